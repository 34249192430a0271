"""The zoo's spin failures (issue 14, afc item): the decay runs' 1x envelope at a speed whose period
is not a whole number of samples, and the normalised GAFC's gain limit on the whole loop.

References are independent of the code under test: a synthetic signal with a known decay rate, the
closed-loop state matrix python-control builds from the GAFC's (6.15) transfer form, and the
closed-form stability limit of the GAFC on a static loop (Jury's criterion)."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

DT = 1e-4


def _switch_on_signal(f_hz: float, p: float, on: int, n: int, *, p_off: float = 0.9975, off_hz: float | None = None):
    """Four channels: a static load 0.73 V, runout 2x 0.05 V, a 1x of 0.2 V that decays as p^t from
    the switch-on ``on``, and a lightly damped loop mode (rate p_off, 0.3 % of the 1x start) at
    ``off_hz`` excited at the switch-on: what the IAFC's decay run on zoo-s0-000 (755 Hz) shows."""
    t = np.arange(n)
    angle = 2 * np.pi * f_hz * DT * t
    a1 = np.where(t < on, 1.0, p ** np.clip(t - on, 0, None))
    x = 0.73 + 0.05 * np.cos(2 * angle + 0.3) + 0.2 * a1 * np.sin(angle + 0.7)
    if off_hz is not None:
        x = x + np.where(t < on, 0.0, 6e-4 * p_off ** np.clip(t - on, 0, None) * np.cos(2 * np.pi * off_hz * DT * t))
    return np.repeat(x[:, None], 4, axis=1) * np.array([1.0, 0.9, 1.1, 1.0]), angle


