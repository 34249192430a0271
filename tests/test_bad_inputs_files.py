"""Bad files a recipe points to, found by ``amb check`` (which reads them and builds the plant):
plant and controller state-space files (.npz, .mat, .h5), FE models, measured records and sweeps
(CSV and HDF5).  Each: exit 2, a message naming the file and what is wrong, no traceback."""

import h5py
import numpy as np
import pytest
import scipy.io
import yaml

from ambdesign.bench.measured import SWEEP_COLS, read_record, write_record_csv, write_record_h5, write_sweep_csv, \
    write_sweep_h5
from bad_inputs import amb, recipe_file
from conftest import ROOT, SMALL

DT = 1e-4
NOSCEN = {"scenarios": []}


def _ss(n=6, seed=0):
    rng = np.random.default_rng(seed)
    A = np.diag(np.linspace(0.2, 0.8, n))
    return dict(A=A, B=rng.normal(size=(n, 4)) * 1e-3, C=rng.normal(size=(4, n)), D=np.zeros((4, 4)), dt=DT)


def _save(path, d):
    if path.suffix == ".npz":
        np.savez(path, **d)
    elif path.suffix == ".mat":
        scipy.io.savemat(path, d)
    else:
        with h5py.File(path, "w") as f:
            for k, v in d.items():
                if k == "dt" and not isinstance(v, (dict, str)):
                    f.attrs["dt"] = v
                elif isinstance(v, dict):  # a group where a dataset belongs
                    g = f.create_group(k)
                    for j, w in v.items():
                        g[j] = w
                else:
                    f[k] = v
    return path


def _plant_recipe(tmp_path, name):
    return recipe_file(tmp_path, dict(SMALL, plant={"source": "file", "path": name}, verify=NOSCEN))


def test_valid_plant_file_passes(tmp_path):
    for suf in (".npz", ".mat", ".h5"):
        _save(tmp_path / f"p{suf}", _ss())
        amb("check", _plant_recipe(tmp_path, f"p{suf}"), code=0, says="valid recipe")


S = _ss()
PLANT = {
    "complex_A": (".npz", dict(S, A=S["A"] * (1 + 1j)), "complex"),
    "complex_B_mat": (".mat", dict(S, B=S["B"] * 1j), "complex"),
    "string_A": (".npz", dict(S, A=np.array([["a", "b"], ["c", "d"]])), "not numeric"),
    "string_dt": (".npz", dict(S, dt="0.0001"), "dt"),
    "string_dt_mat": (".mat", dict(S, dt="fast"), "dt"),
    "empty_A": (".npz", dict(S, A=np.zeros((0, 0))), "empty"),
    "empty_dt": (".npz", dict(S, dt=np.array([])), "empty"),
    "dt_array": (".npz", dict(S, dt=np.array([1e-4, 1e-4])), "single number"),
    "dt_zero": (".npz", dict(S, dt=0.0), "positive"),
    "dt_negative": (".npz", dict(S, dt=-1e-4), "positive"),
    "dt_nan": (".npz", dict(S, dt=np.nan), "positive"),
    "dt_other_rate": (".npz", dict(S, dt=2e-4), "dt"),
    "dt_missing": (".npz", {k: v for k, v in S.items() if k != "dt"}, "lacks"),
    "C_missing": (".npz", {k: v for k, v in S.items() if k != "C"}, "lacks"),
    "A_nan": (".npz", dict(S, A=np.full((6, 6), np.nan)), "NaN"),
    "D_inf": (".npz", dict(S, D=np.full((4, 4), np.inf)), "NaN"),
    "A_not_square": (".npz", dict(S, A=np.zeros((6, 5))), "square"),
    "A_3d": (".npz", dict(S, A=np.zeros((6, 6, 2))), "matrix"),
    "B_8_inputs": (".npz", dict(S, B=np.zeros((6, 8))), "B must be"),
    "C_3_outputs": (".npz", dict(S, C=np.zeros((3, 6))), "C must be"),
    "object_array": (".npz", dict(S, A=np.array([{"a": 1}], dtype=object)), "cannot read"),
    "h5_group_for_A": (".h5", dict(S, A={"x": np.zeros(3)}), "group"),
    "h5_string_dt": (".h5", dict(S, dt="0.0001"), "dt"),
    "h5_string_B": (".h5", dict(S, B=np.array([b"x", b"y"])), "not numeric"),
    "h5_no_root_A": (".h5", {"K": np.zeros(2)}, "no datasets A"),
}


