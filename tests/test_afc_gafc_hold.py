"""The comparison laws' gates on the zoo justified from Theorem 3 (issue 14, the afc item).

zoo-s0-001 at 445 Hz: sigma(G_k) spans 71:1 and 74 % of the 1x error lies along the weakest left
singular direction, whose GAFC mode is 0.9999978 per sample at the normalised gain (5.34, 5.35):
the normalised GAFCs reduced the hold's 1x by 2.84 dB against a fixed 20 dB, and their decay run
never reached 0.1 % of its start.  Lemma 1's loop predicts both (2.91 dB; an envelope at 0.71 of its
start after 1 s), so the hold gate takes the reduction the theory predicts (less the prediction
factor) where the recipe asks for more, and the decay gate applies only where the predicted
envelope itself can be fitted.

References are independent of the code under test: the GAFC's transfer form (6.15) as
:func:`ambdesign.afc.analysis.gafc_lti` realises it (G_k transposed), marched sample by sample
against the design loop; the gates must fail on a deliberately mis-set gain.
"""

from types import SimpleNamespace

import control as ct
import numpy as np
import pytest

from ambdesign.afc.analysis import gafc_lti
from ambdesign.afc.sim import synchronous_fit
from ambdesign.lti import freqresp

DT, F = 1e-4, 445.0
W = 2 * np.pi * F * DT


def _loop(sigmas, seed=3):
    """A stable 4 x 4 loop U diag(sigmas) V^T z^-1 with a first-order lag per channel: G_k is
    ill-conditioned as the sigmas say (random orthogonal U, V)."""
    rng = np.random.default_rng(seed)
    U = np.linalg.qr(rng.standard_normal((4, 4)))[0]
    V = np.linalg.qr(rng.standard_normal((4, 4)))[0]
    lag = ct.ss([[0.6]], [[1.0]], [[0.4]], [[0.0]], DT)
    L = ct.append(lag, lag, lag, lag)
    return ct.ss([], [], [], U @ np.diag(sigmas) @ V.T, DT) * L, U


def _design(G, mu):
    return SimpleNamespace(G=G, mu=mu, F_L=None, d1=0, d2=0, F_R=None, configuration=1, objective="u",
                           engage_hz=0.0, dc_block_hz=0.0, _gains={})


def _direction(U, weights):
    """A 1x phasor along U's columns with the given weights (complex)."""
    return U @ np.asarray(weights, complex)


def _march(G, mu_run, D, on, n, G_hat=None):
    """e = G r + Re(D e^{j w t}), r = K e from sample ``on`` on, K the GAFC's (6.15) transfer form
    (:func:`gafc_lti`) with the gain ``mu_run`` and the model ``G_hat`` (default G): one sample at a
    time, the brute-force reference."""
    G_hat = G if G_hat is None else G_hat
    K = gafc_lti(mu_run, [W], [freqresp(G_hat, [F], DT)[0]], DT)
    Ag, Bg, Cg, Dg = (np.asarray(m) for m in (G.A, G.B, G.C, G.D))
    Ak, Bk, Ck = (np.asarray(m) for m in (K.A, K.B, K.C))
    xg, xk = np.zeros(Ag.shape[0]), np.zeros(Ak.shape[0])
    t = np.arange(n)
    e_d = (D[None, :] * np.exp(1j * W * t)[:, None]).real
    e = e_d.copy()
    for k in range(on, n):
        r = Ck @ xk
        e[k] = Cg @ xg + Dg @ r + e_d[k]
        xg = Ag @ xg + Bg @ r
        xk = Ak @ xk + Bk @ e[k]
    return e, W * t


def test_law_switch_on_error_equals_a_brute_force_march_of_the_gafc_loop():
    """Lemma 1's closed form (every mode, from the 1x before the switch-on) equals the sample-by-sample
    march of the loop with the GAFC of (6.15), to 1e-9 of the 1x."""
    from ambdesign.verify.afc_scenarios import law_switch_on_error

    G, U = _loop([1.0, 0.6, 0.1, 0.02])
    D = _direction(U, [0.3, 0.2j, 0.5, 0.7 - 0.2j])
    on, n, mu = 600, 4000, 0.05
    e_ref, angle = _march(G, mu, D, on, n)
    e = law_switch_on_error("gafc_mm", _design(G, mu), F, e_ref, angle, on, n, mu)
    assert np.max(np.abs(e - e_ref)) < 1e-9 * np.linalg.norm(D)


