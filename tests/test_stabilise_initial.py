"""The LQGi fitted to the initial controller's loop (issue 14 §1, stabilise item) against
independent references: the Jacobian of its residual against central finite differences; on a
plant whose initial controller is itself an LQGi (so the structure can reproduce it exactly), the
fit from other gains recovers that controller's frequency response and its closed-loop stability
(python-control); the fit's cap pass holds the FRD peak below the initial controller's; and the
search given an initial controller never returns a design worse on the FRD than it (with the
bandwidth conflict decided by the recipe's rule, stated in the candidate's record)."""

import control as ct
import numpy as np
import pytest

from ambdesign.lti import freqresp
from ambdesign.recipe import LQGiSearch
from ambdesign.stabilise import initial as I
from ambdesign.stabilise import search as S
from ambdesign.stabilise.lqgi import LQGi, design_lqgi

DT = 1e-4


def _plant(seed=0, k=2):
    """``k`` inputs and outputs, one unstable real pole (a bearing axis) and a lightly damped mode
    (``k`` = 4 for the search, whose weights are per bearing axis)."""
    rng = np.random.default_rng(seed)
    a = np.exp(2 * np.pi * 30 * DT)
    w, z = 2 * np.pi * 900, 0.02
    Am = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    import scipy.linalg as sla
    A = sla.block_diag(np.diag([a, 0.999]), sla.expm(Am * DT))
    B = 0.05 * rng.standard_normal((4, k))
    B[0, :2] = [0.05, 0.01]
    C = rng.standard_normal((k, 4))
    C[:2, 0] = [1.0, 0.3]
    return A, B, C, np.zeros((k, k))


def test_jacobian_against_finite_differences():
    A, B, C, D = _plant()
    L = design_lqgi(A, B, C, DT, q_y=1.0, q_i=1e-3, r_u=1e2, w_u=1.0, v_y=1.0)
    f = np.array([5.0, 80.0, 900.0, 3000.0])
    z = np.exp(2j * np.pi * f * DT)
    P = freqresp((A, B, C, D), f, DT)
    Kinit = freqresp(L.controller, f, DT) * 1.3
    M, N = I._loop_weights(P, Kinit)
    r, J = I.residual_and_jacobian(L, z, M, N, Kinit)
    x0 = np.r_[L.K0.ravel(), L.Ki.ravel(), L.L0.ravel()]
    a, b = L.K0.size, L.K0.size + L.Ki.size

    def res(x):
        Lx = LQGi(x[:a].reshape(L.K0.shape), x[a:b].reshape(L.Ki.shape), x[b:].reshape(L.L0.shape), A, B, C, DT)
        return I.residual_and_jacobian(Lx, z, M, N, Kinit, jac=False)[0]

    h = 1e-7 * np.maximum(np.abs(x0), 1e-3)  # per gain, relative to its size
    F = np.stack([(res(x0 + hk * e) - res(x0 - hk * e)) / (2 * hk) for hk, e in zip(h, np.eye(len(x0)))], axis=-1)
    assert np.abs(F - J).max() <= 1e-5 * np.abs(F).max()


@pytest.fixture(scope="module")
def exact():
    """The initial controller is an LQGi of the model (weights w1); the fit starts from the LQGi
    of other weights (w2)."""
    A, B, C, D = _plant()
    f = np.geomspace(2.0, 0.499 / DT, 80)
    ds = S.DesignSet((A, B, C, D), DT, f, freqresp((A, B, C, D), f, DT), 0.0, 45.0)
    Li = design_lqgi(A, B, C, DT, q_y=1.0, q_i=1e-3, r_u=1e4, w_u=0.1, v_y=10.0)  # its own poles stable (|z| 0.97)
    L0 = design_lqgi(A, B, C, DT, q_y=1.0, q_i=1e-2, r_u=1e4, w_u=0.01, v_y=100.0)  # stable own poles too (0.96)
    return ds, Li, L0


