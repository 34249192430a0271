"""Bad and stale artefacts: damaged files refused by ``amb show`` and by the stage that reads them
(a flipped byte inside a dataset included), inputs made from another recipe or changed since,
and what must *not* count as stale (a byte-identical re-run).  Uses the session's small chain
(tests/conftest.py); every refusal here happens before any computation."""

import json
import shutil

import h5py
import numpy as np
import pytest

from ambdesign import artefact as h5layer
from ambdesign import contracts, pipeline
from ambdesign.artefacts import PlantArtefact
from ambdesign.errors import ArtefactError, NonFiniteError
from ambdesign.recipe import load_recipe
from bad_inputs import amb, nested, recipe_file
from conftest import SMALL


@pytest.fixture
def chain(stage_chain, tmp_path):
    """A private copy of the small chain up to identify: (recipe, folder)."""
    rp, out = stage_chain("identify")
    d = tmp_path / "out"
    shutil.copytree(out, d)
    return recipe_file(tmp_path, SMALL, "small.yaml"), d


def _flip_byte(path, dataset):
    with h5py.File(path, "r") as f:
        ds = f[dataset]
        off, n = ds.id.get_offset(), ds.id.get_storage_size()
    assert off is not None, "contiguous dataset expected"
    data = bytearray(path.read_bytes())
    data[off + n // 2] ^= 0x5A
    path.write_bytes(bytes(data))


def _edit(fn):
    def apply(path):
        with h5py.File(path, "r+") as f:
            fn(f)
    return apply


def _set_item(name, index, value):
    def fn(f):
        f[name][index] = value
    return _edit(fn)


def _attr(name, value, where="/"):
    def fn(f):
        if value is None:
            del f[where].attrs[name]
        else:
            f[where].attrs[name] = value
    return _edit(fn)


def _replace(name, make):
    def fn(f):
        del f[name]
        make(f, name)
    return _edit(fn)


DAMAGE = {
    "flipped_byte_in_model_A": (lambda p: _flip_byte(p, "systems/model/A"), "checksum"),
    "edited_model_A": (_set_item("systems/model/A", (0, 0), 1.0094), "checksum"),
    "edited_metric": (_edit(lambda f: f["metrics/n_states"].write_direct(np.array(99, dtype=np.int64))), "checksum"),
    "edited_frd": (_set_item("frd/freq_hz", 0, 11.0), "checksum"),
    "nan_in_system": (_set_item("systems/model/B", (0, 0), np.nan), "NaN"),
    "truncated": (lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]), "not a readable HDF5"),
    "empty_file": (lambda p: p.write_bytes(b""), "not a readable HDF5"),
    "text_file": (lambda p: p.write_text("model: 42\n"), "not a readable HDF5"),
    "png_bytes": (lambda p: p.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 200), "not a readable HDF5"),
    "schema_removed": (_attr("schema", None), "no 'schema' attribute"),
    "schema_unknown": (_attr("schema", "ambdesign.nonsense"), "unknown schema"),
    "version_newer": (_attr("schema_version", 99), "newer"),
    "version_zero": (_attr("schema_version", 0), "invalid schema_version"),
    "version_string": (_attr("schema_version", "one"), "unreadable"),
    "recipe_hash_removed": (_attr("recipe_sha256", None), "missing root attribute"),
    "metric_is_group": (_replace("metrics/n_states", lambda f, n: f.create_group(n)), "is a group"),
    "system_is_dataset": (_replace("systems/model", lambda f, n: f.create_dataset(n, data=1.0)), "is a dataset"),
    "system_lacks_D": (_edit(lambda f: f["systems/model"].__delitem__("D")), "lacks dataset"),
    "system_dt_string": (_attr("dt", "fast", "systems/model"), "dt"),
    "not_an_artefact": (lambda p: h5py.File(p, "w").close(), "no 'schema' attribute"),
}


@pytest.mark.parametrize("case", sorted(DAMAGE))
def test_damaged_artefact_refused_by_show(chain, case):
    _, out = chain
    p = out / "identify.h5"
    fn, says = DAMAGE[case]
    fn(p)
    amb("show", p, code=2, says=(str(p), says))


@pytest.mark.parametrize("case", ["flipped_byte_in_model_A", "edited_model_A", "truncated", "schema_removed"])
def test_damaged_input_refused_by_the_next_stage(chain, case):
    rp, out = chain
    DAMAGE[case][0](out / "identify.h5")
    amb("stabilise", rp, "--out", out, code=2, says="identify.h5")
    assert not (out / "stabilise.h5").exists()