def test_decay_envelope_recovers_the_rate_where_the_one_period_dft_cannot():
    """At 755 Hz (13.25 samples a period) the one-period DFT's envelope reads the static load as
    1x (a floor above 10 % of the start: the old decay gate's inf), while the Blackman-weighted
    fit over 8 periods gives the 1x rate to 0.5 %, also with a slow loop mode 263 Hz off the tone
    that a one-period fit of the constant and the harmonics passes (it halves the fitted rate)."""
    from ambdesign.afc.sim import synchronous_track, synchronous_track_dc
    from ambdesign.verify.afc_scenarios import decay_envelope, measured_rate

    f, p, on, n = 755.0, 0.975, 1000, 10000
    x, angle = _switch_on_signal(f, p, on, n, off_hz=1018.0)
    win = int(round(1 / (f * DT)))
    old = np.linalg.norm(synchronous_track(x[on:], angle[on:], 1, win), axis=1)
    assert np.median(old[len(old) // 2:]) / old[0] > 0.1  # the floor the old gate could not get under
    assert np.isnan(measured_rate(old, win))
    dc = np.linalg.norm(synchronous_track_dc(x[on:], angle[on:], 1, win), axis=1)
    r_dc = measured_rate(dc, win)
    assert not np.isfinite(r_dc) or abs(r_dc / -np.log(p) - 1) > 0.2  # the constant fitted, the loop mode not
    t, env, a0 = decay_envelope(x, angle, f, DT, on)
    assert a0 == pytest.approx(0.2 * np.sqrt(1 + 0.81 + 1.21 + 1), rel=1e-3)  # the 1x before the switch-on
    assert t[0] >= 0 and np.all(np.diff(t) > 0)
    r = measured_rate(env, 1, t=t, a0=a0)
    assert r == pytest.approx(-np.log(p), rel=5e-3)


def test_decay_envelope_on_whole_periods_and_without_a_window_before_the_switch_on():
    """At 500 Hz (20 samples a period, the bench) the rate is recovered as well; a switch-on
    before the first whole window is refused."""
    from ambdesign.verify.afc_scenarios import decay_envelope, measured_rate

    x, angle = _switch_on_signal(500.0, 0.974, 1000, 6000)
    t, env, a0 = decay_envelope(x, angle, 500.0, DT, 1000)
    assert measured_rate(env, 1, t=t, a0=a0) == pytest.approx(-np.log(0.974), rel=5e-3)
    with pytest.raises(ValueError, match="no 160-sample window before the switch-on"):
        decay_envelope(x, angle, 500.0, DT, 100)


def _random_loop(seed: int, n: int = 2, states: int = 6) -> ct.StateSpace:
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((states, states))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    return ct.ss(A, rng.standard_normal((states, n)), rng.standard_normal((n, states)), 0.1 * rng.standard_normal((n, n)), DT)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_law_loop_radius_is_every_pole_of_the_gafc_loop(seed):
    """law_loop_radius of the GAFC equals the spectral radius of python-control's positive feedback
    of the loop with the GAFC's transfer form (6.15, :func:`gafc_lti`), and is at least the
    largest AFC pole (:func:`law_poles_by_speed`)."""
    from ambdesign.afc.analysis import gafc_lti, law_loop_radius, law_poles_by_speed
    from ambdesign.lti import freqresp

    G = _random_loop(seed)
    f = 700.0
    Gk = freqresp(G, [f], DT)[0]
    mu = 0.3 / np.linalg.svd(Gk, compute_uv=False)[0] ** 2
    ref = np.max(np.abs(np.linalg.eigvals(ct.feedback(G, gafc_lti(mu, [2 * np.pi * f * DT], [Gk], DT), sign=1).A)))
    rho = law_loop_radius(G, "gafc", mu, f, DT)
    assert rho == pytest.approx(ref, rel=1e-9)
    assert rho >= law_poles_by_speed(G, "gafc", mu, [f], DT)[0] - 1e-12


def test_law_gain_limit_of_the_gafc_on_a_static_loop_is_two_over_g_squared():
    """On a static loop G = g (scalar) the GAFC's characteristic polynomial is
    z^2 - (2 - mu g^2) cos(w) z + (1 - mu g^2) (from (6.9) with Gamma Phi = g): by Jury's criterion
    it is stable exactly for 0 < mu g^2 < 2, at any tone."""
    from ambdesign.afc.analysis import law_gain_limit

    g = 3.0
    G = ct.ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[g]], DT)
    for f in (50.0, 755.0, 3000.0):
        assert law_gain_limit([G], "gafc", 1.0 / g**2, f, DT, rtol=1e-4) == pytest.approx(2.0 / g**2, rel=2e-4)


def test_normalised_gain_is_limited_by_the_model_at_speed_only_there():
    """normalised_gain: the normalised gradient mu / sigma_max(G_k)^2 where the whole loop allows
    it with the margin; at the speed of the model identified at speed, at most its mu_bar / margin."""
    from ambdesign.afc.analysis import law_gain_limit
    from ambdesign.lti import freqresp
    from ambdesign.verify.afc_scenarios import AFCDesign, normalised_gain

    des = AFCDesign.__new__(AFCDesign)
    des.G, des.mu, des.F_L, des.gain_margin, des.speed_model_hz, des._gains = _random_loop(3), 0.03, None, 2.0, 755.0, {}
    mu_n = 0.03 / np.linalg.svd(freqresp(des.G, [755.0], DT)[0], compute_uv=False)[0] ** 2
    des.gafc_mu_bar_at_speed_model = 0.6 * mu_n  # zoo-s0-000's ratio
    at = normalised_gain("gafc_mm_normalised", des, 755.0)
    assert at["mu_normalised"] == pytest.approx(mu_n)
    own = law_gain_limit([des.G], "gafc", mu_n, 755.0, DT)
    assert at["mu_bar"] == pytest.approx(min(own, 0.6 * mu_n))
    assert at["mu"] == pytest.approx(min(mu_n, at["mu_bar"] / 2.0)) and at["limited"] == 1.0
    off = normalised_gain("gafc_mm_normalised", des, 500.0)
    assert off["mu_bar"] == pytest.approx(law_gain_limit([des.G], "gafc", off["mu_normalised"], 500.0, DT))
    assert off["mu"] == pytest.approx(min(off["mu_normalised"], off["mu_bar"] / 2.0))