def test_fit_recovers_an_lqgi_initial_controller(exact):
    ds, Li, L0 = exact
    Ki = Li.controller
    fr = I.fit_initial(L0, Ki, ds, max_nfev=200)
    f = ds.f_dense
    Kf, Kt, K0 = (freqresp(K, f, DT) for K in (fr.lqgi.controller, Ki, L0.controller))
    P = ds.P_dense[0]
    dS = lambda K: np.abs(np.linalg.inv(np.eye(2) + P @ K) - np.linalg.inv(np.eye(2) + P @ Kt)).max()  # noqa: E731
    assert dS(K0) > 0.1  # the start's loop is far from the initial one ...
    assert dS(Kf) < 1e-2 * dS(K0)  # ... the fitted one close to it
    assert fr.rel_residual < 1e-2
    # its own poles stay inside the unit circle, and the closed loop is stable (python-control)
    assert I._own_radius(fr.lqgi) < 1
    assert np.abs(ct.feedback(ct.ss(*ds.model, DT), fr.lqgi.controller).poles()).max() < 1


@pytest.fixture(scope="module")
def four():
    """A 4 x 4 plant (the search's weights are per bearing axis); the initial controller is the
    best design of a larger weight search than the one under test (so it can beat it)."""
    A, B, C, D = _plant(k=4)
    f = np.geomspace(2.0, 0.499 / DT, 80)
    ds = S.DesignSet((A, B, C, D), DT, f, freqresp((A, B, C, D), f, DT), 0.0, 45.0)
    big, _ = S.search(ds, LQGiSearch(n_random=150, n_polish=1, polish_evals=60, gain_tuning_steps=0, seed=7), 5.0,
                      target_db=1e3)
    assert big.feasible
    return ds, big.lqgi.controller


SMALL = LQGiSearch(n_random=8, n_polish=0, polish_evals=0, gain_tuning_steps=8, seed=3)


@pytest.fixture(scope="module")
def plain_fits(four):
    """The weight search without gain tuning and ``fit(max_nfev)``, the plain fit (no cap) from its
    design to the initial controller's loop with that many evaluations: the start of
    :func:`test_cap_pass_holds_the_fit_below_the_initial_peak`, whose misses share the plain fit
    and (when their cap passes take as many evaluations) the fit given the cap pass's evaluations
    too.  Each fit is made once in the module (deterministic: the same fit, bit for bit)."""
    ds, Ki = four
    plain, _ = S.search(ds, SMALL.model_copy(update={"gain_tuning_steps": 0}), 5.0, target_db=1e3)
    fits = {}

    def fit(max_nfev=I.FIT_NFEV):
        if max_nfev not in fits:
            fits[max_nfev] = I.fit_initial(plain.lqgi, Ki, ds, max_nfev=max_nfev)
        return fits[max_nfev]

    return plain, fit


def test_search_is_never_worse_on_the_frd_than_the_initial_controller(four):
    """A small search whose weight search does not reach the initial controller's FRD peak: the
    design returned is no worse on the FRD than the initial controller (the stage's gate
    ``lqgi_frd_not_worse_than_initial`` compares the same two figures), and stable with the
    model (python-control)."""
    ds, Ki = four
    init_db = S.axis_peak(ds.P_frd, freqresp(Ki, ds.f_frd, DT), ds.f_frd)["peak_axis_db"]
    plain, _ = S.search(ds, SMALL, 5.0, target_db=1e3)
    assert plain.feasible and plain.frd["peak_axis_db"] > init_db  # the small weight search alone is worse
    best, _ = S.search(ds, SMALL, 5.0, target_db=1e3, initial=Ki)
    assert best.rule in ("initial_fit", "initial_fit_tuning") and best.fit is not None
    assert best.initial_frd_db == pytest.approx(init_db, abs=1e-12)
    assert best.frd["peak_axis_db"] <= init_db + 1e-9
    assert np.abs(ct.feedback(ct.ss(*ds.model, DT), best.lqgi.controller).poles()).max() < 1
    # the initial controller's bandwidth (1 Hz on the model grid) misses the goal (5 Hz): under the
    # default rule the goal gave way, to the initial controller's bandwidth, and the record says so
    fig = S.axis_peak(ds.P_dense[0], freqresp(Ki, ds.f_dense, DT), ds.f_dense)
    assert best.initial_bandwidth_hz == pytest.approx(min(fig["bandwidth_hz"], 2.0)) and best.initial_bandwidth_hz < 5
    assert best.relaxed == "bandwidth" and best.bandwidth_goal_hz == best.initial_bandwidth_hz
    assert best.weight_search_frd_db == pytest.approx(plain.frd["peak_axis_db"], abs=1e-9)


