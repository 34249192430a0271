"""The detect stage's estimator choice, Fig. 4.5 and R_i on the small recipe's chain (issue 18)."""

import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from ambdesign.artefacts import DetectArtefact
from ambdesign.cli import app
from conftest import SMALL, write_recipe

runner = CliRunner()


@pytest.fixture(scope="module")
def detect_dir(stage_chain):
    return stage_chain("detect")[1]


def test_auto_records_the_choice_and_its_reason(detect_dir):
    art = DetectArtefact.read(detect_dir / "detect.h5", force=True)
    m = art.metrics
    assert m["estimator_rule"] == "auto"
    assert m["estimator_kind"] == ", ".join(["h2_fixed_lag"] * 4) and m["estimator_virtual_uio"] == [0] * 4
    for i in range(1, 5):  # (3.30) fails on the bench: the reason names the failed condition
        assert m[f"estimator_reason_{i}"].startswith("auto: virtual-plant UIO not available")
        assert "undetectable modes" in m[f"estimator_reason_{i}"]
        assert np.asarray(art.gtdf[i]["sigma_min_history"]).shape == (m["algorithm1_iterations"][i - 1] + 1,)
        assert "lambda" not in art.gtdf[i] and "R" not in art.gtdf[i]
    assert "virtual_uio_lambda" in art.not_applicable
    assert m["residual_weighted"] == [0] * 4
    assert (detect_dir / "figures" / "detect_detection_space.png").is_file()


def test_virtual_uio_where_it_does_not_exist_is_a_user_error(tmp_path, detect_dir):
    rp = write_recipe(tmp_path / "v.yaml", dict(SMALL, detect={"estimator": {"kind": "virtual_uio"}}))
    shutil.copytree(detect_dir, tmp_path / "a")
    before = (tmp_path / "a" / "detect.h5").read_bytes()
    r = runner.invoke(app, ["detect", str(rp), "--out", str(tmp_path / "a"), "--force"])
    assert r.exit_code == 2, r.output
    text = " ".join(r.output.split())
    assert str(rp.name) in text and "detect.estimator.kind" in text and "(3.30)" in text and "minimum-phase" in text
    assert (tmp_path / "a" / "detect.h5").read_bytes() == before  # nothing written


def test_residual_weight_scales_a_rank_one_residual_and_its_threshold(tmp_path, detect_dir):
    """R_i on the bench's rank-one projectors: the weighted norm is s_i ||r_i|| with
    s_i = sqrt(u_i^T R_i u_i) (u_i spanning Im H_i), so the thresholds from the same healthy record
    scale by s_i and the decision is the same (eq. 4.21 with a scalar residual)."""
    R = [4.0, 1.0, 0.25, 2.0]
    rp = write_recipe(tmp_path / "w.yaml", dict(SMALL, detect={"decision": {"residual_weight": R}}))
    shutil.copytree(detect_dir, tmp_path / "a")
    r = runner.invoke(app, ["detect", str(rp), "--out", str(tmp_path / "a"), "--force", "--figures", "off"])
    assert r.exit_code == 0, r.output
    w = DetectArtefact.read(tmp_path / "a" / "detect.h5", force=True)
    base = DetectArtefact.read(detect_dir / "detect.h5", force=True)
    assert w.metrics["residual_weighted"] == [1] * 4
    for i in range(1, 5):
        U = np.asarray(w.gtdf[i]["U"])
        np.testing.assert_array_equal(w.gtdf[i]["R"], np.diag(R))
        s = float(np.sqrt(U[:, 0] @ np.diag(R) @ U[:, 0]))
        assert w.threshold[i - 1] == pytest.approx(s * base.threshold[i - 1], rel=1e-9)
        np.testing.assert_allclose(w.residual[i].C, s * base.residual[i].C, rtol=1e-12)
    np.testing.assert_allclose(w.metrics["threshold_factor_over_max"], base.metrics["threshold_factor_over_max"])
