"""AFC analysis against brute force: the LTI equivalents of the real-sine laws against the
adaptive laws themselves, Theorem 3's stability boundary against simulation on a small MIMO
plant, and the dominant-pole computation against Theorem 4 (E = 0)."""

import control as ct
import numpy as np
import pytest

from ambdesign.afc.analysis import dominant_afc_pole, gafc_lti, iafc_lti, pseudo_gradient_lti, theorem3_stable
from ambdesign.afc.theory import dominant_pole


def simulate_law(e, w, mu, d2, d1=0, X=None):
    """The real-sine law itself, one channel per column of e: a += -mu s(t - d2) X^T e, r = a s(t + d1) + b c(t + d1)
    (X = identity: IAFC; X = G: GAFC matrix-multiplication form)."""
    N, n = e.shape
    a = np.zeros(n)
    b = np.zeros(n)
    r = np.zeros((N, n))
    for t in range(N):
        r[t] = a * np.sin(w * (t + d1)) + b * np.cos(w * (t + d1))
        if X is None:
            a = a - mu * np.sin(w * (t - d2)) * e[t]
            b = b - mu * np.cos(w * (t - d2)) * e[t]
        else:
            Xa = X.real * np.sin(w * t) + X.imag * np.cos(w * t)
            Xb = X.real * np.cos(w * t) - X.imag * np.sin(w * t)
            a = a - mu * Xa.T @ e[t]
            b = b - mu * Xb.T @ e[t]
    return r


@pytest.mark.parametrize("d", [0, 3, 10])
def test_iafc_lti_equivalent_is_exact(d):
    rng = np.random.default_rng(d)
    e = rng.standard_normal((500, 2))
    w, mu = 0.37, 0.05
    r = simulate_law(e, w, mu, d)
    K = iafc_lti(mu, [w], d, 2, 1.0) if d else pseudo_gradient_lti(mu, [w], 2, 1.0)
    rl = ct.forced_response(K, np.arange(500), e.T).outputs.T
    np.testing.assert_allclose(r, rl, atol=1e-12)


def test_gafc_matrix_form_lti_equivalent_is_exact():
    rng = np.random.default_rng(1)
    e = rng.standard_normal((400, 2))
    w, mu = 0.5, 0.03
    X = rng.standard_normal((2, 2)) + 1j * rng.standard_normal((2, 2))
    r = simulate_law(e, w, mu, 0, X=X)
    K = gafc_lti(mu, [w], [X], 1.0)
    rl = ct.forced_response(K, np.arange(400), e.T).outputs.T
    np.testing.assert_allclose(r, rl, atol=1e-12)


@pytest.mark.parametrize("w", [0.05, 0.3, 1.2])
def test_dominant_pole_with_ideal_inverse_against_polynomial_roots(w):
    """G F_R = z^-d I (E = 0).  The real-sine law (6.19) is two complex tones +-w with mu / 2 each
    (2 cos(w(d+1)) z - 2 cos(w d) = e^{jw(d+1)} (z - e^{-jw}) + e^{-jw(d+1)} (z - e^{jw})), so the
    closed-loop poles are the roots of (5.55) with mu / 2:
    (zh1 - 1) zh1^d (zh2 - 1) zh2^d + mu/2 [(zh2 - 1) zh2^d + (zh1 - 1) zh1^d] = 0, zh1,2 = z e^{-+jw}."""
    d, mu = 5, 0.02
    delay = ct.ss(np.eye(d, k=-1), np.eye(d, 1), np.eye(1, d, d - 1), [[0.0]], 1.0)
    GF = ct.append(delay, delay)
    p = dominant_afc_pole(GF, iafc_lti(mu, [w], d, 2, 1.0))
    a1, a2 = np.exp(-1j * w), np.exp(1j * w)
    q1 = np.polymul([a1, -1.0], np.r_[a1 ** d, np.zeros(d)])  # (a1 z - 1)(a1 z)^d
    q2 = np.polymul([a2, -1.0], np.r_[a2 ** d, np.zeros(d)])
    poly = np.polyadd(np.polymul(q1, q2), 0.5 * mu * np.polyadd(q1, q2))
    assert p == pytest.approx(np.max(np.abs(np.roots(poly))), rel=1e-6)
    # at low frequency the two halves merge (Remark 8 with m = 2 and mu / 2): Theorem 4 with mu
    if w <= 0.05:
        assert p == pytest.approx(dominant_pole(mu, d), rel=0.02)


