"""The afc design's independent evaluations as tasks (issue 19): the gain limits one task per
speed and the convergence curves one task per curve give what the serial loops give, for one
thread and for two, on a loop with a non-ideal inversion (a lag added to z^-d)."""

import control as ct
import numpy as np

from ambdesign.afc.analysis import dominant_afc_pole, dominant_poles_by_speed, gain_limits_by_speed, iafc_matrices
from ambdesign.afc.design import convergence_curve_tasks, convergence_curves, design_iafc
from ambdesign.lti import freqresp_schur

DT = 1e-4


def loop(d: int, a: float = 0.3, n: int = 4) -> ct.StateSpace:
    """z^-d (1 - a) / (1 - a z^-1) I_n: an inversion error that the ideal-inverse tests do not have."""
    lag = ct.ss(ct.tf([1 - a, 0.0], [1.0, -a], DT))
    z = ct.ss(ct.tf([1.0], [1.0] + [0.0] * d, DT))
    return ct.append(*([lag * z] * n))


def test_tasks_match_the_serial_loops(monkeypatch):
    GF = {2: loop(2), 4: loop(4)}
    out = {}
    for threads in ("1", "2"):
        monkeypatch.setenv("AMB_THREADS", threads)
        des = design_iafc(GF, 10.0, 200.0, 5, DT, gain_margin=2.0, advance_samples=1)
        out[threads] = (des, convergence_curves(GF, des, DT))
    (d1, c1), (d2, c2) = out["1"], out["2"]
    for a, b in ((d1.mu_bar_w, d2.mu_bar_w), (d1.mu_opt_w, d2.mu_opt_w), (d1.p_opt_w, d2.p_opt_w),
                 (d1.single.p_by_speed, d2.single.p_by_speed), (d1.double.p_by_speed, d2.double.p_by_speed)):
        assert np.array_equal(a, b, equal_nan=True)
    # the serial references, written as the loops were before the tasks
    mb, mo, po = gain_limits_by_speed(GF[d1.d], d1.speeds_hz, [1], d1.d, DT, d1.single.mu)
    assert np.array_equal(mb, d1.mu_bar_w, equal_nan=True) and np.array_equal(mo, d1.mu_opt_w)
    assert np.array_equal(po, d1.p_opt_w)
    for c in (c1, c2):
        for dd, mu_d, p in c.by_delay:
            assert np.array_equal(p, dominant_poles_by_speed(GF[dd], mu_d, d1.speeds_hz, dd, DT))
        assert list(c.locus) == [d1.speeds_hz[0], d1.speeds_hz[len(d1.speeds_hz) // 2], d1.speeds_hz[-1]]
        for s, p in c.locus.items():
            assert p == [dominant_afc_pole(GF[d1.d], iafc_matrices(m, [2 * np.pi * s * DT], d1.d, 4)) for m in c.mus]
        for dd, diag in c.diagonal.items():
            ref = freqresp_schur(GF[dd], c.f_hz, DT) * np.exp(2j * np.pi * c.f_hz * dd * DT)[:, None, None]
            assert np.array_equal(diag, np.einsum("fii->fi", ref))
        assert sorted(c.diagonal) == sorted(GF)
    # one task per curve (the stage puts them in the design's batch): 3 loci and a diagonal per delay, every delay's
    # curve at its chosen gain kept by the search
    tasks, assemble = convergence_curve_tasks(GF, d1.single, DT)
    assert len(tasks) == 3 + len(GF) and set(d1.single.p_by_delay) == set(GF)


def _search_delay_full_rows(GF, d, speeds, harmonics, dt, gain_margin, rel):
    """The delay search as it was before issue 19's row cut (every speed of every grid row, the
    bisection's speeds by the unstable row's poles): the reference for the cut rows."""
    from ambdesign.afc.theory import mu_opt_closed
    from ambdesign.numerics import bisect_limit

    mu0 = mu_opt_closed(d, len(harmonics))
    rows = []
    for r in rel:
        p = dominant_poles_by_speed(GF, r * mu0, speeds, d, dt, harmonics)
        rows.append((r * mu0, float(p.max()), p, bool(p.max() >= 1)))
        if rows[-1][3]:
            break
    unstable = [x[0] for x in rows if x[3]]
    mu_bar = unstable[0] if unstable else rows[-1][0]
    if unstable and len(rows) > 1:
        order = np.argsort(-rows[-1][2])
        mu_bar = bisect_limit(lambda mu: any(dominant_poles_by_speed(GF, mu, [speeds[i]], d, dt, harmonics)[0] >= 1
                                             for i in order), rows[-2][0], rows[-1][0], 2e-3)
    ok = [x[:3] for x in rows if x[0] <= mu_bar / gain_margin and not x[3]]
    if unstable:
        pm = dominant_poles_by_speed(GF, mu_bar / gain_margin, speeds, d, dt, harmonics)
        if pm.max() < 1:
            ok.append((mu_bar / gain_margin, float(pm.max()), pm))
    return mu_bar, bool(unstable), min(ok, key=lambda x: x[1]), mu0


def test_cut_rows_give_the_full_rows_search():
    """A grid row stops at its first unstable speed (issue 19): mu_bar, the chosen gain and its poles
    are bit for bit those of the search that evaluated every speed of every row."""
    from ambdesign.afc.analysis import _search_delay

    speeds = np.linspace(10.0, 400.0, 7)
    rel = np.geomspace(0.1, 12.0, 24)
    for d, harm in ((2, [1]), (4, [1]), (4, [1, 2])):
        got = _search_delay(loop(d), d, speeds, harm, DT, 2.0, rel)
        want = _search_delay_full_rows(loop(d), d, speeds, harm, DT, 2.0, rel)
        assert got[0] == want[0] and got[1] == want[1] and got[3] == want[3]
        assert got[2][0] == want[2][0] and got[2][1] == want[2][1] and np.array_equal(got[2][2], want[2][2])
        assert got[1]  # the grid brackets the limit here: the cut row and the bisection were exercised


def test_row_until_unstable_stops_and_orders():
    from ambdesign.afc.analysis import _row_until_unstable

    calls = []
    poles = np.array([0.9, 0.95, 1.02, 0.97, 1.5])

    def pole(i):
        calls.append(int(i))
        return poles[i]

    p, order = _row_until_unstable(pole, np.array([3, 0, 2, 1, 4]))
    assert calls == [3, 0, 2]  # stopped at the first pole outside
    assert np.isnan(p[[1, 4]]).all() and p[2] == 1.02
    assert list(order) == [2, 3, 0, 1, 4]  # the unstable speed first, the rest as they were
    calls.clear()
    p, order = _row_until_unstable(lambda i: [0.9, 0.95, 0.5][i], np.arange(3))
    assert list(order) == [1, 0, 2] and not np.isnan(p).any()  # a stable row: largest pole first


def test_run_parallel_dispatches_in_list_order(monkeypatch):
    """run_parallel's tasks start in list order on two threads (issue 19: dask's random pure=False
    keys had dispatched them in an arbitrary order), and its results are in list order."""
    from dask.callbacks import Callback

    from ambdesign.afc.analysis import _dispatch_keys, run_parallel

    monkeypatch.setenv("AMB_THREADS", "2")
    fired = []
    with Callback(pretask=lambda key, dsk, state: fired.append(key)):
        out = run_parallel([(lambda i=i: i * i) for i in range(12)])
    assert out == [i * i for i in range(12)]
    assert fired == _dispatch_keys(12)  # the key of task j is the j-th dispatched
    assert sorted(fired) == sorted(f"afc-task-{j:04d}" for j in range(12))


def test_also_tasks_give_the_stage_parts():
    """design_iafc's ``also`` tasks (the stage's checks, comparison laws and chirp analysis in the
    design's batch) give what the parts give called on their own after the design."""
    from ambdesign.afc.design import (chirp_analysis, comparison_law_tasks, comparison_laws, range_check_tasks,
                                      range_checks)

    lag = ct.ss(ct.tf([0.7, 0.0], [1.0, -0.3], DT))
    G = ct.append(*([lag] * 4))
    FR = {d: ct.append(*([ct.ss(ct.tf([1.0], [1.0] + [0.0] * d, DT))] * 4)) for d in (2, 4)}
    GF = {d: G * F for d, F in FR.items()}
    parts = {}

    def also(single):
        d, mu, sp = single.d, single.mu, single.speeds_hz
        lt, parts["laws"] = comparison_law_tasks(G, mu, sp, DT, gain_margin=2.0)
        rt, parts["checks"] = range_check_tasks(G, FR[d], GF[d], mu, d, sp, DT)
        return lt + [lambda: chirp_analysis(GF[d], mu, d, sp, 200.0, 0.05, DT)] + rt

    des = design_iafc(GF, 10.0, 200.0, 5, DT, gain_margin=2.0, advance_samples=1, also=also)
    laws, ch, chk = parts["laws"](des.also[:5]), des.also[5], parts["checks"](des.also[6:])
    ref_laws = comparison_laws(G, des, DT, gain_margin=2.0)
    ref_chk = range_checks(G, FR[des.d], GF[des.d], des, DT)
    ref_ch = chirp_analysis(GF[des.d], des.single.mu, des.d, des.speeds_hz, 200.0, 0.05, DT)
    for a, b in ((laws.theorem3_gafc, ref_laws.theorem3_gafc), (laws.p_pseudo_gradient, ref_laws.p_pseudo_gradient),
                 (laws.gafc.p_by_speed, ref_laws.gafc.p_by_speed), (chk.p_low, ref_chk.p_low),
                 (chk.p_gafc, ref_chk.p_gafc), (chk.corollary4, ref_chk.corollary4), (ch.p_model, ref_ch.p_model),
                 (ch.e_printed, ref_ch.e_printed)):
        assert np.array_equal(a, b)
    assert (laws.gafc.mu, laws.mu_ref, chk.p_max_speed, chk.corollary5_deg, chk.engage_hz) == \
        (ref_laws.gafc.mu, ref_laws.mu_ref, ref_chk.p_max_speed, ref_chk.corollary5_deg, ref_chk.engage_hz)
    assert len(des.also) == 11
    plain = design_iafc(GF, 10.0, 200.0, 5, DT, gain_margin=2.0, advance_samples=1)
    assert plain.also == [] and plain.single.mu == des.single.mu and np.array_equal(plain.mu_opt_w, des.mu_opt_w)


def test_a_failing_curve_fails_the_figures_not_the_design(monkeypatch):
    """The curves run in the design's batch (issue 19), where an exception would refuse the design
    (the stage turns design_iafc's ValueError into its GateError): a curve task returns its exception,
    and only ``assemble`` (the figures' side) raises it."""
    import ambdesign.afc.design as D

    GF = {2: loop(2), 4: loop(4)}
    des = design_iafc(GF, 10.0, 200.0, 5, DT, gain_margin=2.0, advance_samples=1)

    def broken(*a, **k):
        raise ValueError("a curve's numerics failed")

    monkeypatch.setattr(D, "freqresp_schur", broken)
    tasks, assemble = convergence_curve_tasks(GF, des.single, DT)
    results = [t() for t in tasks]  # no task raises ...
    try:
        assemble(results)  # ... the figures do
    except ValueError as exc:
        assert "curve's numerics" in str(exc)
    else:
        raise AssertionError("assemble did not raise the curve's error")