@pytest.mark.parametrize("case", sorted(PLANT))
def test_bad_plant_file(tmp_path, case):
    suf, d, says = PLANT[case]
    _save(tmp_path / f"p{suf}", d)
    amb("check", _plant_recipe(tmp_path, f"p{suf}"), code=2, says=("plant.path", f"p{suf}", says))


CORRUPT = {"npz_garbage.npz": b"PK\x03\x04 not really a zip", "mat_garbage.mat": b"MATLAB 5.0 junk" * 20,
           "h5_garbage.h5": b"\x89HDF\r\n\x1a\n" + b"\0" * 64, "plant.txt": b"A = [1 2; 3 4]\n",
           "empty.npz": b""}


@pytest.mark.parametrize("name", sorted(CORRUPT))
def test_corrupt_plant_file(tmp_path, name):
    (tmp_path / name).write_bytes(CORRUPT[name])
    amb("check", _plant_recipe(tmp_path, name), code=2, says=("plant.path", name))


def test_plant_h5_missing_system_group(tmp_path):
    _save(tmp_path / "p.h5", S)
    rp = recipe_file(tmp_path, dict(SMALL, plant={"source": "file", "path": "p.h5", "system": "truth_9hz"},
                                    verify=NOSCEN))
    amb("check", rp, code=2, says="no group 'truth_9hz'")


CONTROLLER = {
    "controller_string_D": (dict(S, D=np.array(["x"] * 4)), "error", "not numeric"),
    "controller_other_dt": (dict(S, dt=5e-4), "error", "dt"),
    "controller_complex_C": (dict(S, C=S["C"] * 1j), "error", "complex"),
    "controller_no_convention": (S, None, "sign convention"),
}


@pytest.mark.parametrize("case", sorted(CONTROLLER))
def test_bad_controller_file(tmp_path, case):
    d, conv, says = CONTROLLER[case]
    np.savez(tmp_path / "k.npz", **d)
    c = {"kind": "file", "path": "k.npz"} | ({"input": conv} if conv else {})
    rp = recipe_file(tmp_path, dict(SMALL, experiment=dict(SMALL["experiment"], controller=c)))
    amb("check", rp, code=2, says=("experiment.controller", "k.npz", says))


# ------------------------------------------------------------------ FE models ----------------
@pytest.fixture(scope="module")
def fe_base():
    z = np.load(ROOT / "recipes" / "examples" / "hard_rotor_fe.npz")
    rec = yaml.safe_load((ROOT / "recipes" / "own_spindle_fe.yaml").read_text())
    return {k: np.asarray(z[k]) for k in z.files}, rec


def _fe(tmp_path, fe_base, mats, **fe_spec):
    base, rec = fe_base
    np.savez(tmp_path / "fe.npz", **mats)
    plant = dict(rec["plant"], fe=dict(rec["plant"]["fe"], path="fe.npz", **fe_spec))
    return recipe_file(tmp_path, dict(SMALL, plant=plant, experiment=rec["experiment"], verify=NOSCEN))


def _fe_cases(b):
    n = b["M"].shape[0]
    asym = b["K"].copy()
    asym[0, 0] *= 2.0
    stiff = b["K"] + np.eye(n) * 1e6
    return {
        "fe_missing_K": ({k: v for k, v in b.items() if k != "K"}, {}, "lacks"),
        "fe_M_not_square": (dict(b, M=b["M"][:, :-1]), {}, "square"),
        "fe_string_z": (dict(b, z=np.array(["a"] * len(b["z"]))), {}, "not numeric"),
        "fe_complex_K": (dict(b, K=b["K"] * (1 + 1j)), {}, "complex"),
        "fe_nan_M": (dict(b, M=np.where(np.eye(n) > 0, np.nan, b["M"])), {}, "NaN"),
        "fe_z_length": (dict(b, z=b["z"][:-3]), {}, "node positions"),
        "fe_dofs_not_multiple": (dict(b, M=b["M"][:-1, :-1], K=b["K"][:-1, :-1], G=b["G"][:-1, :-1]), {}, "multiple"),
        "fe_asymmetric_planes": (dict(b, K=asym), {}, "differs between the x and y"),
        "fe_no_rigid_modes": (dict(b, K=stiff), {}, "rigid-body"),
        "fe_empty_z": (dict(b, z=np.array([])), {}, "empty"),
        "fe_M_zero": (dict(b, M=np.zeros_like(b["M"])), {}, "M"),
    }


