"""The DOBC weights chosen by rule (issue 14, :mod:`ambdesign.invert.weights`) on a small
four-channel test plant with an observer-based controller: the rule against brute force over the
whole family, the FRD-residual uncertainty check against a direct closed-loop eigenvalue test on
perturbed models, and the stage's handling of a failed synthesis."""

import control as ct
import numpy as np
import pytest

from ambdesign.invert import dobc as db
from ambdesign.invert import weights as wt
from ambdesign.lti import freqresp
from ambdesign.recipe import DOBCSpec

import q0_cache
from dobc_plant import DT
from dobc_plant import lqg as _lqg
from dobc_plant import plant as _plant




# (truth gain behind the FRD, flexible mode of the model at speed): the first refuses the strongest
# candidates on the FRD-residual set (a 50 % gain error), the second on the model at speed (the
# flexible mode moved from 1000 to 600 Hz)
CASES = {"uncertainty": (1.5, 1000.0), "at_speed": (1.02, 600.0)}
# the family of every case: 4 peaks x 2 W_u orders x 2 corners (16 candidates, ~1.5 s of brute force each)
FULL_GRID = dict(auto_peaks=[640.0, 160.0, 40.0, 10.0], auto_wu_orders=[1, 2], auto_fu_fractions=[0.25, 0.0625])
# the fast suite's sub-families (4 candidates each; together they vary the peak, the W_u order and the corner),
# per case and rule, chosen by brute force (``_brute`` over the full family; the tests assert it again) so that
# neither rule's answer is trivial: the strongest-passing rule ("peak") must pass over a refused stronger
# candidate, the prediction rule over a refused candidate predicting more than the best passing one.
# uncertainty, peak: 640/order 2/0.25 refused (small gain 1.27), 640/2/0.0625 chosen; uncertainty, prediction:
# 10/1/0.0625 (9.47 dB, small gain 1.002) and 10/2/0.0625 refused, 640/2/0.0625 (7.90 dB) chosen over 640/1 (7.19);
# at speed (both rules): 640/1/0.25, 640/1/0.0625 and 640/2/0.25 (10.2, 7.8, 9.0 dB) refused on the model at speed
# (spectral radius 1.016-1.021), 640/2/0.0625 (9.45 dB) chosen.  (The H-infinity estimator's realisation with one
# copy of W per channel, 707b8ab, moved the test plant's predictions: its syntheses are ill-conditioned, see
# tests/test_dobc_weights_search.py; the sub-families were re-chosen on it.)
_AT_SPEED = dict(auto_peaks=[640.0], auto_wu_orders=[1, 2], auto_fu_fractions=[0.25, 0.0625])
SMALL_GRIDS = {("uncertainty", "peak"): dict(auto_peaks=[640.0, 40.0], auto_wu_orders=[2], auto_fu_fractions=[0.25, 0.0625]),
               ("uncertainty", "prediction"): dict(auto_peaks=[640.0, 10.0], auto_wu_orders=[1, 2], auto_fu_fractions=[0.0625]),
               ("at_speed", "peak"): _AT_SPEED, ("at_speed", "prediction"): _AT_SPEED}
# the full family under `make test-slow`, a sub-family of it under `make test`
GRIDS = ["small", pytest.param("full", marks=pytest.mark.slow)]


@pytest.fixture(scope="module", params=list(CASES), ids=list(CASES))
def case(request):
    gain, f_speed = CASES[request.param]
    model = _plant()
    at_speed = _plant(f_flex=f_speed)
    truth = _plant(gain=gain)
    K, L0 = _lqg(*model[:3])
    f = np.geomspace(10.0, 3000.0, 80)
    frd = (f, freqresp(truth, f, DT))
    spec = DOBCSpec(weights="auto", auto_select="peak", **FULL_GRID)
    A, B, C, _ = model

    # both cases design on the same model (they differ in the truth behind the FRD and the model at speed only),
    # and the rule (``wt.choose``) and ``_brute`` design the same candidates: each (W, W_u) is synthesised once
    # per run (tests/q0_cache.py, a deterministic synthesis: the same design)
    def design(W, Wu):
        return q0_cache.design_q0(A, B, C, L0, DT, W, Wu, spec.rho, spec.reduce_tolerance, "hinf")

    return dict(model=model, at_speed=at_speed, K=K, L0=L0, frd=frd, spec=spec, design=design,
                alphas=db.frozen_alphas(spec.alpha_grid), id=request.param, brute={})


