"""The invert stage's cost (issue 19): its syntheses on worker processes give the filters and the
table bit for bit as one after the other; the gamma bisection's skip below the Nevanlinna-Pick
bound gives the filter bit for bit as the plain bisection, with fewer syntheses; and invert.h5's
content digest holds no wall-clock time, so a re-run with the same results leaves the stages after
it up to date."""

import shutil

import numpy as np
import pytest

from ambdesign import contracts, pipeline
from ambdesign.artefact import content_digest
from ambdesign.artefacts import InvertArtefact, StabiliseArtefact
from ambdesign.invert import design as ds
from ambdesign.invert import matching as mt
from ambdesign.numerics import gamma_iteration
from ambdesign.recipe import load_recipe
from ambdesign.stages.invert import _inversion_plants


def _same_design(a: ds.InversionDesign, b: ds.InversionDesign):
    assert list(a.rows) == list(b.rows) and a.circle_zero == b.circle_zero
    for k in a.rows:
        ra = {c: v for c, v in a.rows[k].items() if c not in ds.TIMING_COLUMNS}
        rb = {c: v for c, v in b.rows[k].items() if c not in ds.TIMING_COLUMNS}
        assert ra.keys() == rb.keys(), k
        for c in ra:
            assert ra[c] == rb[c] or (ra[c] != ra[c] and rb[c] != rb[c]), (k, c, ra[c], rb[c])
    assert list(a.filters) == list(b.filters)
    for k, F in a.filters.items():
        for m in "ABCD":
            assert np.array_equal(getattr(F, m), getattr(b.filters[k], m)), (k, m)
    assert np.array_equal(a.table(), b.table(), equal_nan=True)


@pytest.fixture(scope="module")
def small_plants(stage_chain):
    rp, out = stage_chain("stabilise")
    r = load_recipe(rp)
    return _inversion_plants(StabiliseArtefact.read(out / "stabilise.h5"), r.afc.objective), ds.InversionOptions.of(r.invert)


def test_workers_give_the_serial_design(small_plants, monkeypatch):
    """Configuration 1 (H-infinity and H2) and configuration 2 (zeros on the circle: H2 only) at
    two delays, on one process and on two: the same rows, filters and log, in the same order."""
    plants, opt = small_plants
    log1, log2 = [], []
    serial = ds.design_inversions(plants, [3, 5], opt, log=log1.append, workers=1)
    import dask
    import dask.multiprocessing

    calls = []
    compute = dask.compute
    monkeypatch.setattr(dask, "compute", lambda *a, **k: calls.append(k.get("scheduler")) or compute(*a, **k))
    forked = ds.design_inversions(plants, [3, 5], opt, log=log2.append, workers=2)
    assert calls == [dask.multiprocessing.get]  # the syntheses did run on the worker processes
    _same_design(serial, forked)
    assert log1 == log2 and len(log1) == 4
    assert all(r.get("hinf_seconds", 0) >= 0 for r in forked.rows.values())


def test_share_out_is_longest_processing_time_first():
    # 10 alone; 6 + 3 + 1 beside it; every index once
    assert ds.share_out([1.0, 10.0, 3.0, 6.0], 2) == [[1], [3, 2, 0]]
    assert ds.share_out([5.0, 4.0, 3.0, 3.0, 3.0], 2) == [[0, 3], [1, 2, 4]]  # loads 8 and 10
    assert ds.share_out([2.0], 4) == [[0]]  # no empty batch
    assert sorted(sum(ds.share_out(list(np.random.default_rng(0).uniform(size=9)), 3), [])) == list(range(9))
    # the d = 20 H-infinity synthesis of configuration 1 costs more than all the rest of the default recipe
    order = lambda d: 22 + 4 * d  # noqa: E731
    rest = sum(ds.synthesis_cost("hinf", order(d)) for d in (1, 3, 5, 10)) + sum(
        ds.synthesis_cost(m, order(d), m == "h2") for d in (1, 3, 5, 10, 20) for m in ("h2", "hinf"))
    assert ds.synthesis_cost("hinf", order(20)) > 0.5 * rest
    assert ds.synthesis_cost("hinf", order(20), hinf_possible=False) < ds.synthesis_cost("h2", order(20))


