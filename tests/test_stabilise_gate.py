"""The stabilise stage's safety gate (ambdesign.stabilise.gate and the stage's _gate) on loops
whose closed-loop poles and sensitivity peak are known in closed form: four decoupled channels
y = b / (z - a) u with a static controller u = k (r - y), closed-loop pole a - b k and
S(z) = (z - a) / (z - a + b k), largest at z = -1."""

from types import SimpleNamespace

import control as ct
import numpy as np
import pytest

from ambdesign.errors import GateError
from ambdesign.stabilise import gate as gt
from ambdesign.stages import stabilise as st

DT = 1e-4
F = np.geomspace(1.0, 0.499 / DT, 400)


def _plant(a, b=0.1):
    return (np.diag(np.broadcast_to(a, 4).astype(float)), b * np.eye(4), np.eye(4), np.zeros((4, 4)))


def _static(k):
    return ct.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((4, 0)), k * np.eye(4), DT)


def _peak_db(a, b, k):
    return 20 * np.log10(abs((-1 - a) / (-1 - a + b * k)))


def test_check_loops_radius_and_peak_are_the_closed_forms():
    K = _static(1.0)
    checks = gt.check_loops(K, {"stable": _plant(0.9), "unstable": _plant(1.2)}, DT, F)
    assert [c.case for c in checks] == ["stable", "unstable"]
    assert checks[0].rho == pytest.approx(0.8, rel=1e-12) and checks[1].rho == pytest.approx(1.1, rel=1e-12)
    assert checks[1].fig is None  # no sensitivity figures for an unstable loop
    assert checks[0].fig["peak_axis_db"] == pytest.approx(_peak_db(0.9, 0.1, 1.0), abs=1e-3)
    w = gt.worst_case(0.5, checks[:1])
    assert w.rho == checks[0].rho and w.case == "stable" and w.rho_model == 0.5


def test_worst_case_takes_the_first_loop_of_the_largest_peak():
    K = _static(1.0)
    checks = gt.check_loops(K, {"a": _plant(0.9), "b": _plant(0.5), "c": _plant(0.5)}, DT, F)
    w = gt.worst_case(0.8, checks)
    # |S(-1)| = (1 + a) / (1 + a - b k): a = 0.5 gives the larger peak; "b" is its first loop
    assert w.case == "b" and w.peak_db == pytest.approx(_peak_db(0.5, 0.1, 1.0), abs=1e-3)
    assert w.rho == pytest.approx(0.8)


def test_sensitivity_curves_are_S_and_I_minus_S():
    (lab, S, T), = gt.sensitivity_curves({"m": _plant(0.9)}, _static(1.0), F[:5], DT)
    z = np.exp(2j * np.pi * F[:5] * DT)
    np.testing.assert_allclose(S[:, 1, 1], (z - 0.9) / (z - 0.8), rtol=1e-10)
    np.testing.assert_allclose(S + T, np.broadcast_to(np.eye(4), S.shape), atol=1e-12)


def _stage_gate(model, truths, limit_db=9.5):
    ctx = SimpleNamespace(recipe=SimpleNamespace(stabilise=SimpleNamespace(sensitivity_gate_db=limit_db)),
                          log=lambda s: None)
    K = _static(1.0)
    fig = gt.check_loops(K, {"m": model}, DT, F)[0].fig or {}  # the design-side figures of the model
    c = SimpleNamespace(lqgi=SimpleNamespace(controller=K), model=[fig], frd=fig, rounds=1)
    inp = st._Inputs(model, DT, F, None, truths, 0.0, None, float("nan"))
    return st._gate(ctx, "lqgi", c, inp, gt.check_designs({"lqgi": K}, truths, DT, F)["lqgi"])


def test_stage_gate_refuses_an_unstable_model_loop():
    with pytest.raises(GateError, match=r"identified model is unstable \(rho 1.40000\)"):
        _stage_gate(_plant(1.5), {"truth_0hz": _plant(0.9)})


def test_stage_gate_refuses_an_unstable_truth_loop():
    with pytest.raises(GateError, match=r"unstable with the high-order plant truth_500hz \(spectral radius 1.10000\)"):
        _stage_gate(_plant(0.9), {"truth_0hz": _plant(0.9), "truth_500hz": _plant(1.2)})


def test_stage_gate_refuses_a_sensitivity_peak_over_the_limit():
    peak = _peak_db(0.9, 0.1, 1.0)  # 0.47 dB
    w = _stage_gate(_plant(0.9), {"truth_0hz": _plant(0.9)}, limit_db=peak + 0.01)
    assert w.peak_db == pytest.approx(peak, abs=1e-3)
    with pytest.raises(GateError, match="with the high-order plant truth_0hz exceeds the gate"):
        _stage_gate(_plant(0.9), {"truth_0hz": _plant(0.9)}, limit_db=peak - 0.01)
    # without a truth plant the model/FRD figures are gated
    with pytest.raises(GateError, match="on the model/FRD exceeds the gate"):
        _stage_gate(_plant(0.9), {}, limit_db=peak - 0.01)
    assert _stage_gate(_plant(0.9), {}, limit_db=peak + 0.01).case.startswith("identified model and FRD")


