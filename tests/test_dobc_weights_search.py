"""The weight rule's cheaper synthesis gives the same answer (issue 14, invert item 1).

The estimator problem of eqs. 4.9/4.13 is now realised with one copy of W per channel, driven by
d - u (:func:`ambdesign.invert.dobc.matching_plant`), instead of one copy on d and another on u
(:func:`ambdesign.invert.dobc.matching_plant_copies`, the reference).  Checked here against that
reference on a four-channel test plant: the same transfer function (the generalised plant's
frequency response), the same bisection (the same gammas, bit for bit), the same estimator
(frequency response of the filter), and the rule (``auto_select: prediction``, every candidate
synthesised) makes the same choice with the same record on two constructed cases, one refusing
the strongest settings on the FRD-residual set and one on the model at speed."""

import control as ct
import numpy as np
import pytest

from ambdesign.invert import dobc as db
from ambdesign.invert import weights as wt
from ambdesign.lti import freqresp
from ambdesign.recipe import DOBCSpec

from dobc_plant import DT, problem
from dobc_plant import lqg as _lqg
from dobc_plant import plant as _plant




SPEC = DOBCSpec(weights="auto", auto_peaks=[640.0, 40.0, 10.0], auto_wu_orders=[2, 4], auto_fu_fractions=[0.25, 0.0625])


def _E0():
    A, B, C, _ = _plant()
    _, L0 = _lqg(A, B, C)
    return ct.ss(A - L0 @ C, B, C, np.zeros((4, 4)), DT)


@pytest.mark.parametrize("peak, order, fraction", [(40.0, 2, 0.25), (640.0, 4, 0.0625)])
def test_minimal_realisation_same_plant(peak, order, fraction):
    """The generalised plant with one W per channel has the frequency response of the copies'
    (the reference) with q n_W fewer states, for the MIMO E_0 of Q_0 and a scalar E_i of the bank."""
    E = _E0()
    W, Wu = db.weights(SPEC.tones_hz, peak, SPEC.zeta, SPEC.wu, fraction * 1000.0, SPEC.wu_ratio, DT, order=order)
    f = np.geomspace(1.0, 0.49 / DT, 400)
    for Ei in (E, E[0, 0]):
        new, old = db.matching_plant(Ei, W, Wu, SPEC.rho), db.matching_plant_copies(Ei, W, Wu, SPEC.rho)
        assert old[0].shape[0] - new[0].shape[0] == Ei.ninputs * W.nstates
        Gn, Go = freqresp(new, f, DT), freqresp(old, f, DT)
        assert np.abs(Gn - Go).max() <= 1e-9 * np.abs(Go).max()


def _sound(E, c, f1):
    """Whether the H-infinity synthesis of candidate ``c`` on E is numerically sound with each
    realisation: the cost its estimator achieves (the closed loop of the generalised plant and
    the filter on a dense grid) within 0.1 % of the gamma SB10DD accepted.  (new, old)."""
    W, Wu, _ = wt.candidate_weights(SPEC, c, DT, f1)
    f = np.geomspace(1.0, 0.499 / DT, 3000)
    out = []
    for mp in (db.matching_plant, db.matching_plant_copies):
        real = db.matching_plant
        try:
            db.matching_plant = mp
            F, g, _ = db.hinf_estimator(E, W, Wu, SPEC.rho, DT)
        finally:
            db.matching_plant = real
        cl = db.lft_cost(*mp(E, W, Wu, SPEC.rho), F, 2 * E.ninputs, 2 * E.ninputs)
        out.append(bool(np.linalg.norm(freqresp(cl, f, DT), ord=2, axis=(1, 2)).max() <= 1.001 * g))
    return tuple(out)


@pytest.mark.slow
def test_rule_same_choice_as_with_the_copies(monkeypatch):
    """``auto_select: prediction`` on the case whose strongest settings the FRD-residual set
    refuses: the rule with the cheaper realisation chooses what it chooses with the copies (the
    reference); where the two records differ (a candidate checked by one and not the other, or
    another verdict or prediction), the candidate's synthesis is numerically unsound with at
    least one realisation (its estimator misses the gamma SB10DD accepted: the rounding of two
    realisations then gives two different filters, and neither is the optimum).

    The family is SPEC's without peak 10 (8 candidates, not 12: every one is synthesised twice):
    a candidate's prediction does not depend on the others, and the two the records reach (640 Hz
    order 4 at 0.0625 f1, refused by the FRD-residual set with the cheaper realisation; 40 Hz
    order 2 at 0.25 f1, chosen by both) are the two largest predictions of the 12 with the cheaper
    realisation, and the 40 Hz one the largest with the copies."""
    spec = DOBCSpec(weights="auto", auto_peaks=[640.0, 40.0], auto_wu_orders=[2, 4], auto_fu_fractions=[0.25, 0.0625])
    new, old, pb = _choose_with_both_realisations(spec, monkeypatch)
    assert any(t.check == "uncertainty" for t in new.trials)  # the case: a stronger candidate refused
    _same_choice_differences_unsound(new, old, pb)


