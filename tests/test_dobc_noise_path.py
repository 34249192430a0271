"""The DOBC estimator's noise through the observer (eqs. 4.6/4.7, :class:`ambdesign.invert.dobc.NoisePath`)
and the weight rule's extended family (issue 14, zoo-s0-004), against independent references:

- the generalised plant's n -> y map is rho R_y, the y-part of the observer residual built by
  :func:`ambdesign.invert.dobc.observer_residual` (a different construction), and its d -> y map E_0;
- the least-squares noise limit of :func:`ambdesign.invert.dobc.noise_limit_db` against a brute-force
  minimisation over the complex gain at one frequency;
- the synthesis with the noise path: its gamma bounds the closed-loop cost, evaluated independently
  (python-control's lower LFT, dense frequency grid);
- the prediction of eq. 4.17 for a design with the noise path against a brute-force time-domain
  simulation of the loop P, K, Q (R_u u + R_y y) with a tone on one channel;
- the rule: tier 1 alone (the record unchanged) where it meets ``required_db``; the extended family
  searched, and its choice passing every check and predicting more, where it does not.
"""

import control as ct
import numpy as np
import pytest
import scipy.optimize as so

from ambdesign.invert import dobc as db
from ambdesign.invert import weights as wt
from ambdesign.lti import freqresp
from ambdesign.recipe import DOBCSpec
import q0_cache
from dobc_plant import DT, lqg, plant

SPEC = DOBCSpec(weights="auto", auto_peaks=[40.0], auto_wu_orders=[2], auto_fu_fractions=[0.25], auto_wu_bumps=[10.0])


@pytest.fixture(scope="module")
def pb():
    model = plant()
    K, L0 = lqg(*model[:3])
    A, B, C, _ = model
    E0 = ct.ss(A - L0 @ C, B, C, np.zeros((4, 4)), DT)
    return dict(model=model, K=K, L0=L0, E0=E0)


