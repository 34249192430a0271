"""``amb export`` keeps channel names, units, dt as a scalar and the controller's sign
convention (issue 16, item 5); weights_json is real JSON; the JSON export has the datasets."""

import json
import shutil

import numpy as np
import pytest
import scipy.io

from ambdesign.artefacts import StabiliseArtefact
from ambdesign.export import export_artefact


@pytest.fixture(scope="module")
def stab(stage_chain, tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    shutil.copy(stage_chain("stabilise")[1] / "stabilise.h5", d / "stabilise.h5")
    return d / "stabilise.h5", StabiliseArtefact.read(d / "stabilise.h5", force=True)


def test_weights_json_is_json(stab):
    w = json.loads(stab[1].weights_json)
    assert set(w) >= {"q_y", "q_i", "r_u"} and len(w["r_u"]) == 4


def test_mat_keeps_names_units_dt_and_convention(stab):
    path, art = stab
    m = scipy.io.loadmat(export_artefact(path, "mat"), squeeze_me=True, simplify_cells=True)
    K = m["lqgi"]
    np.testing.assert_array_equal(K["A"], art.lqgi.A)
    assert np.ndim(K["Ts"]) == 0 and K["Ts"] == art.lqgi.dt
    assert list(K["InputName"]) == art.lqgi.input_names and list(K["OutputUnit"]) == art.lqgi.output_units
    assert np.ndim(m["lqgi_dt"]) == 0
    assert m["attr_controller_convention"] == art.controller_convention
    assert list(m["lqgi_input_units"]) == art.lqgi.input_units
    np.testing.assert_array_equal(m["lqgi_A"], art.lqgi.A)  # the flat names of before still there


def test_npz_keeps_names_units_dt_and_convention_without_pickle(stab):
    path, art = stab
    z = np.load(export_artefact(path, "npz"), allow_pickle=False)
    assert z["lqgi_dt"].shape == () and float(z["lqgi_dt"]) == art.lqgi.dt
    assert z["lqgi_input_names"].tolist() == art.lqgi.input_names
    assert z["lqgi_output_units"].tolist() == art.lqgi.output_units
    assert str(z["attr_controller_convention"]) == art.controller_convention
    assert json.loads(str(z["lqgi_weights_json"])) == json.loads(art.weights_json)


def test_json_has_datasets_gates_and_parsed_text(stab):
    path, art = stab
    j = json.loads(export_artefact(path, "json").read_text())
    assert j["schema"] == "ambdesign.stabilise"
    assert j["attrs"]["controller_convention"] == art.controller_convention
    assert set(j["gates"]) == set(art.gates) and "libraries" in j and j["header"]["recipe_sha256"]
    np.testing.assert_allclose(j["datasets"]["lqgi/K0"], art.lqgi_gains["K0"])
    assert j["datasets"]["lqgi/weights_json"] == json.loads(art.weights_json)
    assert j["datasets"]["candidate_columns"] == art.candidate_columns
    assert j["systems"]["lqgi"]["input_units"] == art.lqgi.input_units


def _strict(text: str):
    """json.loads that refuses NaN / Infinity (what a browser's or jq's parser does)."""
    return json.loads(text, parse_constant=lambda c: pytest.fail(f"not strict JSON: {c}"))


def test_json_of_infinite_gate_is_strict_and_keeps_the_run_report(tmp_path):
    """A verify.h5 with an infinite gate value (a rotor that never lifted) and a not-applicable
    metric: the JSON export (was exit 3) and ``amb show --json`` are strict JSON, and the export's
    default name does not replace the run's verify.json."""
    from typer.testing import CliRunner

    from ambdesign.artefacts import VerifyArtefact
    from ambdesign.cli import app
    from ambdesign.gates import Gate, GateBook

    VerifyArtefact(metrics={"a": 1.0, "b": None}, passed=False,
                   gates=GateBook({"x": Gate(np.inf, 1.0, "<"), "y": Gate(np.nan, 1.0, "<")})).write(
        tmp_path, recipe_sha256="r")
    (tmp_path / "verify.json").write_text('{"passed": false}')
    r = CliRunner().invoke(app, ["export", str(tmp_path / "verify.h5"), "--format", "json"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "verify.json").read_text() == '{"passed": false}'
    ex = _strict((tmp_path / "verify_export.json").read_text())
    assert ex["gates"]["x"]["value"] == "inf" and ex["gates"]["y"]["value"] is None
    assert ex["not_applicable"] == ["b"] and "b" not in ex["metrics"]
    sh = _strict(CliRunner().invoke(app, ["show", str(tmp_path / "verify.h5"), "--json"]).stdout)
    assert sh["gates"]["x"]["value"] == "inf" and sh["not_applicable"] == ["b"]
    (tmp_path / "other").mkdir()  # -o a folder: the same name
    assert export_artefact(tmp_path / "verify.h5", "json", tmp_path / "other").name == "verify_export.json"
