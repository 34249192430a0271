"""Issue 16: a value that does not apply is absent (a scalar metric, named in the artefact's
``not_applicable``) or NaN (an entry of a declared dataset), never -1.0 or 1e300; the HDF5 layer
accepts NaN only where an artefact class declares it; every reader says "n/a"."""

import importlib.util
import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from ambdesign import contracts
from ambdesign.artefact import NAN_ATTR, read_artefact, write_artefact
from ambdesign.artefacts import AFCArtefact, InvertArtefact, VerifyArtefact, metric_or_na
from ambdesign.cli import app
from ambdesign.errors import ArtefactError, NonFiniteError
from ambdesign.gates import Gate as StageGate
from ambdesign.invert.design import TABLE_COLUMNS, InversionOptions, design_inversions
from ambdesign.recipe import load_recipe
from ambdesign.verify.result import Gate, ScenarioResult

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("metric_table", ROOT / "tools" / "metric_table.py")
mt = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mt)
runner = CliRunner()
# one xdist worker runs the module (``make test`` distributes with --dist loadgroup): na_run is built once
pytestmark = pytest.mark.xdist_group("not_applicable")


def _no_minus_one(art):
    """No metric and no float dataset of a typed artefact holds the old -1 / 1e300 markers."""
    for k, v in art.metrics.items():
        if isinstance(v, str):  # a rule's name (e.g. dobc_schedule_rule): never a number's marker
            assert v.strip() not in ("-1", "-1.0", "1e300", "nan"), k
            continue
        assert not np.any(np.isin(np.asarray(v, float), [-1.0, 1e300])), k


# ------------------------------------------------------------------ the HDF5 layer -------------
def test_nan_only_in_declared_datasets(tmp_path):
    p = tmp_path / "a.h5"
    v = np.array([1.0, np.nan, 3.0])
    write_artefact(p, "ambdesign.invert", recipe_sha256="x", data={"table": v, "delays": np.array([1])},
                   nan_allowed={"table"})
    with h5py.File(p, "r") as f:
        assert f["table"].attrs[NAN_ATTR] == "not applicable" and NAN_ATTR not in f["delays"].attrs
    raw = read_artefact(p)
    assert np.array_equal(raw.data["table"], v, equal_nan=True) and raw.nan_allowed == {"table"}
    with pytest.raises(NonFiniteError, match="Inf"):  # declared NaN still refuses Inf
        write_artefact(tmp_path / "b.h5", "ambdesign.invert", recipe_sha256="x", data={"table": np.array([np.inf])},
                       nan_allowed={"table"})
    with pytest.raises(NonFiniteError, match="NaN"):  # undeclared: refused as before
        write_artefact(tmp_path / "c.h5", "ambdesign.invert", recipe_sha256="x", data={"delays": v})
    with pytest.raises(NonFiniteError, match="metric"):  # metrics never hold NaN: absent instead
        write_artefact(tmp_path / "d.h5", "ambdesign.invert", recipe_sha256="x", metrics={"m": np.nan})
    with h5py.File(p, "r+") as f:  # the mark is what allows NaN: without it the read refuses
        del f["table"].attrs[NAN_ATTR]
    with pytest.raises(ArtefactError, match="NaN"):
        read_artefact(p)


def test_none_metric_is_absent_and_listed(tmp_path):
    VerifyArtefact(metrics={"a": 1.0, "b": None}, passed=True).write(tmp_path, recipe_sha256="x")
    art = VerifyArtefact.read(tmp_path / "verify.h5")
    assert art.metrics == {"a": 1.0} and art.not_applicable == ["b"]
    assert [metric_or_na(x) for x in (2, np.nan, np.inf, None)] == [2.0, None, None, None]