def _gate(G, U, weights, mu_design, mu_run, on=600, n=20000, floor=20.0):
    from ambdesign.verify.afc_scenarios import hold_reduction_gate

    D = _direction(U, weights)
    hold = slice(n // 2, n)
    e_run, angle = _march(G, mu_run, D, on, n)
    e_lqgi = _march(G, mu_run, D, n, n)[0]  # the same 1x, no law
    ref = np.linalg.norm(synchronous_fit(e_lqgi, angle, 1, hold))
    measured = float(-20 * np.log10(np.linalg.norm(synchronous_fit(e_run, angle, 1, hold)) / ref))
    sc = SimpleNamespace(all_runs_reduction_min_db=floor, prediction_factor=1.25, profile="constant")
    return hold_reduction_gate("gafc_mm", _design(G, mu_design), sc, F, e_run, angle, on, hold, measured, e_lqgi)


def test_hold_gate_takes_theorem3s_reduction_on_an_ill_conditioned_loop_and_fails_a_mis_set_gain():
    """sigma 1 .. 0.004 with most of the 1x along the weakest direction: the predicted hold reduction
    is far below 20 dB, the limit is Theorem 3's and the right gain passes it; the same run with the
    gain a tenth of the design's fails it (the fast directions no longer converge within the hold)."""
    G, U = _loop([1.0, 0.5, 0.05, 0.004])
    w = [0.3, 0.3, 0.3, 0.85]
    mu = 2e-3  # rates mu sigma^2 / 2: 1e-3 .. 1.6e-8 per sample
    g, m = _gate(G, U, w, mu, mu)
    assert m["gafc_mm.hold_reduction_limit_from_theorem3"] == 1.0
    assert m["gafc_mm.hold_reduction_predicted_db"] < 10.0
    # noise-free: the limit is the reduction with every rate 1.25 times slower, below the prediction at the gain
    assert g.limit == pytest.approx(m["gafc_mm.hold_reduction_theorem3_db"], abs=1e-6)
    assert 0.0 < g.limit < m["gafc_mm.hold_reduction_predicted_db"]
    assert g.value == pytest.approx(m["gafc_mm.hold_reduction_predicted_db"], abs=1e-6)  # the run is the loop
    assert g.passed and g.meaning.startswith("Theorem 3")
    bad, _ = _gate(G, U, w, mu, mu / 10)
    assert not bad.passed, (bad.value, bad.limit)
    # the old fixed limit would have failed the correct run too
    assert g.value < 20.0


def test_hold_gate_keeps_the_recipes_limit_where_the_theory_predicts_more_and_fails_a_mis_set_gain():
    """A well-conditioned loop: the prediction exceeds 20 dB + the factor, the recipe's 20 dB stands
    (source 0), the right gain passes and a gain a tenth of the design's fails."""
    G, U = _loop([1.0, 0.8, 0.6, 0.5])
    w = [0.5, 0.5, 0.5, 0.5]
    mu = 2e-3
    g, m = _gate(G, U, w, mu, mu)
    assert m["gafc_mm.hold_reduction_limit_from_theorem3"] == 0.0 and g.limit == 20.0 and not g.meaning
    assert m["gafc_mm.hold_reduction_predicted_db"] > 25.0 and g.passed
    bad, _ = _gate(G, U, w, mu, mu / 10)
    assert not bad.passed, (bad.value, bad.limit)


def test_hold_gate_of_the_iafc_and_of_a_ramp_is_the_recipes():
    from ambdesign.verify.afc_scenarios import hold_reduction_gate

    sc = SimpleNamespace(all_runs_reduction_min_db=20.0, prediction_factor=1.25, profile="constant")
    g, m = hold_reduction_gate("iafc", None, sc, F, None, None, 0, slice(0, 1), 25.0)
    assert g.limit == 20.0 and m == {}
    sc.profile = "ramp"
    g, m = hold_reduction_gate("gafc_mm_normalised", None, sc, F, None, None, 0, slice(0, 1), 5.0)
    assert g.limit == 20.0 and not g.passed and m == {}


def test_decay_gate_only_where_the_predicted_envelope_can_be_fitted():
    """prediction_checks: a decay run whose predicted envelope (law_decay's fourth value) falls to
    0.1 % is gated as before; one whose predicted envelope cannot be fitted within the run has no
    decay gate (the hold gate holds the run to the theory), the rate predicted reported as None."""
    from ambdesign.verify.afc_scenarios import prediction_checks

    pred = {"p_dominant": 0.999, "p_fastest": 0.99, "theorem3_margin": 0.1, "stable": True}
    o = {"diverged": False, "gap": np.array([1.0])}
    t = np.arange(0, 20000, 10.0)
    env = 0.5 * 0.998 ** t
    sc = SimpleNamespace(prediction_factor=1.25)
    for r_pred, gated in ((-np.log(0.998), True), (np.nan, False)):
        metrics = {"gafc_mm.hold_reduction_db": 30.0}
        g = prediction_checks(sc, "gafc_mm", pred, o, lambda r=r_pred: (t, env, 0.5, r), 1, metrics, 200.0, 10000)
        assert ("gafc_mm_decay_vs_theorem3" in g) is gated
        if gated:
            assert g["gafc_mm_decay_vs_theorem3"].passed
            assert metrics["gafc_mm.p_predicted_envelope"] == pytest.approx(0.998)
        else:
            assert metrics["gafc_mm.p_predicted_envelope"] is None
    # a measured envelope that does not decay while its prediction does: gated, and failed
    flat = np.full_like(t, 0.5)
    g = prediction_checks(sc, "gafc_mm", pred, o, lambda: (t, flat, 0.5, -np.log(0.998)), 1,
                          {"gafc_mm.hold_reduction_db": 30.0}, 200.0, 10000)
    assert not g["gafc_mm_decay_vs_theorem3"].passed


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fit_standard_error_is_the_white_noise_closed_form(seed):
    """White noise of std s on a steady 1x: the cosine and sine coefficients fitted over N samples
    have the standard error s sqrt(2 / N) each (many periods: orthogonal regressors); the scatter of
    eight sub-record fits finds it within 35 % (seven degrees of freedom a coefficient, eight
    coefficients)."""
    from ambdesign.verify.afc_scenarios import fit_standard_error

    rng = np.random.default_rng(seed)
    n, s = 16000, 0.05
    angle = W * np.arange(n) + 0.3
    x = 0.7 + 0.3 * np.cos(angle[:, None] + np.arange(4)[None, :]) + s * rng.standard_normal((n, 4))
    hold = slice(4000, n)
    se = fit_standard_error(x, angle, hold)
    assert se == pytest.approx(s * np.sqrt(2.0 / (hold.stop - hold.start)), rel=0.35)


def test_every_mode_envelope_is_the_brute_force_loop_with_a_mode_at_the_tone():
    """zoo-s0-000's spin_top: a lightly damped mode of the loop a few hertz from the tone joins the
    IAFC's modes.  On a loop I + a resonance at 738 Hz (|p| 0.993, slower than the AFC modes)
    and the tone at 755 Hz, predicted_envelope_rate with every mode equals the sample-by-sample
    march of the loop (the labelled truth check decay.p_predicted_truth_every_mode)."""
    from ambdesign.afc.analysis import iafc_matrices
    from ambdesign.verify.afc_scenarios import decay_envelope, measured_rate, predicted_envelope_rate

    f, f_m, r_m, mu, d, on, n = 755.0, 738.0, 0.993, 0.03, 0, 1000, 8000
    wm = 2 * np.pi * f_m * DT
    res = ct.ss([[2 * r_m * np.cos(wm), -r_m ** 2], [1.0, 0.0]], [[1.0], [0.0]], [[0.08, -0.08 * r_m]], [[0.0]], DT)
    L = ct.append(*([res] * 4)) + ct.ss([], [], [], np.eye(4), DT)
    angle = 2 * np.pi * f * DT * np.arange(n) + 0.4
    x = 0.5 + 0.2 * np.cos(angle[:, None] + np.array([0.0, 0.7, 1.3, 2.1])[None, :])
    x[on:] = 0.0  # only the record before the switch-on is read
    every = predicted_envelope_rate(L, mu, d, x, angle, f, DT, on, n, every_mode=True)
    afc_only = predicted_envelope_rate(L, mu, d, x, angle, f, DT, on, n)
    e_d = 0.2 * np.cos(angle[:, None] + np.array([0.0, 0.7, 1.3, 2.1])[None, :])
    Ak, Bk, Ck = iafc_matrices(mu, [2 * np.pi * f * DT], d, 4)
    A, B, C, D = (np.asarray(m) for m in (L.A, L.B, L.C, L.D))
    xl, xk, e = np.zeros(A.shape[0]), np.zeros(Ak.shape[0]), np.empty((n, 4))
    for t in range(n):
        r = Ck @ xk
        e[t] = C @ xl + D @ r + e_d[t]
        xl = A @ xl + B @ r
        xk = Ak @ xk + (Bk @ e[t] if t >= on else 0.0)
    tt, env, a0 = decay_envelope(e, angle, f, DT, on)
    ref = measured_rate(env, 1, t=tt, a0=a0)
    assert np.isfinite(ref) and every == pytest.approx(ref, rel=1e-6)
    assert np.isfinite(afc_only)
