"""A user's finite-element rotor (from ROSS, ANSYS or their own code) in place of the bench's
beam model.  The matrices are mapped to this tool's per-plane coordinates (x-plane: x and
dx/dz = theta_y; y-plane: y and dy/dz = -theta_x), checked for axial symmetry (the two bending
planes must carry the same mass and stiffness, the gyroscopic matrix must couple only across
them), reduced to the lowest free-free modes, and wrapped in the bench's own AMB, amplifier,
sensor, delay and discretisation models (:func:`ambdesign.bench.spindle.build_spindle`).
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import scipy.io

from ..artefact import read_bytes
from ..errors import DataError
from .fileplant import numeric
from .rotor import RotorFE, free_modes


def _load(path: Path) -> dict:
    try:
        if path.suffix.lower() == ".npz":
            with np.load(io.BytesIO(read_bytes(path)), allow_pickle=False) as z:
                return {k: np.asarray(z[k]) for k in z.files}
        if path.suffix.lower() == ".mat":
            return {k: np.asarray(v) for k, v in scipy.io.loadmat(io.BytesIO(read_bytes(path))).items()
                    if not k.startswith("__")}
    except Exception as exc:
        raise DataError(f"{path}: cannot read FE model: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    raise DataError(f"{path}: unsupported FE model file '{path.suffix}' (use .npz or .mat)")


def plane_matrices(M, K, G, layout: str, path: Path = Path("FE model")):
    """Per-plane (Mp, Kp, Gp) from full matrices in ``layout``; refuses what does not fit."""
    per = {"xy_theta": 4, "ross6": 6}[layout]
    n = M.shape[0]
    if n % per:
        raise DataError(f"{path}: {n} DOFs is not a multiple of {per} (dof_layout '{layout}': "
                        + ("[x, y, theta_x, theta_y] per node)" if per == 4 else "[x, y, z, alpha, beta, gamma] per node)"))
    nodes = n // per
    ix = np.arange(nodes) * per
    # x-plane (x, theta_y), y-plane (y, -theta_x)
    xp = np.ravel(np.column_stack([ix + 0, ix + (3 if per == 4 else 4)]))
    yp = np.ravel(np.column_stack([ix + 1, ix + (2 if per == 4 else 3)]))
    sy = np.tile([1.0, -1.0], nodes)

    def blk(X, a, b, sa=None, sb=None):
        sa = np.ones(len(a)) if sa is None else sa
        sb = np.ones(len(b)) if sb is None else sb
        return sa[:, None] * X[np.ix_(a, b)] * sb[None, :]

    one = np.ones(2 * nodes)
    Mx, My = blk(M, xp, xp), blk(M, yp, yp, sy, sy)
    Kx, Ky = blk(K, xp, xp), blk(K, yp, yp, sy, sy)
    for name, full, A_, B_ in (("M", M, Mx, My), ("K", K, Kx, Ky)):
        if np.abs(A_ - B_).max() > 1e-6 * np.abs(A_).max():
            raise DataError(f"{path}: {name} differs between the x and y bending planes "
                            f"(relative {np.abs(A_ - B_).max() / np.abs(A_).max():.2e}); only axially symmetric rotors are supported")
        if np.abs(blk(full, xp, yp, one, sy)).max() > 1e-9 * np.abs(A_).max():
            raise DataError(f"{path}: {name} couples the x and y bending planes; expected a block-diagonal rotor matrix")
    Gp = blk(G, xp, yp, one, sy)
    Gyx = blk(G, yp, xp, sy, one)
    scale = max(np.abs(Gp).max(), 1e-300)
    if np.abs(Gyx + Gp).max() > 1e-6 * scale or np.abs(blk(G, xp, xp)).max() > 1e-6 * scale:
        raise DataError(f"{path}: G is not skew across the bending planes (expected [[0, Gp], [-Gp, 0]] in plane coordinates)")
    return Mx, Kx, Gp, xp


def load_fe(spec):
    """(RotorFE, w, phi, zeta, unbalance position, unbalance mass) from an ``FEPlant`` recipe."""
    fs = spec.fe
    path = Path(fs.path)
    raw = _load(path)
    missing = [k for k in ("M", "K", "G", "z") if k not in raw]
    if missing:
        raise DataError(f"{path}: FE model lacks {missing} (expected M, K, G, z and optionally C)")
    M, K, G = (np.atleast_2d(numeric(path, k, raw[k])) for k in ("M", "K", "G"))
    z = numeric(path, "z", raw["z"]).ravel()
    for k, X in (("M", M), ("K", K), ("G", G)):
        if X.shape != M.shape or X.shape[0] != X.shape[1]:
            raise DataError(f"{path}: {k} must be square and the size of M, got {X.shape}")
        if not np.all(np.isfinite(X)):
            raise DataError(f"{path}: {k} contains NaN or Inf")
    Mp, Kp, Gp, xp = plane_matrices(M, K, G, fs.dof_layout, path)
    if len(z) != Mp.shape[0] // 2:
        raise DataError(f"{path}: z has {len(z)} node positions, the matrices have {Mp.shape[0] // 2} nodes")
    if not np.all(np.isfinite(z)):
        raise DataError(f"{path}: z contains NaN or Inf")
    if fs.n_modes_per_plane > Mp.shape[0]:
        raise DataError(f"{path}: plant.fe.n_modes_per_plane = {fs.n_modes_per_plane} but the model has only "
                        f"{Mp.shape[0]} DOFs per bending plane ({Mp.shape[0] // 2} nodes): lower it to at most {Mp.shape[0]}")
    fe = RotorFE(z=z, Mp=Mp, Kp=Kp, Gp=Gp)
    try:
        Lm = np.linalg.cholesky(Mp)
    except np.linalg.LinAlgError:
        raise DataError(f"{path}: M is not positive definite (in the bending plane); expected a mass matrix") from None
    ev = np.sort(np.linalg.eigvalsh(np.linalg.solve(Lm, np.linalg.solve(Lm, Kp).T)))
    if np.sum(np.abs(ev) < 1e-6 * ev.max()) < 2:
        raise DataError(f"{path}: K has no rigid-body modes; give the free-free rotor (bearings are added by this tool)")
    w, phi = free_modes(fe, fs.n_modes_per_plane)
    zeta = np.full(len(w), fs.modal_damping)
    zeta[:2] = 0.0
    if "C" in raw:
        C = np.atleast_2d(np.asarray(raw["C"], float))
        Cp = C[np.ix_(xp, xp)]
        cm = phi.T @ Cp @ phi
        zeta[2:] = np.diag(cm)[2:] / (2 * w[2:])
    def at(nodes, what):
        bad = [i for i in nodes if i >= len(z)]
        if bad:
            raise DataError(f"{path}: plant.fe.{what} {bad} out of range (the model has {len(z)} nodes, 0-based)")
        return [float(z[i]) for i in nodes]

    positions = {}
    if fs.bearing_nodes is not None:
        positions["bearings"] = at(fs.bearing_nodes, "bearing_nodes")
    if fs.sensor_nodes is not None:
        positions["sensors"] = at(fs.sensor_nodes, "sensor_nodes")
    if fs.touchdown_nodes is not None:
        positions["touchdown"] = at(fs.touchdown_nodes, "touchdown_nodes")
    unb = at([fs.unbalance_node], "unbalance_node")[0] if fs.unbalance_node is not None else fs.unbalance_position_m
    return fe, w, phi, zeta, unb, fs.unbalance_mass_kg, positions


def reduction_error_percent(fe: RotorFE, n_modes: int, out_nodes, in_nodes, f_hz, zeta: float = 0.005) -> float:
    """Modal-truncation error of the free-free receptance from the input to the output nodes
    (flexible part), max over ``f_hz``, in percent of its peak."""
    w_all, phi_all = free_modes(fe, fe.Mp.shape[0])
    om = 2 * np.pi * np.asarray(f_hz)

    def rec(k):
        ro = phi_all[[2 * i for i in out_nodes], 2:k]
        ri = phi_all[[2 * i for i in in_nodes], 2:k]
        wk = w_all[2:k]
        den = wk[None, :] ** 2 - om[:, None] ** 2 + 2j * zeta * wk[None, :] * om[:, None]
        return np.einsum("ok,fk,ik->foi", ro, 1 / den, ri)

    full, red = rec(len(w_all)), rec(n_modes)
    return float(100 * np.abs(full - red).max() / np.abs(full).max())


def full_matrices(fe: RotorFE) -> dict[str, np.ndarray]:
    """The inverse of :func:`plane_matrices` for the ``xy_theta`` layout: M, K, G and z as a user's
    FE code would hand them over (per node [x, y, theta_x, theta_y])."""
    n = fe.n_nodes
    N = 4 * n
    xp = np.ravel(np.column_stack([4 * np.arange(n), 4 * np.arange(n) + 3]))
    yp = np.ravel(np.column_stack([4 * np.arange(n) + 1, 4 * np.arange(n) + 2]))
    sy = np.tile([1.0, -1.0], n)
    out = {}
    for k, Pm in (("M", fe.Mp), ("K", fe.Kp)):
        X = np.zeros((N, N))
        X[np.ix_(xp, xp)] = Pm
        X[np.ix_(yp, yp)] = sy[:, None] * Pm * sy[None, :]
        out[k] = X
    G = np.zeros((N, N))
    G[np.ix_(xp, yp)] = fe.Gp * sy[None, :]
    G[np.ix_(yp, xp)] = -(sy[:, None] * fe.Gp)
    out["G"] = G
    out["z"] = fe.z.copy()
    return out