# ------------------------------------------------------------------ invert ---------------------
def test_invert_without_a_solution_writes_no_minus_one(tmp_path):
    """A delay too short for a causal low-pass reference has no H-infinity solution: its error
    metrics are absent (listed not applicable), its table row NaN, delays_y absent."""
    from ambdesign.stages import invert as st

    dt = 1e-4
    mp = (0.5 * np.eye(4), np.eye(4), np.eye(4), np.zeros((4, 4)), dt)
    opt = InversionOptions(reference="lowpass", hinf_eps=1e-6, hinf_eps_config2=1e-2, highpass_corner_hz=2.0,
                           lowpass_cutoff_hz=1500.0, lowpass_taps=9, bisection_rtol=1e-4, reduce_tolerance=0.01,
                           h2_eps=1e-5, recheck_points=2000)
    des = design_inversions({1: mp, 2: mp}, [3], opt)
    assert np.isinf(des.rows[(1, 3)]["hinf_norm"]) and not [k for k in des.filters if k[0] == 1]  # the case
    spec = SimpleNamespace(configuration=1, method="hinf", delays=[3], reference="lowpass")
    m = st._metrics(spec, des)
    for k in ("fr_hinf_error_d3", "fr_hinf_error_db_d3", "fr_bound_d3"):
        assert m[k] is None, k
    InvertArtefact(metrics=m, configuration=1, method="hinf", problem="test", table=des.table(),
                   table_columns=list(TABLE_COLUMNS), delays=np.array([], int), delays_y=None).write(
        tmp_path, recipe_sha256="x")
    art = InvertArtefact.read(tmp_path / "invert.h5")
    assert "fr_hinf_error_d3" not in art.metrics and "fr_hinf_error_d3" in art.not_applicable
    assert np.isnan(art.table[0, TABLE_COLUMNS.index("hinf_norm")]) and art.delays_y is None
    _no_minus_one(art)
    out = runner.invoke(app, ["show", str(tmp_path / "invert.h5")]).output
    assert "fr_hinf_error_d3: n/a" in out and "-1" not in out.split("metrics:")[1]
    js = json.loads(runner.invoke(app, ["show", str(tmp_path / "invert.h5"), "--json"]).output)
    assert "fr_hinf_error_d3" in js["not_applicable"] and "fr_hinf_error_d3" not in js["metrics"]
    runner.invoke(app, ["export", str(tmp_path / "invert.h5"), "--format", "json"])
    ex = json.loads((tmp_path / "invert.json").read_text())  # strict JSON: NaN entries as null
    assert ex["datasets"]["table"][0][TABLE_COLUMNS.index("hinf_norm")] is None
    assert "fr_hinf_error_d3" in ex["not_applicable"]


def test_small_chain_invert_and_afc(small_chain):
    """Configuration 2 of the small chain has no H-infinity optimum (zeros on the unit circle):
    its table rows are NaN there; objective u: no delays_y; nothing is -1."""
    inv = InvertArtefact.read(small_chain[1] / "invert.h5", force=True)
    assert inv.metrics["config2_unit_circle_zero"] == 1
    c = TABLE_COLUMNS.index("hinf_norm")
    rows2 = inv.table[:, TABLE_COLUMNS.index("config")] == 2
    assert np.all(np.isnan(inv.table[rows2, c])) and np.all(np.isfinite(inv.table[~rows2, c]))
    assert not np.any(inv.table == -1.0) and inv.delays_y is None
    _no_minus_one(inv)
    afc = AFCArtefact.read(small_chain[1] / "afc.h5", force=True)
    _no_minus_one(afc)
    for k in ("mu_bar_by_speed", "table"):
        assert not np.any(np.asarray(afc.curves[k]) == -1.0), k
    assert ("chirp_printed_divergence_hz" in afc.metrics) != ("chirp_printed_divergence_hz" in afc.not_applicable)


# ------------------------------------------------------------------ afc ------------------------
def test_afc_reads_an_absent_invert_error_as_not_applicable(small_chain, tmp_path):
    """invert.h5 without ||E||_inf of an F_R: the afc stage reads NaN, records no Remark 6 gate
    for it and writes the metric as not applicable (it used to read -1 and pass the gate)."""
    from ambdesign.stages import afc as st

    d = tmp_path / "run"
    shutil.copytree(small_chain[1], d)
    inv = InvertArtefact.read(d / "invert.h5", force=True)
    dd = int(inv.delays[-1])
    with h5py.File(d / "invert.h5") as f:
        rh = f.attrs["recipe_sha256"]
    inv.metrics = {k: v for k, v in inv.metrics.items() if k != InvertArtefact.error_metric(dd)}
    inv.write(d, recipe_sha256=rh, inputs={s: d / f"{s}.h5" for s in ("stabilise", "identify")})
    recipe = load_recipe(small_chain[0])
    ctx = SimpleNamespace(recipe=recipe, input_files={s: d / f"{s}.h5" for s in ("stabilise", "invert", "identify")})
    inp = st._read_inputs(ctx)
    assert np.isnan(inp.fr_error[dd]) and all(np.isfinite(v) for k, v in inp.fr_error.items() if k != dd)
    des = SimpleNamespace(speeds_hz=np.array([10.0, 100.0]), d=dd, single=SimpleNamespace(
        p_worst=0.9, mu=0.01, table=[(dd, 0.01, 0.9, 0.05)]), double=SimpleNamespace(p_worst=0.95))
    chk = SimpleNamespace(corollary4=np.array([0.1, 0.2]))
    assert "remark6_error_norm" not in st._gates(recipe.afc, des, chk, inp.fr_error[dd], 100.0)
    assert st._gates(recipe.afc, des, chk, 0.5, 100.0)["remark6_error_norm"].passed
    assert metric_or_na(inp.fr_error[dd]) is None