def test_candidate_table_columns():
    c = [SimpleNamespace(lg=np.arange(8.0), score=3.5, feasible=True), SimpleNamespace(lg=-np.ones(8), score=100.0,
                                                                                       feasible=False)]
    t = gt.candidate_table(c)
    assert t.shape == (2, 10) and t[0, 8] == 3.5 and t[0, 9] == 1.0 and t[1, 9] == 0.0


def test_no_feasible_candidate_is_refused_and_nothing_written(small_chain, tmp_path, monkeypatch):
    """A Nyquist-consistency bound no loop on the measured FRD can meet: every candidate is
    infeasible, the stage raises and writes nothing.  Every candidate includes each goal's fit
    to the initial (PID) loop, which the stage tries when the weight search has no feasible
    design; it runs here on a budget of 3 evaluations (cap pass 2) instead of 60 (40): no loop
    meets the bound whatever the fit's accuracy, and the fit itself is tested in
    tests/test_stabilise_initial.py (its full budgets were 58 of this test's 60 CPU-s, measured)."""
    import functools
    import re
    import shutil

    from ambdesign import pipeline
    from ambdesign.recipe import load_recipe
    from ambdesign.stabilise import initial as ini
    from ambdesign.stabilise import search as srch
    from ambdesign.stages.context import StageContext
    from conftest import SMALL, write_recipe

    monkeypatch.setattr(srch, "fit_initial", functools.partial(ini.fit_initial, max_nfev=3))
    monkeypatch.setattr(ini, "CAP_NFEV", 2)  # forked search workers inherit both patches
    lines = []
    monkeypatch.setattr(StageContext, "log", lambda self, msg: lines.append(msg))

    tiny = {"n_random": 3, "n_polish": 0, "polish_evals": 0}
    # the lift-off's search tiny too: the stage checks the LQGi's result first and raises on it, so the lift-off
    # search's result is never read here (its 40 candidates and further rounds: 3-6 of the test's ~70 CPU-s, measured)
    rp = write_recipe(tmp_path / "r.yaml", dict(SMALL, stabilise=dict(
        SMALL["stabilise"], nyquist_phase_max_deg=1e-9, lqgi=dict(SMALL["stabilise"]["lqgi"], search=tiny),
        liftoff=dict(SMALL["stabilise"]["liftoff"], search=dict(tiny, seed=1)))))
    out = tmp_path / "o"
    shutil.copytree(small_chain[1], out)
    (out / "stabilise.h5").unlink()
    with pytest.raises(GateError, match=r"stabilise.lqgi: no feasible LQGi .*FRD loop departs from the model"):
        pipeline.run_stage(pipeline.BY_NAME["stabilise"], load_recipe(rp), rp, out, quiet=True)
    assert not (out / "stabilise.h5").exists()
    # both goals' searches tried the fit to the initial loop, on its small budget, and found it infeasible too
    fitted = [s for s in lines if "LQGi fitted to the initial loop" in s]
    assert len(fitted) == 2, lines
    for s in fitted:
        assert int(re.search(r"initial loop \(relative residual [^,]*, (\d+) evaluations", s).group(1)) <= 3, s
        assert "): score" not in s, s  # the fit is no feasible design either


def test_the_designs_truth_checks_as_tasks_are_the_serial_ones(monkeypatch):
    """check_designs (one task per design on runtime.run_independent's forked workers) gives
    check_loops's result of each design, bit for bit, with the workers and without them."""
    from ambdesign import runtime

    plants = {"a": _plant(0.9), "b": _plant(0.5), "c": _plant(1.2)}
    Ks = {"lqgi": _static(1.0), "liftoff": _static(3.0)}
    serial = {name: gt.check_loops(K, plants, DT, F) for name, K in Ks.items()}
    monkeypatch.setattr(runtime, "can_fork", lambda: True)
    for workers in ("1", "2"):
        monkeypatch.setenv("AMB_WORKERS", workers)
        got = gt.check_designs(Ks, plants, DT, F)
        assert list(got) == list(Ks)
        for name in Ks:
            assert [(c.case, c.rho) for c in got[name]] == [(c.case, c.rho) for c in serial[name]]
            for a, b in zip(got[name], serial[name]):
                assert (a.fig is None) == (b.fig is None)
                if a.fig is not None:
                    assert a.fig.keys() == b.fig.keys()
                    assert all(np.array_equal(a.fig[k], b.fig[k]) for k in a.fig)
    assert gt.check_designs(Ks, {}, DT, F) == {"lqgi": [], "liftoff": []}
