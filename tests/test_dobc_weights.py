"""The DOBC weights chosen by rule (issue 14, :mod:`ambdesign.invert.weights`) on a small
four-channel test plant with an observer-based controller: the rule against brute force over the
whole family, the FRD-residual uncertainty check against a direct closed-loop eigenvalue test on
perturbed models, and the stage's handling of a failed synthesis."""

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla

from ambdesign.invert import dobc as db
from ambdesign.invert import weights as wt
from ambdesign.lti import freqresp
from ambdesign.recipe import DOBCSpec

DT = 1e-4


def _plant(f_flex=1000.0, gain=1.0, coupling=0.1):
    """Four coupled channels: a 60 Hz mode and a lightly damped flexible mode at ``f_flex`` (Hz),
    ZOH at DT: (A, B, C, D)."""
    s = ct.tf("s")
    w0, w1 = 2 * np.pi * 60, 2 * np.pi * f_flex
    g = gain * (w0 ** 2 / (s ** 2 + 2 * 0.3 * w0 * s + w0 ** 2) + 0.3 * w1 ** 2 / (s ** 2 + 2 * 0.01 * w1 * s + w1 ** 2))
    G = ct.c2d(ct.ss(g), DT, "zoh")
    blk = ct.append(*[G] * 4)
    T = np.eye(4) + coupling * (np.ones((4, 4)) - np.eye(4))
    return blk.A, blk.B @ T, blk.C, blk.D @ T


def _lqg(A, B, C):
    """An observer-based controller in predictor form (the structure the DOBC's Youla argument
    needs): K (e = -y -> u) and its observer gain L0."""
    n, R = A.shape[0], 0.1 * np.eye(4)
    X = sla.solve_discrete_are(A, B, C.T @ C, R)
    F = np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)
    V = 1e-3 * np.eye(4)
    Y = sla.solve_discrete_are(A.T, C.T, 1e-2 * np.eye(n), V)
    L0 = A @ Y @ C.T @ np.linalg.inv(C @ Y @ C.T + V)  # predictor gain
    return ct.ss(A - B @ F - L0 @ C, -L0, -F, np.zeros((4, 4)), DT), L0


@pytest.fixture(scope="module")
def case():
    model = _plant()
    at_speed = _plant(f_flex=920.0)
    truth = _plant(f_flex=1040.0, gain=1.05)
    K, L0 = _lqg(*model[:3])
    f = np.geomspace(10.0, 3000.0, 80)
    frd = (f, freqresp(truth, f, DT))
    spec = DOBCSpec(weights="auto", auto_peaks=[640.0, 160.0, 40.0, 10.0], auto_wu_orders=[1, 2],
                    auto_fu_fractions=[0.25, 0.0625])
    A, B, C, _ = model
    design = lambda W, Wu: db.design_q0(A, B, C, L0, DT, W, Wu, spec.rho, spec.reduce_tolerance, "hinf")  # noqa: E731
    return dict(model=model, at_speed=at_speed, K=K, L0=L0, frd=frd, spec=spec, design=design,
                alphas=db.frozen_alphas(spec.alpha_grid))


def _brute(c, case, unc, f1):
    """Every check of one candidate, independently of the rule's code path: eigenvalues of the
    closed loop for every frozen alpha on the model and the model at speed, and the small-gain
    index on the uncertainty set."""
    W, Wu, _ = wt.candidate_weights(case["spec"], c, case["model"][0], DT, f1)
    dd = case["design"](W, Wu)
    rho = {name: max(np.abs(db.closed_loop_poles(P, case["K"], dd, a)).max() for a in case["alphas"])
           for name, P in (("model", case["model"]), ("model_at_speed", case["at_speed"]))}
    sg, _ = wt.small_gain_index(case["model"], case["K"], dd, case["alphas"], unc)
    return rho["model"] < 1 and rho["model_at_speed"] < 1 and sg < 1, rho, sg


def test_rule_is_the_strongest_passing_candidate(case):
    """The rule's choice passes every check, every stronger candidate of the family fails one
    (brute force over the family, eigenvalues and small gain recomputed), and the record says why."""
    plants = {"model": case["model"], "model_at_speed": case["at_speed"]}
    choice = wt.choose(case["spec"], plants, case["K"], case["frd"], DT, case["design"], case["alphas"])
    f1 = wt.first_flexible_hz(list(plants.values()), DT)
    assert f1 == pytest.approx(920.0, rel=0.02)  # the lower of the two models' first flexible modes
    unc = wt.uncertainty_set(case["model"], *case["frd"], DT)
    assert choice.robust_rule == "small_gain" and choice.lqgi_small_gain < 1
    fam = wt.family(case["spec"], f1)
    assert choice.chosen is not None
    k = fam.index(choice.chosen)
    assert k >= 1, "the test needs a refused stronger candidate"
    ok, rho, sg = _brute(choice.chosen, case, unc, f1)
    assert ok, (rho, sg)
    for c in fam[:k]:
        assert not _brute(c, case, unc, f1)[0], c
    assert len(choice.trials) == k + 1 and all(not t.passed for t in choice.trials[:-1])
    m = choice.metrics()
    assert m["dobc_weights_rule"] == "strongest_passing" and m["dobc_weights_peak"] == choice.chosen.peak
    assert m["dobc_weights_refused"].count("refused") == 0 and m["dobc_weights_refused"] != "none"


def test_family_order_strongest_first():
    spec = DOBCSpec(weights="auto")
    fam = wt.family(spec, 1000.0)
    assert fam[0] == wt.Candidate(160.0, 1, 250.0, 0.25) and fam[-1] == wt.Candidate(5.0, 2, 62.5, 0.0625)
    assert len(fam) == 6 * 2 * 3
    bb = wt.family(DOBCSpec(weights="auto", weighting="broadband"), 1000.0)
    assert [(c.peak, c.order) for c in bb[:3]] == [(160.0, 2), (160.0, 4), (160.0, 6)]


