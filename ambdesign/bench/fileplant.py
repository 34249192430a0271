"""A user's own plant as a discrete 4x4 state-space file (.npz, .mat or .h5 with A, B, C, D, dt)."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import scipy.io

from ..errors import DataError


def load_state_space(path: str | Path, n_in: int = 4, n_out: int = 4, what: str = "plant",
                     system: str | None = None) -> tuple[np.ndarray, ...]:
    """Read (A, B, C, D, dt) and check shapes, finiteness and that dt > 0 (discrete time)."""
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix == ".npz":
            with np.load(path) as z:
                raw = {k: np.asarray(z[k]) for k in z.files}
        elif suffix == ".mat":
            raw = {k: np.asarray(v) for k, v in scipy.io.loadmat(path).items() if not k.startswith("__")}
        elif suffix in (".h5", ".hdf5"):
            with h5py.File(path, "r") as f:
                g = f
                if system is not None:
                    g = f.get(system) or f.get(f"systems/{system}")
                    if g is None:
                        raise DataError(f"{path}: no group '{system}' (nor 'systems/{system}')")
                elif "A" not in f:
                    raise DataError(f"{path}: no datasets A, B, C, D at the root; name the group with plant.system")
                raw = {k: np.asarray(g[k][()]) for k in ("A", "B", "C", "D") if k in g}
                dt = g.attrs.get("dt", g["dt"][()] if "dt" in g else None)
                if dt is not None:
                    raw["dt"] = np.asarray(dt)
        else:
            raise DataError(f"{path}: unsupported {what} file type '{suffix}' (use .npz, .mat or .h5)")
    except DataError:
        raise
    except Exception as exc:
        raise DataError(f"{path}: cannot read {what} file: {exc}") from None
    missing = [k for k in ("A", "B", "C", "D", "dt") if k not in raw]
    if missing:
        raise DataError(f"{path}: {what} file lacks {missing} (expected A, B, C, D and dt)")
    A, B, C, D = (np.atleast_2d(np.asarray(raw[k], float)) for k in "ABCD")
    dt = float(np.asarray(raw["dt"], float).ravel()[0])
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