FE_CASES = ["fe_missing_K", "fe_M_not_square", "fe_string_z", "fe_complex_K", "fe_nan_M", "fe_z_length",
            "fe_dofs_not_multiple", "fe_asymmetric_planes", "fe_no_rigid_modes", "fe_empty_z",
            "fe_M_zero"]


@pytest.mark.parametrize("case", FE_CASES)
def test_bad_fe_model(tmp_path, fe_base, case):
    mats, spec, says = _fe_cases(fe_base[0])[case]
    amb("check", _fe(tmp_path, fe_base, mats, **spec), code=2, says=("plant.fe", "fe.npz", says))


def test_fe_node_index_out_of_range(tmp_path, fe_base):
    amb("check", _fe(tmp_path, fe_base, fe_base[0], bearing_nodes=[0, 999]), code=2, says="out of range")


def test_fe_corrupt_file(tmp_path, fe_base):
    rp = _fe(tmp_path, fe_base, fe_base[0])
    (tmp_path / "fe.npz").write_bytes(b"PK\x03\x04garbage")
    amb("check", rp, code=2, says=("fe.npz", "cannot read FE model"))


# ------------------------------------------------------------------ measured records ---------
N = 400


def _sig(seed, n=N):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 4)) * 0.1, rng.normal(size=(n, 4)), rng.normal(size=(n, 4)) * 0.05


def _sweep():
    f = np.linspace(10.0, 2000.0, 12)
    P = (np.ones((12, 4, 4)) + 0.1j) * np.linspace(1, 2, 12)[:, None, None]
    return f, P


def _measured(tmp_path, fmt="csv", prbs=None, validation=None, sweep=None):
    """Write a valid set, then replace the named file's content by the given bytes/callable."""
    u, y, x = _sig(1)
    w = write_record_csv if fmt == "csv" else write_record_h5
    w(tmp_path / f"prbs.{fmt}", u, y, x, DT)
    u2, y2, x2 = _sig(2)
    w(tmp_path / f"validation.{fmt}", u2, y2, x2, DT)
    (write_sweep_csv if fmt == "csv" else write_sweep_h5)(tmp_path / f"sweep.{fmt}", *_sweep())
    for name, v in (("prbs", prbs), ("validation", validation), ("sweep", sweep)):
        if v is None:
            continue
        p = tmp_path / f"{name}.{fmt}"
        if callable(v):
            v(p)
        else:
            p.write_bytes(v if isinstance(v, bytes) else v.encode())
    plant = {"source": "measured", "prbs_path": f"prbs.{fmt}", "validation_path": f"validation.{fmt}",
             "sweep_path": f"sweep.{fmt}"}
    return recipe_file(tmp_path, dict(SMALL, plant=plant, verify=NOSCEN))


def test_valid_measured_passes(tmp_path):
    amb("check", _measured(tmp_path), code=0, says="valid recipe")
    amb("check", _measured(tmp_path, "h5"), code=0)


def test_csv_with_byte_order_mark_is_read(tmp_path):
    rp = _measured(tmp_path)
    p = tmp_path / "prbs.csv"
    p.write_bytes(b"\xef\xbb\xbf" + p.read_bytes())
    amb("check", rp, code=0)
    assert read_record(p, DT).u.shape == (N, 4)


def _csv_text(seed=1, n=N, cols=None, dt=DT, edit=None):
    u, y, x = _sig(seed, n)
    t = np.arange(n) * dt
    header = ["t_s"] + [f"u{i}_V" for i in range(1, 5)] + [f"y{i}_um" for i in range(1, 5)] + [f"x{i}_V" for i in range(1, 5)]
    rows = np.hstack([t[:, None], u, y, x])
    if edit:
        header, rows = edit(header, rows)
    lines = [",".join(header)] + [",".join(f"{v:.17g}" for v in r) for r in rows]
    return "\n".join(lines) + "\n"


