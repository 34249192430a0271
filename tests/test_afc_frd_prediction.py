"""The IAFC's dominant pole predicted from a sweep FRD (issues 14, 18): the loop from a plant FRD
and the LQGi by exact algebra, the tone correction (FRD = model: the model's prediction), the
refusal outside the sweep, and brute-force simulation of the linear loop."""

import control as ct
import numpy as np
import pytest

from ambdesign.afc.analysis import iafc_lti
from ambdesign.afc.design import _tone_correction, frd_closed_loop, frd_mismatch_at, frd_pole_at_speed, pole_at_speed
from ambdesign.afc.sim import closed_loop, dc_block, lqgi_with_r1
from ambdesign.lti import freqresp

DT = 1e-4
N = 4


def _plant_and_lqgi(seed=3):
    """A stable 4 x 4 discrete plant and an observer-based controller with integrators (eq. 6.3's
    structure, gains chosen small enough that the loop is stable)."""
    rng = np.random.default_rng(seed)
    n = 6
    A = np.diag(rng.uniform(0.3, 0.8, n)) + 0.02 * rng.standard_normal((n, n))
    B, C = rng.standard_normal((n, N)), rng.standard_normal((N, n))
    D = np.zeros((N, N))
    K0 = 0.05 * rng.standard_normal((N, n))
    Ki = 0.01 * rng.standard_normal((N, N))
    L0 = 0.05 * rng.standard_normal((n, N))
    return (A, B, C, D), lqgi_with_r1(K0, Ki, L0, A, B, C, DT)


@pytest.mark.parametrize("cfg, obj", [(1, "u"), (1, "y"), (2, "u"), (2, "y")])
def test_frd_closed_loop_is_the_state_space_closed_loop(cfg, obj):
    plant, Kr1 = _plant_and_lqgi()
    f = np.array([10.0, 120.0, 500.0, 2100.0])
    P = freqresp(ct.ss(*plant, DT), f, DT)
    got = frd_closed_loop(P, freqresp(Kr1, f, DT), cfg, obj)
    ref = freqresp(closed_loop(cfg, Kr1, plant, slice(0, 4) if obj == "u" else slice(4, 8)), f, DT)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_tone_correction_matches_value_and_slope_at_both_tones():
    rng = np.random.default_rng(1)
    X = rng.standard_normal((N, N)) + 1j * rng.standard_normal((N, N))
    dX = rng.standard_normal((N, N)) + 1j * rng.standard_normal((N, N))
    f0 = 500.0
    w = 2 * np.pi * f0 * DT
    Cz = _tone_correction(X, dX, w, DT)
    Hp, Hm = freqresp(Cz, [f0, -f0], DT)
    np.testing.assert_allclose(Hp, X, atol=1e-12)
    np.testing.assert_allclose(Hm, X.conj(), atol=1e-12)
    h = 1e-3  # Hz: central difference of the realised filter against the slope asked for (per rad/sample)
    a, b = freqresp(Cz, [f0 - h, f0 + h], DT)
    np.testing.assert_allclose((b - a) / (2 * 2 * np.pi * h * DT), dX, rtol=0, atol=1e-6 * np.abs(dX).max())
    C1 = _tone_correction(np.eye(N, dtype=complex), np.zeros((N, N)), w, DT)
    np.testing.assert_allclose(C1.D, np.eye(N), atol=1e-14)
    np.testing.assert_allclose(C1.C, 0, atol=1e-14)


def test_mismatch_interpolant_is_exact_on_a_quadratic():
    """The mismatch X(f) = I + Q0 + Q1 f + Q2 f^2 sampled at sweep points: value and slope between
    them are the quadratic's (the stated interpolation is the 3-point Lagrange one)."""
    G, _ = _loop()
    rng = np.random.default_rng(4)
    Q = [0.1 * (rng.standard_normal((N, N)) + 1j * rng.standard_normal((N, N))) for _ in range(3)]
    f = np.array([100.0, 300.0, 480.0, 540.0, 700.0])
    Xq = lambda x: np.eye(N) + Q[0] + Q[1] * x / 500 + Q[2] * (x / 500) ** 2
    G_frd = np.array([gk @ Xq(x) for gk, x in zip(freqresp(G, f, DT), f)])
    s = 510.0
    X, dX = frd_mismatch_at(G, f, G_frd, s, DT)
    np.testing.assert_allclose(X, Xq(s), atol=1e-12)
    np.testing.assert_allclose(dX, (Q[1] / 500 + 2 * Q[2] * s / 500 ** 2) / (2 * np.pi * DT), atol=1e-9)


def _loop(d=3, a=0.3, seed=0):
    """G (4 x 4, first-order lags with weak coupling) and F_R = z^-(d-1): G F_R ~ z^-d at low frequency."""
    rng = np.random.default_rng(seed)
    lag = ct.ss(ct.tf([1 - a], [1, -a], DT))
    G = ct.append(*[lag] * N)
    G = G * ct.ss(np.zeros((0, 0)), np.zeros((0, N)), np.zeros((N, 0)), np.eye(N) + 0.05 * rng.standard_normal((N, N)), DT)
    F = ct.ss(ct.tf([1], [1] + [0] * (d - 1), DT))
    return G, ct.append(*[F] * N)


