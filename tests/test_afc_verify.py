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


def test_comparison_laws_against_theorem3(tmp_path, small_chain):
    """The pseudo-gradient and the GAFC of (6.13) at constant 500 Hz (normalised gains) on the
    truth: each run's measured stability agrees with its Theorem-3 prediction from the design
    model, a stable one decays within the scenario's factor of its predicted AFC modes, and a
    run predicted to diverge is reported, not failed (the scenario passes)."""
    sc = [{"kind": "spin", "name": "laws", "profile": "constant", "speed_hz": 500.0, "hold_s": 0.8, "afc_on_s": 0.1,
           "runs": ["gafc_regressor_normalised", "gafc_mm_normalised", "pseudo_gradient_normalised"],
           "hold_reduction_min_db": None, "ramp_reduction_min_db": None, "decay_check": False}]
    rp = write_recipe(tmp_path / "s.yaml", dict(SMALL, verify={"scenarios": sc}))
    shutil.copytree(small_chain[1], tmp_path / "a")
    r = runner.invoke(app, ["verify", str(rp), "--out", str(tmp_path / "a"), "--force", "--figures", "off"])
    rep = json.loads((tmp_path / "a" / "verify.json").read_text())
    assert r.exit_code == 0, json.dumps(rep, indent=1)[:3000]
    s = rep["scenarios"]["laws"]
    m, g = s["metrics"], s["gates"]
    for k in sc[0]["runs"]:
        assert g[f"{k}_stability_as_predicted"]["passed"]
        assert m[f"{k}.predicted_stable"] == m[f"{k}.measured_stable"]
        if m[f"{k}.predicted_stable"]:
            assert g[f"{k}_decay_vs_theorem3"]["value"] <= 1.25
        else:
            assert f"{k}_decay_vs_theorem3" not in g
    # the two GAFC forms share Gamma Phi = G^H: the same prediction, and in steady state the same run
    assert m["gafc_regressor_normalised.p_predicted"] == m["gafc_mm_normalised.p_predicted"]
    assert abs(m["gafc_regressor_normalised.hold_reduction_db"] - m["gafc_mm_normalised.hold_reduction_db"]) < 0.5