def test_prediction_checks_take_the_envelope_with_its_start():
    """prediction_checks with the (t, env, a0) of decay_envelope gates the measured rate."""
    from types import SimpleNamespace

    from ambdesign.verify.afc_scenarios import prediction_checks

    t = np.arange(0.0, 3000.0, 20.0)
    env = 0.5 * 0.99 ** t
    sc = SimpleNamespace(prediction_factor=1.25)
    pred = {"p_dominant": 0.99, "p_fastest": 0.97, "theorem3_margin": 1e-3, "p_loop": 0.99, "stable": True}
    m = {"x.hold_reduction_db": 40.0}
    g = prediction_checks(sc, "x", pred, {"diverged": False, "gap": np.array([1.0])}, lambda: (t, env, 1.0), 20, m,
                          200.0, 10000)
    assert g["x_decay_vs_theorem3"].passed and m["x.decay_excess_factor"] == pytest.approx(1.0, rel=1e-6)
    assert m["x.p_predicted_loop"] == 0.99


def test_normalised_gain_leaves_the_pseudo_gradient_at_the_normalised_gradient():
    """The pseudo-gradient is run to show Theorem 3 violated: its normalised gain is not limited."""
    from ambdesign.verify.afc_scenarios import AFCDesign, normalised_gain

    des = AFCDesign.__new__(AFCDesign)
    des.G, des.mu, des.F_L, des.gain_margin, des.speed_model_hz, des._gains = _random_loop(3), 0.03, None, 2.0, 755.0, {}
    des.gafc_mu_bar_at_speed_model = 1e-30
    g = normalised_gain("pseudo_gradient_normalised", des, 755.0)
    assert g["mu"] == g["mu_normalised"] and g["limited"] == 0.0


def test_predicted_envelope_rate_equals_a_brute_force_simulation_of_the_loop():
    """On a static loop (every closed-loop mode is an AFC mode) the closed-form modal response of
    predicted_envelope_rate is the loop's time-stepped response: the same fitted rate; the record
    before the switch-on gives the start."""
    from ambdesign.afc.analysis import iafc_matrices
    from ambdesign.verify.afc_scenarios import decay_envelope, measured_rate, predicted_envelope_rate

    rng = np.random.default_rng(5)
    M = rng.standard_normal((4, 4))
    Dm = np.eye(4) + 0.15 * (M + M.T)
    L = ct.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((4, 0)), Dm, DT)
    f, mu, d, on, n = 755.0, 0.02, 0, 1000, 6000
    x, angle = _switch_on_signal(f, 0.0, on, n)
    x = np.where(np.arange(n)[:, None] < on, x, 0.0)  # only the record before the switch-on is used
    rate = predicted_envelope_rate(L, mu, d, x, angle, f, DT, on, n)
    # brute force: e = D r + e_d, r = K e, K switched on at `on`
    sl = slice(0, on)
    ph = angle[sl]
    R = np.stack([np.ones_like(ph), np.cos(ph), np.sin(ph), np.cos(2 * ph), np.sin(2 * ph)], axis=1)
    c = np.linalg.lstsq(R, x[sl], rcond=None)[0]
    e_d = np.cos(angle)[:, None] * c[1] + np.sin(angle)[:, None] * c[2]
    Ak, Bk, Ck = iafc_matrices(mu, [2 * np.pi * f * DT], d, 4)
    xk, e = np.zeros(Ak.shape[0]), np.empty((n, 4))
    for t in range(n):
        e[t] = Dm @ (Ck @ xk) + e_d[t]
        xk = Ak @ xk + (Bk @ e[t] if t >= on else 0.0)
    tt, env, a0 = decay_envelope(e, angle, f, DT, on)
    ref = measured_rate(env, 1, t=tt, a0=a0)
    assert np.isfinite(ref) and rate == pytest.approx(ref, rel=1e-6)