def _spec(case, grid, **update):
    """The case's recipe section on the ``full`` family or on the case's ``small`` sub-family."""
    rule = update.get("auto_select", case["spec"].auto_select)
    return case["spec"].model_copy(update=dict(FULL_GRID if grid == "full" else SMALL_GRIDS[case["id"], rule], **update))


def _brute(c, case, unc, f1):
    """Every check of one candidate, independently of the rule's code path: eigenvalues of the
    closed loop for every frozen alpha on the model and the model at speed, and the small-gain
    index on the uncertainty set.  Computed once per case and candidate (``unc`` and ``f1`` are
    the case's own): both rules' tests read the same verdicts."""
    if c not in case["brute"]:
        case["brute"][c] = _brute_checks(c, case, unc, f1)
    return case["brute"][c]


def _brute_checks(c, case, unc, f1):
    W, Wu, _ = wt.candidate_weights(case["spec"], c, DT, f1)
    dd = case["design"](W, Wu)
    rho = {name: max(np.abs(db.closed_loop_poles(P, case["K"], dd, a)).max() for a in case["alphas"])
           for name, P in (("model", case["model"]), ("model_at_speed", case["at_speed"]))}
    sg, _ = wt.small_gain_index(case["model"], case["K"], dd, case["alphas"], unc)
    unc_s = wt.uncertainty_set(case["model"], *case["frd"], DT, around=case["at_speed"])  # the set around the model at speed
    sgs, _ = wt.small_gain_index(case["at_speed"], case["K"], dd, case["alphas"], unc_s)
    # eq. 4.17's prediction independently of its code path: the loop d -> y solved point by point from
    # the blocks' frequency responses (on the model R_u + R_y P = 0, so this is 4.17), LQGi alone vs alpha = 1
    f = np.asarray(case["spec"].tones_hz, float)
    P, Kf = freqresp(case["model"], f, DT), freqresp(case["K"], f, DT)
    H = freqresp(dd.estimator(), f, DT)
    G0, G = (db.loop_map(P, Kf, H[:, :, :4], H[:, :, 4:], a) for a in (np.zeros(4), np.ones(4)))
    pred = float(min(20 * np.log10(np.linalg.norm(G0[k][:, i]) / np.linalg.norm(G[k][:, i]))
                     for k in range(len(f)) for i in range(4)))
    return rho["model"] < 1 and rho["model_at_speed"] < 1 and sg < 1 and sgs < 1, rho, (sg, sgs), pred


@pytest.mark.parametrize("grid", GRIDS)
def test_rule_is_the_strongest_passing_candidate(case, grid):
    """The rule's choice passes every check, every stronger candidate of the family fails one
    (brute force over the family, eigenvalues and small gain recomputed), and the record says why.
    ``small``: the case's sub-family (the fast suite); ``full``: the whole family (slow)."""
    spec = _spec(case, grid)
    plants = {"model": case["model"], "model_at_speed": case["at_speed"]}
    choice = wt.choose(spec, plants, case["K"], case["frd"], DT, case["design"], case["alphas"])
    f1 = wt.first_flexible_hz(list(plants.values()), DT)
    assert f1 == pytest.approx(min(1000.0, db.first_flexible_hz(case["at_speed"][0], DT)))  # the lower of the two
    unc = wt.uncertainty_set(case["model"], *case["frd"], DT)
    assert choice.robust_rule == "small_gain" and choice.lqgi_small_gain < 1
    fam = wt.family(spec, f1)
    assert len(fam) == (16 if grid == "full" else 4)
    assert choice.chosen is not None
    k = fam.index(choice.chosen)
    assert k >= 1, "the test needs a refused stronger candidate"
    ok, rho, sg, _ = _brute(choice.chosen, case, unc, f1)
    assert ok, (rho, sg)
    for c in fam[:k]:
        assert not _brute(c, case, unc, f1)[0], c
    assert len(choice.trials) == k + 1 and all(not t.passed for t in choice.trials[:-1])
    m = choice.metrics()
    assert m["dobc_weights_rule"] == "strongest_passing" and m["dobc_weights_peak"] == choice.chosen.peak
    assert m["dobc_weights_refused"].count("; ") == k - 1 and m["dobc_weights_refused"] != "none"


