"""The chain on plants it was not tuned to: the bench variant (bearings 25 % weaker, modes
10 % lower) end to end with verify, and rotor B as a plain state-space file with its own PID."""

import pytest
import json

import yaml
from typer.testing import CliRunner

from ambdesign.artefact import read_artefact
from ambdesign.cli import app
from conftest import ROOT, SMALL, write_recipe

runner = CliRunner()
SHORT = {k: SMALL[k] for k in ("experiment", "stabilise", "verify")}


def _shortened(name: str, tmp_path, **extra):
    r = yaml.safe_load((ROOT / "recipes" / name).read_text())
    # the short chain verifies SMALL's three stabilise scenarios, no DOBC one: the variant's DOBC weight rule
    # (invert.dobc.weights auto, the default since s37: 54 candidate syntheses) is CI's full run of the recipe, not
    # this test's; nor are the identification rules on its full records (identify na/nb/order auto): on the short
    # records the chain keeps the orders the recipe held until s37
    r["invert"] = {"dobc": {"weights": "fixed"}}
    r["identify"] = dict(r.get("identify", {}), na=20, nb=20, order=18)
    r.update(SHORT)
    r.update(extra)
    return write_recipe(tmp_path / name, r)


@pytest.mark.slow  # a whole chain (40-65 s): `make test-slow` and CI
def test_bench_variant_passes_every_gate(tmp_path):
    rp = _shortened("ambs_variant.yaml", tmp_path)
    res = runner.invoke(app, ["run", str(rp), "--out", str(tmp_path / "a"), "--figures", "off"])
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "a" / "verify.json").read_text())
    assert rep["passed"] and len(rep["scenarios"]) == 3
    s = read_artefact(tmp_path / "a" / "stabilise.h5").metrics
    assert s["spectral_radius_truth"] < 1 and s["sensitivity_peak_db"] <= 9.5
    i = read_artefact(tmp_path / "a" / "identify.h5").metrics
    assert i["truth_unstable_pole_error_percent"] < 10


@pytest.mark.slow  # a whole chain (40-65 s): `make test-slow` and CI
def test_rotor_b_as_a_state_space_file(tmp_path):
    """Rotor B's high-order model as a plain .npz (recipes/examples/own_plant.npz) with the PID
    of recipes/rotor_b_fe.yaml in the recipe."""
    pid = yaml.safe_load((ROOT / "recipes" / "rotor_b_fe.yaml").read_text())["experiment"]["pid"]
    r = dict(SMALL, plant={"source": "file", "path": str(ROOT / "recipes" / "examples" / "own_plant.npz")},
             experiment=dict(SMALL["experiment"], pid=pid), verify={"scenarios": []})
    rp = write_recipe(tmp_path / "file.yaml", r)
    res = runner.invoke(app, ["run", str(rp), "--out", str(tmp_path / "b"), "--figures", "off"])
    assert res.exit_code == 0, res.output
    assert "no scenarios" in res.output
    m = read_artefact(tmp_path / "b" / "stabilise.h5").metrics
    assert m["spectral_radius_truth"] < 1 and m["sensitivity_peak_db"] <= 9.5
    assert read_artefact(tmp_path / "b" / "identify.h5").metrics["truth_unstable_pole_error_percent"] < 10


def test_every_shipped_recipe_is_valid():
    for rp in sorted((ROOT / "recipes").glob("*.yaml")):
        res = runner.invoke(app, ["check", str(rp)])
        assert res.exit_code == 0, (rp, res.output)


def test_example_controller_file_levitates_rotor_b(tmp_path):
    r = yaml.safe_load((ROOT / "recipes" / "own_spindle_file.yaml").read_text())
    r["plant"]["path"] = str(ROOT / "recipes" / "examples" / "own_plant.npz")
    r["experiment"]["controller"]["path"] = str(ROOT / "recipes" / "examples" / "own_controller.npz")
    r["experiment"].update({k: SMALL["experiment"][k] for k in ("prbs", "sweep")})
    rp = write_recipe(tmp_path / "own.yaml", r)
    # figures off: the test reads the artefact; a file plant's figures are drawn in tests/test_cli.py::test_file_plant
    res = runner.invoke(app, ["plant", str(rp), "--out", str(tmp_path / "o"), "--figures", "off"])
    assert res.exit_code == 0, res.output
    assert read_artefact(tmp_path / "o" / "plant.h5").metrics["initial_controller_spectral_radius"] < 1