def test_rule_same_choice_as_with_the_copies_on_two_candidates(monkeypatch):
    """The fast version in ``make test`` (2 candidates, 640 Hz and 40 Hz at order 2 and 0.25 f1,
    not 8: the slow test above keeps the case with a refused stronger candidate): the same choice
    (40 Hz) with both realisations, and the candidate whose record differs (the chosen one's
    prediction, 10.31 dB against 10.17 dB with the copies) is numerically unsound with one
    realisation at least."""
    spec = DOBCSpec(weights="auto", auto_peaks=[640.0, 40.0], auto_wu_orders=[2], auto_fu_fractions=[0.25])
    new, old, pb = _choose_with_both_realisations(spec, monkeypatch)
    _same_choice_differences_unsound(new, old, pb)


def _choose_with_both_realisations(spec, monkeypatch):
    """The rule's choice on the test plant with the cheaper realisation and with the copies."""
    pb = problem(spec)
    plants, K, frd, design, alphas = pb["plants"], pb["K"], pb["frd"], pb["design"], pb["alphas"]
    new = wt.choose(spec, plants, K, frd, DT, design, alphas, workers=1)
    with monkeypatch.context() as m:
        m.setattr(db, "matching_plant", db.matching_plant_copies)
        old = wt.choose(spec, plants, K, frd, DT, design, alphas, workers=1)
    return new, old, pb


def _same_choice_differences_unsound(new, old, pb):
    assert new.chosen is not None and new.chosen == old.chosen
    rec = lambda ch: {t.candidate: (t.check, round(t.predicted_db, 4)) for t in ch.trials}  # noqa: E731
    rn, ro = rec(new), rec(old)
    differ = [c for c in set(rn) | set(ro) if rn.get(c) != ro.get(c)]
    f1 = wt.first_flexible_hz(list(pb["plants"].values()), DT)
    A, B, C, _ = pb["model"]
    E = ct.ss(A - pb["L0"] @ C, B, C, np.zeros((4, 4)), DT)
    for c in differ:
        assert not all(_sound(E, c, f1)), c


def test_weights_memo_same_as_one_at_a_time():
    """The rule builds W once per peak and W_u once per (order, corner): the same matrices, bit
    for bit, as :func:`ambdesign.invert.dobc.weights` builds for each candidate alone, and one
    object per distinct weight (6 W and 9 W_u for the 54 candidates of 6 peaks x 3 orders x 3 corners)."""
    spec = DOBCSpec(weights="auto", auto_peaks=[10.0, 20.0, 40.0, 80.0, 160.0, 320.0], auto_wu_orders=[2, 3, 4],
                    auto_fu_fractions=[0.25, 0.125, 0.0625])
    fam = wt.family(spec, 1000.0)
    memo: dict = {}
    got = [wt.candidate_weights(spec, c, DT, 1000.0, memo) for c in fam]
    assert len(fam) == 54 and len({id(W) for W, _, _ in got}) == 6 and len({id(Wu) for _, Wu, _ in got}) == 9
    for c, (W, Wu, rule) in zip(fam, got):
        W0, Wu0 = db.weights(spec.tones_hz, c.peak, spec.zeta, spec.wu, c.fu_hz, spec.wu_ratio, DT, order=c.order)
        assert rule is None
        for a, b in ((W, W0), (Wu, Wu0)):
            for x in ("A", "B", "C", "D"):
                assert np.array_equal(getattr(a, x), getattr(b, x))


