"""The comparison laws of ch. 6.2 (issue 18): the pseudo-gradient (6.10-6.12), the GAFC with
Gamma = G_hat^H, Phi = I (6.13), Theorem 3 for arbitrary Gamma/Phi and Remark 4's F_L, each
against an independent reference: the real-sine laws written out sample by sample, the closed
forms of Theorem 3 on scalar and static plants, and the realisations of ``afc/sim.py`` run in a
diagram with a small LTI plant against the LTI equivalent's closed-loop response."""

import control as ct
import numpy as np
import pytest
from scipy.signal import dlsim

from ambdesign.afc.analysis import (afc_matrices, afc_poles, error_weight, law_poles_by_speed, law_product,
                                    pseudo_gradient_lti, theorem3_margin, theorem3_poles, theorem3_stable)


def simulate_general_law(e, w, mu, Gamma, Phi):
    """The real-sine AFC (6.7, 6.8) with arbitrary complex Gamma, Phi, written out:
    a += -mu (Re Phi sin wt - Im Phi cos wt) e, b += -mu (Re Phi cos wt + Im Phi sin wt) e,
    r = (Re Gamma a - Im Gamma b) sin wt + (Re Gamma b + Im Gamma a) cos wt."""
    N, n = e.shape
    a, b = np.zeros(n), np.zeros(n)
    r = np.zeros((N, n))
    for t in range(N):
        s, c = np.sin(w * t), np.cos(w * t)
        r[t] = (Gamma.real @ a - Gamma.imag @ b) * s + (Gamma.real @ b + Gamma.imag @ a) * c
        a = a - mu * (Phi.real * s - Phi.imag * c) @ e[t]
        b = b - mu * (Phi.real * c + Phi.imag * s) @ e[t]
    return r


def delay(k: int, dt: float = 1.0) -> ct.StateSpace:
    if k == 0:
        return ct.ss([], [], [], [[1.0]], dt)
    return ct.ss(np.eye(k, k=-1), np.eye(k, 1), np.eye(1, k, k - 1), [[0.0]], dt)


@pytest.mark.parametrize("which", ["general", "pseudo_gradient", "gafc_613"])
def test_forward_form_69_is_the_real_sine_law(which):
    """(6.9) depends on Gamma Phi only: the written-out law with Gamma, Phi equals afc_matrices
    with their product, for random complex Gamma, Phi, for the pseudo-gradient (Gamma = Phi = I,
    6.10-6.12) and for 6.13 (Gamma = G_hat^H, Phi = I)."""
    rng = np.random.default_rng(7)
    n, w, mu = 3, 0.45, 0.04
    Gh = rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n))
    Gamma, Phi = {"general": (rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n)),
                              rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n))),
                  "pseudo_gradient": (np.eye(n), np.eye(n)),
                  "gafc_613": (Gh.conj().T, np.eye(n))}[which]
    GP = {"general": Gamma @ Phi, "pseudo_gradient": law_product("pseudo_gradient", None, w, n=n),
          "gafc_613": law_product("gafc", Gh, w)}[which]
    e = rng.standard_normal((400, n))
    r = simulate_general_law(e, w, mu, Gamma, Phi)
    A, B, C = afc_matrices(mu, [w], [GP])
    rl = ct.forced_response(ct.ss(A, B, C, np.zeros((n, n)), 1.0), np.arange(400), e.T).outputs.T
    np.testing.assert_allclose(r, rl, atol=1e-11)
    if which == "pseudo_gradient":  # and (6.12) as the module always built it
        rp = ct.forced_response(pseudo_gradient_lti(mu, [w], n, 1.0), np.arange(400), e.T).outputs.T
        np.testing.assert_allclose(r, rp, atol=1e-11)