def test_keep_bandwidth_ranks_by_the_plain_score(four):
    """Under 'keep_bandwidth' the bandwidth goal the initial controller misses is kept: the two
    starts are ranked by the design score at the goal, the fit's (8 dB of bandwidth penalty) loses
    to the weight search's here, and the design is recorded as worse on the FRD."""
    ds, Ki = four
    init_db = S.axis_peak(ds.P_frd, freqresp(Ki, ds.f_frd, DT), ds.f_frd)["peak_axis_db"]
    best, _ = S.search(ds, SMALL, 5.0, target_db=1e3, initial=Ki, conflict="keep_bandwidth")
    assert best.bandwidth_goal_hz == 5.0 and best.fit is not None
    if best.frd["peak_axis_db"] > init_db:
        assert best.relaxed == "initial" and best.rule in ("weights", "gain_tuning")
    else:  # the tuning from the weight search's best met the cap too: nothing gave way
        assert best.relaxed == ""


@pytest.mark.parametrize("miss_db", [0.01, 0.05])
def test_cap_pass_holds_the_fit_below_the_initial_peak(four, plain_fits, miss_db):
    """The fit's cap pass: from a fit whose FRD peak lands above the cap, the second pass holds
    every FRD point and axis below it (the figure checked by the search's own axis_peak, an LU
    solve per frequency), at a small cost in the loop's likeness: its relative residual within
    twice that of the plain fit given the same evaluations (FIT_NFEV and the cap pass's).

    The cap is set ``miss_db`` below the plain fit's FRD peak, not at the initial controller's
    peak: whether the plain fit lands above that one is decided by a few thousandths of a dB
    (3.706 against 3.704 dB on one machine, 3.486 against 3.481 dB on another, where the weight
    search building the initial controller rounds its way to another design), so a fixture at the
    initial peak tests the pass only where rounding lets it.  A cap pass that goes straight to the
    full hinge weight (CAP_CONTINUATION = (1.0,)) crawls along the cap: relative residual 0.136
    against 0.0115 at a 0.005 dB miss, which this test rejects."""
    ds, Ki = four
    plain, fit = plain_fits
    free = fit()
    before = S.axis_peak(ds.P_frd, freqresp(free.lqgi.controller, ds.f_frd, DT), ds.f_frd)["peak_axis_db"]
    cap_db = before - miss_db  # the plain fit misses the cap by miss_db ...
    capped = I.fit_initial(plain.lqgi, Ki, ds, cap_db=cap_db)
    after = S.axis_peak(ds.P_frd, freqresp(capped.lqgi.controller, ds.f_frd, DT), ds.f_frd)["peak_axis_db"]
    assert capped.frd_peak_before_cap_db == pytest.approx(before, abs=1e-9) and capped.cap_nfev > 0
    assert after <= cap_db - 0.5 * I.CAP_TARGET_MARGIN_DB  # ... the cap pass does not
    assert capped.frd_peak_db == pytest.approx(after, abs=1e-9)
    same = fit(I.FIT_NFEV + capped.cap_nfev)
    assert same.rel_residual <= capped.rel_residual < 2 * same.rel_residual
    assert I._own_radius(capped.lqgi) < 1