def test_fixed_weights_unchanged_by_the_order_argument():
    """order = 2 is the recipe's fixed W_u bit for bit; order k keeps the high/low ratio."""
    W0, Wu0 = db.weights([20.0, 40.0], 40.0, 0.05, 0.5, 150.0, 1000.0, DT)
    W2, Wu2 = db.weights([20.0, 40.0], 40.0, 0.05, 0.5, 150.0, 1000.0, DT, order=2)
    assert np.array_equal(Wu0.A, Wu2.A) and np.array_equal(Wu0.C, Wu2.C) and np.array_equal(Wu0.D, Wu2.D)
    for k in (1, 3):
        _, Wu = db.weights([20.0], 40.0, 0.05, 0.5, 20.0, 1000.0, DT, order=k)
        lo, hi = (abs(freqresp(Wu, np.array([f]), DT)[0, 0, 0]) for f in (0.01, 4999.0))
        assert lo == pytest.approx(0.5, rel=1e-3) and hi / lo > 0.6 * 1000  # Tustin warps near Nyquist


def test_uncertainty_set_is_the_frd_residual(case):
    unc = wt.uncertainty_set(case["model"], *case["frd"], DT)
    Pm = freqresp(case["model"], case["frd"][0], DT)
    direct = np.array([np.linalg.svd(a - b, compute_uv=False)[0] for a, b in zip(case["frd"][1], Pm)])
    assert np.allclose(unc.residual, direct)
    on = np.isin(unc.f_hz, case["frd"][0])
    assert np.allclose(unc.bound[on], direct, rtol=1e-9)
    assert unc.f_hz.max() < 0.5 / DT and unc.bound[-1] == pytest.approx(direct[-1])  # held above the sweep


def _allpass_match(z0, phase):
    """A stable first-order all-pass (or its negative) with the phase ``phase`` at z0 = e^{j w dt}:
    |a(z)| = 1 on the unit circle.  Returns (num, den) in z."""
    for sign in (1.0, -1.0):
        for a in np.linspace(-0.999, 0.999, 40001):
            v = sign * (1 - a * z0) / (z0 - a)
            if abs(np.angle(v / np.exp(1j * phase))) < 2e-3:
                return sign * np.array([-a, 1.0]), np.array([1.0, -a])
    raise AssertionError("no all-pass")


def test_small_gain_against_perturbed_models():
    """The uncertainty check against a direct eigenvalue test: on one channel of the test plant,
    with an additive perturbation Delta = g a(z) (a an all-pass matching the phase of the worst
    direction at the frequency where sigma(C (I + P C)^-1) delta peaks), the loop with the DOBC is
    stable for g below the small-gain margin and unstable just above it; random stable
    perturbations inside the set never destabilise it."""
    model = _plant(coupling=0.0)
    K, L0 = _lqg(*model[:3])
    A, B, C, _ = model
    W, Wu = db.weights([20.0, 40.0, 80.0], 40.0, 0.05, 0.5, 150.0, 1000.0, DT)
    dd = db.design_q0(A, B, C, L0, DT, W, Wu, 0.1, 1e-3, "hinf")
    alpha = np.ones(4)
    f = np.geomspace(10.0, 4900.0, 3000)
    unc = wt.UncertaintySet(f, np.ones_like(f), f, np.ones_like(f))  # delta = 1: the index is the peak of sigma(M)
    idx, f0 = wt.small_gain_index(model, K, dd, [alpha], unc)
    # the worst direction: M = C (I + P C)^-1 at f0; channels are decoupled, so the worst is one channel's
    P = freqresp(model, np.array([f0]), DT)[0]
    H = freqresp(dd.estimator(), np.array([f0]), DT)[0]
    Ce = np.linalg.solve(np.eye(4) + H[:, :4], freqresp(K, np.array([f0]), DT)[0] + H[:, 4:])
    M = Ce @ np.linalg.inv(np.eye(4) + P @ Ce)
    assert np.linalg.svd(M, compute_uv=False)[0] == pytest.approx(idx, rel=1e-6)
    i = int(np.argmax(np.abs(np.diag(M))))
    assert abs(M[i, i]) == pytest.approx(idx, rel=1e-3)
    z0 = np.exp(1j * 2 * np.pi * f0 * DT)
    num, den = _allpass_match(z0, np.angle(-1 / M[i, i]))  # 1 + Delta M = 0 at f0 for g = 1 / |M|

    def radius(g, extra=None):
        D = ct.ss(ct.tf(g * num, den, DT))
        Pd = ct.ss(*model, DT)
        e = np.zeros((4, 1))
        e[i] = 1
        Pp = Pd + ct.ss(D.A, D.B @ e.T, e @ D.C, e @ D.D @ e.T, DT)
        if extra is not None:
            Pp = Pp + extra
        return np.abs(db.closed_loop_poles((Pp.A, Pp.B, Pp.C, Pp.D), K, dd, alpha)).max()

    assert radius(0.97 / idx) < 1
    assert radius(1.03 / idx) > 1
    rng = np.random.default_rng(0)
    for _ in range(5):  # random stable Delta of peak gain 0.9 / idx (a scaled random stable system)
        R = ct.drss(3, 4, 4)
        R = ct.ss(R.A * 0.9, R.B, R.C, R.D, DT)
        pk = np.linalg.norm(freqresp(R, f, DT), ord=2, axis=(1, 2)).max()
        Rn = ct.ss(R.A, R.B, R.C * (0.9 / idx / pk), R.D * (0.9 / idx / pk), DT)
        assert radius(0.0, Rn) < 1
