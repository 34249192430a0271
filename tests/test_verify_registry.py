"""The verify scenario registry: every recipe kind is registered, and a scenario that cannot run
(its design unavailable, or a GateError/ValueError inside the run) is recorded as failed with
the reason while the other scenarios still run and verify.h5/verify.json are written (exit 1)."""

import json
import shutil
import typing

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from ambdesign import recipe as rc
from ambdesign.artefact import _tree_digest, read_artefact
from ambdesign.cli import app
from ambdesign.errors import GateError
from ambdesign.verify import registry
from ambdesign.verify.registry import ScenarioContext, ScenarioKind
from conftest import SMALL, write_recipe

runner = CliRunner()


def _recipe_kinds():
    union = typing.get_args(rc.Scenario)[0]
    return {m.model_fields["kind"].default for m in typing.get_args(union)}


def test_every_recipe_kind_is_registered():
    assert _recipe_kinds() == set(registry.kinds())
    for k in registry.kinds():
        sk = registry.lookup(k)
        assert callable(sk.run) and callable(sk.figure) and sk.kind == k
    with pytest.raises(KeyError, match="no verify scenario kind 'nonsense'"):
        registry.lookup("nonsense")


def _context(loaders):
    return ScenarioContext(dt=1e-4, substeps=1, noise_std_um=0.0, command_limit_v=10.0, clearance_um=200.0,
                           spindle=None, alarm_level=0.5, loaders=loaders)


def test_missing_design_is_a_failed_scenario(tmp_path):
    """A loader that finds no system (KeyError) makes the scenario fail before any simulation
    (the spindle is None here: running it would raise AttributeError), with the reason."""
    def no_lqgi():
        raise KeyError("systems/lqgi")

    res = registry.run_scenario(rc.StepForceScenario(name="sf"), _context({"lqgi": no_lqgi}), tmp_path)
    assert not res.passed and list(res.gates) == ["available"]
    g = res.gates["available"].as_dict()
    assert (g["value"], g["limit"], g["passed"]) == (0.0, 1.0, False)
    assert "lqgi" in g["reason"] and "systems/lqgi" in g["reason"] and "sf" in g["reason"]
    assert not list(tmp_path.iterdir())  # no figure for a scenario that did not run


@pytest.mark.parametrize("exc", [GateError("gate says no"), ValueError("bad shape")])
def test_error_inside_run_is_a_failed_scenario(tmp_path, monkeypatch, exc):
    def boom(sc, c):
        raise exc

    monkeypatch.setitem(registry._KINDS, "step_force", ScenarioKind("step_force", boom, lambda *a: None))
    res = registry.run_scenario(rc.StepForceScenario(name="sf"), _context({}), tmp_path)
    assert not res.passed and str(exc) in res.gates["available"].reason


def test_other_errors_propagate(tmp_path, monkeypatch):
    """Only a missing design, a GateError or a ValueError is recorded; a bug stays a bug."""
    def boom(sc, c):
        raise ZeroDivisionError("bug")

    monkeypatch.setitem(registry._KINDS, "step_force", ScenarioKind("step_force", boom, lambda *a: None))
    with pytest.raises(ZeroDivisionError):
        registry.run_scenario(rc.StepForceScenario(name="sf"), _context({}), tmp_path)


def test_refused_dobc_recorded_others_run(tmp_path, small_chain):
    """invert.h5 without the DOBC (its safety gate refused it): the dobc scenario is recorded as
    failed with the invert stage's reason, the levitate scenario after it still runs and passes,
    both are in verify.json and verify.h5, and the CLI exits 1 (a failed gate), not 2."""
    out = tmp_path / "a"
    shutil.copytree(small_chain[1], out)
    why = "frozen alpha case 7 unstable on the truth plant (test)"
    with h5py.File(out / "invert.h5", "a") as f:
        del f["systems/dobc_Q"]
        if "dobc_unavailable_reason" in f:
            del f["dobc_unavailable_reason"]
        f.create_dataset("dobc_unavailable_reason", data=why.encode())
        f.attrs["content_sha256"] = _tree_digest(f)  # re-signed, as the invert stage writing it would
    sc = [{"kind": "dobc", "name": "d20", "duration_s": 1.0, "score_window_s": 0.4},
          {"kind": "levitate", "lift_s": 0.2, "hold_s": 0.4, "overshoot_fraction": 0.2}]  # the small chain's (conftest)
    rp = write_recipe(tmp_path / "d.yaml", dict(SMALL, verify={"scenarios": sc}))
    # --force: afc.h5 records the invert.h5 it was designed from, which this test rewrote
    r = runner.invoke(app, ["verify", str(rp), "--out", str(out), "--force"])
    assert r.exit_code == 1, r.output
    rep = json.loads((out / "verify.json").read_text())
    assert list(rep["scenarios"]) == ["d20", "levitate"] and rep["passed"] is False
    assert rep["scenarios"]["levitate"]["passed"] is True
    d = rep["scenarios"]["d20"]
    assert d["passed"] is False and list(d["gates"]) == ["available"]
    assert d["gates"]["available"]["value"] == 0.0 and d["gates"]["available"]["limit"] == 1.0
    assert why in d["gates"]["available"]["reason"] and "refused" in d["gates"]["available"]["reason"]
    art = read_artefact(out / "verify.h5", "ambdesign.verify")
    assert art.metrics["d20.gate.available"] == 0.0 and art.metrics["passed"] == 0.0
    assert art.metrics["gates_failed"] == 1.0 and "levitate.lift_time_s" in art.metrics
    assert why in str(np.asarray(art.data["scenarios/d20/available_reason"]).astype(str))
    assert (out / "figures" / "verify_levitate.png").is_file()