@pytest.mark.parametrize("grid", GRIDS)
def test_rule_by_prediction_is_the_largest_predicted_passing_candidate(case, grid):
    """``auto_select: prediction``: the choice passes every check and no passing candidate of the
    family predicts more (brute force over the whole family: eigenvalues, both small-gain sets and
    eq. 4.17 recomputed); the candidates checked before it each predict at least as much and fail.
    ``small``: the case's sub-family, where the best-predicted candidate fails a check (asserted by
    brute force), so the rule must pass over it; ``full``: the whole family (slow)."""
    spec = _spec(case, grid, auto_select="prediction")
    plants = {"model": case["model"], "model_at_speed": case["at_speed"]}
    choice = wt.choose(spec, plants, case["K"], case["frd"], DT, case["design"], case["alphas"], workers=1)
    f1 = wt.first_flexible_hz(list(plants.values()), DT)
    unc = wt.uncertainty_set(case["model"], *case["frd"], DT)
    brute = {c: _brute(c, case, unc, f1) for c in wt.family(spec, f1)}
    assert len(brute) == (16 if grid == "full" else 4)
    passing = {c: b[3] for c, b in brute.items() if b[0]}
    assert choice.chosen is not None and brute[choice.chosen][0]
    best = max(passing.values())
    if grid == "small":  # not trivially the best-predicted candidate: one that predicts more fails
        assert max(b[3] for b in brute.values()) > best + 0.05
    assert brute[choice.chosen][3] == pytest.approx(best, abs=1e-6)
    assert choice.trials[-1].predicted_db == pytest.approx(best, abs=1e-6)
    if len(choice.trials) == 1:  # the best-predicted candidate of the whole family passes
        assert best == pytest.approx(max(b[3] for b in brute.values()), abs=1e-6)
    for t in choice.trials[:-1]:
        assert not t.passed and t.predicted_db >= best - 1e-6 and not brute[t.candidate][0]
    m = choice.metrics()
    assert m["dobc_weights_rule"] == "largest_predicted_passing" and m["dobc_weights_predicted_db"] == pytest.approx(best)


def test_no_setting_passes_is_reported():
    """With a 100 % gain error behind the FRD the LQGi alone fails the small-gain test on the
    additive set, the rule takes the FRD increment test instead (robust rule frd_increment), and
    no setting of a short family meets it (the LQGi is not even stable on that plant): no choice,
    every candidate refused with its number."""
    model = _plant()
    K, L0 = _lqg(*model[:3])
    A, B, C, _ = model
    f = np.geomspace(10.0, 3000.0, 80)
    spec = DOBCSpec(weights="auto", auto_peaks=[160.0], auto_wu_orders=[1], auto_fu_fractions=[0.25, 0.0625])
    design = lambda W, Wu: q0_cache.design_q0(A, B, C, L0, DT, W, Wu, spec.rho, spec.reduce_tolerance, "hinf")  # noqa: E731
    ch = wt.choose(spec, {"model": model}, K, (f, freqresp(_plant(gain=2.0), f, DT)), DT, design,
                   db.frozen_alphas(spec.alpha_grid))
    assert ch.robust_rule == "frd_increment" and ch.lqgi_small_gain > 1
    assert ch.chosen is None and len(ch.trials) == 2
    assert all(t.check == "frd_increment" and t.value >= 1 for t in ch.trials)
    assert "frd increment" in ch.refusal_summary()
    assert "dobc_weights_peak" not in ch.metrics()


