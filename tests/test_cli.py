"""The amb command: exit codes, messages, up-to-date skipping, show and export."""

import json
import shutil
import subprocess
import sys

import h5py
import numpy as np
import scipy.io
from typer.testing import CliRunner

from ambdesign.artefact import _tree_digest
from ambdesign.cli import app
from conftest import ROOT, SMALL, write_recipe

runner = CliRunner()


def amb(*args):
    """``amb ARGS`` in a real process (the console entry point: its exit code and stderr)."""
    return subprocess.run([sys.executable, "-m", "ambdesign.cli", *map(str, args)], capture_output=True, text=True)


def amb_here(*args):
    """``amb ARGS`` in this process (no interpreter start and imports, ~3 s of CPU each): the exit
    code and stderr of the command itself; an exception the command did not turn into its own
    exit code (exit 3 from the console entry point) fails here.  The real-process path is tested
    by test_bad_recipe_exit_2_no_traceback and test_corrupt_artefact_exit_2."""
    r = runner.invoke(app, [str(a) for a in args])
    assert r.exception is None or isinstance(r.exception, SystemExit), f"uncaught {r.exception!r}"
    assert "Traceback" not in r.output
    return r


def test_check_default_recipe():
    r = runner.invoke(app, ["check", str(ROOT / "recipes" / "ambs.yaml")])
    assert r.exit_code == 0 and "valid recipe" in r.output


def test_bad_recipe_exit_2_no_traceback(tmp_path):
    rp = write_recipe(tmp_path / "bad.yaml", {"plant": {"rotor": {"n_modes_per_plane": 1000}}})
    p = amb("check", rp)
    assert p.returncode == 2
    assert "plant.bench.rotor.n_modes_per_plane" in p.stderr and str(rp) in p.stderr
    assert "Traceback" not in p.stderr


def test_corrupt_artefact_exit_2(tmp_path):
    f = tmp_path / "plant.h5"
    f.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)
    p = amb("show", f, "--json")
    assert p.returncode == 2 and "not a readable HDF5" in p.stderr and "Traceback" not in p.stderr


def test_run_show_export_and_skip(tmp_path, small_chain):
    src_recipe, src = small_chain
    rp = write_recipe(tmp_path / "same_content.yaml", SMALL)
    out = tmp_path / "art"
    shutil.copytree(src, out)
    for fig in ["plant_bode", "identify_bode", "stabilise_sensitivity", "stabilise_poles", "verify_levitate",
                "verify_liftoff_lqgi", "verify_step_force"]:
        assert (out / "figures" / f"{fig}.png").is_file(), fig
    rep = json.loads((out / "verify.json").read_text())
    assert rep["passed"] and rep["scenarios"]["levitate"]["gates"]["touchdowns_after_lift"]["passed"]
    # the same recipe content in another file: every stage up to date, verify still reported
    r2 = runner.invoke(app, ["run", str(rp), "--out", str(out)])
    assert r2.exit_code == 0 and r2.output.count("up to date") == 7, r2.output
    assert "verify: all 16 gates passed" in r2.output
    # show --json
    r3 = runner.invoke(app, ["show", str(out / "plant.h5"), "--json"])
    s = json.loads(r3.stdout)
    for k in ["schema", "schema_version", "created_utc", "recipe_sha256", "inputs", "metrics"]:
        assert k in s
    for k in ["n_states", "unstable_pole_count", "unstable_poles_hz", "flexible_modes_hz"]:
        assert k in s["metrics"]
    v = json.loads(runner.invoke(app, ["show", str(out / "verify.h5"), "--json"]).stdout)
    assert set(v["inputs"]) == {"plant", "identify", "stabilise", "detect", "invert", "afc"}
    # export.  The JSON of stabilise.h5 (114 kB, text datasets and the weights' JSON among its numbers), not of
    # plant.h5 (3.5 MB of numbers: 2.4 CPU-s of JSON text for the same command path); the JSON export's content is
    # tested in tests/test_export.py
    for art, fmt in [("plant", "mat"), ("plant", "npz"), ("stabilise", "json")]:
        r4 = runner.invoke(app, ["export", str(out / f"{art}.h5"), "--format", fmt])
        assert r4.exit_code == 0, r4.output
    m = scipy.io.loadmat(out / "plant.mat")
    with h5py.File(out / "plant.h5") as f:
        np.testing.assert_array_equal(m["initial_A"], f["systems/initial/A"][()])
    assert "truth_0hz_A" in np.load(out / "plant.npz").files
    j = json.loads((out / "stabilise.json").read_text())
    with h5py.File(out / "stabilise.h5") as f:
        assert j["schema"] == "ambdesign.stabilise" and j["systems"]["lqgi"]["A"] == f["systems/lqgi/A"][()].tolist()
    assert runner.invoke(app, ["export", str(out / "plant.h5"), "--format", "xls"]).exit_code == 2
    # a changed plant.h5 makes the inputs of verify stale: refused, unless --force
    with h5py.File(out / "plant.h5", "a") as f:  # other content, re-signed as a re-run of the plant stage would
        f.attrs["note"] = "touched"
        f.attrs["content_sha256"] = _tree_digest(f)
    p = amb_here("verify", rp, "--out", out)
    assert p.exit_code == 2 and "stale" in p.stderr and "plant.h5" in p.stderr
    # --force lifts the refusal: what is tested is that verify then runs and passes on the stale inputs, not its
    # scenarios (tested above and in tests/test_verify*.py), so the small chain's step_force scenario alone (0.6 s of
    # simulation instead of the three scenarios' 2.2 s), figures off; refused without --force on that recipe too
    one = [sc for sc in SMALL["verify"]["scenarios"] if sc["kind"] == "step_force"]
    rq = write_recipe(tmp_path / "one_scenario.yaml", dict(SMALL, verify={"scenarios": one}))
    assert amb_here("verify", rq, "--out", out, "--figures", "off").exit_code == 2
    p = amb_here("verify", rq, "--out", out, "--force", "--figures", "off")
    assert p.exit_code == 0, p.output
    assert "verify: all" in p.output and json.loads((out / "verify.json").read_text())["passed"]