@pytest.mark.parametrize("speed", [100.0, 500.0, 517.3])  # on sweep points and between them
@pytest.mark.parametrize("blocker", [False, True])
def test_frd_equal_to_model_gives_the_model_prediction(speed, blocker):
    G, F = _loop()
    d, mu = 3, 0.03
    f = np.array([50.0, 100.0, 250.0, 500.0, 540.0, 1000.0])
    H = dc_block(1.0, DT) if blocker else None
    p_model = pole_at_speed(G if H is None else H * G, F, mu, d, speed, DT)
    p_frd = frd_pole_at_speed(G, F, mu, d, speed, DT, f, freqresp(G, f, DT), H)
    assert abs(p_frd - p_model) < 1e-9


def test_frd_prediction_refuses_outside_the_sweep():
    G, F = _loop()
    f = np.array([50.0, 100.0, 500.0])
    with pytest.raises(ValueError, match="outside the sweep"):
        frd_pole_at_speed(G, F, 0.03, 3, 600.0, DT, f, freqresp(G, f, DT))
    with pytest.raises(ValueError, match="outside the sweep"):
        frd_pole_at_speed(G, F, 0.03, 3, 20.0, DT, f, freqresp(G, f, DT))


def _simulated_rate(Gt, F, mu, d, speed, n=20000):
    """Brute force: the linear loop e = e_d - ..., e = Gt F r + e_d, r = K_IAFC e (6.19) stepped
    sample by sample with a synchronous disturbance e_d switched on with the AFC; the decay rate of
    the 1x envelope of e, fitted between 1e-3 and 1e-7 of its start (deeper than verify's decay gate,
    10 % to 0.1 %: noise-free, so the tail where the slowest AFC mode alone remains)."""
    L = Gt * F
    K = iafc_lti(mu, [2 * np.pi * speed * DT], d, N, DT)
    xl, xk = np.zeros(L.nstates), np.zeros(K.nstates)
    t = np.arange(n)
    ed = np.outer(np.sin(2 * np.pi * speed * DT * t), np.arange(1, N + 1))
    e = np.empty((n, N))
    for k in range(n):
        r = K.C @ xk
        e[k] = L.C @ xl + L.D @ r + ed[k]
        xl = L.A @ xl + L.B @ r
        xk = K.A @ xk + K.B @ e[k]
    win = int(round(1 / (speed * DT)))
    m = n // win
    ph = 2 * np.pi * speed * DT * t[:m * win]
    z = (e[:m * win] * np.exp(-1j * ph)[:, None]).reshape(m, win, N).mean(axis=1)
    env = np.linalg.norm(z, axis=1)
    k1, k2 = int(np.argmax(env < 1e-3 * env[0])), int(np.argmax(env < 1e-7 * env[0]))
    assert k2 > k1 + 5
    slope = np.polyfit((np.arange(k1, k2) + 0.5) * win, np.log(env[k1:k2]), 1)[0]
    return -slope


@pytest.mark.parametrize("gain, lag", [(0.8, None), (1.2, None), (1.0, 0.5)])
def test_frd_prediction_against_simulation_of_the_true_loop(gain, lag):
    """The model G, the 'rig' Gt = G S (S a gain error, or a mismatched lag): the FRD path sees only
    Gt's FRD, and predicts the rate the simulated true loop decays at; the model path does not."""
    G, F = _loop()
    d, mu, speed = 3, 0.03, 500.0
    S = ct.ss(np.zeros((0, 0)), np.zeros((0, N)), np.zeros((N, 0)), gain * np.eye(N), DT)
    if lag is not None:  # an extra lag the model lacks: a phase error at the tone
        S = ct.append(*[ct.ss(ct.tf([1 - lag], [1, -lag], DT))] * N)
    Gt = G * S
    f = np.array([100.0, 250.0, 480.0, 500.0, 540.0])
    p_frd = frd_pole_at_speed(G, F, mu, d, speed, DT, f, freqresp(Gt, f, DT))
    p_model = pole_at_speed(G, F, mu, d, speed, DT)
    rate = _simulated_rate(Gt, F, mu, d, speed)
    p_true = pole_at_speed(Gt, F, mu, d, speed, DT)  # the true loop's own prediction (exact eigenvalues)
    assert abs(rate / -np.log(p_true) - 1) < 0.01  # the simulation measures the dominant pole
    if lag is None:  # a gain error: C = S exactly, the FRD's prediction is the true loop's
        assert abs(p_frd - p_true) < 1e-12
    assert abs(rate / -np.log(p_frd) - 1) < 0.02
    assert abs(rate / -np.log(p_model) - 1) > 0.1  # the mismatch matters: the test can tell the two apart
