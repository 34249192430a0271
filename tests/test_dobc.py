"""The integrated DOBC and fault detection (ch. 4.3-4.5) on the small recipe's chain: the invert
stage's safety gate held (every frozen alpha stable on model and truth), and in closed loop with
the truth plant the detectors of the disturbed channels switch the DOBC on, the others stay off,
and the 20 Hz disturbance in the output falls by more than 15 dB (the bench chain's verify gates
20 dB; the default design reaches 21.9 dB there)."""

import json
import shutil

from ambdesign.artefact import read_artefact
from ambdesign.cli import app
from conftest import SMALL, write_recipe
from typer.testing import CliRunner

runner = CliRunner()


def test_dobc_design_and_loop(tmp_path, small_chain):
    inv = read_artefact(small_chain[1] / "invert.h5", "ambdesign.invert")
    m = inv.metrics
    assert m["dobc_frozen_alpha_cases"] == 19
    assert all(m[k] < 1 for k in m if k.startswith("dobc_rho_worst_"))
    assert m["dobc_q0_estimation_error_db_target_at_tones"] < -18
    sc = [{"kind": "dobc", "name": "d20", "duration_s": 2.0, "reduction_min_db": 15.0,
           "disturbances": [{"channel": 1, "freq_hz": 20.0, "amplitude_v": 0.2},
                            {"channel": 2, "freq_hz": 20.0, "amplitude_v": 0.2}]}]
    rp = write_recipe(tmp_path / "d.yaml", dict(SMALL, verify={"scenarios": sc}))
    shutil.copytree(small_chain[1], tmp_path / "a")
    r = runner.invoke(app, ["verify", str(rp), "--out", str(tmp_path / "a"), "--figures", "off"])
    rep = json.loads((tmp_path / "a" / "verify.json").read_text())
    assert r.exit_code == 0, json.dumps(rep, indent=1)[:2000]
    g = rep["scenarios"]["d20"]["gates"]
    assert g["disturbed_detectors_active"]["passed"] and g["undisturbed_detectors_off"]["passed"]
    assert rep["scenarios"]["d20"]["metrics"]["reduction_db_20hz"] > 15