def test_failed_gate_exits_1(tmp_path, small_chain):
    strict = dict(SMALL, verify={"scenarios": [{"kind": "levitate", "lift_s": 0.2, "hold_s": 0.4,
                                                "centre_tolerance_um": 1e-9}]})
    rp = write_recipe(tmp_path / "s.yaml", strict)
    shutil.copytree(small_chain[1], tmp_path / "a")
    r = runner.invoke(app, ["run", str(rp), "--out", str(tmp_path / "a"), "--figures", "off"])
    assert r.exit_code == 1
    assert r.output.count("up to date") == 6  # only verify re-ran
    rep = json.loads((tmp_path / "a" / "verify.json").read_text())
    assert rep["passed"] is False
    assert rep["scenarios"]["levitate"]["gates"]["final_position_error_um"]["passed"] is False


def test_refused_design_gate_exits_1_and_writes_nothing(tmp_path, small_chain):
    """A design stage that cannot meet its safety gate is a failed gate (exit 1), not a user error
    (exit 2): one paragraph, the stage's refusal, and the previous artefact left as it was."""
    # a gate of 0.5 dB no LQGi meets; the refusal does not depend on the search's size, so an eight-candidate search
    # without polish or gain tuning (the small recipe's 40 candidates, polish and tuning cost about 4 CPU-s more):
    # a stage that wrote its artefact, raised, or exited other than 1 on it still fails below
    tiny = {"n_random": 8, "n_polish": 0, "polish_evals": 0, "gain_tuning_steps": 0}
    rec = dict(SMALL, stabilise={"lqgi": {"bandwidth_min_hz": 16.0, "search": tiny},
                                 "liftoff": {"bandwidth_min_hz": 5.0, "search": dict(tiny, seed=1)},
                                 "sensitivity_gate_db": 0.5})
    rp = write_recipe(tmp_path / "g.yaml", rec)
    shutil.copytree(small_chain[1], tmp_path / "a")
    before = (tmp_path / "a" / "stabilise.h5").read_bytes()
    r = runner.invoke(app, ["stabilise", str(rp), "--out", str(tmp_path / "a"), "--force"])
    assert r.exit_code == 1, r.output
    assert "stabilise" in r.output and "Traceback" not in r.output and "\n\n" not in r.output.strip()
    # the safety gate's refusal (the searches found feasible designs), not the no-feasible-candidate one
    assert "exceeds the gate 0.5 dB" in r.output and "nothing written" in r.output, r.output
    assert (tmp_path / "a" / "stabilise.h5").read_bytes() == before


def test_file_plant(tmp_path, spindle):
    A, B, C, D = spindle.discrete(0.0, 1e-4)
    np.savez(tmp_path / "p.npz", A=A, B=B[:, :4], C=C, D=D[:, :4], dt=1e-4)
    rec = dict(SMALL, plant={"source": "file", "path": "p.npz"}, verify={"scenarios": []})
    rp = write_recipe(tmp_path / "f.yaml", rec)
    # figures off: the file plant's Bode grid (the figure the bench's chain draws, as costly as the stage's rest) is
    # not what is tested here
    r = runner.invoke(app, ["plant", str(rp), "--out", str(tmp_path / "o"), "--figures", "off"])
    assert r.exit_code == 0, r.output
    np.savez(tmp_path / "p.npz", A=A, B=B, C=C, D=D, dt=1e-4)  # 8 inputs: wrong shape
    p = amb_here("plant", rp, "--out", tmp_path / "o2")
    assert p.exit_code == 2 and "B must be 100x4" in p.stderr
    np.savez(tmp_path / "p.npz", A=A, B=B[:, :4], C=C, D=D[:, :4], dt=2e-4)
    p = amb_here("plant", rp, "--out", tmp_path / "o2")
    assert p.exit_code == 2 and "dt" in p.stderr
    A2 = A.copy()
    A2[0, 0] = np.nan
    np.savez(tmp_path / "p.npz", A=A2, B=B[:, :4], C=C, D=D[:, :4], dt=1e-4)
    p = amb_here("plant", rp, "--out", tmp_path / "o2")
    assert p.exit_code == 2 and "NaN" in p.stderr
