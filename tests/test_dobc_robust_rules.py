"""The weight rule's robustness checks where the LQGi alone fails the FRD-residual additive set
(issue 14, zoo-s0-000): the FRD increment index (:func:`ambdesign.invert.weights.frd_increment_index`,
robust rule ``frd_increment``) and the frequency-by-frequency "no worse than the LQGi" test
(:func:`ambdesign.invert.weights.no_worse_by_frequency`).

References: a brute-force loop over the frozen activations and frequencies with the SVD and the
estimator's product realisation (python-control), and the closed-loop eigenvalues on the plant
whose FRD is measured (the increment index below 1 must mean a stable loop: the small-gain
argument of its docstring, checked on a family of designs)."""

import control as ct
import numpy as np
import pytest

from ambdesign.invert import dobc as db
from ambdesign.invert import weights as wt
from ambdesign.lti import freqresp
from ambdesign.recipe import DOBCSpec

import q0_cache
from dobc_plant import DT, lqg, plant

SPEC = DOBCSpec(weights="auto", auto_peaks=[160.0, 10.0, 2.0], auto_wu_orders=[1, 2], auto_fu_fractions=[0.25, 0.0625])
F_SWEEP = np.geomspace(10.0, 3000.0, 80)


@pytest.fixture(scope="module")
def designs():
    """The test plant's model, LQG, and the q0 designs of the family (12 candidates)."""
    model = plant()
    K, L0 = lqg(*model[:3])
    A, B, C, _ = model
    out = {}
    for c in wt.family(SPEC, 1000.0):
        W, Wu, _ = wt.candidate_weights(SPEC, c, DT, 1000.0)
        out[c] = q0_cache.design_q0(A, B, C, L0, DT, W, Wu, SPEC.rho, SPEC.reduce_tolerance, "hinf")
    return dict(model=model, K=K, L0=L0, designs=out, alphas=db.frozen_alphas(SPEC.alpha_grid))


def _increment_brute(K, dd, alphas, f, P):
    """max over alpha and f of ||diag(alpha) Q (R_u + R_y P) (I + K P)^-1||_2, one alpha and one
    frequency at a time, the estimator through python-control's series realisation."""
    H = freqresp(dd.estimator(), f, DT)
    Kf = freqresp(K, f, DT)
    best = 0.0
    for a in alphas:
        for k in range(len(f)):
            M = np.diag(a) @ (H[k, :, :4] + H[k, :, 4:] @ P[k]) @ np.linalg.inv(np.eye(4) + Kf[k] @ P[k])
            best = max(best, float(np.linalg.norm(M, 2)))
    return best


def test_increment_index_is_the_brute_force_maximum(designs):
    """The batched index equals the brute-force maximum on the loop's own grid (sweep and
    extension), and is exactly 0 on the design model (R_u + R_y P = 0: the Youla
    parameterisation, eq. 4.8)."""
    model, K, alphas = designs["model"], designs["K"], designs["alphas"]
    truth = plant(gain=1.2)
    loop = wt.frd_increment_loop(K, F_SWEEP, freqresp(truth, F_SWEEP, DT), DT, model)
    assert loop.measured.sum() == len(F_SWEEP) and loop.f_hz.min() == pytest.approx(0.1)
    assert np.all(np.diff(loop.f_hz) > 0) and loop.f_hz.max() < 0.5 / DT
    own = wt.frd_increment_loop(K, F_SWEEP, freqresp(model, F_SWEEP, DT), DT, model)
    for c in list(designs["designs"])[::3]:
        dd = designs["designs"][c]
        idx, at = wt.frd_increment_index(K, dd, alphas, loop)
        assert idx == pytest.approx(_increment_brute(K, dd, alphas, loop.f_hz, loop.P), rel=1e-9)
        assert at in loop.f_hz
        assert wt.frd_increment_index(K, dd, alphas, own)[0] < 1e-6 * max(idx, 1.0)


def test_extension_is_the_model_with_the_end_error(designs):
    """Outside the sweep the plant is (I + E) P with E the output-multiplicative error at the
    sweep's nearer end: for a truth that is the model times a constant gain, exactly the truth."""
    model, K = designs["model"], designs["K"]
    truth = plant(gain=1.5)
    loop = wt.frd_increment_loop(K, F_SWEEP, freqresp(truth, F_SWEEP, DT), DT, model)
    assert np.allclose(loop.P, freqresp(truth, loop.f_hz, DT), rtol=1e-9, atol=1e-12)
    Kf = freqresp(K, loop.f_hz, DT)
    assert np.allclose(loop.S @ (np.eye(4)[None] + Kf @ loop.P), np.eye(4)[None], atol=1e-9)


