"""The fixed-lag smoother in closed form (issue 14, s37: the lag rule's cost): one DARE on the lag-free
state and the smoother's gains g_j = cf P (A_s - K C_s)^T^j C_s^T Sinn^-1 (Anderson & Moore ch. 7.3),
against the lag-augmented DARE (scipy) and the Lyapunov error variance of the estimator it builds."""

import numpy as np
import pytest

from ambdesign.detect import estimator as es

DT = 1e-4


def _problem(seed=0, n=8, m=4, p=4):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= 0.95 / np.max(np.abs(np.linalg.eigvals(A)))
    B, C = rng.standard_normal((n, m)), rng.standard_normal((p, n))
    L = 0.1 * rng.standard_normal((n, p))
    A = A - L @ C
    A *= 0.95 / max(np.max(np.abs(np.linalg.eigvals(A))), 0.95)
    U = np.linalg.qr(rng.standard_normal((p, 2)))[0]
    return A, B[:, [0]], B[:, 1:], L, U @ U.T, C


@pytest.mark.parametrize("delay", [0, 1, 7, 30])
def test_the_closed_form_is_the_augmented_dare(delay):
    Ab, Bt, Bn, L, H, C = _problem()
    kw = dict(delay=delay, bandwidth_hz=100.0, rho_n=1.0, rho_w=3.0)
    F1, U1, e1 = es.fixed_lag_estimator(Ab, Bt, Bn, L, H, C, DT, **kw)
    F2, U2, e2 = es.fixed_lag_estimator_augmented(Ab, Bt, Bn, L, H, C, DT, **kw)
    np.testing.assert_allclose(U1, U2)
    assert e1 == pytest.approx(e2, rel=1e-9)
    z = np.exp(1j * np.linspace(0.01, 3.1, 40))
    f1, f2 = np.array([F1(x) for x in z]), np.array([F2(x) for x in z])
    # the augmented DARE's own accuracy (scipy's Schur method on n + nw + d states) is about 1e-9 here
    np.testing.assert_allclose(f1, f2, atol=1e-7 * np.abs(f2).max())
    # and the error the closed form states is the estimator's by one Lyapunov equation (eq. 4.13's H2 norm)
    ev = es.error_variance(F1, Ab, Bt, Bn, L, U1, C, DT, **kw)
    assert ev == pytest.approx(e1, rel=1e-8)


def test_the_error_curve_falls_to_the_smoothing_limit():
    Ab, Bt, Bn, L, H, C = _problem(1)
    sm = es.fixed_lag_smoother(Ab, Bt, Bn, L, H, C, DT, lags=200, bandwidth_hz=100.0, rho_n=1.0, rho_w=3.0)
    E = sm.errors()
    assert np.all(np.diff(E) <= 1e-15) and E[0] < 1.0 and E[-1] > 0.0
    assert all(sm.error(d) == pytest.approx(E[d], rel=1e-12) for d in (0, 3, 200))
    # the terms fall as the filter's closed loop: |g_j| <= c rho^j
    rho = np.max(np.abs(np.linalg.eigvals(sm.As - sm.Kp @ sm.Cs)))
    assert sm.h[150] <= sm.h[:10].max() * rho ** (2 * 140)
    # a smoother computed for more lags builds the same estimator
    F1, _, e1 = es.fixed_lag_estimator(Ab, Bt, Bn, L, H, C, DT, delay=12, bandwidth_hz=100.0, rho_n=1.0, rho_w=3.0,
                                       smoother=sm)
    F2, _, e2 = es.fixed_lag_estimator(Ab, Bt, Bn, L, H, C, DT, delay=12, bandwidth_hz=100.0, rho_n=1.0, rho_w=3.0)
    assert e1 == e2
    np.testing.assert_array_equal(F1.A, F2.A)
