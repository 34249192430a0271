"""identify's two fits on worker processes (issue 19): where the recipe fixes the orders the model
at speed is fitted beside the standstill selection, and both are exactly what one after the other
gives; where a rule chooses the orders, the model at speed waits for them."""

import numpy as np
import pytest

from ambdesign import runtime
from ambdesign.identify import model as im
from ambdesign.recipe import IdentifySpec


def _records(n=3000, seed=0):
    """A stable 8-state 4x4 plant under random excitation, at rest and 'spinning' (a synchronous
    line on every output along an encoder angle)."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((8, 8))
    A *= 0.8 / np.max(np.abs(np.linalg.eigvals(A)))
    B, C = rng.standard_normal((8, 4)), rng.standard_normal((4, 8))

    def sim(u):
        x, y = np.zeros(8), np.zeros((len(u), 4))
        for k in range(len(u)):
            y[k] = C @ x
            x = A @ x + B @ u[k]
        return y + 1e-3 * rng.standard_normal(y.shape)

    u = np.sign(rng.standard_normal((n, 4)))
    us = np.sign(rng.standard_normal((n, 4)))
    ang = 2 * np.pi * 0.013 * np.arange(n)
    ys = sim(us) + 0.5 * np.sin(ang)[:, None] + 0.2 * np.cos(2 * ang)[:, None]
    return u, sim(u), (ang, us, ys, "constant", "test record at speed")


def _run(spec, u, y, at_speed, workers, monkeypatch):
    monkeypatch.setenv("AMB_WORKERS", str(workers))
    monkeypatch.setattr(runtime, "can_fork", lambda: True)  # under pytest-xdist the worker has threads
    return im.select_and_identify_with_speed(u, y, spec, None, at_speed)


def test_fixed_orders_fit_beside_each_other_as_one_after_the_other(monkeypatch):
    u, y, at_speed = _records()
    spec = IdentifySpec(na=3, nb=3, nk=2, order=6, detrend="none")
    assert im.fixed_orders(spec) == (3, 3, 6)
    import dask
    import dask.multiprocessing

    calls = []
    compute = dask.compute
    monkeypatch.setattr(dask, "compute", lambda *a, **k: calls.append(k.get("scheduler")) or compute(*a, **k))
    sel2, m2, h2, ms2 = _run(spec, u, y, at_speed, 2, monkeypatch)
    assert calls == [dask.multiprocessing.get]  # the fits did run on the workers
    sel1, m1, h1, ms1 = _run(spec, u, y, at_speed, 1, monkeypatch)
    assert (sel1.na, sel1.nb, sel1.order) == (sel2.na, sel2.nb, sel2.order) == (3, 3, 6)
    for a, b in zip(m1 + ms1, m2 + ms2):
        assert np.array_equal(a, b)
    assert np.array_equal(h1, h2) and m1[0].shape == (6, 6) and ms1[0].shape == (6, 6)
    # the sequential reference: the model at speed with the orders the selection returned
    ref = im.model_at_speed(*at_speed[:4], sel1.na, sel1.nb, 2, sel1.order, at_speed[4])
    assert all(np.array_equal(a, b) for a, b in zip(ref, ms1))
    # and without a spinning record only the standstill selection
    assert _run(spec, u, y, None, 2, monkeypatch)[3] is None


@pytest.mark.parametrize("update", [dict(order="auto"), dict(na="auto", na_candidates=[2, 3])])
def test_a_rule_that_chooses_the_orders_is_waited_for(update):
    spec = IdentifySpec(na=3, nb=3, nk=2, order=6).model_copy(update=update)
    assert im.fixed_orders(spec) is None


def test_nb_auto_is_na_under_fixed_orders():
    assert im.fixed_orders(IdentifySpec(na=5, nb="auto", nk=2, order=None)) == (5, 5, None)


def test_a_recording_view_of_the_recipe_crosses_to_the_workers(monkeypatch):
    """The contract test runs the stage on a recording view of the recipe (it does not pickle):
    a plain copy of the section goes to the worker, and the section is recorded as read here."""
    from ambdesign.contracts import RecordingRecipe

    u, y, at_speed = _records(n=1500)
    spec = IdentifySpec(na=2, nb=2, nk=2, order=4, detrend="none")
    view = RecordingRecipe(spec, "identify")
    got = _run(view, u, y, at_speed, 2, monkeypatch)
    want = _run(spec, u, y, at_speed, 1, monkeypatch)
    assert all(np.array_equal(a, b) for a, b in zip(got[1] + got[3], want[1] + want[3]))
    assert "identify" in view.reads


@pytest.mark.parametrize("update", [dict(na="auto", nb="auto", order="auto", na_candidates=[2, 3, 4]),
                                    dict(order="auto")])
def test_a_rule_s_refit_and_the_fit_at_speed_run_beside_each_other(monkeypatch, update):
    """Where a rule chooses the orders, na is chosen first, then the refit with the order's choice
    and the spinning record's ARX fit run as two worker tasks: the result is exactly the
    sequential one (select_orders, then model_at_speed with the orders it returned)."""
    import dask
    import dask.multiprocessing

    u, y, at_speed = _records()
    spec = IdentifySpec(na=3, nb=3, nk=2, order=6, detrend="none").model_copy(update=update)
    assert im.fixed_orders(spec) is None
    f = np.geomspace(10, 4000, 30)
    K = __import__("control").ss(np.zeros((1, 1)), np.zeros((1, 4)), np.zeros((4, 1)), np.zeros((4, 4)), 1e-4)
    from ambdesign.identify import order as rule
    from ambdesign.lti import freqresp

    sel0 = rule.select_orders(u, y, 2, spec.na_tried, spec.nb, "auto", rule.Data(
        K, u[:1000], y[:1000], f, np.ones((30, 4, 4)), (10.0, 4000.0), 1e-4), 5.0, 0.5, 1.1, 2.0, 2.0)
    d = rule.Data(K, u[:1000], y[:1000], f, freqresp(sel0.full, f, 1e-4), (10.0, 4000.0), 1e-4)
    calls = []
    compute = dask.compute
    monkeypatch.setattr(dask, "compute", lambda *a, **k: calls.append(k.get("scheduler")) or compute(*a, **k))
    monkeypatch.setenv("AMB_WORKERS", "2")
    monkeypatch.setattr(runtime, "can_fork", lambda: True)
    sel2, m2, h2, (ms2, full2) = im.select_and_identify_with_speed(u, y, spec, d, at_speed, with_full=True)
    assert calls == [dask.multiprocessing.get]
    ref_sel, ref_m, ref_h = im.select_and_identify(u, y, spec, d)
    ref_ms, ref_full = im.model_at_speed(*at_speed[:4], ref_sel.na, ref_sel.nb, 2, ref_sel.order, at_speed[4],
                                         with_full=True)
    assert (sel2.na, sel2.nb, sel2.order) == (ref_sel.na, ref_sel.nb, ref_sel.order)
    for a, b in zip(m2 + ms2 + full2, ref_m + ref_ms + ref_full):
        assert np.array_equal(a, b)
    assert np.array_equal(h2, ref_h) and np.array_equal(sel2.na_table(), ref_sel.na_table())


def test_a_recording_view_crosses_to_the_workers_under_a_rule(monkeypatch):
    """As above, where a rule chooses the order (the na step here, the rest on the workers)."""
    from ambdesign.contracts import RecordingRecipe

    u, y, at_speed = _records(n=1500)
    spec = IdentifySpec(na=2, nb=2, nk=2, order="auto", detrend="none")
    f = np.geomspace(10, 4000, 20)
    K = __import__("control").ss(np.zeros((1, 1)), np.zeros((1, 4)), np.zeros((4, 1)), np.zeros((4, 4)), 1e-4)
    from ambdesign.identify import order as rule

    d = rule.Data(K, u[:500], y[:500], f, np.ones((20, 4, 4)), (10.0, 4000.0), 1e-4)
    view = RecordingRecipe(spec, "identify")
    monkeypatch.setenv("AMB_WORKERS", "2")
    monkeypatch.setattr(runtime, "can_fork", lambda: True)
    got = im.select_and_identify_with_speed(u, y, view, d, at_speed)
    monkeypatch.setenv("AMB_WORKERS", "1")
    want = im.select_and_identify_with_speed(u, y, spec, d, at_speed)
    assert all(np.array_equal(a, b) for a, b in zip(got[1] + got[3], want[1] + want[3]))
    assert "identify" in view.reads