@pytest.mark.parametrize("k", [3, 4, 5, 6, 7])
def test_theorem3_boundary_scalar_closed_form_and_simulation(k):
    """Scalar plant G = g z^-k at w = 0.3: Theorem 3 holds iff Re(g e^{-jwk}) > 0, i.e.
    k < pi / (2 w) = 5.24 (the closed-form boundary: k = 3, 4, 5 stable, 6, 7 unstable), and the
    small-mu pole is |e^{jw}(1 - mu/2 g e^{-jwk})|; the pseudo-gradient law itself, simulated in
    closed loop with the plant, converges or diverges accordingly at that rate."""
    w, g, mu = 0.3, 0.8, 2e-3
    expect = k * w < np.pi / 2
    Gk = g * np.exp(-1j * w * k) * np.eye(1)
    assert theorem3_stable(Gk, np.eye(1), np.eye(1)) == expect
    p_closed = abs(theorem3_poles(Gk, np.eye(1), w, mu)[0])
    assert p_closed == pytest.approx(abs(1 - 0.5 * mu * g * np.exp(-1j * w * k)))
    G = delay(k) * g
    p_exact = float(np.abs(afc_poles(G, afc_matrices(mu, [w], [np.eye(1)]))).max())
    assert (p_exact < 1) == expect
    # first order in mu (5.28): 6 % off at k = 5, where cos(w k) = 0.07 makes the first-order term small
    assert np.log(p_exact) == pytest.approx(np.log(p_closed), rel=0.1)
    # brute force: e = d + g r(t - k), pseudo-gradient (6.10, 6.11)
    N = 30000
    t = np.arange(N)
    dist = np.cos(w * t + 0.7)
    a = b = 0.0
    r, e = np.zeros(N), np.zeros(N)
    for i in range(N):
        r[i] = a * np.sin(w * i) + b * np.cos(w * i)
        e[i] = dist[i] + (g * r[i - k] if i >= k else 0.0)
        a -= mu * np.sin(w * i) * e[i]
        b -= mu * np.cos(w * i) * e[i]
    env = np.abs(np.convolve(e * np.exp(-1j * w * t), np.ones(200) / 200, mode="valid"))[::200]
    lo, hi = 20, 120  # windows 4000 .. 24000 samples: past the start, before a floor
    rate = np.polyfit(np.arange(lo, hi) * 200.0, np.log(env[lo:hi]), 1)[0]
    assert (rate < 0) == expect
    assert rate == pytest.approx(np.log(p_exact), rel=0.1)


def test_theorem3_mimo_margin_is_the_closed_form():
    """G = z^-k M with M's eigenvalues real positive: Re lambda(G_k) = cos(w k) lambda(M), so the
    margin of (5.25) is cos(w k) min lambda(M) (k w < pi / 2) or cos(w k) max lambda(M) beyond."""
    M = np.array([[1.0, 0.3], [0.2, 0.8]])
    lam = np.linalg.eigvals(M).real
    w = 0.3
    for k in (1, 7):
        Gk = np.exp(-1j * w * k) * M
        ref = np.cos(w * k) * (lam.min() if np.cos(w * k) > 0 else lam.max())
        assert theorem3_margin(Gk, np.eye(2)) == pytest.approx(ref)


def test_gafc_small_mu_poles_are_corollary3():
    """G = G_hat (static, complex at the tone): the GAFC's AFC poles are e^{jw}(1 - mu/2 sigma_l^2)
    (Corollary 3, 5.35, for a real sine), computed exactly by law_poles_by_speed for a small mu."""
    rng = np.random.default_rng(2)
    M = rng.standard_normal((3, 3))
    G = ct.ss([], [], [], M, 1e-4)
    f, mu = 500.0, 1e-3
    s = np.linalg.svd(M, compute_uv=False)
    p = law_poles_by_speed(G, "gafc", mu, [f], 1e-4, fastest=True)[0]
    # first order in mu sigma^2 (at most 0.012 here): 1 - |p| within 1 %
    assert 1 - p == pytest.approx(0.5 * mu * np.array([s.min(), s.max()]) ** 2, rel=1e-2)


def test_remark4_weighting_changes_the_prediction_as_remark4_says():
    """Remark 4: with e_f = F_L e the GAFC's Gamma Phi is G_hat^H F_L^H and the loop F_L G, so its
    small-mu poles are e^{jw}(1 - mu/2 sigma_l^2(F_L G)).  A static F_L = diag(2, 1, 0.5) moves the
    poles to those of the weighted plant; a low pass scales sigma^2 by |N(e^{jw})|^2 (its phase
    cancels); F_L = I (the default) changes nothing."""
    rng = np.random.default_rng(4)
    dt, f, mu = 1e-4, 500.0, 1e-4
    M = rng.standard_normal((4, 4))
    G = ct.ss([], [], [], M, dt)
    base = law_poles_by_speed(G, "gafc", mu, [f], dt, fastest=True)[0]
    W = np.diag([2.0, 1.0, 0.5, 1.0])
    FL = error_weight([2.0, 1.0, 0.5, 1.0], None, dt)
    weighted = law_poles_by_speed(G, "gafc", mu, [f], dt, F_L=FL, fastest=True)[0]
    s = np.linalg.svd(W @ M, compute_uv=False)
    assert 1 - weighted == pytest.approx(0.5 * mu * np.array([s.min(), s.max()]) ** 2, rel=1e-2)
    s_base = np.linalg.svd(M, compute_uv=False)
    ratio = (1 - weighted) / (1 - base)  # the weighting moves the slowest and the fastest mode
    assert ratio == pytest.approx((s[[-1, 0]] / s_base[[-1, 0]]) ** 2, rel=1e-2) and np.all(np.abs(ratio - 1) > 0.1)
    lp = error_weight([1.0] * 4, 200.0, dt)
    a = np.exp(-2 * np.pi * 200.0 * dt)
    z = np.exp(2j * np.pi * f * dt)
    N2 = abs((1 - a) * z / (z - a)) ** 2
    s0 = np.linalg.svd(M, compute_uv=False)
    p_lp = law_poles_by_speed(G, "gafc", mu, [f], dt, F_L=lp, fastest=True)[0]
    assert 1 - p_lp == pytest.approx(0.5 * mu * N2 * np.array([s0.min(), s0.max()]) ** 2, rel=1e-2)
    assert error_weight([1.0] * 4, None, dt) is None