def _drop(col):
    def e(h, r):
        i = h.index(col)
        return h[:i] + h[i + 1:], np.delete(r, i, axis=1)
    return e


def _rename(col, new):
    return lambda h, r: ([new if c == col else c for c in h], r)


def _set(row, col, value):
    def e(h, r):
        r = r.copy()
        r[row, col] = value
        return h, r
    return e


def _clip(h, r):
    r = r.copy()
    r[50:60, 5] = r[:, 5].max() + 1.0
    return h, r


def _irregular(h, r):
    r = r.copy()
    r[100:, 0] += 0.5 * DT
    return h, r


CSV_RECORDS = {
    "csv_missing_u3": (_csv_text(edit=_drop("u3_V")), "u3_V"),
    "csv_missing_t": (_csv_text(edit=_drop("t_s")), "t_s"),
    "csv_wrong_unit": (_csv_text(edit=_rename("y1_um", "y1_mm")), "wrong unit"),
    "csv_text_cell": ("\n".join([ln if i != 2 else "abc," + ln.split(",", 1)[1]
                                  for i, ln in enumerate(_csv_text().split("\n"))]), "not a number"),
    "csv_empty_cell": ("\n".join([ln if i != 3 else ",".join([""] + ln.split(",")[1:])
                                  for i, ln in enumerate(_csv_text().split("\n"))]), "not a number"),
    "csv_header_only": (_csv_text().split("\n")[0] + "\n", "no data rows"),
    "csv_empty_file": ("", "empty CSV"),
    "csv_latin1": (b"t_s,u1_V\xb5,u2_V\n0,1,2\n", "UTF-8"),
    "csv_binary": (b"\0\1\2\3" * 50, "NUL"),
    "csv_nan_value": (_csv_text(edit=_set(10, 2, np.nan)), "NaN"),
    "csv_irregular": (_csv_text(edit=_irregular), "irregular sampling"),
    "csv_wrong_rate": (_csv_text(dt=2e-4), "dt_s"),
    "csv_clipped": (_csv_text(edit=_clip), "clipped"),
    "csv_one_row": (_csv_text(n=1), "two"),
    "csv_ragged_row": (_csv_text() + "1,2,3\n", "cannot read CSV"),
    "csv_constant_time": (_csv_text(edit=lambda h, r: (h, np.where(np.arange(r.shape[1]) == 0, 0.0, r))),
                          "positive"),
    "csv_extra_header_column": (_csv_text(edit=lambda h, r: (h + ["note"], r)), "header columns"),
}


@pytest.mark.parametrize("case", sorted(CSV_RECORDS))
def test_bad_csv_record(tmp_path, case):
    text, says = CSV_RECORDS[case]
    amb("check", _measured(tmp_path, prbs=text), code=2, says=("plant.prbs_path", "prbs.csv", says))


def test_validation_record_without_excitation(tmp_path):
    u, y, _ = _sig(3)
    rp = _measured(tmp_path, validation=lambda p: write_record_csv(p, u, y, None, DT))
    amb("check", rp, code=2, says="excitation")


def _h5rec(**change):
    def w(p):
        u, y, x = _sig(4)
        d = {"u": u, "y": y, "excitation": x}
        attrs = {"dt": DT, "u_units": "V", "y_units": "um"}
        for k, v in change.items():
            (attrs if k in attrs or k.endswith("_units") else d)[k] = v
        with h5py.File(p, "w") as f:
            for k, v in d.items():
                if v is None:
                    continue
                if isinstance(v, dict):
                    g = f.create_group(k)
                    for j, a in v.items():
                        g[j] = a
                else:
                    f[k] = v
            for k, v in attrs.items():
                if v is not None:
                    f.attrs[k] = v
    return w