def test_failed_synthesis_refuses_the_candidate():
    """A synthesis that raises ValueError (no admissible gamma, an unstable H2 estimator) refuses
    the candidate with the reason; the next one is tried."""
    model = _plant()
    K, L0 = _lqg(*model[:3])
    A, B, C, _ = model
    f = np.geomspace(10.0, 3000.0, 40)
    spec = DOBCSpec(weights="auto", auto_peaks=[160.0, 10.0], auto_wu_orders=[2], auto_fu_fractions=[0.25])
    good = lambda W, Wu: q0_cache.design_q0(A, B, C, L0, DT, W, Wu, spec.rho, spec.reduce_tolerance, "hinf")  # noqa: E731
    calls = []

    def design(W, Wu):
        calls.append(1)
        if len(calls) == 1:
            raise ValueError("DOBC synthesis: no admissible gamma below 1e+06")
        return good(W, Wu)

    ch = wt.choose(spec, {"model": model}, K, (f, freqresp(model, f, DT)), DT, design, db.frozen_alphas(spec.alpha_grid),
                   workers=1)  # in this process: the failing first call is counted here
    assert ch.trials[0].check == "synthesis" and "no admissible gamma" in ch.trials[0].reason
    assert (ch.chosen.peak, ch.chosen.order) == (10.0, 2) and ch.chosen.fu_hz == pytest.approx(0.25 * ch.flexible_hz)


def test_family_order_strongest_first():
    spec = DOBCSpec(weights="auto")
    fam = wt.family(spec, 1000.0)
    assert fam[0] == wt.Candidate(160.0, 2, 250.0, 0.25) and fam[-1] == wt.Candidate(5.0, 4, 62.5, 0.0625)
    assert len(fam) == 6 * 3 * 3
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
        # Tustin maps 4999 Hz to (2/dt) tan(pi f dt), far above the top corner: the full high/low ratio (to ~2e-6)
        assert lo == pytest.approx(0.5, rel=1e-5) and hi / lo == pytest.approx(1000.0, rel=1e-4)


def test_uncertainty_set_is_the_frd_residual(case):
    unc = wt.uncertainty_set(case["model"], *case["frd"], DT)
    Pm = freqresp(case["model"], case["frd"][0], DT)
    direct = np.array([np.linalg.svd(a - b, compute_uv=False)[0] for a, b in zip(case["frd"][1], Pm)])
    assert np.allclose(unc.residual, direct)
    on = np.isin(unc.f_hz, case["frd"][0])
    assert np.allclose(unc.bound[on], direct, rtol=1e-9)
    assert unc.f_hz.max() < 0.5 / DT and unc.bound[-1] == pytest.approx(direct[-1])  # held above the sweep


def _allpass(z0, phase, dt):
    """A stable first-order all-pass s (1 - a z) / (z - a) (s = +-1) with the phase ``phase`` at
    z0 = e^{j w dt} (|.| = 1 on the unit circle), by a dense search over the pole a."""
    a = np.linspace(-0.9995, 0.9995, 40001)
    best = None
    for sign in (1.0, -1.0):
        err = np.abs(np.angle(sign * (1 - a * z0) / (z0 - a) / np.exp(1j * phase)))
        k = int(np.argmin(err))
        if best is None or err[k] < best[0]:
            best = (err[k], sign, a[k])
    assert best[0] < 1e-3
    _, sign, ak = best
    return ct.ss(ct.tf(sign * np.array([-ak, 1.0]), np.array([1.0, -ak]), dt))