def test_show_missing_and_folder(chain, tmp_path):
    amb("show", tmp_path / "none.h5", code=2, says="not found")
    amb("show", tmp_path, code=2, says="not found")


def test_wrong_artefact_in_place(chain):
    rp, out = chain
    shutil.copy(out / "plant.h5", out / "identify.h5")
    amb("stabilise", rp, "--out", out, code=2, says="expected 'ambdesign.identify'")


def test_missing_input_artefact(tmp_path):
    rp = recipe_file(tmp_path, SMALL)
    amb("stabilise", rp, "--out", tmp_path / "empty", code=2, says=("missing input artefact", "amb identify"))


# ------------------------------------------------------------------ stale --------------------
STALE = {
    "identify_after_noise_changed": ("identify", "plant.sensors.noise_std_um", 0.2, "amb plant"),
    "identify_after_prbs_amplitude": ("identify", "experiment.prbs.amplitude_v", 0.2, "amb plant"),
    "stabilise_after_arx_order": ("stabilise", "identify.na", 12, "amb identify"),
    "stabilise_after_frd_band": ("stabilise", "identify.frd_band_hz", [20.0, 2500.0], "amb identify"),
}


@pytest.mark.parametrize("case", sorted(STALE))
def test_input_made_from_another_recipe(chain, tmp_path, case):
    stage, key, value, says = STALE[case]
    _, out = chain
    rp = recipe_file(tmp_path, nested(SMALL, key, value), "changed.yaml")
    amb(stage, rp, "--out", out, code=2, says=("stale", says, "--force"))


def test_verify_inputs_stale_after_gate_tightened(stage_chain, tmp_path):
    """The issue's case: stabilise.sensitivity_gate_db tightened after stabilise ran."""
    _, src = stage_chain("stabilise")
    out = tmp_path / "o"
    shutil.copytree(src, out)
    rp = recipe_file(tmp_path, nested(SMALL, "stabilise.sensitivity_gate_db", 9.0))
    amb("detect", rp, "--out", out, code=2, says=("stabilise.h5", "stale", "amb stabilise"))


def test_input_changed_on_disk(chain):
    rp, out = chain
    a = PlantArtefact.read(out / "plant.h5")  # plant.h5 rewritten with other content, as a re-run would
    with h5py.File(out / "plant.h5") as f:
        rh = f.attrs["recipe_sha256"]
    a.metrics = dict(a.metrics, note_touched=1.0)
    a.write(out, recipe_sha256=rh, inputs={})
    amb("stabilise", rp, "--out", out, code=2, says=("identify.h5", "stale", "plant"))
    pipeline.check_inputs(contracts.BY_NAME["stabilise"], load_recipe(rp), out, force=True)  # --force accepts it


@pytest.mark.parametrize("where", ["root", "system", "dataset"])
def test_edited_attribute_refused(chain, tmp_path, where):
    """An attribute edited after the write (a root attribute, a system's dt, a dataset's unit) changes
    what the artefact says without touching a dataset: refused on read, naming the file."""
    rp, out = chain
    p = tmp_path / "plant.h5"
    shutil.copy(out / "plant.h5", p)
    with h5py.File(p, "a") as f:
        if where == "root":
            f.attrs["note"] = "touched"
        elif where == "system":
            g = f["systems"][next(iter(f["systems"]))]
            g.attrs["dt"] = 2 * float(g.attrs["dt"])
        else:
            f["metrics"][next(iter(f["metrics"]))].attrs["unit"] = "furlong"
    with pytest.raises(ArtefactError, match=r"plant.h5: its content .* changed after it was written"):
        PlantArtefact.read(p)


def test_identical_rerun_keeps_downstream_current(chain):
    """Rewriting plant.h5 with the same content (a new created_utc) leaves identify up to date."""
    rp, out = chain
    r = load_recipe(rp)
    st = contracts.BY_NAME["identify"]
    ctx = pipeline.context(st, r, rp, out, False, quiet=True)
    assert pipeline.up_to_date(st, ctx)[0]
    before = (out / "plant.h5").read_bytes()
    a = PlantArtefact.read(out / "plant.h5")
    with h5py.File(out / "plant.h5") as f:
        rh = f.attrs["recipe_sha256"]
    a.metrics = dict(a.metrics)
    import time

    time.sleep(1.1)
    a.write(out, recipe_sha256=rh, inputs={})
    assert (out / "plant.h5").read_bytes() != before  # other bytes (time stamp) ...
    assert pipeline.up_to_date(st, ctx) == (True, "up to date")  # ... same content


