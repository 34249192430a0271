"""Experiment records from a real rig, in the documented CSV and HDF5 formats (README,
"Experiment data format"), checked on import: sample rate, channels, NaN runs and clipped
(saturated) stretches, each reported with its row or time.

Time records (PRBS, validation), channels in the thesis's order (u1..u4 = front v, front w,
rear v, rear w; y1..y4 = front x, front y, rear x, rear y), units in the names:
  CSV  header ``t_s,u1_V,u2_V,u3_V,u4_V,y1_um,y2_um,y3_um,y4_um[,x1_V,x2_V,x3_V,x4_V]``
       (x = the injected excitation), one row per sample;
  HDF5 datasets ``u``, ``y`` (N x 4) and optionally ``excitation`` (N x 4); attributes ``dt``
       (s), ``u_units`` = "V", ``y_units`` = "um".
Sine sweep (open-loop FRD, um/V):
  CSV  header ``f_hz`` then ``P_re_ij``, ``P_im_ij`` for i, j = 1..4;
  HDF5 datasets ``freq_hz`` (F) and ``P_re``, ``P_im`` (F x 4 x 4).
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from ..artefact import read_bytes
from ..errors import DataError
from .fileplant import numeric, scalar

U_COLS = [f"u{i}_V" for i in range(1, 5)]
Y_COLS = [f"y{i}_um" for i in range(1, 5)]
X_COLS = [f"x{i}_V" for i in range(1, 5)]
UNITS = {"t": "s", "u": "V", "y": "um", "x": "V"}
SWEEP_COLS = ["f_hz"] + [f"P_{part}_{i}{j}" for i in range(1, 5) for j in range(1, 5) for part in ("re", "im")]


@dataclass
class Record:
    u: np.ndarray
    y: np.ndarray
    excitation: np.ndarray | None
    dt: float


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """Header and numbers of a CSV (UTF-8, with or without the byte-order mark spreadsheet
    programs write); hashed as read."""
    try:
        raw = read_bytes(path)
    except OSError as exc:
        raise DataError(f"{path}: cannot read CSV: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not a UTF-8 text file (byte {exc.start}: {raw[exc.start:exc.start + 1]!r}); "
                        "export the record as CSV text") from None
    if "\0" in text:
        raise DataError(f"{path}: not a text file (it contains NUL bytes); export the record as CSV text")
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise DataError(f"{path}: empty CSV file (expected a header line and one row per sample)")
    header = [h.strip().strip('"') for h in lines[0].strip().split(",")]
    body = [ln for ln in lines[1:] if ln.strip()]
    if not body:
        raise DataError(f"{path}: no data rows below the header")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            data = np.genfromtxt(io.StringIO("\n".join(body)), delimiter=",", dtype=float)
    except ValueError as exc:
        raise DataError(f"{path}: cannot read CSV: {str(exc).splitlines()[0]}") from None
    data = np.atleast_2d(data)
    if data.ndim != 2 or data.size == 0:
        raise DataError(f"{path}: no data rows below the header")
    bad = np.argwhere(np.isnan(data))
    if len(bad):
        r, c = bad[0]
        cell = body[r].split(",")[c].strip() if c < len(body[r].split(",")) else ""
        if cell.lower() not in ("nan", "inf", "-inf", "+inf"):
            raise DataError(f"{path}: row {r + 2}, column '{header[c] if c < len(header) else c + 1}': "
                            f"{cell!r} is not a number")
    if data.shape[1] != len(header):
        raise DataError(f"{path}: {len(header)} header columns but {data.shape[1]} data columns")
    return header, data


def _columns(path: Path, header: list[str], data: np.ndarray, names: list[str], required: bool = True):
    missing = [n for n in names if n not in header]
    for n in missing:  # the channel is there but in other units?
        stem = n.split("_")[0]
        other = [h for h in header if h.split("_")[0] == stem]
        if other and stem[0] in UNITS and n.count("_") == 1:
            raise DataError(f"{path}: column '{other[0]}' has the wrong unit: expected '{n}' ({UNITS[stem[0]]})")
    if missing:
        if required:
            raise DataError(f"{path}: missing channel column(s) {missing} (header: {','.join(header)})")
        return None
    return data[:, [header.index(n) for n in names]]


def _finite(path: Path, dt: float, name: str, v: np.ndarray) -> None:
    bad = ~np.isfinite(v)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise DataError(f"{path}: {name}{c + 1} is NaN/Inf at row {r + 1} (t = {r * dt:.4f} s)")


def check_signals(path: Path, dt: float, **sig: np.ndarray | None) -> None:
    """NaN/Inf (first row), clipped stretches (>= 5 samples pinned at the record's extreme)."""
    for name, v in sig.items():
        if v is None:
            continue
        _finite(path, dt, name, v)
        for c in range(v.shape[1]):
            x = v[:, c]
            for ext in (x.max(), x.min()):
                pinned = np.concatenate([[0], (x == ext).astype(int), [0]])
                starts = np.nonzero(np.diff(pinned) == 1)[0]
                ends = np.nonzero(np.diff(pinned) == -1)[0]
                long = np.nonzero(ends - starts >= 5)[0]
                if len(long) and np.ptp(x) > 0:
                    s = starts[long[0]]
                    raise DataError(f"{path}: {name}{c + 1} is clipped at {ext:g} for {ends[long[0]] - s} samples "
                                    f"from row {s + 1} (t = {s * dt:.4f} s); a saturated record cannot be identified")


def read_record(path: str | Path, dt_expected: float, open_loop: bool = False) -> Record:
    """A measured record (the documented CSV or HDF5 layout), checked.  ``open_loop``: a record
    with no controller (the PRBS on the touchdown bearings, ``plant.contact_path``), whose command
    u is the piecewise-constant excitation by design: u gets the NaN check only, y the clipping
    check as well."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: measured record not found")
    if path.suffix.lower() == ".csv":
        header, data = _read_csv(path)
        t = _columns(path, header, data, ["t_s"])[:, 0]
        u = _columns(path, header, data, U_COLS)
        y = _columns(path, header, data, Y_COLS)
        x = _columns(path, header, data, X_COLS, required=False)
        if len(t) < 2:
            raise DataError(f"{path}: fewer than two samples")
        steps = np.diff(t)
        dt = float(np.median(steps))
        off = np.nonzero(np.abs(steps - dt) > 1e-6 * dt + 1e-12)[0]
        if len(off):
            raise DataError(f"{path}: irregular sampling at row {off[0] + 2} (t = {t[off[0] + 1]:.6f} s, step "
                            f"{steps[off[0]]:.3g} s instead of {dt:.3g} s)")
    elif path.suffix.lower() in (".h5", ".hdf5"):
        try:
            with h5py.File(io.BytesIO(read_bytes(path)), "r") as f:
                for k in ("u", "y"):
                    if k not in f:
                        raise DataError(f"{path}: missing dataset '{k}' (N x 4)")
                u, y = numeric(path, "dataset u", f["u"]), numeric(path, "dataset y", f["y"])
                x = numeric(path, "dataset excitation", f["excitation"]) if "excitation" in f else None
                if "dt" not in f.attrs:
                    raise DataError(f"{path}: missing attribute 'dt' (sample period, s)")
                dt = scalar(path, "attribute dt", f.attrs["dt"])
                for k, want in (("u_units", "V"), ("y_units", "um")):
                    got = f.attrs.get(k)
                    got = got.decode() if isinstance(got, bytes) else got
                    if got != want:
                        raise DataError(f"{path}: attribute '{k}' is {got!r}, expected '{want}'")
        except OSError as exc:
            raise DataError(f"{path}: not a readable HDF5 file: {str(exc).splitlines()[0]}") from None
        for k, v in (("u", u), ("y", y), ("excitation", x)):
            if v is not None and (v.ndim != 2 or v.shape[1] != 4):
                raise DataError(f"{path}: dataset '{k}' must be N x 4, got {v.shape}")
        if len(u) != len(y) or (x is not None and len(x) != len(u)):
            raise DataError(f"{path}: u, y (and excitation) differ in length")
    else:
        raise DataError(f"{path}: unsupported record type (use .csv or .h5)")
    if len(u) < 2:
        raise DataError(f"{path}: {len(u)} sample(s); a record needs at least two")
    if not (np.isfinite(dt) and dt > 0):
        raise DataError(f"{path}: the sample period dt must be a positive number, got {dt:g} s")
    if abs(dt - dt_expected) > 1e-6 * dt_expected:
        raise DataError(f"{path}: sampled at {1 / dt:.6g} Hz (dt {dt:.6g} s) but the recipe's dt_s is {dt_expected:g} s")
    check_signals(path, dt, u=None if open_loop else u, y=y)  # the excitation is piecewise constant by design:
    if open_loop:  # NaN check only (and so is an open-loop command)
        _finite(path, dt, "u", u)
    if x is not None:
        _finite(path, dt, "x", x)
    return Record(u=u, y=y, excitation=x, dt=dt)


def read_sweep(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: measured sweep not found")
    if path.suffix.lower() == ".csv":
        header, data = _read_csv(path)
        cols = _columns(path, header, data, SWEEP_COLS)
        f = cols[:, 0]
        P = (cols[:, 1::2] + 1j * cols[:, 2::2]).reshape(len(f), 4, 4)
    elif path.suffix.lower() in (".h5", ".hdf5"):
        try:
            with h5py.File(io.BytesIO(read_bytes(path)), "r") as h:
                missing = [k for k in ("freq_hz", "P_re", "P_im") if k not in h]
                if missing:
                    raise DataError(f"{path}: missing datasets {missing}")
                f = numeric(path, "dataset freq_hz", h["freq_hz"]).ravel()
                re_, im_ = numeric(path, "dataset P_re", h["P_re"]), numeric(path, "dataset P_im", h["P_im"])
                if re_.shape != im_.shape:
                    raise DataError(f"{path}: P_re {re_.shape} and P_im {im_.shape} differ in shape")
                P = re_ + 1j * im_
        except OSError as exc:
            raise DataError(f"{path}: not a readable HDF5 file: {str(exc).splitlines()[0]}") from None
        if P.shape != (len(f), 4, 4):
            raise DataError(f"{path}: P must be F x 4 x 4 for {len(f)} frequencies, got {P.shape}")
    else:
        raise DataError(f"{path}: unsupported sweep type (use .csv or .h5)")
    if len(f) < 2:
        raise DataError(f"{path}: {len(f)} sweep frequencies; the sweep needs at least two")
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(P))):
        r = int(np.nonzero(~(np.isfinite(f) & np.isfinite(P).all(axis=(1, 2))))[0][0])
        raise DataError(f"{path}: NaN/Inf at frequency row {r + 1}")
    if np.any(np.diff(f) <= 0) or f[0] <= 0:
        raise DataError(f"{path}: frequencies must be positive and increasing")
    return f, P


def write_record_csv(path: Path, u, y, excitation, dt: float) -> None:
    """The documented CSV layout (what a rig's logger exports)."""
    t = np.arange(len(u)) * dt
    cols = [t[:, None], u, y] + ([excitation] if excitation is not None else [])
    header = ["t_s"] + U_COLS + Y_COLS + (X_COLS if excitation is not None else [])
    np.savetxt(path, np.hstack(cols), delimiter=",", header=",".join(header), comments="", fmt="%.17g")


def write_sweep_csv(path: Path, f, P) -> None:
    cols = [f[:, None]]
    for i in range(4):
        for j in range(4):
            cols += [P[:, i, j].real[:, None], P[:, i, j].imag[:, None]]
    np.savetxt(path, np.hstack(cols), delimiter=",", header=",".join(SWEEP_COLS), comments="", fmt="%.17g")


def write_record_h5(path: Path, u, y, excitation, dt: float) -> None:
    with h5py.File(path, "w") as f:
        f["u"], f["y"] = u, y
        if excitation is not None:
            f["excitation"] = excitation
        f.attrs.update(dt=dt, u_units="V", y_units="um")


def write_sweep_h5(path: Path, freq, P) -> None:
    with h5py.File(path, "w") as h:
        h["freq_hz"], h["P_re"], h["P_im"] = freq, P.real, P.imag


def export_records(plant_h5, out_dir: Path, fmt: str) -> list[Path]:
    """The experiment records of a plant.h5 in the documented measured-data format
    (``fmt`` = 'csv' or 'h5'): prbs, validation and sweep files in ``out_dir``."""
    from ..artefacts import PlantArtefact, sweep_frd

    from ..artefact import atomic_output, check_writable_folder

    check_writable_folder(out_dir, "--out")
    a = PlantArtefact.read(plant_h5)
    dt = float(a.dt_s)
    paths = []
    for name, rec in (("prbs", a.prbs), ("validation", a.validation)):
        p = out_dir / f"{name}.{fmt}"
        with atomic_output(p) as tmp:
            (write_record_csv if fmt == "csv" else write_record_h5)(tmp, rec["u"], rec["y"], rec["excitation"], dt)
        paths.append(p)
    f, P = sweep_frd(a.sweep)
    p = out_dir / f"sweep.{fmt}"
    with atomic_output(p) as tmp:
        (write_sweep_csv if fmt == "csv" else write_sweep_h5)(tmp, f, P)
    paths.append(p)
    return paths
