"""Imbalance compensation (afc.objective = y): invert adds F_R for G_yr1, the AFC minimises the
measured position, and at constant 500 Hz the synchronous y falls."""

import json
import shutil

import pytest

from ambdesign.cli import app
from conftest import SMALL, write_recipe
from typer.testing import CliRunner

runner = CliRunner()


@pytest.mark.slow  # invert, afc and verify on the small chain (16 s CPU): `make test-slow` and CI
def test_imbalance_compensation(tmp_path, small_chain):
    sc = [{"kind": "spin", "name": "y500", "profile": "constant", "speed_hz": 500.0, "hold_s": 0.8, "afc_on_s": 0.1,
           "runs": ["iafc"], "hold_reduction_min_db": 20.0, "ramp_reduction_min_db": None, "decay_check": False}]
    rec = dict(SMALL, invert={"delays": [10], "dobc": {"weights": "fixed"}}, afc={"objective": "y", "n_speeds": 6}, verify={"scenarios": sc})
    rp = write_recipe(tmp_path / "y.yaml", rec)
    shutil.copytree(small_chain[1], tmp_path / "a")
    r = runner.invoke(app, ["run", str(rp), "--out", str(tmp_path / "a"), "--figures", "off"])
    rep = json.loads((tmp_path / "a" / "verify.json").read_text())
    assert r.exit_code == 0, r.output[-3000:]
    m = rep["scenarios"]["y500"]["metrics"]
    assert m["objective_y"] == 1 and m["iafc.hold_reduction_db"] > 20