@pytest.mark.parametrize("figure", ["frd_axis_db", "frd_sigma1_db"])
def test_cap_figures_jacobian_against_finite_differences(exact, figure):
    """The gradient of the cap passes' FRD figures in the gains (chain rule through the controller's
    realisation) against central finite differences: 20 log10 |S_ii| per axis, and the MIMO cap's
    20 log10 sigma_1(S_o)."""
    ds, Li, _ = exact
    fig = getattr(I, figure)
    v, J = fig(Li, ds, jac=True)
    x0 = np.r_[Li.K0.ravel(), Li.Ki.ravel(), Li.L0.ravel()]
    a, b = Li.K0.size, Li.K0.size + Li.Ki.size

    def val(x):
        Lx = LQGi(x[:a].reshape(Li.K0.shape), x[a:b].reshape(Li.Ki.shape), x[b:].reshape(Li.L0.shape), Li.A, Li.B,
                  Li.C, DT)
        return fig(Lx, ds)[0]

    h = 1e-6 * np.maximum(np.abs(x0), 1e-3)
    F = np.stack([(val(x0 + hk * e) - val(x0 - hk * e)) / (2 * hk) for hk, e in zip(h, np.eye(len(x0)))], axis=-1)
    assert np.abs(F - J).max() <= 1e-5 * np.abs(F).max()


def test_search_unchanged_when_the_weight_search_beats_the_initial_controller(four):
    """An initial controller the weight search does not lose to (its own design) changes
    nothing: the same design, bit for bit, as without it."""
    ds, _ = four
    plain, _ = S.search(ds, SMALL, 5.0, target_db=1e3)
    best, _ = S.search(ds, SMALL, 5.0, target_db=1e3, initial=plain.lqgi.controller)
    assert best.rule == "weights" and best.fit is None
    np.testing.assert_array_equal(best.lqgi.K0, plain.lqgi.K0)
    assert best.score == plain.score


def _cand(relaxed, frd_db, fit=None):
    from types import SimpleNamespace
    return SimpleNamespace(start_why="why", initial_bandwidth_hz=4.87, bandwidth_goal_hz=4.87 if relaxed == "bandwidth"
                           else 16.0, relaxed=relaxed, weight_search_frd_db=5.1, frd={"peak_axis_db": frd_db}, fit=fit)


@pytest.mark.parametrize("conflict", ["relax_bandwidth", "keep_bandwidth", "refuse"])
def test_stage_states_the_conflict_rule(conflict):
    """The stage's record of the bandwidth conflict: the relaxed goal is logged with its numbers;
    under 'refuse' an LQGi worse on the FRD than an initial controller below the goal is refused
    (exit 1) with the recipe keys to change; the never-worse gate's text says by how much it is
    missed and why."""
    from ambdesign.errors import GateError
    from ambdesign.recipe import StabiliseSpec
    from ambdesign.stages import stabilise as st

    spec = StabiliseSpec(initial_conflict=conflict)
    lines = []
    ctx = type("Ctx", (), {"log": staticmethod(lines.append)})()
    init = {"frd_db": 2.516}
    if conflict == "relax_bandwidth":
        st._initial_rule(ctx, spec, _cand("bandwidth", 2.01), init)
        assert any("bandwidth goal 16 Hz relaxed to 4.87 Hz" in s and "5.100 dB" in s for s in lines)
        assert st._initial_miss(_cand("bandwidth", 2.01), init, spec) == ""
        return
    c = _cand("initial", 5.1)
    if conflict == "refuse":
        with pytest.raises(GateError, match="initial_conflict.*bandwidth_min_hz to 4.87"):
            st._initial_rule(ctx, spec, c, init)
    else:
        st._initial_rule(ctx, spec, c, init)  # kept, not refused: the gate reports the miss
        assert lines == ["lqgi: start rule: why"]
    miss = st._initial_miss(c, init, spec)
    assert "MISSED by 2.5840 dB" in miss and "keep_bandwidth" in miss