def test_rule_checks_in_batches_same_record():
    """``auto_select: prediction`` with the checks run on two forked workers, a stride of the
    prediction's order each (:func:`ambdesign.invert.weights.checks_in_order`), keeps the serial
    record: the same trials in the same order with the same verdicts and numbers, the same choice
    and the same chosen filter (candidates after the first that passes are not recorded)."""
    from ambdesign.runtime import can_fork

    if not can_fork():
        pytest.skip("no forked workers here: run_independent would run serially")
    spec = DOBCSpec(weights="auto", auto_peaks=[640.0, 10.0], auto_wu_orders=[2], auto_fu_fractions=[0.25, 0.0625])
    pb = problem(spec, f_speed=950.0)
    plants, K, frd, design, alphas = pb["plants"], pb["K"], pb["frd"], pb["design"], pb["alphas"]
    serial = wt.choose(spec, plants, K, frd, DT, design, alphas, workers=1)
    batched = wt.choose(spec, plants, K, frd, DT, design, alphas, workers=2)
    rec = lambda ch: [(t.candidate, t.check, t.value, t.predicted_db, t.small_gain, dict(t.rho),  # noqa: E731
                       dict(t.small_gain_by)) for t in ch.trials]
    assert len(serial.trials) >= 1
    assert str(rec(batched)) == str(rec(serial)) and batched.chosen == serial.chosen
    if serial.design is not None:
        for x in ("A", "B", "C", "D"):
            assert np.array_equal(getattr(batched.design.Q, x), getattr(serial.design.Q, x))


class _FakeTrial:
    def __init__(self, k, passed):
        self.k, self.passed = k, passed


def _fake_check(c, dd, pred, passing):
    return _FakeTrial(c, c in passing)


@pytest.mark.parametrize("passing", [(), (0,), (1,), (5, 6), (13, 2), (29,)])
@pytest.mark.parametrize("workers", [1, 2, 3])
def test_checks_in_order_is_the_serial_find_first(passing, workers):
    """:func:`ambdesign.invert.weights.checks_in_order` on forked workers (a stride each, stopped
    by the shared first-pass index) gives the serial record: every item in order up to and
    including the first passing one (all 30 where none passes), each the check's own result."""
    items = [(k, None, 0.0) for k in range(30)]
    got = wt.checks_in_order(items, (set(passing),), workers, check=_fake_check)
    first = min(passing) if passing else len(items) - 1
    assert [t.k for t in got] == list(range(first + 1))
    assert [t.passed for t in got] == [k in passing for k in range(first + 1)]
    assert wt._FIRST_PASS == [None]


def _raising_check(c, dd, pred, passing, raising):
    if c in raising:
        raise ValueError(f"check {c} failed")
    return _fake_check(c, dd, pred, passing)


@pytest.mark.parametrize("workers", [1, 2])
def test_checks_in_order_raises_only_where_one_after_the_other_does(workers):
    """A check that raises after the first pass (a stride ran past it) is not raised; one placed
    before it is, as the serial loop raises it."""
    items = [(k, None, 0.0) for k in range(12)]
    got = wt.checks_in_order(items, ({4}, {5, 6, 11}), workers, check=_raising_check)
    assert [t.k for t in got] == [0, 1, 2, 3, 4]
    with pytest.raises(ValueError, match="check 2 failed"):
        wt.checks_in_order(items, ({4}, {2, 9}), workers, check=_raising_check)


@pytest.mark.parametrize("passing", [(), (1,), (7, 3)])
def test_checks_in_order_in_this_process_stops_at_the_first_pass(passing, monkeypatch):
    """Where the workers cannot fork (a dask.distributed worker), one stride in this process: the
    checks made are those of one after the other, none beyond the first pass."""
    import ambdesign.runtime as rt

    monkeypatch.setattr(rt, "can_fork", lambda: False)
    calls = []

    def counted(c, dd, pred, passing):
        calls.append(c)
        return _fake_check(c, dd, pred, passing)

    items = [(k, None, 0.0) for k in range(30)]
    got = wt.checks_in_order(items, (set(passing),), 2, check=counted)
    first = min(passing) if passing else len(items) - 1
    assert calls == [t.k for t in got] == list(range(first + 1))