def test_error_weight_recipe_key(tmp_path):
    """afc.error_weight: default I_n; four positive gains; a bad value is refused naming the key."""
    from ambdesign.recipe import AFCSpec
    from pydantic import ValidationError

    assert AFCSpec().error_weight.identity
    assert not AFCSpec(error_weight={"gains": [1, 1, 2, 1]}).error_weight.identity
    assert not AFCSpec(error_weight={"lowpass_hz": 300.0}).error_weight.identity
    for bad in ({"gains": [1, 1, 1]}, {"gains": [1, 1, -1, 1]}, {"lowpass_hz": 0.0}):
        with pytest.raises(ValidationError, match="error_weight"):
            AFCSpec(error_weight=bad)


# ------------------------------------------------------------------ the diagram realisations
def _diagram_run(kind, G, Gm, FL, mu, f, dt, n, dist):
    """The AFC of afc/sim.py (add_afc) in a diagram with the LTI plant G: u = dist + G r."""
    from ambdesign.afc.sim import AFCParams, add_afc
    from ambdesign.sim.engine import Diagram

    speed = np.full(n, f)
    angle = 2 * np.pi * f * dt * np.arange(n)
    d = Diagram(dt)
    d.exogenous("dist", dist)
    d.lti("G", G, ["r1"], ["g_out"])
    d.gain("sum", np.hstack([np.eye(4), np.eye(4)]), ["g_out", "dist"], ["u"])
    prm = AFCParams(kind, mu, (1,), 0, 0, None, Gm, 0, "u", 1, 0.0, FL)
    add_afc(d, prm, speed, angle, dt, np.ones(n), np.ones(n), "r1")
    return d.run(n, log=["u"])["u"]


def _lti_run(G, FL, GP, mu, w, dist):
    """The same loop with the AFC's LTI equivalent (6.9): u = dist + G r, r = K (F_L u), i.e.
    u = (I - G K F_L)^-1 dist."""
    A, B, C = afc_matrices(mu, [w], [GP])
    K = ct.ss(A, B, C, np.zeros((4, 4)), G.dt)
    uK = K if FL is None else K * FL  # u -> r
    cl = ct.feedback(ct.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((4, 0)), np.eye(4), G.dt), G * uK, sign=1)
    _, y, _ = dlsim((cl.A, cl.B, cl.C, cl.D, 1.0), dist)
    return y