def test_multi_model_fit_follows_the_initial_loop_on_every_design_model():
    """The multi-model fit (``all_models``): the initial controller is an LQGi designed on the
    mode-shifted model (+10 %) behind a 1.5 kHz lowpass, which the LQGi structure on the
    standstill model cannot reproduce exactly.  Fitted on every design model, the LQGi's loop is closer to K_init's on the shifted
    models (max |S - S_init| on their dense grids) than the fit on the standstill model alone, and
    its own cost on every model is no larger than that fit's (the least-squares objective it
    minimises, evaluated for both)."""
    from ambdesign.stabilise.robust import shift_modes

    A, B, C, D = _plant()
    f = np.geomspace(2.0, 0.499 / DT, 80)
    ds = S.DesignSet((A, B, C, D), DT, f, freqresp((A, B, C, D), f, DT), 0.1, 45.0)
    assert len(ds.models) == 3
    As, Bs, Cs, _ = shift_modes(A, B, C, D, DT, 0.1)
    Li = design_lqgi(As, Bs, Cs, DT, q_y=1.0, q_i=1e-3, r_u=1e4, w_u=0.1, v_y=10.0).controller
    lp = ct.c2d(ct.ss(ct.tf([1.0], [1 / (2 * np.pi * 1500.0), 1.0])), DT)  # a lowpass: no LQGi reproduces it
    Ki = ct.series(ct.append(lp, lp), Li)
    L0 = design_lqgi(A, B, C, DT, q_y=1.0, q_i=1e-2, r_u=1e4, w_u=0.01, v_y=100.0)
    one = I.fit_initial(L0, Ki, ds, max_nfev=80)
    allm = I.fit_initial(L0, Ki, ds, max_nfev=80, all_models=True)
    Kt = freqresp(Ki, ds.f_dense, DT)

    def miss(fr, j):
        P, K = ds.P_dense[j], freqresp(fr.lqgi.controller, ds.f_dense, DT)
        S_ = lambda K_: np.linalg.inv(np.eye(2) + P @ K_)  # noqa: E731
        return np.abs(S_(K) - S_(Kt)).max()

    worst_one = max(miss(one, j) for j in (1, 2))
    worst_all = max(miss(allm, j) for j in (1, 2))
    assert worst_all < 0.5 * worst_one  # 1.07 against 4.39 (the +10 % model), the standstill one alike (0.562)
    # both fits stable with every design model (python-control) and their own poles inside
    for fr in (one, allm):
        assert I._own_radius(fr.lqgi) < 1
    for m in ds.models:
        assert np.abs(ct.feedback(ct.ss(*m, DT), allm.lqgi.controller).poles()).max() < 1


def test_without_tuning_the_fit_runs_only_above_the_gate(four):
    """The lift-off LQGi's path (no gain tuning, ``fit_above_db`` its gate): a weight search
    worse on the FRD than the initial controller and above ``fit_above_db`` gives way to the fit
    to the initial loop, not tuned, no worse on the FRD than the initial controller; below
    ``fit_above_db`` the weight search's design stands, bit for bit."""
    ds, Ki = four
    init_db = S.axis_peak(ds.P_frd, freqresp(Ki, ds.f_frd, DT), ds.f_frd)["peak_axis_db"]
    spec = SMALL.model_copy(update={"gain_tuning_steps": 0})
    plain, _ = S.search(ds, spec, 5.0, target_db=1e3)
    assert plain.frd["peak_axis_db"] > init_db
    low, _ = S.search(ds, spec, 5.0, target_db=1e3, initial=Ki, fit_above_db=plain.score - 1.0)
    assert low.rule == "initial_fit" and low.fit is not None and low.tuning is None
    assert low.frd["peak_axis_db"] <= init_db + 1e-9
    high, _ = S.search(ds, spec, 5.0, target_db=1e3, initial=Ki, fit_above_db=plain.score + 1.0)
    assert high.rule == "weights" and high.fit is None
    np.testing.assert_array_equal(high.lqgi.K0, plain.lqgi.K0)
    assert high.score == plain.score
    # no fit_above_db: without tuning nothing runs, as before
    none, _ = S.search(ds, spec, 5.0, target_db=1e3, initial=Ki)
    assert none.fit is None and none.score == plain.score