def test_noise_path_generalised_plant_is_eq_4_6_4_7(pb):
    """n -> y of :func:`matching_plant` with a NoisePath is rho R_y (R_y from observer_residual),
    d -> y is E_0, and the z rows (d, u columns) are those of the scalar form: the only change is
    how the noise enters."""
    W, Wu = db.weights([20.0, 80.0], 40.0, 0.05, 0.5, 250.0, 1000.0, DT, 2)
    rho = 0.1
    A, B, C, D = db.matching_plant(pb["E0"], W, Wu, db.NoisePath.observer(pb["L0"], rho))
    A1, B1, C1, D1 = db.matching_plant(pb["E0"], W, Wu, rho)
    assert A.shape == A1.shape  # the same order: the noise shares E_0's states
    f = np.geomspace(5.0, 4000.0, 40)
    G, G1 = freqresp((A, B, C, D), f, DT), freqresp((A1, B1, C1, D1), f, DT)
    q, p = 4, 4
    _, Ry = db.observer_residual(*pb["model"][:3], pb["L0"], DT)
    np.testing.assert_allclose(G[:, 2 * q:, q:q + p], rho * freqresp(Ry, f, DT), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(G[:, 2 * q:, :q], freqresp(pb["E0"], f, DT), rtol=1e-9, atol=1e-12)
    cols = np.r_[0:q, q + p:2 * q + p]
    np.testing.assert_allclose(G[:, :, cols], G1[:, :, cols], rtol=1e-9, atol=1e-12)


def test_noise_limit_against_brute_force():
    """1x1: min over complex g of |1 - g E|^2 + rho^2 |g|^2 leaves |1 - g E| = rho^2 / (|E|^2 + rho^2)."""
    E = ct.ss([[0.9]], [[0.02]], [[1.0]], [[0.0]], DT)
    f, rho = 37.0, 0.1
    e = freqresp(E, [f], DT)[0, 0, 0]

    def cost(x):
        g = x[0] + 1j * x[1]
        return abs(1 - g * e) ** 2 + rho ** 2 * abs(g) ** 2

    x = so.minimize(cost, [0.0, 0.0], method="Nelder-Mead", options=dict(xatol=1e-12, fatol=1e-14, maxiter=5000)).x
    resid = abs(1 - (x[0] + 1j * x[1]) * e)
    # the brute-force optimum (Nelder-Mead, xatol 1e-12) against the closed form, to 1e-4 dB
    assert db.noise_limit_db(E, rho, [f], DT)[0] == pytest.approx(-20 * np.log10(resid), abs=1e-4)


def test_noise_path_synthesis_gamma_bounds_the_cost(pb):
    """The H-infinity estimator with the noise path (rho 0.01, two tones): its gamma bounds the
    closed-loop cost of the generalised plant with the filter, evaluated independently on a dense
    grid through python-control's lower LFT (not :func:`lft_cost`), within 1e-3 (the bisection's
    rtol: SB10DD's central filter at gamma just above the optimum, where its Riccati solutions are
    ill conditioned, exceeds gamma here by 5e-4), and the peak is no further below gamma than that.  On this plant with rho 0.1 SB10DD's filter
    exceeds its gamma in both noise forms (93.96 against 20.23 residual, 206.1 against 6.23
    observer): the synthesis's own soundness, outside the noise path (see the s36 dobczoo report)."""
    W, Wu = db.weights([20.0, 80.0], 40.0, 0.05, 0.5, 250.0, 1000.0, DT, 2)
    npth = db.NoisePath.observer(pb["L0"], 0.01)
    F, gamma, lo = db.hinf_estimator(pb["E0"], W, Wu, npth, DT)
    Gp = ct.ss(*db.matching_plant(pb["E0"], W, Wu, npth), DT)
    T = Gp.lft(F, nu=4, ny=4)  # u = F y (Skogestad's lower LFT, positive feedback)
    f = np.geomspace(1.0, 0.499 / DT, 4000)
    peak = np.linalg.svd(freqresp(T, f, DT), compute_uv=False)[:, 0].max()
    assert (T.ninputs, T.noutputs) == (8, 8) and lo < gamma
    assert gamma * (1 - 1e-3) < peak <= gamma * (1 + 1e-3)


def _simulate_tone(P, K, dd, f_hz, channel, n, with_dobc):
    """y of the loop y = P (u + d), u = -K y - Q (R_u u + R_y y) (Q off: without the DOBC),
    simulated sample by sample from rest, d a unit cosine at f_hz on ``channel``."""
    A, B, C, D = P
    Ak, Bk, Ck, Dk = (np.asarray(M, float) for M in (K.A, K.B, K.C, K.D))
    R = (dd.Ru.A, dd.Ru.B, dd.Ry.B, dd.Ru.C, dd.Ry.D)  # R_u and R_y share their states
    Q = tuple(np.asarray(M, float) for M in (dd.Q.A, dd.Q.B, dd.Q.C, dd.Q.D))
    x, xk, xr, xq = np.zeros(A.shape[0]), np.zeros(Ak.shape[0]), np.zeros(R[0].shape[0]), np.zeros(Q[0].shape[0])
    ys = np.empty((n, 4))
    for t in range(n):
        d = np.zeros(4)
        d[channel] = np.cos(2 * np.pi * f_hz * t * DT)
        y = C @ x  # D = 0
        r = R[3] @ xr + R[4] @ y  # R_u strictly proper
        dhat = Q[2] @ xq + Q[3] @ r if with_dobc else np.zeros(4)
        u = Ck @ xk + Dk @ (-y) - dhat
        x = A @ x + B @ (u + d)
        xk = Ak @ xk + Bk @ (-y)
        xr = R[0] @ xr + R[1] @ u + R[2] @ y
        xq = Q[0] @ xq + Q[1] @ r
        ys[t] = y
    return ys


def _amplitude(y, f_hz, start):
    t = np.arange(len(y))[start:] * DT
    M = np.column_stack([np.cos(2 * np.pi * f_hz * t), np.sin(2 * np.pi * f_hz * t)])
    coef = np.linalg.lstsq(M, y[start:], rcond=None)[0]
    return np.linalg.norm(coef, axis=0)  # (4,) amplitude per output


def test_prediction_against_simulation(pb):
    """Eq. 4.17 on the model for a design with the noise through the observer (rho 0.01, the sound
    synthesis of the test above): the predicted tone
    reduction ||G_0yd e_i|| / ||G_yd e_i|| against the simulated loop's steady-state amplitudes,
    within 1e-6 dB (the least-squares fit of 1 s of steady state; measured 4e-12 dB)."""
    A, B, C, _ = pb["model"]
    W, Wu = db.weights([20.0, 80.0], 40.0, 0.05, 0.5, 250.0, 1000.0, DT, 2)
    dd = q0_cache.design_q0(A, B, C, pb["L0"], DT, W, Wu, 0.01, 1e-3, "hinf", noise="observer")
    f, ch = 80.0, 1
    G0, G = db.disturbance_maps(dd, pb["model"], pb["K"], [f], np.ones(4))
    pred = db.tone_reduction_db(G0, G, np.eye(4)[ch])[0]
    n, start = 30000, 20000
    y0 = _amplitude(_simulate_tone(pb["model"], pb["K"], dd, f, ch, n, False), f, start)
    y1 = _amplitude(_simulate_tone(pb["model"], pb["K"], dd, f, ch, n, True), f, start)
    meas = 20 * np.log10(np.linalg.norm(y0) / np.linalg.norm(y1))
    assert pred > 10  # the case is a working DOBC
    # a noiseless linear loop in steady state: the fit and eq. 4.17 agree to round-off (4e-12 dB measured)
    assert meas == pytest.approx(pred, abs=1e-6)


def _choose(pb, spec, required_db):
    A, B, C, _ = pb["model"]
    model = pb["model"]
    at_speed = plant(f_flex=1000.0 * 0.97)

    def design(W, Wu, noise="residual"):
        return q0_cache.design_q0(A, B, C, pb["L0"], DT, W, Wu, spec.rho, spec.reduce_tolerance, "hinf", True, noise)

    f = np.geomspace(10.0, 3000.0, 80)
    frd = (f, freqresp(plant(gain=1.05), f, DT))
    return wt.choose(spec, {"model": model, "model_at_speed": at_speed}, pb["K"], frd, DT, design,
                     db.frozen_alphas(spec.alpha_grid), workers=1, required_db=required_db, L0=pb["L0"])


def test_rule_searches_the_extended_family_only_below_required(pb):
    """The tiers of :func:`ambdesign.invert.weights.choose`: with required_db at or below tier 1's
    best passing prediction (or None) the record is tier 1's alone, as before the extended family;
    above it the extended family (the noise through the observer, W_u raised at the flexible
    modes) is searched with the same checks, every trial recorded, and the choice is the passing
    trial of largest prediction over both tiers (tier 1's on a tie), with the residual form's
    noise limit of E_0 at the tones recorded."""
    spec = SPEC.model_copy(update=dict(tones_hz=[20.0, 80.0], rho=0.01))
    base = _choose(pb, spec, None)
    assert base.chosen is not None and base.tiers_searched == 1 and not base.noise_limit_db
    p1 = base.chosen_trial.predicted_db
    low = _choose(pb, spec, p1)
    assert low.tiers_searched == 1 and low.chosen == base.chosen and len(low.trials) == len(base.trials)
    assert low.metrics()["dobc_weights_predicted_db"] == base.metrics()["dobc_weights_predicted_db"]
    assert "dobc_weights_noise_observer" not in low.metrics()
    high = _choose(pb, spec, p1 + 30.0)
    assert high.tiers_searched == 2
    ext = [t for t in high.trials if t.candidate.noise == "observer"]
    assert ext and all(t.candidate.bump == 10.0 for t in ext)
    assert [(t.candidate, t.check, t.predicted_db) for t in high.trials[:len(base.trials)]] == \
        [(t.candidate, t.check, t.predicted_db) for t in base.trials]  # tier 1 as before
    passing = [t for t in high.trials if t.passed]
    assert high.chosen_trial in passing
    assert high.chosen_trial.predicted_db == max(t.predicted_db for t in passing)
    m = high.metrics()
    assert m["dobc_weights_required_db"] == p1 + 30.0 and m["dobc_weights_tiers_searched"] == 2
    assert m["dobc_weights_noise_observer"] == int(high.chosen.noise == "observer")
    E0 = pb["E0"]
    np.testing.assert_allclose(list(high.noise_limit_db.values()), db.noise_limit_db(E0, 0.01, [20.0, 80.0], DT))