def _worst_delta(M, z0, dt):
    """The rank-one perturbation of the small-gain theorem, Delta(z0) = -v u^H / sigma_1 (M = U S
    V^H at z0), realised element by element with all-passes: Delta_ij(z) = |v_i u_j| a_ij(z),
    so that g Delta destabilises the loop at g = 1 (det(I + Delta M) = 0 at z0), while on the
    whole circle sigma_max(Delta) <= ||Delta||_F = ||D0||_F = 1 / sigma_1 (|Delta_ij| = |D0_ij|):
    g Delta lies inside the set {sigma_max <= g / sigma_1}."""
    U, S, Vh = np.linalg.svd(M)
    u, v = U[:, 0], Vh[0].conj()
    D0 = -np.outer(v, u.conj()) / S[0]
    n = M.shape[0]
    blocks = ct.append(*[_allpass(z0, np.angle(D0[i, j]), dt) * abs(D0[i, j]) for i in range(n) for j in range(n)])
    Ein = np.zeros((n * n, n))
    Eout = np.zeros((n, n * n))
    for i in range(n):
        for j in range(n):
            Ein[i * n + j, j] = 1
            Eout[i, i * n + j] = 1
    return ct.ss(blocks.A, blocks.B @ Ein, Eout @ blocks.C, Eout @ blocks.D @ Ein, dt), D0


def test_small_gain_against_perturbed_models():
    """The uncertainty check against a direct eigenvalue test: with delta = 1, the additive
    perturbation g Delta (Delta the all-pass realisation of the small-gain theorem's worst rank-one
    direction at the frequency where sigma(C (I + P C)^-1) peaks, of size 1 / index) leaves the
    LQGi + DOBC loop stable at g = 0.97 and destabilises it at g = 1.03 (closed-loop eigenvalues);
    random stable perturbations of peak gain 0.9 / index never destabilise it."""
    model = _plant(coupling=0.0)
    K, L0 = _lqg(*model[:3])
    A, B, C, _ = model
    W, Wu = db.weights([20.0, 40.0, 80.0], 40.0, 0.05, 0.5, 150.0, 1000.0, DT)
    dd = q0_cache.design_q0(A, B, C, L0, DT, W, Wu, 0.1, 1e-3, "hinf")
    alpha = np.ones(4)
    f = np.geomspace(10.0, 4900.0, 3000)
    unc = wt.UncertaintySet(f, np.ones_like(f), f, np.ones_like(f))  # delta = 1: the index is the peak of sigma(M)
    idx, f0 = wt.small_gain_index(model, K, dd, [alpha], unc)
    # the worst direction: M = C (I + P C)^-1 at f0; channels are decoupled, so the worst is one channel's
    P = freqresp(model, np.array([f0]), DT)[0]
    H = freqresp(dd.estimator(), np.array([f0]), DT)[0]
    Ce = np.linalg.solve(np.eye(4) + H[:, :4], freqresp(K, np.array([f0]), DT)[0] + H[:, 4:])
    M = Ce @ np.linalg.inv(np.eye(4) + P @ Ce)
    # the same algebra as small_gain_index at f0 (rounding only): the independent check is the eigenvalue test below
    assert np.linalg.svd(M, compute_uv=False)[0] == pytest.approx(idx, rel=1e-12)
    Delta, D0 = _worst_delta(M, np.exp(1j * 2 * np.pi * f0 * DT), DT)
    assert np.allclose(freqresp(Delta, np.array([f0]), DT)[0], D0, atol=1e-3 * np.abs(D0).max())
    Pd = ct.ss(*model, DT)

    def radius(g, extra=None):
        Pp = Pd + (ct.ss(Delta.A, Delta.B, g * Delta.C, g * Delta.D, DT) if extra is None else extra)
        return np.abs(db.closed_loop_poles((Pp.A, Pp.B, Pp.C, Pp.D), K, dd, alpha)).max()

    assert radius(0.97) < 1  # ||0.97 Delta|| at f0 is 0.97 / idx: inside the set the test guarantees
    assert radius(1.03) > 1  # just above the small-gain margin, the worst perturbation destabilises
    rng = np.random.default_rng(0)
    for _ in range(5):  # random stable Delta of peak gain 0.9 / idx (a scaled random stable system)
        R = ct.drss(3, 4, 4)
        R = ct.ss(R.A * 0.9, R.B, R.C, R.D, DT)
        pk = np.linalg.norm(freqresp(R, f, DT), ord=2, axis=(1, 2)).max()
        Rn = ct.ss(R.A, R.B, R.C * (0.9 / idx / pk), R.D * (0.9 / idx / pk), DT)
        assert radius(0.0, Rn) < 1


