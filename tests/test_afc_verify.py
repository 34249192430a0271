"""The IAFC of afc.h5 on the truth plant at constant 500 Hz spin (small recipe's chain): switched
on at 0.1 s, it removes the synchronous control effort; GAFC with the same mu barely moves it."""

import json
import shutil

from ambdesign.cli import app
from conftest import SMALL, write_recipe
from typer.testing import CliRunner

runner = CliRunner()


def test_iafc_at_constant_speed(tmp_path, small_chain):
    sc = [{"kind": "spin", "name": "c500", "profile": "constant", "speed_hz": 500.0, "hold_s": 0.8, "afc_on_s": 0.1,
           "runs": ["iafc", "gafc_mm"], "hold_reduction_min_db": 30.0, "ramp_reduction_min_db": None}]
    rp = write_recipe(tmp_path / "s.yaml", dict(SMALL, verify={"scenarios": sc}))
    shutil.copytree(small_chain[1], tmp_path / "a")
    r = runner.invoke(app, ["verify", str(rp), "--out", str(tmp_path / "a")])
    rep = json.loads((tmp_path / "a" / "verify.json").read_text())
    assert r.exit_code == 0, json.dumps(rep, indent=1)[:2000]
    m = rep["scenarios"]["c500"]["metrics"]
    assert m["iafc.hold_reduction_db"] > 30
    assert m["gafc_mm.hold_reduction_db"] < 3  # same mu, |G_ur1|^2 << 1: GAFC hardly adapts
    assert 0 < m["decay.p_measured"] < 1 and 0 < m["decay.p_predicted"] < 1
    assert (tmp_path / "a" / "figures" / "verify_c500.png").is_file()
