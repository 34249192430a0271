"""Artefacts: round trip, atomic writes, and every kind of corruption refused."""

import h5py
import numpy as np
import pytest

from ambdesign import artefact as art
from ambdesign.errors import ArtefactError


def _write(path, **kw):
    sysm = art.System.from_matrices(np.eye(2) * 0.5, np.ones((2, 1)), np.ones((1, 2)), np.zeros((1, 1)), 1e-4,
                                    ["u1"], ["y1"], ["V"], ["um"])
    args = dict(recipe_sha256="abc", metrics={"n_states": 2, "peak_db": 7.5, "poles_hz": [1.0, 2.0], "note": "ok"},
                systems={"G": sysm}, data={"exp/u": np.arange(10.0)})
    args.update(kw)
    return art.write_artefact(path, "ambdesign.plant", **args)


def test_round_trip(tmp_path):
    p = _write(tmp_path / "a.h5")
    a = art.read_artefact(p, "ambdesign.plant", required=["exp/u"], required_systems=["G"])
    assert a.metrics == {"n_states": 2, "peak_db": 7.5, "poles_hz": [1.0, 2.0], "note": "ok"}
    assert isinstance(a.metrics["n_states"], int)
    g = a.systems["G"]
    np.testing.assert_array_equal(g.A, np.eye(2) * 0.5)
    assert (g.dt, g.input_names, g.output_units) == (1e-4, ["u1"], ["um"])
    np.testing.assert_array_equal(a.data["exp/u"], np.arange(10.0))
    for key in ["schema", "schema_version", "created_utc", "ambdesign_version", "recipe_sha256", "inputs", "libraries"]:
        assert key in a.attrs
    assert g.to_control().dt == 1e-4


def test_atomic_write_keeps_old_file_on_failure(tmp_path, monkeypatch):
    p = _write(tmp_path / "a.h5")
    before = p.read_bytes()
    with pytest.raises(ArtefactError):  # NaN in a dataset aborts the write half way
        _write(p, data={"exp/u": np.array([1.0, np.nan])})
    assert p.read_bytes() == before
    assert [f.name for f in tmp_path.iterdir()] == ["a.h5"]  # no temporary left behind


def test_refuses_wrong_schema(tmp_path):
    p = _write(tmp_path / "a.h5")
    with pytest.raises(ArtefactError, match="expected 'ambdesign.verify'"):
        art.read_artefact(p, "ambdesign.verify")


def test_refuses_newer_version(tmp_path):
    p = _write(tmp_path / "a.h5")
    with h5py.File(p, "a") as f:
        f.attrs["schema_version"] = 99
    with pytest.raises(ArtefactError, match="newer"):
        art.read_artefact(p)


def test_refuses_missing_dataset_and_system(tmp_path):
    p = _write(tmp_path / "a.h5")
    with pytest.raises(ArtefactError, match="missing datasets"):
        art.read_artefact(p, required=["exp/y"])
    with pytest.raises(ArtefactError, match="missing systems"):
        art.read_artefact(p, required_systems=["K"])
    with h5py.File(p, "a") as f:
        del f["systems/G/B"]
    with pytest.raises(ArtefactError, match="lacks dataset"):
        art.read_artefact(p)


def test_refuses_nan(tmp_path):
    p = _write(tmp_path / "a.h5")
    with h5py.File(p, "a") as f:
        f["systems/G/A"][0, 0] = np.nan
    with pytest.raises(ArtefactError, match="NaN"):
        art.read_artefact(p)


def test_refuses_truncated_and_non_hdf5(tmp_path):
    p = _write(tmp_path / "a.h5")
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(ArtefactError, match="not a readable HDF5"):
        art.read_artefact(p)
    q = tmp_path / "b.h5"
    q.write_text("plain text")
    with pytest.raises(ArtefactError, match="not a readable HDF5"):
        art.read_artefact(q)
    with pytest.raises(ArtefactError, match="not found"):
        art.read_artefact(tmp_path / "none.h5")


def test_refuses_stale_inputs_unless_forced(tmp_path):
    src = _write(tmp_path / "plant.h5")
    p = _write(tmp_path / "a.h5", inputs={"plant": src})
    art.read_artefact(p, expected_inputs={"plant": src})
    _write(src, recipe_sha256="changed")
    with pytest.raises(ArtefactError, match="stale"):
        art.read_artefact(p, expected_inputs={"plant": src})
    art.read_artefact(p, expected_inputs={"plant": src}, force=True)
