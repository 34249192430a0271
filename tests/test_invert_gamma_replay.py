"""The replayed gamma iteration (:func:`ambdesign.numerics.gamma_iteration` with an indicator,
issue 19) against the legacy doubling and bisection (:func:`ambdesign.numerics.gamma_iteration_legacy`)
and against a brute-force bisection of SB10DD's feasibility from a wide bracket."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
import slycot

from ambdesign import numerics
from ambdesign.invert import dobc as db
from ambdesign.recipe import DOBCSpec

from dobc_plant import DT
from dobc_plant import lqg as _lqg
from dobc_plant import plant as _plant

SPEC = DOBCSpec()


def _oracle(threshold, shape):
    """A monotone synthesis: feasible above ``threshold``, its result carrying an indicator that
    vanishes there (``shape`` of the distance: linear, concave or convex), and the gammas attempted."""
    seen = []

    def attempt(g):
        seen.append(g)
        return ("K", g, shape(g - threshold)) if g >= threshold else None
    return attempt, seen


@pytest.mark.parametrize("shape, fewer", [(lambda x: 3.0 * x, True), (lambda x: np.log1p(5.0 * x), True),
                                          (lambda x: x + 2.0 * x * x, False)], ids=["linear", "concave", "convex"])
def test_replay_is_the_legacy_search_with_fewer_attempts(shape, fewer):
    """On monotone syntheses (thresholds spread over four decades, with and without a lower bound):
    the same result, the same final bracket, bit for bit, as the legacy search; at most two
    attempts more than it per prediction (a wrong prediction's two attempts).  Together fewer
    attempts where the indicator is linear or concave next to the optimum (1 / rho(X Z) of the
    bench's estimator problems is close to linear); more where it is convex (measured: 1240
    against 1092 here), which is why the matching problems keep the legacy search."""
    rng = np.random.default_rng(19)
    n_legacy = n_new = 0
    for thr in 10 ** rng.uniform(-1.5, 2.5, 40):
        for below in (0.0, thr * rng.uniform(0.2, 0.9)):
            a0, seen0 = _oracle(thr, shape)
            a1, seen1 = _oracle(thr, shape)
            ref = numerics.gamma_iteration_legacy(a0, 1e-3, infeasible_below=below)
            stats = {}
            got = numerics.gamma_iteration(a1, 1e-3, infeasible_below=below, indicator=lambda r: r[2], stats=stats)
            assert got == ref and got[2] < thr <= got[1] and got[0] == ("K", got[1], shape(got[1] - thr))
            assert len(seen1) <= len(seen0) + 2 * 3 and stats["attempts"] == len(seen1) and not stats["fallback"]
            assert len(set(seen1)) == len(seen1)  # no gamma attempted twice
            n_legacy += len(seen0)
            n_new += len(seen1)
    print(f"attempts: legacy {n_legacy}, replayed {n_new}")
    assert (n_new < n_legacy) == fewer


def test_replay_answer_is_admissible_when_the_synthesis_is_not_monotone():
    """A synthesis with a hole (infeasible on (1.3, 1.31) above a threshold at 1.2, as SB10DD can be
    next to the optimum): whatever path is taken, the answer is an attempt's own result at the
    returned gamma, the lower end failed (or lies below the bound) and the bracket has the width asked."""
    for hole in ((1.3, 1.31), (1.2001, 1.2004), (1.25, 1.5)):
        def attempt(g):
            ok = g >= 1.2 and not (hole[0] < g < hole[1])
            return ("K", g, g - 1.2) if ok else None
        best, hi, lo = numerics.gamma_iteration(attempt, 1e-3, indicator=lambda r: r[2])
        assert best == attempt(hi) and attempt(lo) is None and hi - lo <= 1e-3 * hi


def test_replay_raises_as_the_legacy_search():
    with pytest.raises(ValueError, match="no admissible gamma below 10"):
        numerics.gamma_iteration(lambda g: None, 1e-3, cap=10.0, indicator=lambda r: 1.0)


def _problem(peak, order, fraction, channel=None):
    A, B, C, _ = _plant()
    _, L0 = _lqg(A, B, C)
    E = ct.ss(A - L0 @ C, B, C, np.zeros((4, 4)), DT)
    if channel is not None:
        E = E[channel, channel]
    W, Wu = db.weights(SPEC.tones_hz, peak, SPEC.zeta, SPEC.wu, fraction * 1000.0, SPEC.wu_ratio, DT, order=order)
    return E, W, Wu


@pytest.mark.parametrize("peak, order, fraction, channel, same", [(40.0, 2, 0.25, None, True),
                                                                  (160.0, 4, 0.0625, None, False),
                                                                  (10.0, 3, 0.125, 0, True)])
def test_estimator_replay_against_legacy(peak, order, fraction, channel, same, monkeypatch):
    """The DOBC estimator synthesis (eq. 4.9/4.13 in H-infinity) of the small test plant with
    ``predict=True``: an admissible answer (SB10DD succeeds with a stable filter at the returned
    gamma and fails at the returned lower end, the bracket as narrow as asked), with at most two
    SB10DD calls more than the legacy search per prediction.  Where SB10DD's outcomes are monotone
    on the legacy search's gammas the bracket and filter are the legacy ones bit for bit; the
    second problem is not (SB10DD fails at 1000 on this plant, and next to the optimum), and the
    replay ends elsewhere (80.06 against 80.69): why ``predict`` is not the default."""
    E, W, Wu = _problem(peak, order, fraction, channel)
    calls = []
    real = slycot.sb10dd

    def counting(*a, **k):
        calls.append(a[5])
        return real(*a, **k)
    monkeypatch.setattr(slycot, "sb10dd", counting)
    F0, hi0, lo0 = db.hinf_estimator(E, W, Wu, SPEC.rho, DT)
    n_legacy = len(calls)
    calls.clear()
    F1, hi1, lo1 = db.hinf_estimator(E, W, Wu, SPEC.rho, DT, predict=True)
    print(f"SB10DD calls: legacy {n_legacy}, replayed {len(calls)}; gamma {hi0} -> {hi1}")
    assert len(calls) <= n_legacy + 2 * 3
    assert ((hi1, lo1) == (hi0, lo0)) == same
    if same:
        for x in ("A", "B", "C", "D"):
            assert np.array_equal(getattr(F1, x), getattr(F0, x))
    monkeypatch.setattr(slycot, "sb10dd", real)
    P = db.matching_plant(E, W, Wu, SPEC.rho)
    q, p = E.ninputs, E.noutputs

    def synth(g):
        try:
            return slycot.sb10dd(P[0].shape[0], 2 * q + p, 2 * q + p, q, p, g, *P)
        except slycot.exceptions.SlycotError:
            return None
    out = synth(hi1)
    assert out is not None and numerics.is_schur(out[1]) and np.array_equal(out[1], F1.A)
    low = synth(lo1) if lo1 >= db.weight_bound(W, Wu, DT) else None
    assert low is None or not numerics.is_schur(low[1])
    assert hi1 - lo1 <= 1e-3 * hi1
