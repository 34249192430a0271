"""A user's own plant as a discrete 4x4 state-space file (.npz, .mat or .h5 with A, B, C, D, dt).

The file gives one linear model, u1..u4 (V) to y1..y4 (um), at one speed: the plant stage stores
it as the truth at standstill, and nothing here reads a speed dependence, a force input or an
unbalance/runout model.  So verify runs the linear scenarios (fault, healthy, dobc) on this
model, and reports the lift, step-force and spin scenarios as not applicable
(:mod:`ambdesign.verify.linear`)."""

from __future__ import annotations

import io
from pathlib import Path

import h5py
import numpy as np
import scipy.io

from ..artefact import read_bytes
from ..errors import DataError


def numeric(path: Path, name: str, v, what: str = "") -> np.ndarray:
    """``v`` as a real float array, or DataError naming the file and the item: strings, objects,
    complex values with an imaginary part and empty arrays are refused."""
    if isinstance(v, (h5py.Group,)):
        raise DataError(f"{path}: {what}{name} is a group, expected a dataset (an array of numbers)")
    if isinstance(v, h5py.Dataset):
        v = v[()]
    a = np.asarray(v)
    if a.dtype.kind == "c":
        if np.any(np.imag(a) != 0):
            raise DataError(f"{path}: {what}{name} is complex; expected real numbers")
        a = np.real(a)
    if a.dtype.kind not in "biuf":
        raise DataError(f"{path}: {what}{name} is not numeric (it holds {a.dtype.kind!r}-type data such as "
                        f"text); expected real numbers")
    if a.size == 0:
        raise DataError(f"{path}: {what}{name} is empty")
    return a.astype(float)


def scalar(path: Path, name: str, v, what: str = "") -> float:
    """One real number (a 1-element array is accepted), else DataError."""
    a = numeric(path, name, v, what)
    if a.size != 1:
        raise DataError(f"{path}: {what}{name} must be a single number, got an array of shape {a.shape}")
    return float(a.ravel()[0])


def load_state_space(path: str | Path, n_in: int = 4, n_out: int = 4, what: str = "plant",
                     system: str | None = None) -> tuple[np.ndarray, ...]:
    """Read (A, B, C, D, dt) and check shapes, finiteness and that dt > 0 (discrete time)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".npz", ".mat", ".h5", ".hdf5"):
        raise DataError(f"{path}: unsupported {what} file type '{suffix}' (use .npz, .mat or .h5)")
    try:
        blob = io.BytesIO(read_bytes(path))  # hashed as read: the stage records what it used
        if suffix == ".npz":
            with np.load(blob, allow_pickle=False) as z:
                raw = {k: np.asarray(z[k]) for k in z.files}
        elif suffix == ".mat":
            raw = {k: np.asarray(v) for k, v in scipy.io.loadmat(blob).items() if not k.startswith("__")}
        else:
            with h5py.File(blob, "r") as f:
                g = f
                if system is not None:
                    g = f.get(system) or f.get(f"systems/{system}")
                    if not isinstance(g, h5py.Group):
                        raise DataError(f"{path}: no group '{system}' (nor 'systems/{system}')")
                elif "A" not in f:
                    raise DataError(f"{path}: no datasets A, B, C, D at the root; name the group with plant.system")
                raw = {k: numeric(path, k, g[k]) for k in ("A", "B", "C", "D") if k in g}
                dt = g.attrs.get("dt", g["dt"] if "dt" in g else None)
                if dt is not None:
                    raw["dt"] = scalar(path, "dt", dt)
    except DataError:
        raise
    except Exception as exc:
        raise DataError(f"{path}: cannot read {what} file: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    missing = [k for k in ("A", "B", "C", "D", "dt") if k not in raw]
    if missing:
        raise DataError(f"{path}: {what} file lacks {missing} (expected A, B, C, D and dt)")
    A, B, C, D = (np.atleast_2d(numeric(path, k, raw[k])) for k in "ABCD")
    dt = scalar(path, "dt", raw["dt"])
    for k, m in zip("ABCD", (A, B, C, D)):
        if m.ndim != 2:
            raise DataError(f"{path}: {k} must be a matrix, got an array of shape {m.shape}")
    n = A.shape[0]
    if A.shape != (n, n):
        raise DataError(f"{path}: A must be square, got {A.shape}")
    if B.shape != (n, n_in):
        raise DataError(f"{path}: B must be {n}x{n_in} ({n_in} inputs), got {B.shape}")
    if C.shape != (n_out, n):
        raise DataError(f"{path}: C must be {n_out}x{n} ({n_out} outputs), got {C.shape}")
    if D.shape != (n_out, n_in):
        raise DataError(f"{path}: D must be {n_out}x{n_in}, got {D.shape}")
    for k, m in zip("ABCD", (A, B, C, D)):
        if not np.all(np.isfinite(m)):
            raise DataError(f"{path}: {k} contains NaN or Inf")
    if not (dt > 0 and np.isfinite(dt)):
        raise DataError(f"{path}: dt must be a positive sample period (discrete time), got {dt}")
    return A, B, C, D, dt
