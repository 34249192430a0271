"""An unstable model-matching filter is a failed synthesis (ValueError, which the invert stage
reports and leaves that estimator out), not SLICOT AB09AD's arithmetic error escaping as an
internal error (exit 3): measured on zoo_s0_001 with a 30-state model, where the bank's F_i came
out unstable and ``reduce_stable`` raised "state matrix A is not convergent"."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from ambdesign.invert import dobc as db
from ambdesign.stages.invert import _estimator
from dobc_plant import DT, lqg, plant


def _unstable(n=3, radius=1.02):
    """A filter with one pole outside the unit circle (|z| = radius) and 4 inputs / 1 output."""
    A = np.diag([radius] + [0.5] * (n - 1))
    return ct.ss(A, np.ones((n, 4)), np.ones((1, n)), np.zeros((1, 4)), DT)


def test_stable_filter_passes_through_and_unstable_is_refused_with_its_radius():
    F = _unstable(radius=0.9)
    assert db._stable_filter(F, "F") is F
    with pytest.raises(ValueError, match=r"F_2 synthesised unstable \(spectral radius 1\.020000"):
        db._stable_filter(_unstable(), "F_2")


def test_design_bank_refuses_an_unstable_bank_filter_and_the_task_reports_it(monkeypatch):
    """design_bank with a synthesis returning an unstable F_i: a ValueError naming the filter; the
    invert stage's task wrapper turns it into (None, None, why), so the stage warns and goes on
    (or withholds the DOBC when it is the recipe's estimator) instead of crashing."""
    A, B, C, _ = plant()
    K, L0 = lqg(A, B, C)
    R = db.observer_residual(A, B, C, L0, DT)
    gens = [ct.ss(R[0].A, np.hstack([R[0].B, R[1].B]), R[0].C[[i]], np.hstack([R[0].D, R[1].D])[[i]], DT)
            for i in range(4)]
    monkeypatch.setattr(db, "estimator", lambda *a, **k: (_unstable(), 1.0, 0.5))
    with pytest.raises(ValueError, match="the bank's F_1 synthesised unstable"):
        db.design_bank(A, B, C, DT, gens, None, None, 1e-3, 1e-6)

    def synth(W, Wu):
        return db.design_bank(A, B, C, DT, gens, W, Wu, 1e-3, 1e-6)

    dd, a, why = _estimator(synth, None, None, assess=lambda d: pytest.fail("an unstable design was assessed"))
    assert dd is None and a is None and "unstable" in why
