"""Verify on a plant file (issue 13 item 3): the linear scenarios run on the file's model, the
touchdown, step-force and spin scenarios are reported not applicable with the reason.

The file plant here is the small bench chain's own high-order model at standstill (plant.h5's
truth at 0 Hz, written as a user's .npz), so the designs of the small chain (LQGi, detection
bank) are reused; verify runs with ``--force`` since the plant section of the recipe changed."""

import json
import shutil

import control as ct
import numpy as np
import pytest
from typer.testing import CliRunner

from ambdesign import recipe as rc
from ambdesign.artefacts import DetectArtefact, PlantArtefact, StabiliseArtefact, VerifyArtefact
from ambdesign.cli import app
from ambdesign.verify import registry
from ambdesign.verify.registry import ScenarioContext, ScenarioKind
from conftest import SMALL, write_recipe

runner = CliRunner()

FAULT = {"kind": "fault", "name": "fault_file", "plant": "truth", "onset_s": 0.2, "duration_s": 0.8,
         "score_after_s": 0.2, "isolation": False, "gtdf_nrmse_max": 0.5}
LEVITATE = {"kind": "levitate", "name": "lev", "lift_s": 0.2, "hold_s": 0.4}
SPIN = {"kind": "spin", "name": "spin", "profile": "constant", "speed_hz": 100.0, "hold_s": 0.5, "afc_on_s": 0.1,
        "runs": ["iafc"], "hold_reduction_min_db": None, "ramp_reduction_min_db": None, "decay_check": False}


@pytest.fixture(scope="module")
def file_verify(stage_chain, tmp_path_factory):
    """verify on the small chain with the plant given as the file of its truth at 0 Hz, no noise."""
    rp0, out0 = stage_chain("afc")
    d = tmp_path_factory.mktemp("fileplant")
    out = d / "out"
    shutil.copytree(out0, out)
    P = PlantArtefact.read(out / "plant.h5").truth[0.0]
    np.savez(d / "own_plant.npz", A=P.A, B=P.B, C=P.C, D=P.D, dt=P.dt)
    r = dict(SMALL, plant={"source": "file", "path": "own_plant.npz", "noise_std_um": 0.0},
             verify={"scenarios": [LEVITATE, FAULT, SPIN]})
    rp = write_recipe(d / "file.yaml", r)
    res = runner.invoke(app, ["verify", str(rp), "--out", str(out), "--force"])
    assert res.exit_code in (0, 1), res.output
    return out, (P.A, P.B, P.C, P.D, P.dt)


