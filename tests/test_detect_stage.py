"""The detect stage on the small recipe's chain, and the fault scenarios of verify."""

import json
import shutil

import numpy as np

from ambdesign.artefact import read_artefact
from ambdesign.cli import app
from conftest import SMALL, write_recipe
from typer.testing import CliRunner

runner = CliRunner()


def test_detect_artefact(small_chain):
    art = read_artefact(small_chain[1] / "detect.h5", "ambdesign.detect")
    m = art.metrics
    assert m["decoupling_db_min"] > 50  # the thesis: above 50 dB on the design model
    assert m["direct_uio_exists_case1"] == 1 and m["direct_uio_exists_case2"] == 0
    assert not any(np.atleast_1d(m["virtual_uio_exists"]))  # (3.30) fails on this plant (NMP zeros)
    assert all(r < 1 for r in np.atleast_1d(m["gtdf_spectral_radius"]))
    assert all(r > 1 for r in np.atleast_1d(m["gtdf_printed_rho"]))  # the printed A - L C is unstable here
    assert m["estimator_bandwidth_hz_min"] > 100
    # the estimate does not depend on the loop on the model, up to the balanced reduction (tolerance 1e-3)
    assert m["model_closed_loop_consistency_db"] < 0.05
    eps = np.asarray(art.data["threshold"])
    assert eps.shape == (4,) and np.all(eps > 0)
    # the projector annihilates C W* (eq. 3.19)
    A = art.data
    for i in range(1, 5):
        H, W = A[f"gtdf_{i}/H"], A[f"gtdf_{i}/W_star"]
        C = read_artefact(small_chain[1] / "identify.h5", "ambdesign.identify").systems["model"].C
        assert np.linalg.norm(H @ C @ W) < 1e-10 * np.linalg.norm(C @ W)


def test_fault_scenarios(tmp_path, small_chain):
    faults1 = [{"channel": 1, "tones_hz": [4.0, 13.0], "amplitude_v": [0.2, 0.1]},
               {"channel": 2, "tones_hz": [7.0, 23.0], "amplitude_v": [0.15, 0.1]}]
    sc = [{"kind": "fault", "name": "ideal", "plant": "model", "onset_s": 0.3, "duration_s": 0.8,
           "direct_uio_nrmse_max": 0.01, "direct_uio_expected": "exists", "faults": faults1},
          {"kind": "fault", "name": "robust", "plant": "truth", "onset_s": 0.3, "duration_s": 0.8,
           "gtdf_nrmse_max": 0.2, "gtdf_better_than_direct": True, "faults": faults1},
          {"kind": "healthy", "name": "healthy", "duration_s": 1.0}]
    rp = write_recipe(tmp_path / "f.yaml", dict(SMALL, verify={"scenarios": sc}))
    shutil.copytree(small_chain[1], tmp_path / "a")
    r = runner.invoke(app, ["verify", str(rp), "--out", str(tmp_path / "a")])
    rep = json.loads((tmp_path / "a" / "verify.json").read_text())
    assert r.exit_code == 0, json.dumps(rep, indent=1)[:3000]
    ideal = rep["scenarios"]["ideal"]["metrics"]
    assert ideal["direct_uio_nrmse_ch1"] < 1e-6  # exact up to round-off on its own model
    rob = rep["scenarios"]["robust"]["metrics"]
    assert rob["gtdf_nrmse_ch1"] < 0.2 < rob["direct_uio_nrmse_ch1"]
    assert [rob[f"fired_{i}"] for i in range(1, 5)] == [1, 1, 0, 0]
    for f in ("ideal", "robust", "healthy"):
        assert (tmp_path / "a" / "figures" / f"verify_{f}.png").is_file()


def test_bad_gtdf_weights_exit_2(tmp_path, small_chain):
    rp = write_recipe(tmp_path / "b.yaml", dict(SMALL, detect={"gtdf": {"gamma": 1e-5, "q": 1e-4}}))
    shutil.copytree(small_chain[1], tmp_path / "a")
    r = runner.invoke(app, ["detect", str(rp), "--out", str(tmp_path / "a"), "--force"])
    assert r.exit_code == 2 and "detect.gtdf.q" in r.output
