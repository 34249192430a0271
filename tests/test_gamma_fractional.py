"""The linear-fractional prediction of the replayed gamma iteration (issue 19, chain60):
:func:`ambdesign.numerics.fractional_root` against its closed form, and
:func:`ambdesign.numerics.gamma_iteration` with ``fit="fractional"`` against the legacy doubling
and bisection (:func:`ambdesign.numerics.gamma_iteration_legacy`) and the inverse quadratic fit."""

from __future__ import annotations

import numpy as np
import pytest

from ambdesign import numerics
from ambdesign.invert import dobc as db
from ambdesign.recipe import DOBCSpec

from dobc_plant import DT
from dobc_plant import lqg as _lqg
from dobc_plant import plant as _plant


def test_fractional_root_is_exact_on_a_linear_fractional_indicator():
    """s = c (g - g*) / (g - g_p) is linear fractional in g, so its inverse is too: the curve
    through any three of its points has its zero at g* (closed form), to rounding."""
    rng = np.random.default_rng(7)
    for _ in range(50):
        gs, gp, c = rng.uniform(0.5, 50.0), 0.0, rng.uniform(0.1, 10.0)
        gp = gs * rng.uniform(-2.0, 0.9)
        g = np.sort(gs * (1 + rng.uniform(0.01, 2.0, 3)))
        s = c * (g - gs) / (g - gp)
        assert numerics.fractional_root(g, s) == pytest.approx(gs, rel=1e-9)


def test_fractional_root_of_a_singular_system_is_nan():
    assert np.isnan(numerics.fractional_root([1.0, 1.0, 1.0], [1.0, 1.0, 1.0]))


def _oracle(threshold, shape):
    seen = []

    def attempt(g):
        seen.append(g)
        return ("K", g, shape(g, threshold)) if g >= threshold else None
    return attempt, seen


SHAPES = {"linear": lambda g, t: 3.0 * (g - t), "concave": lambda g, t: np.log1p(5.0 * (g - t)),
          "convex": lambda g, t: (g - t) + 2.0 * (g - t) ** 2,
          "pole": lambda g, t: (g - t) / (g - 0.4 * t)}  # 1 / rho(X Z) bends so on the bench's problems


@pytest.mark.parametrize("shape", list(SHAPES), ids=list(SHAPES))
def test_fractional_replay_is_the_legacy_search(shape):
    """On monotone syntheses (thresholds over four decades, with and without a lower bound) the
    same result and the same final bracket, bit for bit, as the legacy search, whatever the
    indicator's shape; no gamma attempted twice; at most two attempts more than the legacy search
    per prediction.  Where the indicator is linear fractional (``pole``) the prediction is exact
    and the fractional fit needs fewer attempts than the inverse quadratic one."""
    f = SHAPES[shape]
    rng = np.random.default_rng(19)
    n = {"legacy": 0, "iqi": 0, "fractional": 0}
    for thr in 10 ** rng.uniform(-1.5, 2.5, 40):
        for below in (0.0, thr * rng.uniform(0.2, 0.9)):
            a0, seen0 = _oracle(thr, f)
            ref = numerics.gamma_iteration_legacy(a0, 1e-3, infeasible_below=below)
            n["legacy"] += len(seen0)
            for fit in ("iqi", "fractional"):
                a1, seen1 = _oracle(thr, f)
                stats = {}
                got = numerics.gamma_iteration(a1, 1e-3, infeasible_below=below, indicator=lambda r: r[2],
                                               stats=stats, fit=fit)
                assert got == ref and got[2] < thr <= got[1]
                assert len(set(seen1)) == len(seen1) and not stats["fallback"]
                assert len(seen1) <= len(seen0) + 2 * 3
                n[fit] += len(seen1)
    print(f"{shape}: attempts {n}")
    if shape == "pole":
        assert n["fractional"] < n["iqi"]


def test_fractional_fit_keeps_the_estimator_of_a_monotone_problem(monkeypatch):
    """The DOBC estimator of the small test plant (peak 40, second-order W_u from 250 Hz), whose
    SB10DD outcomes are monotone on the gammas visited: the same bracket and the same filter, bit
    for bit, with the fractional fit (the default, :data:`ambdesign.invert.dobc.PREDICT_FIT`) and
    with the inverse quadratic one."""
    import control as ct

    spec = DOBCSpec()
    A, B, C, _ = _plant()
    _, L0 = _lqg(A, B, C)
    E = ct.ss(A - L0 @ C, B, C, np.zeros((4, 4)), DT)
    W, Wu = db.weights(spec.tones_hz, 40.0, spec.zeta, spec.wu, 250.0, spec.wu_ratio, DT, order=2)
    got = {}
    for fit in ("iqi", "fractional"):
        monkeypatch.setattr(db, "PREDICT_FIT", fit)
        got[fit] = db.hinf_estimator(E, W, Wu, spec.rho, DT, predict=True)
    (F0, hi0, lo0), (F1, hi1, lo1) = got["iqi"], got["fractional"]
    assert (hi0, lo0) == (hi1, lo1)
    for x in ("A", "B", "C", "D"):
        assert np.array_equal(getattr(F0, x), getattr(F1, x))