def test_fault_on_the_file_model_matches_forced_response(file_verify):
    """The logged loop and the GTDF estimates of the fault scenario against python-control: the
    file's (A, B, C, D) in feedback with the LQGi (u = -K y + f at the plant input), simulated
    by ``control.forced_response``, and each target-fault estimator run on [u - u0, y]."""
    out, (A, B, C, D, dt) = file_verify
    K = StabiliseArtefact.read(out / "stabilise.h5").lqgi.to_control()
    det = DetectArtefact.read(out / "detect.h5")
    sc = rc.FaultScenario(**FAULT)
    n = int(round(sc.duration_s / dt))
    t = np.arange(n) * dt
    f = np.zeros((n, 4))
    on = t >= sc.onset_s
    for fs in sc.faults:  # multi-tone faults of the recipe, written out here
        for fk, ak in zip(fs.tones_hz, fs.amplitude_v):
            f[on, fs.channel - 1] += ak * np.sin(2 * np.pi * fk * (t[on] - sc.onset_s))
    G = ct.ss(A, B, C, D, dt)
    # y = G (u + f), u = -K y: from f to [y, u]
    cl = ct.feedback(G, K)  # f -> y
    y = ct.forced_response(cl, T=t, U=f.T).outputs.T
    u = -ct.forced_response(K, T=t, U=y.T).outputs.T
    vj = VerifyArtefact.read(out / "verify.h5")
    s = vj.series["fault_file"]
    scale = np.abs(y).max()
    assert scale > 1e-3  # the fault moves the rotor
    np.testing.assert_allclose(s["y"], y[::10], rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(s["u"], u[::10], rtol=0, atol=1e-7 * np.abs(u).max())
    # the scored NRMSE of each faulty channel from the estimators run by python-control
    inp = np.hstack([u - np.asarray(det.u0)[None, :], y])
    fh = np.column_stack([ct.forced_response(e.to_control(), T=t, U=inp.T).outputs.reshape(-1, n).T
                          for _, e in sorted(det.estimator.items())])
    lag = int(det.estimate_delay_samples)
    ref = np.zeros_like(f)
    ref[lag:] = f[:-lag]
    sl = slice(int(round((sc.onset_s + sc.score_after_s) / dt)), n)
    for ch in (1, 2):
        nr = np.sqrt(np.mean((fh[sl, ch - 1] - ref[sl, ch - 1]) ** 2)) / np.sqrt(np.mean(ref[sl, ch - 1] ** 2))
        assert vj.metrics[f"fault_file.gtdf_nrmse_ch{ch}"] == pytest.approx(nr, rel=1e-6)
    assert "no_touchdown" not in vj.gates  # a linear file models no touchdown bearing


def test_touchdown_and_spin_scenarios_are_not_applicable(file_verify):
    out, _ = file_verify
    rep = json.loads((out / "verify.json").read_text())
    assert "own_plant.npz" in rep["plant"] and "not a nonlinear truth" in rep["plant"]
    lev, spin, fault = rep["scenarios"]["lev"], rep["scenarios"]["spin"], rep["scenarios"]["fault_file"]
    assert lev["applicable"] is False and lev["passed"] is None and lev["gates"] == {}
    assert "touchdown" in lev["reason"] and "not applicable" in lev["reason"]
    assert spin["applicable"] is False and "standstill" in spin["reason"]
    assert fault["applicable"] is True and fault["gates"]
    assert set(rep["not_applicable"]) == {"lev", "spin"}
    assert rep["passed"] == all(g["passed"] for g in fault["gates"].values())  # n/a counts as neither
    art = VerifyArtefact.read(out / "verify.h5")
    assert art.metrics["lev.not_applicable"] == 1.0 and "fault_file.not_applicable" not in art.metrics
    assert art.metrics["gates_total"] == len(fault["gates"])
    assert b"touchdown" in bytes(np.asarray(art.series["lev"]["not_applicable_reason"]))
    assert not list((out / "figures").glob("verify_lev*.png"))
    assert (out / "figures" / "verify_fault_file.png").is_file()


def _context(linear_plant):
    return ScenarioContext(dt=1e-4, substeps=1, noise_std_um=0.0, command_limit_v=None, clearance_um=None,
                           spindle=None, alarm_level=0.5, loaders={}, linear_plant=linear_plant)


def test_registry_dispatch_on_a_linear_plant(tmp_path, monkeypatch):
    """A kind that does not declare a linear run is not applicable there, before any design is
    loaded (the loaders are empty: loading one would record the scenario as failed instead);
    a kind that declares one runs on the file's matrices."""
    P = (np.zeros((1, 1)), np.zeros((1, 4)), np.zeros((4, 1)), np.zeros((4, 4)))
    res = registry.run_scenario(rc.LevitateScenario(name="lev"), _context(P), tmp_path)
    assert res.not_applicable and "touchdown" in res.not_applicable and not res.gates and res.passed
    seen = []

    def run(sc, c):
        seen.append(c.plant)
        return registry.ScenarioResult(sc.name, {}, {"x": 1.0})

    monkeypatch.setitem(registry._KINDS, "levitate", ScenarioKind("levitate", run, lambda *a: None, (), True))
    res = registry.run_scenario(rc.LevitateScenario(name="lev"), _context(P), tmp_path)
    assert res.not_applicable is None and res.metrics == {"x": 1.0} and seen == [P]
    monkeypatch.setitem(registry._KINDS, "levitate", ScenarioKind("levitate", run, lambda *a: None))
    res = registry.run_scenario(rc.LevitateScenario(name="lev"), _context(P), tmp_path)
    assert "does not declare a run on a linear plant" in res.not_applicable and len(seen) == 1


def test_every_kind_says_whether_it_runs_on_a_file_plant():
    for k in registry.kinds():
        lp = registry.lookup(k).linear_plant
        assert lp is True or (isinstance(lp, str) and lp), k
    assert {k for k in registry.kinds() if registry.lookup(k).linear_plant is True} == {"fault", "healthy", "dobc"}


def test_report_lists_not_applicable_scenarios(file_verify, tmp_path):
    """The design review names the plant verify ran on and shows each not-applicable scenario as
    N/A with its reason, not as PASS or FAIL."""
    out, _ = file_verify
    res = runner.invoke(app, ["report", str(out), "--out", str(tmp_path / "r.html")])
    assert res.exit_code == 0, res.output
    html = (tmp_path / "r.html").read_text()
    assert "computed on the plant file model own_plant.npz" in html
    assert 'data-scenario="lev" data-passed="na"' in html and 'data-scenario="spin" data-passed="na"' in html
    assert 'data-scenario="fault_file" data-passed="true"' in html or 'data-scenario="fault_file" data-passed="false"' in html