def test_weight_bound_pointwise_minimum():
    """The bound's per-frequency value |W| |W_u| / sqrt(|W|^2 + |W_u|^2) is the minimum over the
    estimate x of |[W (1 - x); W_u x]| (scalar channel), checked by brute force over a grid of
    complex x and by Nelder-Mead (scipy), at a tone and above the corner."""
    from scipy.optimize import minimize

    W, Wu = db.weights(SPEC.tones_hz, 40.0, SPEC.zeta, SPEC.wu, 250.0, SPEC.wu_ratio, DT, order=4)
    for f in (40.0, 700.0):
        a, b = abs(freqresp(W, [f], DT)[0, 0, 0]), abs(freqresp(Wu, [f], DT)[0, 0, 0])
        cost = lambda x: np.sqrt(a ** 2 * np.abs(1 - x) ** 2 + b ** 2 * np.abs(x) ** 2)  # noqa: E731
        xs = (np.linspace(-1.5, 1.5, 601)[:, None] + 1j * np.linspace(-1.5, 1.5, 601)[None, :]).ravel()
        brute = cost(xs).min()
        best = minimize(lambda v: cost(v[0] + 1j * v[1]), [0.3, 0.3], method="Nelder-Mead",
                        options={"xatol": 1e-10, "fatol": 1e-14}).fun
        closed = a * b / np.hypot(a, b)
        assert closed <= brute <= closed * (1 + 1e-3) and abs(best - closed) <= 1e-8 * closed


@pytest.mark.parametrize("peak, order, fraction", [(40.0, 4, 0.25), (640.0, 2, 0.0625), (640.0, 4, 0.25)])
def test_weight_bound_below_gamma_and_same_bisection(peak, order, fraction, monkeypatch):
    """The gamma iteration with the weights' lower bound (:func:`ambdesign.invert.dobc.weight_bound`)
    accepts the gamma of the plain bisection (bound 0: every gamma attempted), with the same
    largest infeasible gamma and the same filter bit for bit, for the MIMO E_0 and a scalar E_i;
    the bound is below that gamma and the plain bisection's attempts below the bound all failed."""
    from ambdesign import numerics

    E = _E0()
    W, Wu = db.weights(SPEC.tones_hz, peak, SPEC.zeta, SPEC.wu, fraction * 1000.0, SPEC.wu_ratio, DT, order=order)
    bound = db.weight_bound(W, Wu, DT)
    assert bound > 0
    real_iter = numerics.gamma_iteration
    for Ei in (E, E[0, 0]):
        F, hi, lo = db.hinf_estimator(Ei, W, Wu, SPEC.rho, DT)
        seen = []

        def plain(attempt, rtol, **kw):
            kw["infeasible_below"] = 0.0
            return real_iter(lambda g: seen.append((g, attempt(g))) or seen[-1][1], rtol, **kw)

        with monkeypatch.context() as m:
            m.setattr(db, "gamma_iteration", plain)
            F0, hi0, lo0 = db.hinf_estimator(Ei, W, Wu, SPEC.rho, DT)
        assert (hi, lo) == (hi0, lo0) and bound < hi
        assert all(r is None for g, r in seen if g < bound)
        for x in ("A", "B", "C", "D"):
            assert np.array_equal(getattr(F, x), getattr(F0, x))


def test_weight_bound_memo_is_the_direct_evaluation():
    """:func:`ambdesign.invert.dobc.weight_bound` with its memo of the weights' magnitudes equals,
    bit for bit, the bound evaluated from scratch (the formula on freshly computed responses), for
    the same weights, for equal copies of them (a worker's unpickled weights) and after the memo is
    emptied; a different weight is not confused with a memoised one."""
    def direct(W, Wu, n=2000):
        f = np.geomspace(0.1, 0.4999 / DT, n)
        a, b = np.abs(freqresp(W, f, DT)[:, 0, 0]), np.abs(freqresp(Wu, f, DT)[:, 0, 0])
        return float(np.max(a * b / np.sqrt(a * a + b * b)) * (1 - 1e-9))

    W = db.resonant_weight([20.0, 40.0, 80.0], 40.0, 0.05, DT)
    Wu, Wu2 = db.effort_weight(0.1, 250.0, 100.0, DT, 2), db.effort_weight(0.1, 125.0, 100.0, DT, 4)
    db._WEIGHT_MAGNITUDES.clear()
    first = db.weight_bound(W, Wu, DT)
    assert first == direct(W, Wu)
    copies = [ct.ss(*(np.array(getattr(S, x)) for x in "ABCD"), DT) for S in (W, Wu)]  # as a worker's unpickled ones
    assert db.weight_bound(*copies, DT) == first
    assert db.weight_bound(W, Wu2, DT) == direct(W, Wu2) != first
    db._WEIGHT_MAGNITUDES.clear()
    assert db.weight_bound(W, Wu, DT) == first