def _loop_problem(n_points: int):
    """(L, z, M, N, K_init) of the fit's residual on ``n_points`` log-spaced points of _plant(k=4):
    an LQGi and an initial controller 1.3 times its response."""
    A, B, C, D = _plant(k=4)
    L = design_lqgi(A, B, C, DT, q_y=1.0, q_i=1e-3, r_u=1e2, w_u=1.0, v_y=1.0)
    f = np.geomspace(3.0, 4000.0, n_points)
    z = np.exp(2j * np.pi * f * DT)
    P = freqresp((A, B, C, D), f, DT)
    Kinit = freqresp(L.controller, f, DT) * 1.3
    M, N = I._loop_weights(P, Kinit)
    return L, z, M, N, Kinit


def test_gram_against_the_formed_jacobian():
    """residual_and_gram's Gram matrix and gradients (from the Jacobian's outer-product factors,
    J never formed) against J_R^T J_R and J_R^T [Re v; Im v] of the formed Jacobian J_R =
    [Re J; Im J] of residual_and_jacobian (itself checked against finite differences)."""
    L, z, M, N, Kinit = _loop_problem(9)
    v = np.random.default_rng(1).standard_normal((len(z), 4, 4, 2)) @ np.array([1.0, 1j])
    r, J = I.residual_and_jacobian(L, z, M, N, Kinit)
    r2, G, (g, gv) = I.residual_and_gram(L, z, M, N, Kinit, (v,))
    JR = np.vstack([J.reshape(-1, J.shape[-1]).real, J.reshape(-1, J.shape[-1]).imag])
    np.testing.assert_allclose(r2, r, rtol=0, atol=1e-14 * np.abs(r).max())
    np.testing.assert_allclose(G, JR.T @ JR, rtol=0, atol=1e-12 * np.abs(G).max())
    for a, b in ((g, r), (gv, v)):
        ref = JR.T @ np.concatenate([b.real.ravel(), b.imag.ravel()])
        np.testing.assert_allclose(a, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_reduced_problem_steps_as_the_full_one(four):
    """The (d + 1)-row problem of _compressed has the full one's J^T J, J^T f and |f|, and scipy's
    trust-region reflective least squares on it ends where it ends on the full problem (the fit's
    own residual and Jacobian, formed) to the rounding of the iterates."""
    from scipy.optimize import least_squares

    ds, Ki = four
    L0 = design_lqgi(*ds.model[:3], DT, q_y=1.0, q_i=1e-2, r_u=1e4, w_u=0.01, v_y=100.0)
    f = ds.f_frd
    z = np.exp(2j * np.pi * f * DT)
    Kf = freqresp(Ki, f, DT)
    M, N = I._loop_weights(ds.P_frd, Kf)
    x0 = np.r_[L0.K0.ravel(), L0.Ki.ravel(), L0.L0.ravel()]
    a, b = L0.K0.size, L0.K0.size + L0.Ki.size
    Lx = lambda x: LQGi(x[:a].reshape(L0.K0.shape), x[a:b].reshape(L0.Ki.shape), x[b:].reshape(L0.L0.shape),  # noqa: E731
                        *ds.model[:3], DT)

    def full(x):
        r, J = I.residual_and_jacobian(Lx(x), z, M, N, Kf)
        J = J.reshape(-1, len(x))
        return np.concatenate([r.real.ravel(), r.imag.ravel()]), np.vstack([J.real, J.imag])

    def normal(x):
        r, G, (g,) = I.residual_and_gram(Lx(x), z, M, N, Kf)
        return G, g, float(np.vdot(r, r).real)

    fr, Jr = full(x0)
    fc, Jc = I._compressed(*normal(x0))
    assert Jc.shape == (len(x0) + 1, len(x0))
    np.testing.assert_allclose(Jc.T @ Jc, Jr.T @ Jr, rtol=0, atol=1e-10 * np.abs(Jr.T @ Jr).max())
    np.testing.assert_allclose(Jc.T @ fc, Jr.T @ fr, rtol=0, atol=1e-10 * np.abs(Jr.T @ fr).max())
    assert fc @ fc == pytest.approx(fr @ fr, rel=1e-12)
    red = I._Reduced(normal, full)
    kw = dict(method="trf", x_scale="jac", max_nfev=30, xtol=1e-10, ftol=1e-8)
    ref = least_squares(lambda x: full(x)[0], x0, jac=lambda x: full(x)[1], **kw)
    new = least_squares(red.fun, x0, jac=red.jac, **kw)
    assert new.nfev == ref.nfev and ref.cost < 0.5 * (fr @ fr)
    assert new.cost == pytest.approx(ref.cost, rel=1e-9)
    np.testing.assert_allclose(new.x, ref.x, rtol=0, atol=1e-8 * np.abs(ref.x).max())


def test_factors_on_threads_are_the_one_call_bit_for_bit(monkeypatch):
    """_factors splits the points into a chunk a thread (issue 19): r and every factor equal, bit for
    bit, those of one call on every point (_factors_at), with and without the Jacobian's factors."""
    import ambdesign.afc.analysis as an

    L, z, M, N, Kinit = _loop_problem(301)
    batches, run = [], an.run_parallel
    monkeypatch.setenv("AMB_THREADS", "2")
    monkeypatch.setattr(an, "run_parallel", lambda tasks: batches.append(len(tasks)) or run(tasks))
    ref = I._factors_at(L, I.controller_matrices(L), z, M, N, Kinit)
    r, UV = I._factors(L, z, M, N, Kinit)
    assert batches == [2]  # two chunks, on two threads
    assert np.array_equal(r, ref[0])
    for (U, V), (U0, V0) in zip(UV, ref[1]):
        assert U.shape == U0.shape and np.array_equal(U, U0) and np.array_equal(V, V0)
    assert np.array_equal(I._factors(L, z, M, N, Kinit, jac=False)[0], ref[0])
    monkeypatch.setenv("AMB_THREADS", "1")
    assert np.array_equal(I._factors(L, z, M, N, Kinit)[0], ref[0]) and batches[-1] == 1


def _sv_peak(ds, K):
    """The MIMO rule's figure as the search records it (an SVD per FRD point of the LU-solved S)."""
    return S.sv_peak(ds.P_frd, freqresp(K, ds.f_frd, DT), ds.f_frd)[0]


@pytest.fixture(scope="module")
def sv_fits(four, plain_fits):
    """``fit(cap_db, sv_cap_db)``: the fit from the plain search's design with those caps, made once in the module
    (deterministic), and the caps of the sigma_1 tests: the per-axis cap 0.5 dB above the plain fit's peak (no
    per-axis pass), the MIMO cap 0.02 dB below its sigma_1 peak."""
    ds, Ki = four
    plain, fit = plain_fits
    free = fit()
    axis = S.axis_peak(ds.P_frd, freqresp(free.lqgi.controller, ds.f_frd, DT), ds.f_frd)["peak_axis_db"]
    fits = {}

    def capped(cap_db, sv_cap_db=None):
        if (cap_db, sv_cap_db) not in fits:
            fits[cap_db, sv_cap_db] = I.fit_initial(plain.lqgi, Ki, ds, cap_db=cap_db, sv_cap_db=sv_cap_db)
        return fits[cap_db, sv_cap_db]

    return capped, axis, axis + 0.5, _sv_peak(ds, free.lqgi.controller) - 0.02


def test_cap_pass_holds_sigma1_below_the_mimo_cap(four, plain_fits, sv_fits):
    """The fit's cap pass with a MIMO cap (zoo-s0-005, s43: the fit's sigma_1 0.011 dB above the initial
    controller's, which the tuning could not remove): from a fit whose sigma_1 peak on the FRD lands
    0.02 dB above ``sv_cap_db`` while its per-axis peak is within its cap, the pass brings sigma_1
    below the cap less half the margin, and leaves the per-axis peak within its cap.  Without the
    sigma_1 hinge the pass would not run at all (the per-axis peak meets its cap)."""
    ds, Ki = four
    fit, _, cap_db, sv_cap = sv_fits
    sv0 = sv_cap + 0.02
    capped = fit(cap_db, sv_cap)
    assert capped.frd_sv_before_cap_db == pytest.approx(sv0, abs=1e-9) and capped.cap_nfev > 0
    sv1 = _sv_peak(ds, capped.lqgi.controller)
    # the pass stops at the cap less CAP_TARGET_MARGIN_DB on its own figure; half that margin is left for the
    # independent LU-solved figure's rounding, as the per-axis cap-pass test above does
    assert sv1 <= sv_cap - 0.5 * I.CAP_TARGET_MARGIN_DB and capped.frd_sv_db == pytest.approx(sv1, abs=1e-9)
    assert S.axis_peak(ds.P_frd, freqresp(capped.lqgi.controller, ds.f_frd, DT), ds.f_frd)["peak_axis_db"] <= cap_db
    assert I._own_radius(capped.lqgi) < 1


def test_a_mimo_cap_that_does_not_bind_changes_nothing(four, plain_fits, sv_fits):
    """A MIMO cap above the fit's sigma_1 peak leaves the fit (and a per-axis cap pass) bit for bit
    as without it: the sigma_1 hinge is added only where sigma_1 is above its target."""
    ds, Ki = four
    plain, fit = plain_fits
    free = fit()
    axis = S.axis_peak(ds.P_frd, freqresp(free.lqgi.controller, ds.f_frd, DT), ds.f_frd)["peak_axis_db"]
    sv0 = _sv_peak(ds, free.lqgi.controller)
    for cap_db in (axis + 0.5, axis - 0.01):  # no cap pass; a per-axis cap pass
        a = sv_fits[0](cap_db)
        b = I.fit_initial(plain.lqgi, Ki, ds, cap_db=cap_db, sv_cap_db=sv0 + 1.0)
        assert a.cap_nfev == b.cap_nfev and b.frd_sv_db is not None
        for m in ("K0", "Ki", "L0"):
            assert np.array_equal(getattr(a.lqgi, m), getattr(b.lqgi, m))


def test_a_sigma1_pass_unstable_with_a_design_model_is_not_taken(four, plain_fits, sv_fits):
    """The sigma_1 pass is kept only where it is stable with every design model (zoo-s0-002, s43: a pass that
    met the MIMO cap but was unstable on the model, rho 1.0041).  With a further design model that no
    controller stabilises (the model with an uncontrollable, unobservable pole at z = 1.5), the pass that the
    design set without it takes is refused: the fit stays at the per-axis pass's end, the gains bit for bit
    those of the fit without a MIMO cap, sigma_1 as before the pass.  The per-axis pass and the fit itself do
    not read the further model (``all_models`` False), so only the stability rule tells the two apart."""
    ds, Ki = four
    plain, _ = plain_fits
    fit, _, cap_db, sv_cap = sv_fits
    taken = fit(cap_db, sv_cap)
    assert taken.frd_sv_db < taken.frd_sv_before_cap_db  # without the further model the pass is taken
    A, B, C, D = ds.model
    n = A.shape[0]
    bad = (np.block([[A, np.zeros((n, 1))], [np.zeros((1, n)), np.array([[1.5]])]]),
           np.vstack([B, np.zeros((1, B.shape[1]))]), np.hstack([C, np.zeros((C.shape[0], 1))]), D)
    ds2 = S.DesignSet(ds.model, DT, ds.f_frd, ds.P_frd, 0.0, 45.0, extra=(bad,))
    kept = I.fit_initial(plain.lqgi, Ki, ds2, cap_db=cap_db, sv_cap_db=sv_cap)
    uncapped = fit(cap_db)
    assert kept.frd_sv_db == kept.frd_sv_before_cap_db == taken.frd_sv_before_cap_db
    for m in ("K0", "Ki", "L0"):
        assert np.array_equal(getattr(kept.lqgi, m), getattr(uncapped.lqgi, m))
    assert np.abs(ct.feedback(ct.ss(*bad, DT), taken.lqgi.controller).poles()).max() > 1  # python-control agrees