H5_RECORDS = {
    "h5_dt_array": (_h5rec(dt=np.array([DT, DT])), "single number"),
    "h5_dt_string": (_h5rec(dt="0.0001"), "dt"),
    "h5_dt_missing": (_h5rec(dt=None), "missing attribute 'dt'"),
    "h5_dt_zero": (_h5rec(dt=0.0), "positive"),
    "h5_u_strings": (_h5rec(u=np.array([[b"a"] * 4] * 10)), "not numeric"),
    "h5_y_group": (_h5rec(y={"x": np.zeros(4)}), "group"),
    "h5_zero_rows": (_h5rec(u=np.zeros((0, 4)), y=np.zeros((0, 4)), excitation=np.zeros((0, 4))), "empty"),
    "h5_y_three_columns": (_h5rec(y=np.zeros((N, 3))), "N x 4"),
    "h5_lengths_differ": (_h5rec(y=np.zeros((N - 5, 4))), "differ in length"),
    "h5_units_wrong": (_h5rec(y_units="mm"), "y_units"),
    "h5_u_missing": (_h5rec(u=None), "missing dataset 'u'"),
    "h5_u_1d": (_h5rec(u=np.zeros(N)), "N x 4"),
    "h5_corrupt": (lambda p: p.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\1" * 100), "HDF5"),
    "h5_u_complex": (_h5rec(u=np.ones((N, 4)) * 1j), "complex"),
    "h5_single_sample": (_h5rec(u=np.zeros((1, 4)), y=np.zeros((1, 4)), excitation=np.zeros((1, 4))), "two"),
}


@pytest.mark.parametrize("case", sorted(H5_RECORDS))
def test_bad_h5_record(tmp_path, case):
    w, says = H5_RECORDS[case]
    amb("check", _measured(tmp_path, "h5", prbs=w), code=2, says=("plant.prbs_path", "prbs.h5", says))


def _h5sweep(**change):
    def w(p):
        f, P = _sweep()
        d = {"freq_hz": f, "P_re": P.real, "P_im": P.imag}
        d.update(change)
        with h5py.File(p, "w") as h:
            for k, v in d.items():
                if v is None:
                    continue
                if isinstance(v, dict):
                    h.create_group(k)
                else:
                    h[k] = v
    return w


def _sweep_csv(edit):
    def w(p):
        write_sweep_csv(p, *_sweep())
        lines = p.read_text().splitlines()
        p.write_text("\n".join(edit(lines)) + "\n")
    return w


def _drop_col(name):
    def e(lines):
        h = lines[0].split(",")
        i = h.index(name)
        return [",".join(c for j, c in enumerate(ln.split(",")) if j != i) for ln in lines]
    return e


SWEEPS = {
    "sweep_csv_missing_column": ("csv", _sweep_csv(_drop_col("P_im_44")), "P_im_44"),
    "sweep_csv_zero_rows": ("csv", _sweep_csv(lambda ls: ls[:1]), "no data rows"),
    "sweep_csv_decreasing": ("csv", _sweep_csv(lambda ls: ls[:1] + ls[1:][::-1]), "increasing"),
    "sweep_csv_one_frequency": ("csv", _sweep_csv(lambda ls: ls[:2]), "at least two"),
    "sweep_h5_no_frequencies": ("h5", _h5sweep(freq_hz=np.zeros(0), P_re=np.zeros((0, 4, 4)),
                                               P_im=np.zeros((0, 4, 4))), "empty"),
    "sweep_h5_wrong_shape": ("h5", _h5sweep(P_re=np.zeros((12, 4, 3)), P_im=np.zeros((12, 4, 3))), "F x 4 x 4"),
    "sweep_h5_string_P": ("h5", _h5sweep(P_re=np.array([b"x"] * 12)), "not numeric"),
    "sweep_h5_freq_group": ("h5", _h5sweep(freq_hz={}), "group"),
    "sweep_h5_negative_freq": ("h5", _h5sweep(freq_hz=np.linspace(-10, 100, 12)), "positive"),
    "sweep_h5_nan_row": ("h5", _h5sweep(P_im=np.where(np.arange(12)[:, None, None] == 3, np.nan,
                                                      _sweep()[1].imag)), "row 4"),
    "sweep_h5_re_im_shapes": ("h5", _h5sweep(P_im=np.zeros((11, 4, 4))), "differ in shape"),
    "sweep_h5_missing_P_im": ("h5", _h5sweep(P_im=None), "P_im"),
}


@pytest.mark.parametrize("case", sorted(SWEEPS))
def test_bad_sweep(tmp_path, case):
    fmt, w, says = SWEEPS[case]
    amb("check", _measured(tmp_path, fmt, sweep=w), code=2, says=("plant.sweep_path", f"sweep.{fmt}", says))


def test_sweep_columns_documented():
    assert SWEEP_COLS[0] == "f_hz" and len(SWEEP_COLS) == 33