# ------------------------------------------------------------------ verify ---------------------
def _verify_run(small_chain, tmp_path) -> Path:
    """A copy of the small chain whose verify.h5 / verify.json are rewritten by the verify stage's
    own writer from results with a not-applicable metric and an infinite gate value."""
    from ambdesign.stages import verify as st

    d = tmp_path / "run"
    shutil.copytree(small_chain[1], d)
    old = VerifyArtefact.read(d / "verify.h5", force=True)
    res = [ScenarioResult("never", {"lifted": Gate(np.inf, 1.0, "<", "um"), "ok": Gate(0.5, 1.0, "<")},
                          {"activation_delay_s_1": None, "peak_um": 2.0}, {"t": np.arange(3.0)})]
    ctx = SimpleNamespace(recipe=load_recipe(small_chain[0]), recipe_path=small_chain[0], out_dir=d,
                          recipe_hash=old.header.recipe_sha256,
                          input_files={s: d / f"{s}.h5" for s in contracts.BY_NAME["verify"].inputs})
    st._write(ctx, res)
    return d


@pytest.fixture(scope="module")
def na_run(small_chain, tmp_path_factory) -> Path:
    """:func:`_verify_run` once for the module (the tests below only read it; what they write goes
    to their own tmp_path).  Under xdist the module is one group (``pytestmark``), so one worker
    builds it."""
    return _verify_run(small_chain, tmp_path_factory.mktemp("na"))


def test_verify_writes_not_applicable_as_absent(na_run):
    d = na_run
    art = VerifyArtefact.read(d / "verify.h5", force=True)
    assert "never.activation_delay_s_1" not in art.metrics and "never.activation_delay_s_1" in art.not_applicable
    assert "never.gate.lifted" not in art.metrics and art.metrics["never.gate.ok"] == 0.5  # no 1e300
    assert art.gates["never.lifted"].value == np.inf
    vj = json.loads((d / "verify.json").read_text())
    assert vj["scenarios"]["never"]["metrics"]["activation_delay_s_1"] is None
    _no_minus_one(art)


def test_a_diverged_run_is_a_failed_verify_not_a_refused_write(small_chain, tmp_path):
    """A run that overflowed (zoo-s0-023's levitate, s44: NaN and Inf in its position record and figures) is a
    failed gate (exit 1), not a refused write (exit 2): verify.h5 holds its series up to the first non-finite
    sample (series on the time axis; a spectrum with a NaN is left out and named), the time of that sample, the
    number of non-finite metrics (a list with a NaN among them), and no NaN; verify.json the figures as they were
    (null)."""
    from ambdesign.stages import verify as st

    d = tmp_path / "run"
    shutil.copytree(small_chain[1], d)
    old = VerifyArtefact.read(d / "verify.h5", force=True)
    t = np.arange(10) * 0.1
    y = np.ones((10, 4))
    y[6:, 2] = np.inf
    y[7:] = np.nan
    psd = np.ones(7)
    psd[0] = np.nan  # a spectrum of the overflowed record: off the time axis, left out
    res = [ScenarioResult("diverged", {"final_um": Gate(float("nan"), 5.0, "<", "um")},
                          {"rms_um": float("nan"), "peak_um": float("inf"), "lift_s": 0.3, "per_axis": [1.0, np.nan],
                           "delay_s": None},
                          {"t": t, "y": y, "u": np.zeros((10, 4)), "i": np.zeros((20, 4)), "psd": psd,
                           "psd_f": np.arange(7.0), "none": np.zeros((0, 4))})]
    ctx = SimpleNamespace(recipe=load_recipe(small_chain[0]), recipe_path=small_chain[0], out_dir=d,
                          recipe_hash=old.header.recipe_sha256,
                          input_files={s: d / f"{s}.h5" for s in contracts.BY_NAME["verify"].inputs})
    st._write(ctx, res)
    art = VerifyArtefact.read(d / "verify.h5", force=True)
    assert art.metrics["passed"] == 0.0 and art.metrics["diverged.lift_s"] == 0.3
    assert "diverged.rms_um" not in art.metrics and art.metrics["diverged.nonfinite_metrics"] == 3.0
    assert "diverged.delay_s" in art.not_applicable  # None is not applicable, not non-finite
    assert art.metrics["diverged.series_cut_at_s"] == pytest.approx(0.6)
    ser = art.series["diverged"]
    assert ser["y"].shape == ser["u"].shape == (6, 4) and ser["t"].shape == (6,)
    assert ser["i"].shape == (20, 4) and ser["none"].shape == (0, 4) and ser["psd_f"].shape == (7,)  # off t: kept
    assert "psd" not in ser and ser["nonfinite_series_dropped"] in (b"psd", "psd")
    assert np.all(np.isfinite(ser["y"]))
    vj = json.loads((d / "verify.json").read_text())
    assert vj["scenarios"]["diverged"]["metrics"]["rms_um"] is None and not vj["passed"]
    out, cut, dropped = st._finite_series({"t": t, "y": np.ones((10, 4))})  # a finite run: as it was
    assert cut is None and not dropped and out["y"].shape == (10, 4) and out["t"] is t


