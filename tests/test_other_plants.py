"""The chain on plants it was not tuned to: the bench variant (bearings 25 % weaker, modes
10 % lower) end to end with verify, and rotor B as a plain state-space file with its own PID."""

import json

import yaml
from typer.testing import CliRunner

from ambdesign.artefact import read_artefact
from ambdesign.cli import app
from conftest import FAST_SEARCH, ROOT, SMALL, write_recipe

runner = CliRunner()
SHORT = {k: SMALL[k] for k in ("experiment", "stabilise", "verify")}


def _shortened(name: str, tmp_path, **extra):
    r = yaml.safe_load((ROOT / "recipes" / name).read_text())
    r.update(SHORT)
    r.update(extra)
    return write_recipe(tmp_path / name, r)


def test_bench_variant_passes_every_gate(tmp_path):
    rp = _shortened("ambs_variant.yaml", tmp_path)
    res = runner.invoke(app, ["run", str(rp), "--out", str(tmp_path / "a")])
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "a" / "verify.json").read_text())
    assert rep["passed"] and len(rep["scenarios"]) == 3
    s = read_artefact(tmp_path / "a" / "stabilise.h5").metrics
    assert s["spectral_radius_truth"] < 1 and s["sensitivity_peak_db"] <= 9.5
    i = read_artefact(tmp_path / "a" / "identify.h5").metrics
    assert i["truth_unstable_pole_error_percent"] < 10


def test_rotor_b_as_a_state_space_file(tmp_path):
    fe = _shortened("rotor_b_fe.yaml", tmp_path, verify={"scenarios": []})
    assert runner.invoke(app, ["plant", str(fe), "--out", str(tmp_path / "fe")]).exit_code == 0
    r = yaml.safe_load((ROOT / "recipes" / "rotor_b_file.yaml").read_text())
    r["plant"]["path"] = str(tmp_path / "fe" / "plant.h5")
    r["experiment"] = dict(SMALL["experiment"], pid=r["experiment"]["pid"])
    r["stabilise"] = SMALL["stabilise"]
    rp = write_recipe(tmp_path / "file.yaml", r)
    res = runner.invoke(app, ["run", str(rp), "--out", str(tmp_path / "b")])
    assert res.exit_code == 0, res.output
    assert "no scenarios" in res.output
    m = read_artefact(tmp_path / "b" / "stabilise.h5").metrics
    assert m["spectral_radius_truth"] < 1 and m["sensitivity_peak_db"] <= 9.5
    assert read_artefact(tmp_path / "b" / "identify.h5").metrics["truth_unstable_pole_error_percent"] < 10
    _ = FAST_SEARCH