@pytest.mark.parametrize("kind", ["pseudo_gradient", "gafc_regressor", "gafc_mm"])
@pytest.mark.parametrize("weighted", [False, True])
def test_sim_realisations_against_the_lti_equivalent(kind, weighted):
    """The realisations of afc/sim.py in closed loop with a small plant G = z^-2 M (4 x 4) at a
    constant tone: the error u(t) equals the LTI equivalent's closed loop (I - G K F_L)^-1 d with
    K of (6.9) and the law's Gamma Phi (exact for the pseudo-gradient and 6.13, to the look-up
    table's interpolation for the matrix multiplication), and its envelope decays at the rate of
    the dominant AFC pole; with Remark 4's F_L (static weights and a low pass) likewise."""
    dt, f, n = 1e-4, 500.0, 6000
    w = 2 * np.pi * f * dt
    M = np.array([[1.0, 0.2, 0.0, 0.1], [0.1, 0.9, 0.2, 0.0], [0.0, 0.1, 1.1, 0.2], [0.2, 0.0, 0.1, 0.8]])
    z2 = ct.ss(np.eye(2, k=-1), np.eye(2, 1), np.eye(1, 2, 1), [[0.0]], dt)
    G = ct.append(z2, z2, z2, z2) * ct.ss([], [], [], M, dt)
    FL = error_weight([1.5, 1.0, 0.7, 1.0], 2000.0, dt) if weighted else None
    mu = {"pseudo_gradient": 0.01, "gafc_regressor": 0.01, "gafc_mm": 0.01}[kind]
    rng = np.random.default_rng(5)
    ph = rng.uniform(0, 2 * np.pi, 4)
    t = np.arange(n)
    dist = np.cos(w * t[:, None] + ph[None, :])
    u = _diagram_run(kind, G, G, FL, mu, f, dt, n, dist)
    from ambdesign.lti import freqresp

    Gk = freqresp(G, [f], dt)[0]
    FLk = freqresp(FL, [f], dt)[0] if FL is not None else None
    law = "pseudo_gradient" if kind == "pseudo_gradient" else "gafc"
    GP = law_product(law, Gk, w, 0.0, FLk, 4)  # Remark 4: G_hat^H F_L^H (pseudo-gradient: F_L^H)
    y = _lti_run(G, FL, GP, mu, w, dist)
    tol = 1e-6 if kind != "gafc_mm" else 2e-3  # rounding of the engine's realisations over 6000 samples: 5e-8
    assert np.max(np.abs(u - y)) <= tol * np.max(np.abs(dist))
    # the envelope's rate (30 % .. 1 %) lies between the slowest (dominant) and the fastest AFC mode
    p_slow, p_fast = law_poles_by_speed(G, law, mu, [f], dt, F_L=FL, fastest=True)[0]
    env = np.linalg.norm(_envelope(u, w, 20), axis=1)
    k1, k2 = int(np.argmax(env < 0.3 * env[0])), int(np.argmax(env < 0.01 * env[0]))
    assert 0 < k1 < k2
    rate = -np.polyfit(np.arange(k1, k2) * 20.0, np.log(env[k1:k2]), 1)[0]
    assert -np.log(p_slow) / 1.05 <= rate <= -np.log(p_fast) * 1.05


def _envelope(x, w, win):
    t = np.arange(len(x))
    m = (len(x) // win) * win
    z = x[:m] * np.exp(-1j * w * t[:m])[:, None]
    return 2 * np.abs(z.reshape(-1, win, x.shape[1]).mean(axis=1))


def test_measured_rate_and_prediction_checks_on_synthetic_runs():
    """measured_rate recovers the rate of a two-mode envelope's tail (the slow mode) above a floor,
    and is NaN when the floor hides the decay; prediction_checks gates a decisive prediction only
    (a growth under 6 dB over the run is not), and a run that diverges as predicted passes."""
    from types import SimpleNamespace

    from ambdesign.verify.afc_scenarios import measured_rate, prediction_checks

    win, k = 20, np.arange(400)
    env = 0.7 * 0.95 ** (k * win) + 0.3 * 0.99 ** (k * win) + 1e-9
    assert measured_rate(env, win) == pytest.approx(-np.log(0.99), rel=0.02)
    assert np.isnan(measured_rate(env + 0.2, win))  # a floor at 20 % of the start
    sc = SimpleNamespace(prediction_factor=1.25)
    ok = {"diverged": False, "gap": np.array([1.0])}
    bad = {"diverged": True, "gap": np.array([1e30])}
    stable = {"p_dominant": 0.99, "p_fastest": 0.95, "theorem3_margin": 1e-3, "stable": True}
    m = {"x.hold_reduction_db": 40.0}
    g = prediction_checks(sc, "x", stable, ok, lambda: env, win, m, 200.0, 10000)
    assert g["x_stability_as_predicted"].passed and g["x_decay_vs_theorem3"].passed
    growing = {"p_dominant": 1.001, "p_fastest": 1.0, "theorem3_margin": -1e-3, "stable": False}
    m = {"x.hold_reduction_db": -300.0}
    g = prediction_checks(sc, "x", growing, bad, lambda: env, win, m, 200.0, 10000)
    assert g["x_stability_as_predicted"].passed and "x_decay_vs_theorem3" not in g
    g = prediction_checks(sc, "x", growing, ok, None, win, {"x.hold_reduction_db": 40.0}, 200.0, 10000)
    assert not g["x_stability_as_predicted"].passed  # predicted to diverge, measured converged: fails
    slow = dict(growing, p_dominant=1.00001)  # e^{0.1} over the run: too little to tell
    assert prediction_checks(sc, "x", slow, ok, None, win, {"x.hold_reduction_db": 0.1}, 200.0, 10000) == {}