def test_stage_withholds_the_dobc_when_its_synthesis_fails(tmp_path, small_chain, monkeypatch):
    """The clear-failure rule: an estimator synthesis that fails (here every gamma refused, the
    ValueError of the bisection) withholds the DOBC with the reason and a failed ``dobc_synthesis``
    gate, writes the inversion filters, and the invert command exits 0 as for a DOBC refused by its
    safety gate (it was exit 3, an internal error)."""
    import shutil

    from typer.testing import CliRunner

    from ambdesign.artefact import read_artefact
    from ambdesign.artefacts import InvertArtefact
    from ambdesign.cli import app
    from conftest import SMALL, write_recipe

    out = tmp_path / "a"
    shutil.copytree(small_chain[1], out)
    rp = write_recipe(tmp_path / "r.yaml", dict(SMALL, invert={"delays": [10], "dobc": {"weights": "fixed"}}))

    def refuse(*a, **k):
        raise ValueError("DOBC synthesis: no admissible gamma below 1e+06")

    monkeypatch.setattr(db, "hinf_estimator", refuse)
    res = CliRunner().invoke(app, ["invert", str(rp), "--out", str(out), "--force", "--figures", "off"])
    assert res.exit_code == 0, res.output
    art = read_artefact(out / "invert.h5", "ambdesign.invert")
    assert art.metrics["dobc_available"] == 0 and "dobc_Q" not in art.systems and "F_R_d10" in art.systems
    why = np.asarray(art.data["dobc_unavailable_reason"]).tobytes()
    assert b"synthesis failed" in why and b"no admissible gamma" in why
    assert not InvertArtefact.read(out / "invert.h5").gates["dobc_synthesis"].passed


@pytest.mark.parametrize("peak,order,fu", [(40.0, 2, 150.0), (40.0, 4, 224.0), (160.0, 2, 56.0)])
def test_tone_error_is_bounded_by_the_cost_over_the_peak(peak, order, fu):
    """What limits the tone reduction (the rule's premise): the H-infinity cost gamma bounds every
    entry of [W (1 - G); W_u G], so at a tone |1 - G_ii| <= gamma / |W| (to the reduction
    tolerance); checked on the estimation map's frequency response at the tones.  That the design
    sits near the bound there is no theorem: on the bench and its variant |W| |1 - G_ii| is
    0.96-0.99 gamma, on this test plant 0.5-0.7 gamma (its gamma is set away from the tones)."""
    model = _plant()
    K, L0 = _lqg(*model[:3])
    A, B, C, _ = model
    tones = [20.0, 40.0, 80.0]
    W, Wu = db.weights(tones, peak, 0.05, 0.5, fu, 1000.0, DT, order=order)
    dd = q0_cache.design_q0(A, B, C, L0, DT, W, Wu, 0.1, 1e-3, "hinf")
    f = np.asarray(tones)
    G = db.estimation_maps(dd, A, B, C, f, DT)
    e = np.abs(1 - np.einsum("fii->fi", G))
    w, wu = np.abs(freqresp(W, f, DT)[:, 0, 0]), np.abs(freqresp(Wu, f, DT)[:, 0, 0])
    assert np.all(w[:, None] * e <= dd.gamma * 1.01)
    assert np.all(wu[:, None] * np.abs(np.einsum("fii->fi", G)) <= dd.gamma * 1.01)
