"""amb deploy takes the decision's residual canceller (speed-tracking notches and DC tracker) from
detect.h5, which records it from version 2 on (gap left by issue 18: it used to come from
``--recipe``, or silently from the recipe defaults without it).  A chain designed with
non-default notch settings deploys its own notch lines without a recipe; a detect.h5 of an
older ambdesign is refused (exit 2, re-run amb detect); a recipe that disagrees is refused
(exit 2), never an override."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest
import yaml

from ambdesign import contracts, pipeline
from ambdesign.artefacts import AFCArtefact, DetectArtefact, InvertArtefact
from ambdesign.deploy.cli import deploy_command
from ambdesign.detect.notch import canceller_lines
from ambdesign.errors import ArtefactError
from ambdesign.recipe import load_recipe
from bad_inputs import amb

#: non-default detect.decision notch settings (defaults: [1, 2], 10 Hz, 0.5 Hz)
OTHER = {"notch_harmonics": [1, 3], "notch_bandwidth_hz": 6.0, "notch_dc_bandwidth_hz": 0.25}


def _rerecord(d):
    """invert.h5 and afc.h5 written again, the same content, recording the files now beside them
    (their own content does not depend on detect.h5's notch record: the test checks the bank
    they read is unchanged)."""
    for cls in (InvertArtefact, AFCArtefact):
        art = cls.read(d / cls.FILENAME, force=True)
        st = contracts.BY_NAME[cls.STAGE]
        art.write(d, recipe_sha256=art.header.recipe_sha256, inputs={k: d / contracts.BY_NAME[k].filename
                                                                     for k in st.inputs})


@pytest.fixture(scope="module")
def other(stage_chain, tmp_path_factory):
    """The small chain with detect re-run by the detect stage on a recipe with the notch settings
    OTHER; returns (default recipe, other recipe, folder, the original detect.h5)."""
    rp, out = stage_chain("afc")
    root = tmp_path_factory.mktemp("deploy_record")
    d = root / "out"
    shutil.copytree(out, d)
    data = yaml.safe_load(rp.read_text())
    data.setdefault("detect", {}).setdefault("decision", {}).update(OTHER)
    rp2 = root / "other.yaml"
    rp2.write_text(yaml.safe_dump(data, sort_keys=False))
    pipeline.run_stage(contracts.BY_NAME["detect"], load_recipe(rp2), rp2, d, quiet=True, figures=False)
    _rerecord(d)
    return rp, rp2, d, out / "detect.h5"


def test_detect_records_the_notch_settings(other, stage_chain):
    rp, _, d, orig = other
    a, b = DetectArtefact.read(orig, force=True), DetectArtefact.read(d / "detect.h5")
    assert a.header.schema_version == b.header.schema_version == DetectArtefact.VERSION == 2
    dec = load_recipe(rp).detect.decision  # the small recipe: the defaults (B and f_c auto: the rules' values)
    assert dec.notch_bandwidth_hz == dec.notch_dc_bandwidth_hz == "auto"
    assert a.metrics["notch_bandwidth_rule"] == "speed_ramp_tracking"
    assert a.notch_settings() == {**{k: getattr(dec, k) for k in DetectArtefact.NOTCH_KEYS},
                                  "notch_bandwidth_hz": a.metrics["notch_bandwidth_hz"],
                                  "notch_dc_bandwidth_hz": a.metrics["notch_dc_bandwidth_hz"]}
    assert b.notch_settings() == OTHER
    # the notches act only spinning: the bank, the standstill thresholds and the FRD floor are the same, to the bit
    # (eps_i is the larger of the floor and the healthy part over the record's speeds, spinning included: where a
    # spinning healthy part sets it, the notch settings move it, as OTHER's 500 Hz part on the small chain's channel 1)
    for i in a.residual:
        assert all(np.array_equal(getattr(a.residual[i], m), getattr(b.residual[i], m)) for m in "ABCD")
    by_speed = [np.reshape(x.metrics["threshold_by_speed"], (len(x.metrics["threshold_record_speeds_hz"]), -1))
                for x in (a, b)]
    assert a.metrics["threshold_record_speeds_hz"][0] == 0.0 and np.array_equal(by_speed[0][0], by_speed[1][0])
    assert np.array_equal(a.metrics["threshold_model_error_part"], b.metrics["threshold_model_error_part"])
    floor = [np.array(x.metrics["threshold_set_by"].split(",")) == "frd_leak" for x in (a, b)]
    assert np.array_equal(a.threshold[floor[0] & floor[1]], b.threshold[floor[0] & floor[1]])
    assert np.array_equal(a.u0, b.u0)


def test_other_notches_deploy_without_recipe(other, tmp_path):
    _, rp2, d, _ = other
    out = deploy_command(d, tmp_path / "src")
    text = (out / "amb_controller.c").read_text()
    # amb_info()'s string literal (C escapes \" and \\ are JSON's): what the library reports
    lit = re.search(r'const char \*amb_info\(void\)\s*\{\s*return "((?:[^"\\]|\\.)*)";', text).group(1)
    info = json.loads(json.loads(f'"{lit}"'))
    dt = info["dt_s"]
    h, mu = canceller_lines(OTHER["notch_harmonics"], OTHER["notch_bandwidth_hz"], dt, OTHER["notch_dc_bandwidth_hz"])
    assert info["residual_notch"]["harmonics"] == list(h) == [0.0, 1.0, 3.0]  # the DC tracker, 1x, 3x
    assert info["residual_notch"]["mu"] == list(mu)
    assert mu == pytest.approx([np.pi * 0.25 * dt, np.pi * 6.0 * dt, np.pi * 6.0 * dt], rel=1e-15)
    assert info["residual_notch"]["source"].startswith("detect.h5: ")
    assert "notch_harmonics [1, 3], notch_bandwidth_hz 6, notch_dc_bandwidth_hz 0.25" in info["residual_notch"]["source"]
    # the recipe it was made from agrees: the same library, byte for byte
    out2 = deploy_command(d, tmp_path / "src2", recipe=rp2)
    assert (out2 / "amb_controller.c").read_text() == text


def test_disagreeing_recipe_is_a_user_error(other, tmp_path):
    rp, _, d, _ = other
    amb("deploy", d, "--out", tmp_path / "o", "--recipe", rp, code=2,
        says=("detect.decision.notch_harmonics = [1, 2]", "notch_harmonics = [1, 3]", "detect.h5", str(rp)))
    assert not (tmp_path / "o").exists()
    # the notch keys agree but another detect.decision key does not: the artefacts are not that recipe's
    data = yaml.safe_load(rp.read_text())
    data.setdefault("detect", {}).setdefault("decision", {}).update(OTHER, alarm_level=0.6)
    rp3 = tmp_path / "other_alarm.yaml"
    rp3.write_text(yaml.safe_dump(data, sort_keys=False))
    amb("deploy", d, "--out", tmp_path / "o", "--recipe", rp3, code=2,
        says=("detect.h5: stale or from another recipe", "detect, plant, dt_s", str(rp3)))
    assert not (tmp_path / "o").exists()


def test_older_detect_is_refused(stage_chain, tmp_path, monkeypatch):
    """A chain whose detect.h5 was written by ambdesign's version 1 (no notch record, every
    artefact consistent with it): exit 2, re-run amb detect; never the recipe defaults."""
    rp, out = stage_chain("afc")
    d = tmp_path / "out"
    shutil.copytree(out, d)
    art = DetectArtefact.read(d / "detect.h5")
    art.notch_harmonics = art.notch_bandwidth_hz = art.notch_dc_bandwidth_hz = None
    with monkeypatch.context() as m:
        m.setattr(DetectArtefact, "VERSION", 1)
        art.write(d, recipe_sha256=art.header.recipe_sha256,
                  inputs={k: d / contracts.BY_NAME[k].filename for k in contracts.BY_NAME["detect"].inputs})
    _rerecord(d)
    old = DetectArtefact.read(d / "detect.h5")
    assert old.header.schema_version == 1 and old.notch_harmonics is None
    with pytest.raises(ArtefactError, match="re-run amb detect"):
        old.notch_settings()
    for extra in ((), ("--recipe", rp)):
        amb("deploy", d, "--out", tmp_path / "o", *extra, code=2, says=("detect.h5", "re-run amb detect"))
    assert not (tmp_path / "o").exists()