def test_theorem3_boundary_against_simulation():
    """G = z^-k M, M with real positive eigenvalues (1.13, 0.67): lambda(G_k) = e^{-j w k} lambda(M),
    so Theorem 3 for the pseudo-gradient (Gamma = Phi = I) holds exactly when cos(w k) > 0, i.e.
    k w < pi / 2 (the closed form; here k = 1 holds, k = 7 fails).  Theorem 3's test, the exact
    dominant pole of the LTI form, and the adaptive law itself simulated in closed loop with the
    plant (its synchronous error decays or grows) all agree with it."""
    w, mu = 0.3, 1e-3
    M = np.array([[1.0, 0.3], [0.2, 0.8]])
    for phase in (0.4, 2.0):
        k = int(round(phase / w))
        expect = k * w < np.pi / 2  # closed form: Re(e^{-jwk} lambda) > 0 for lambda > 0
        Gk = np.exp(-1j * w * k) * M
        assert theorem3_stable(Gk, np.eye(2), np.eye(2)) == expect
        dl = ct.ss(np.eye(k, k=-1), np.eye(k, 1), np.eye(1, k, k - 1), [[0.0]], 1.0)
        G = ct.append(dl, dl) * ct.ss([], [], [], M, 1.0)
        p = dominant_afc_pole(G, pseudo_gradient_lti(mu, [w], 2, 1.0))
        assert (p < 1) == expect
        # brute force: e = d + M r(t - k) with the pseudo-gradient (6.10, 6.11)
        N = 20000
        a, b = np.zeros(2), np.zeros(2)
        r, e = np.zeros((N, 2)), np.zeros((N, 2))
        for t in range(N):
            r[t] = a * np.sin(w * t) + b * np.cos(w * t)
            e[t] = np.array([np.cos(w * t), np.sin(w * t + 1.0)]) + (M @ r[t - k] if t >= k else 0.0)
            a = a - mu * np.sin(w * t) * e[t]
            b = b - mu * np.cos(w * t) * e[t]
        early, late = np.abs(e[1000:3000]).max(), np.abs(e[-2000:]).max()
        assert (late < early) == expect


def test_corollary4_against_the_dominant_pole():
    """G F_R = z^-d diag(0.5, s): E = z^-d diag(0.5, 1 - s); with s = -0.5 the second channel's
    |lambda| cos(w d + angle lambda) = 1.5 > 1 (5.40 violated) and a small mu is unstable."""
    from ambdesign.afc.analysis import corollary4_margin

    d, w = 3, 0.2
    delay = ct.ss(np.eye(d, k=-1), np.eye(d, 1), np.eye(1, d, d - 1), [[0.0]], 1.0)
    for s, holds in ((0.8, True), (-0.5, False)):
        GF = ct.append(delay, delay) * ct.ss([], [], [], np.diag([0.5, s]), 1.0)
        ident = ct.ss([], [], [], np.eye(2), 1.0)
        m = corollary4_margin(GF, ident, d, [w / (2 * np.pi)], 1.0)[0]
        assert (m > 0) == holds
        p = dominant_afc_pole(GF, iafc_lti(1e-3, [w], d, 2, 1.0))
        assert (p < 1) == holds


def test_corollary5_phase_of_a_pure_delay_is_zero():
    from ambdesign.afc.analysis import corollary5_phase_deg

    d = 4
    delay = ct.ss(np.eye(d, k=-1), np.eye(d, 1), np.eye(1, d, d - 1), [[0.0]], 1.0)
    ph = corollary5_phase_deg(ct.append(delay, delay), ct.ss([], [], [], -np.eye(2), 1.0) * -1, d, [0.01, 0.1, 0.3], 1.0)
    np.testing.assert_allclose(ph, 0.0, atol=1e-9)


@pytest.mark.parametrize("d,eta", [(3, 2e-4), (10, 5e-5)])
def test_chirp_residual_against_the_adaptive_law(d, eta):
    """Complex IAFC with the exact delayed phase on a linear chirp, G F_R = z^-d: the simulated
    steady residual equals |S(e^{j eta d})| of the demodulated LTI loop (Theorem 4's polynomial)."""
    from ambdesign.afc.chirp import chirp_residual

    mu, N, A = 0.05, 6000, 1.3
    t = np.arange(N)
    phi = 0.2 * t + 0.5 * eta * t ** 2
    dist = A * np.exp(1j * phi)
    q = 0.0 + 0.0j
    r = np.zeros(N, complex)
    e = np.zeros(N, complex)
    for k in range(N):
        r[k] = q * np.exp(1j * phi[k])
        e[k] = dist[k] + (r[k - d] if k >= d else 0.0)
        if k >= d:  # the adaptation starts once the phase history reaches d samples back
            q = q - mu * np.exp(-1j * phi[k - d]) * e[k]
    tail = np.abs(e[-500:]) / A
    assert np.allclose(tail, chirp_residual(mu, d, eta), rtol=1e-6)