@pytest.mark.parametrize("gain", [1.2, 1.5])
def test_increment_below_one_means_stable_on_the_swept_plant(designs, gain):
    """The small-gain argument, on every design of the family: where the index is below 1 the
    LQG + DOBC loop on the swept plant (gain times the model) is stable for every frozen alpha
    (eigenvalues); the family holds designs on both sides (the check is not vacuous), and the
    LQG alone is stable on that plant (the argument's premise)."""
    model, K, alphas = designs["model"], designs["K"], designs["alphas"]
    truth = plant(gain=gain)
    assert np.abs(ct.feedback(ct.ss(*truth, DT), K).poles()).max() < 1
    loop = wt.frd_increment_loop(K, F_SWEEP, freqresp(truth, F_SWEEP, DT), DT, model)
    below = unstable = 0
    for dd in designs["designs"].values():
        idx, _ = wt.frd_increment_index(K, dd, alphas, loop)
        rho = db.worst_frozen_radius({"t": truth}, K, dd, alphas)["t"]
        if idx < 1:
            below += 1
            assert rho < 1, (idx, rho)
        unstable += rho >= 1
    assert below >= 2 and unstable >= 2


def test_the_sweep_alone_misses_the_real_pole_below_it(designs):
    """Why the loop is extended below the sweep: on the 1.5-gain plant one design (peak 10,
    second-order W_u from 62.5 Hz) moves a real pole through z = 1 (unstable at 0 Hz) while its
    index on the sweep's frequencies alone is below 1; with the extension the index says so."""
    model, K, alphas = designs["model"], designs["K"], designs["alphas"]
    truth = plant(gain=1.5)
    dd = designs["designs"][wt.Candidate(10.0, 2, 62.5, 0.0625)]
    rho, _, f_pole = db.worst_frozen_pole(truth, K, dd, alphas)
    assert rho > 1 and f_pole == pytest.approx(0.0, abs=1e-9)
    loop = wt.frd_increment_loop(K, F_SWEEP, freqresp(truth, F_SWEEP, DT), DT, model)
    sweep_only = wt.FRDLoop(loop.f_hz[loop.measured], loop.P[loop.measured], loop.S[loop.measured], loop.measured[loop.measured])
    assert wt.frd_increment_index(K, dd, alphas, sweep_only)[0] < 1 <= wt.frd_increment_index(K, dd, alphas, loop)[0]


def _no_worse_brute(P, K, dd, alphas, unc):
    """s(f) (max over alpha) and s_0(f) (the LQG alone) of :func:`ambdesign.invert.weights.no_worse_by_frequency`,
    one alpha and one frequency at a time (SVD; C_alpha by an explicit inverse, the loop of
    ``small_gain_index_loop``)."""
    f = unc.f_hz
    Pf, Kf = freqresp(P, f, DT), freqresp(K, f, DT)
    H = freqresp(dd.estimator(), f, DT)
    s = np.zeros(len(f))
    s0 = np.zeros(len(f))
    for k in range(len(f)):
        s0[k] = np.linalg.norm(Kf[k] @ np.linalg.inv(np.eye(4) + Pf[k] @ Kf[k]), 2) * unc.bound[k]
        for a in alphas:
            Ce = np.linalg.solve(np.eye(4) + np.diag(a) @ H[k, :, :4], Kf[k] + np.diag(a) @ H[k, :, 4:])
            s[k] = max(s[k], np.linalg.norm(Ce @ np.linalg.inv(np.eye(4) + Pf[k] @ Ce), 2) * unc.bound[k])
    return s, s0