def test_plant_file_contents_enter_the_key(tmp_path):
    A = np.diag([0.5, 0.6])
    np.savez(tmp_path / "p.npz", A=A, B=np.ones((2, 4)), C=np.ones((4, 2)), D=np.zeros((4, 4)), dt=1e-4)
    rp = recipe_file(tmp_path, dict(SMALL, plant={"source": "file", "path": "p.npz"}, verify={"scenarios": []}))
    st = contracts.BY_NAME["plant"]
    h0 = st.recipe_hash(load_recipe(rp))
    np.savez(tmp_path / "p.npz", A=A, B=2 * np.ones((2, 4)), C=np.ones((4, 2)), D=np.zeros((4, 4)), dt=1e-4)
    h1 = st.recipe_hash(load_recipe(rp))
    assert h1 != h0  # doubling B re-runs the plant stage
    (tmp_path / "sub").mkdir()
    shutil.copy(tmp_path / "p.npz", tmp_path / "sub" / "q.npz")
    rp2 = recipe_file(tmp_path, dict(SMALL, plant={"source": "file", "path": "sub/q.npz"}, verify={"scenarios": []}),
                      "moved.yaml")
    assert st.recipe_hash(load_recipe(rp2)) == h1  # the same contents elsewhere: the same key
    assert contracts.BY_NAME["identify"].recipe_hash(load_recipe(rp)) == contracts.BY_NAME["identify"].recipe_hash(
        load_recipe(rp2))


def test_input_replaced_while_the_stage_runs(tmp_path):
    p = tmp_path / "rec.csv"
    p.write_text("a\n1\n")
    expected = {str(p): h5layer.sha256_file(p)}
    p.write_text("a\n2\n")  # replaced after the key was computed
    with h5layer.read_session(expected=expected):
        with pytest.raises(ArtefactError, match="changed while the stage ran"):
            h5layer.read_bytes(p)


def test_inputs_recorded_as_read(tmp_path):
    """The digest recorded for an input is that of what was read, not of the file at write time."""
    sysm = h5layer.System.from_matrices(np.eye(1), np.eye(1), np.eye(1), np.zeros((1, 1)), 1e-4, ["u"], ["y"])
    src = h5layer.write_artefact(tmp_path / "plant.h5", "ambdesign.plant", recipe_sha256="a", systems={"G": sysm})
    with h5layer.read_session():
        read = h5layer.read_artefact(src)
        h5layer.write_artefact(src, "ambdesign.plant", recipe_sha256="b", systems={"G": sysm})  # replaced meanwhile
        out = h5layer.write_artefact(tmp_path / "identify.h5", "ambdesign.identify", recipe_sha256="c",
                                     inputs={"plant": src})
    rec = h5layer.read_artefact(out).inputs["plant"]
    assert rec == read.digest and rec != h5layer.content_digest(src)
    files = json.loads(h5layer.read_artefact(out).attrs["files_read"])
    assert files[str(src.resolve())] == read.digest
    with pytest.raises(ArtefactError, match="stale"):
        h5layer.read_artefact(out, expected_inputs={"plant": src})


def _nan_stage(ctx):
    return h5layer.write_artefact(ctx.out_dir / "plant.h5", "ambdesign.plant", recipe_sha256=ctx.recipe_hash,
                                  metrics={"prbs_y_rms_um": float("nan")})


def test_non_finite_metric_names_file_and_recipe_fields(tmp_path):
    rp = recipe_file(tmp_path, SMALL)
    st = contracts.Stage("plant", (), ("plant", "experiment", "dt_s"), PlantArtefact, "test_bad_inputs_artefacts:_nan_stage",
                         "test")
    with pytest.raises(NonFiniteError) as e:
        pipeline.run_stage(st, load_recipe(rp), rp, tmp_path / "o", quiet=True)
    msg = str(e.value)
    for s in ("plant.h5", "metric prbs_y_rms_um", "NaN", "plant, experiment, dt_s", str(rp), "unchanged"):
        assert s in msg, msg
    assert [p.name for p in (tmp_path / "o").iterdir()] == []


def test_internal_error_exit_3_with_log(tmp_path, monkeypatch, capsys):
    from ambdesign.runtime import safety_net

    monkeypatch.setenv("AMB_LOG_DIR", str(tmp_path))
    with pytest.raises(SystemExit) as e, safety_net():
        raise RuntimeError("boom")
    assert e.value.code == 3
    err = capsys.readouterr().err
    assert "internal error" in err and "Traceback" not in err and str(tmp_path) in err
    log = next(tmp_path.glob("amb-*.log")).read_text()
    assert "Traceback" in log and "boom" in log