@pytest.mark.parametrize("d,f_hz", [(10, 500.0), (10, 2500.0), (3, 500.0)])
def test_gain_limits_by_speed_against_the_polynomial(d, f_hz):
    """mu_bar(w), mu_o(w) of the real-sine IAFC on G F_R = z^-d against the roots of its
    characteristic polynomial z^d (z^2 - 2 cos w z + 1) + mu (cos(w(d+1)) z - cos(w d)) = 0
    (brentq and bounded minimisation on max |root|); well inside the band a real sine with mu is
    two complex tones with mu / 2, so mu_bar -> 2 x (5.44) and mu_o -> 2 x (5.45)."""
    import control as ct
    from scipy.optimize import brentq, minimize_scalar

    from ambdesign.afc.analysis import gain_limits_by_speed
    from ambdesign.afc.theory import mu_max_closed, mu_opt_closed

    dt = 1e-4
    w = 2 * np.pi * f_hz * dt
    G = ct.ss(np.eye(d, k=-1), np.eye(d, 1), np.eye(1, d, d - 1), [[0.0]], dt)

    def rho(mu):
        c = np.zeros(d + 3)
        c[:3] = [1.0, -2 * np.cos(w), 1.0]
        c[-2:] += mu * np.array([np.cos(w * (d + 1)), -np.cos(w * d)])
        return float(np.abs(np.roots(c)).max())

    mb, mo, po = gain_limits_by_speed(G, [f_hz], [1], d, dt, mu_opt_closed(d))
    grid = np.geomspace(1e-3, 2.0, 400)
    k = int(np.argmax([rho(x) >= 1 for x in grid]))
    ref_mb = brentq(lambda x: rho(x) - 1.0, grid[k - 1], grid[k], xtol=1e-10)
    assert mb[0] == pytest.approx(ref_mb, rel=2e-3)
    j = int(np.argmin([rho(x) for x in grid[:k]]))
    ref = minimize_scalar(rho, bounds=(grid[max(j - 1, 0)], grid[j + 1]), method="bounded", options=dict(xatol=1e-9))
    assert po[0] == pytest.approx(ref.fun, rel=1e-3)
    if d == 10 and f_hz == 2500.0:  # the two-tone picture is approximate: measured 4.8 % and 4.4 % off
        assert mb[0] == pytest.approx(2 * mu_max_closed(d), rel=0.06)
        assert mo[0] == pytest.approx(2 * mu_opt_closed(d), rel=0.06)


@pytest.mark.parametrize("omegas,d", [([0.37], 10), ([0.05, 0.1], 3), ([1.2, 2.4], 0)])
def test_direct_iafc_realisation_against_the_transfer_function_conversion(omegas, d):
    """The IAFC built directly (iafc_matrices) and through python-control's tf -> ss conversion
    (SLICOT TD04AD, the code before issue 19) are the same system: equal Markov parameters, and
    the same dominant pole in the loop with a plant."""
    from ambdesign.afc.analysis import iafc_lti_tf, iafc_matrices

    mu, n = 0.04, 3
    A, B, C = iafc_matrices(mu, omegas, d, n)
    K = iafc_lti_tf(mu, omegas, d, n, 1.0)
    assert A.shape == K.A.shape
    Ak, Bk, Ck = (np.asarray(x) for x in (K.A, K.B, K.C))
    for k in range(12):  # impulse response C A^k B of both realisations
        np.testing.assert_allclose(C @ np.linalg.matrix_power(A, k) @ B,
                                   Ck @ np.linalg.matrix_power(Ak, k) @ Bk, atol=1e-12)
    rng = np.random.default_rng(3)
    Ag = rng.standard_normal((6, 6))
    Ag *= 0.9 / np.max(np.abs(np.linalg.eigvals(Ag)))  # a stable plant, spectral radius 0.9
    G = ct.ss(Ag, rng.standard_normal((6, n)), 0.1 * rng.standard_normal((n, 6)), np.zeros((n, n)), 1.0)
    assert dominant_afc_pole(G, (A, B, C)) == pytest.approx(dominant_afc_pole(G, K), rel=1e-10)


def test_delay_search_is_the_same_on_one_thread_and_on_two(monkeypatch):
    """The delays are searched as independent tasks on Dask's threaded scheduler: the choice, the
    table and the poles are bit for bit those of the serial search, and the log keeps delay order."""
    from ambdesign.afc.analysis import choose_delay_and_gain

    def delay(d):
        return ct.ss(np.eye(d, k=-1), np.eye(d, 1), np.eye(1, d, d - 1), [[0.0]], 1e-4)

    GF = {d: ct.append(delay(d), delay(d)) * ct.ss([], [], [], np.array([[0.9, 0.05], [0.0, 0.8]]), 1e-4)
          for d in (2, 5, 8)}
    out = {}
    for n in ("1", "2"):
        monkeypatch.setenv("AMB_THREADS", n)
        lines = []
        out[n] = (choose_delay_and_gain(GF, np.linspace(20, 500, 4), [1], 1e-4, gain_margin=2.0, log=lines.append), lines)
    (a, la), (b, lb) = out["1"], out["2"]
    assert (a.d, a.mu, a.p_worst) == (b.d, b.mu, b.p_worst)
    np.testing.assert_array_equal(a.p_by_speed, b.p_by_speed)
    assert a.table == b.table and la == lb and [int(line.split("d = ")[1][:2]) for line in la] == [2, 5, 8]