def test_no_worse_by_frequency_against_brute_force(designs):
    """An additive set the LQG alone fails only around 3 kHz (the residual of a 1.2-gain FRD
    raised a thousandfold there, as zoo-s0-000's at its first bending mode): every design's
    verdict equals the brute-force one; each design of this family raises the LQG's index there
    (by 3e-5 to 0.5 relative) and is refused, while a DOBC made negligible (its Q scaled by 1e-15)
    ties the LQG to rounding and passes.  The comparison of the maxima (the rule's first version)
    could never pass: alpha = 0 is a frozen activation, so the DOBC's maximum is never below the
    LQG's."""
    model, K, alphas = designs["model"], designs["K"], designs["alphas"]
    u = wt.uncertainty_set(model, F_SWEEP, freqresp(plant(gain=1.2), F_SWEEP, DT), DT, n_grid=300)
    bump = 1 + 1000.0 * np.exp(-0.5 * (np.log(u.f_hz / 3000.0) / 0.05) ** 2)
    unc = wt.UncertaintySet(u.f_hz, u.bound * bump, u.f_measured, u.residual)
    lqg_index, _ = wt.small_gain_index(model, K, None, alphas, unc)
    assert lqg_index > 1
    dd0 = next(iter(designs["designs"].values()))
    Q = dd0.Q
    tiny = db.DOBC("q0", ct.ss(Q.A, Q.B, 1e-15 * Q.C, 1e-15 * Q.D, Q.dt), dd0.Ru, dd0.Ry, dd0.gamma, dd0.gamma_infeasible,
                   dd0.orders)
    verdicts = []
    for dd in list(designs["designs"].values()) + [tiny]:
        worse, value, f_at = wt.no_worse_by_frequency(model, K, dd, alphas, unc)
        assert (worse, value, f_at) == wt.no_worse_by_frequency_full(model, K, dd, alphas, unc)  # pruned: bit for bit
        s, s0 = _no_worse_brute(model, K, dd, alphas, unc)
        excess = np.max(np.where(s0 >= 1, s / s0 - 1, -np.inf))
        informative = np.max(np.where(s0 < 1, s, -np.inf))
        if informative >= 1 or excess > 1e-9:
            assert worse
            assert value == pytest.approx(s[np.argmin(np.abs(unc.f_hz - f_at))], rel=1e-9)
        elif excess < 1e-13:  # a tie to rounding (between the two: the slack's own rounding, not asserted)
            assert informative < 1 - 1e-9
            assert not worse
        assert wt.small_gain_index(model, K, dd, alphas, unc)[0] >= lqg_index
        verdicts.append(worse)
    assert all(verdicts[:-1]) and not verdicts[-1]


def test_rule_with_the_lqg_failing_the_set(designs):
    """The rule end to end where the LQG alone fails the additive set around the model (a 1.7
    gain behind the FRD; the LQG is still stable on that plant): robust rule frd_increment, the
    choice passes the increment test and is stable on the swept plant, and every candidate
    checked before it fails a check and predicts at least as much."""
    model, K, alphas = designs["model"], designs["K"], designs["alphas"]
    A, B, C, _ = model
    _, L0 = lqg(A, B, C)
    truth = plant(gain=1.7)
    assert np.abs(ct.feedback(ct.ss(*truth, DT), K).poles()).max() < 1
    frd = (F_SWEEP, freqresp(truth, F_SWEEP, DT))
    assert np.array_equal(L0, designs["L0"])  # the fixture's designs are this problem's (the same family and f1)

    def design(W, Wu):  # the fixture's synthesis of the same weights (tests/q0_cache.py), else a new one
        return q0_cache.design_q0(A, B, C, L0, DT, W, Wu, SPEC.rho, SPEC.reduce_tolerance, "hinf")

    ch = wt.choose(SPEC, {"model": model}, K, frd, DT, design, alphas, workers=1, flexible_hz=1000.0)
    assert ch.robust_rule == "frd_increment" and ch.lqgi_small_gain > 1
    assert ch.chosen is not None and ch.trials[-1].frd_increment < 1
    assert db.worst_frozen_radius({"t": truth}, K, ch.design, alphas)["t"] < 1
    assert ch.metrics()["dobc_weights_frd_increment"] == ch.trials[-1].frd_increment
    assert len(ch.trials) >= 2
    for t in ch.trials[:-1]:
        assert not t.passed and t.predicted_db >= ch.trials[-1].predicted_db - 1e-9


def test_robust_rule_names():
    """small_gain when the LQGi passes every set (the bench and its variant: their records are
    unchanged), no_worse_than_lqgi when it fails only the set at speed, frd_increment when it
    fails the set around the model."""
    assert wt.robust_rules({"uncertainty": (0.3, 1.0), "uncertainty_at_speed": (0.5, 1.0)}) == ("small_gain", False)
    assert wt.robust_rules({"uncertainty": (0.3, 1.0)}) == ("small_gain", False)
    assert wt.robust_rules({"uncertainty": (0.3, 1.0), "uncertainty_at_speed": (1.5, 1.5)}) == ("no_worse_than_lqgi", False)
    assert wt.robust_rules({"uncertainty": (1.7, 1.7)}) == ("frd_increment", True)
    assert wt.robust_rules({"uncertainty": (1.7, 1.7), "uncertainty_at_speed": (1.5, 1.5)}) == \
        ("frd_increment+no_worse_than_lqgi_at_speed", True)