def test_gamma_iteration_skips_only_below_the_bound():
    """A feasibility threshold at 0.4321: with infeasible_below = 0.4, the same gammas are visited
    (the same bracket, bit for bit) and none below 0.4 is attempted."""
    def run(below):
        seen = []

        def attempt(g):
            seen.append(g)
            return ("K", g) if g >= 0.4321 else None
        return gamma_iteration(attempt, 1e-4, infeasible_below=below), seen

    (k0, hi0, lo0), seen0 = run(0.0)
    (k1, hi1, lo1), seen1 = run(0.4)
    assert (k0, hi0, lo0) == (k1, hi1, lo1) and lo1 < 0.4321 <= hi1 and hi1 - lo1 <= 1e-4 * hi1
    assert min(seen1) >= 0.4 and set(seen1) < set(seen0) and len(seen1) < len(seen0)
    # a bound above every feasible gamma only makes the search fail as if infeasible (start gamma skipped)
    with pytest.raises(ValueError, match="no admissible gamma"):
        gamma_iteration(lambda g: "K", 1e-3, cap=10.0, infeasible_below=100.0)


def test_right_inverse_skip_is_the_plain_bisection(small_plants, monkeypatch):
    """Configuration 1, d = 5, of the small chain: the filter, its gammas and norms are those of
    the bisection that attempts every gamma, with fewer SB10DD calls."""
    plants, opt = small_plants
    A, B, C, D, dt = plants[1]
    calls = []
    sb = mt.slycot.sb10dd
    monkeypatch.setattr(mt.slycot, "sb10dd", lambda *a: calls.append(a[5]) or sb(*a))
    fast = mt.right_inverse(A, B, C, D, dt, 5, eps=opt.hinf_eps, rtol=opt.bisection_rtol)
    n_fast = len(calls)
    plain = mt.gamma_iteration
    monkeypatch.setattr(mt, "gamma_iteration", lambda *a, infeasible_below=0.0, **k: plain(*a, **k))
    calls.clear()
    slow = mt.right_inverse(A, B, C, D, dt, 5, eps=opt.hinf_eps, rtol=opt.bisection_rtol)
    assert n_fast < len(calls) and min(calls) < fast.pick_bound  # the plain bisection did try below the bound
    for f in ("achieved_norm", "gamma_feasible", "gamma_infeasible", "pick_bound", "reduced_norm"):
        assert getattr(fast, f) == getattr(slow, f), f
    for F, G in ((fast.F, slow.F), (fast.F_reduced, slow.F_reduced)):
        for m in "ABCD":
            assert np.array_equal(getattr(F, m), getattr(G, m))


def test_rerun_keeps_the_content_digest_and_afc_current(tmp_path, small_chain, monkeypatch):
    """invert re-run on the same inputs (here on one worker process; the chain's on the default)
    writes other wall-clock seconds but the same content digest, and afc (made from the first
    invert.h5) is still up to date after it.  The synthesis seconds are timing metrics, not
    table columns."""
    rp = small_chain[0]
    out = tmp_path / "out"
    shutil.copytree(small_chain[1], out)
    before = content_digest(out / "invert.h5")
    old = InvertArtefact.read(out / "invert.h5")
    monkeypatch.setenv("AMB_WORKERS", "1")
    r = load_recipe(rp)
    _, ran = pipeline.run_stage(contracts.BY_NAME["invert"], r, rp, out, force=True, quiet=True, figures=False)
    assert ran
    new = InvertArtefact.read(out / "invert.h5")
    assert content_digest(out / "invert.h5") == before
    assert new.metrics["design_seconds"] != old.metrics["design_seconds"]  # a new run, other timings
    assert list(new.table_columns) == ds.TABLE_COLUMNS and not any(c.endswith("seconds") for c in new.table_columns)
    assert np.shape(new.metrics["fr_table_hinf_seconds"]) == (new.table.shape[0],)
    afc = contracts.BY_NAME["afc"]
    ok, why = pipeline.up_to_date(afc, pipeline.context(afc, r, rp, out, False, True, afc.input_files(r)))
    assert ok, why
    pipeline.check_inputs(contracts.BY_NAME["verify"], r, out)  # verify's inputs are not stale either