def test_detect_scenario_metrics_keep_not_applicable():
    from ambdesign.verify.detect_scenarios import _flat

    assert _flat({"a": None, "b": [1, 0], "c": 2}) == {"a": None, "b_1": 1.0, "b_2": 0.0, "c": 2.0}


# ------------------------------------------------------------------ readers: report, diff, table
def test_report_and_diff_say_na(small_chain, na_run, tmp_path):
    from ambdesign.report.cli import diff_command, report_command

    d = na_run
    html = report_command(d, tmp_path / "r.html").read_text()
    assert "<code>never.activation_delay_s_1</code></td><td class=\"num\">n/a</td>" in html
    same = diff_command(d, d, "json", None, 1e-3)
    rows = {r["key"]: r for r in json.loads(same)["metrics"]}
    assert rows["verify.never.activation_delay_s_1"] == {"key": "verify.never.activation_delay_s_1", "a": "n/a",
                                                         "b": "n/a", "status": "same", "rel": 0.0}
    text = diff_command(small_chain[1], d, "text", None, 1e-3)
    line = next(x for x in text.splitlines() if "verify.never.activation_delay_s_1" in x)
    assert line.split()[0] == "+" and line.split()[-1] == "n/a"
    page = diff_command(d, d, "html", tmp_path / "d.html", 1e-3).read_text()
    assert 'data-key="verify.never.activation_delay_s_1" data-status="same"' in page
    assert ">n/a</td>" in page


def test_metric_table_nan_equals_nan(na_run, tmp_path, capsys):
    assert not mt.differs(float("nan"), float("nan"), 1e-6) and not mt.differs(None, float("nan"), 1e-6)
    assert mt.differs(-1.0, float("nan"), 1e-6) and mt.differs([1.0, None], [1.0, 2.0], 1e-6)
    assert not mt.differs([1.0, float("nan")], [1.0, None], 1e-6)
    d = na_run
    table = tmp_path / "t.json"
    assert mt.main(["write", str(d), str(table)]) == 0
    assert json.loads(table.read_text())["metrics"]["verify.never.activation_delay_s_1"] is None  # strict JSON
    assert mt.main(["check", str(d), str(table)]) == 0
    ref = json.loads(table.read_text())
    ref["metrics"]["verify.never.activation_delay_s_1"] = -1.0
    table.write_text(json.dumps(ref))
    capsys.readouterr()
    assert mt.main(["check", str(d), str(table)]) == 1
    assert "changed  verify.never.activation_delay_s_1: -1.0 -> n/a" in capsys.readouterr().out


def test_stage_gate_of_nan_value_never_passes():
    """A gate whose value does not apply cannot pass: the stages leave such a gate out."""
    assert not StageGate(float("nan"), 1.0, "<").passed


def test_verify_json_is_strict_json_and_reads_back(tmp_path):
    """A diverged run's gate value is infinite and a missing one NaN: verify.json stays strict
    JSON (parsed with NaN/Infinity refused) and the gates read back as the same numbers."""
    import json
    import math

    from ambdesign.gates import Gate
    from ambdesign.stages.verify import _write_json

    gates = {"decay": Gate(float("inf"), 0.1, "<="), "gap": Gate(float("nan"), 200.0, "<")}
    p = tmp_path / "verify.json"
    _write_json(p, {"scenarios": {"spin": {"gates": {k: g.as_dict() for k, g in gates.items()}}}})

    def refuse(c):
        raise ValueError(c)

    d = json.loads(p.read_text(), parse_constant=refuse)
    back = {k: Gate.from_dict(g) for k, g in d["scenarios"]["spin"]["gates"].items()}
    assert back["decay"].value == math.inf and not back["decay"].passed
    assert math.isnan(back["gap"].value) and not back["gap"].passed
