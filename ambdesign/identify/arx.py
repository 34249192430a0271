"""MIMO ARX identification and its state-space realisation (thesis ch. 2.1).

    y(t) + A_1 y(t-1) + ... + A_na y(t-na) = B_1 u(t-nk) + ... + B_nb u(t-nk-nb+1) + e(t)

with p x p matrices A_i and p x m matrices B_j, estimated by linear least squares (QR) on the
regressor phi(t) = [y(t-1); ...; y(t-na); u(t-nk); ...; u(t-nk-nb+1)].  The realisation is the
block observer-canonical form, built directly from the coefficient matrices (no transfer-function
matrices, whose MIMO conversions misplace poles).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DataError


@dataclass
class ARXModel:
    A: list[np.ndarray]  # A_1..A_na (p x p)
    B: list[np.ndarray]  # B_1..B_nb (p x m)
    nk: int
    residual_std: np.ndarray  # per output

    @property
    def na(self) -> int:
        return len(self.A)

    @property
    def nb(self) -> int:
        return len(self.B)


def check_record(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int, name: str = "record") -> None:
    """Refuse data an ARX fit cannot stand on, with a message that says why."""
    if u.ndim != 2 or y.ndim != 2:
        raise DataError(f"{name}: u and y must be 2-D (samples x channels), got {u.shape} and {y.shape}")
    if len(u) != len(y):
        raise DataError(f"{name}: u has {len(u)} samples, y has {len(y)}")
    for sig, nm in ((u, "u"), (y, "y")):
        bad = ~np.isfinite(sig)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise DataError(f"{name}: {nm} has NaN/Inf (first at sample {r}, channel {nm}{c + 1})")
    p, m = y.shape[1], u.shape[1]
    n_par = p * na + m * nb
    n_eq = len(y) - max(na, nk + nb - 1)
    if n_eq < 10 * n_par:
        raise DataError(f"{name}: {len(y)} samples are too short for ARX(na={na}, nb={nb}, nk={nk}): "
                        f"{n_eq} equations for {n_par} parameters per output (need at least {10 * n_par})")
    su = u.std(axis=0)
    dead = [j + 1 for j in range(m) if su[j] <= 1e-9 * max(1.0, np.abs(u).max())]
    if dead:
        raise DataError(f"{name}: no excitation on input channel(s) u{dead} (constant command)")


def fit_arx(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int) -> ARXModel:
    """Least-squares MIMO ARX (all outputs at once; each output row is an independent LS)."""
    check_record(u, y, na, nb, nk)
    N, p = y.shape
    m = u.shape[1]
    t0 = max(na, nk + nb - 1)
    rows = N - t0
    Phi = np.empty((rows, p * na + m * nb))
    for i in range(na):
        Phi[:, i * p : (i + 1) * p] = -y[t0 - 1 - i : N - 1 - i]
    for j in range(nb):
        lag = nk + j
        Phi[:, p * na + j * m : p * na + (j + 1) * m] = u[t0 - lag : N - lag]
    Y = y[t0:]
    # column scaling for conditioning, then QR least squares
    sc = np.maximum(np.sqrt(np.mean(Phi**2, axis=0)), 1e-300)
    theta, *_ = np.linalg.lstsq(Phi / sc, Y, rcond=None)
    theta = theta / sc[:, None]
    res = Y - Phi @ theta
    Th = theta.T  # p x (p na + m nb)
    A = [Th[:, i * p : (i + 1) * p] for i in range(na)]
    B = [Th[:, p * na + j * m : p * na + (j + 1) * m] for j in range(nb)]
    return ARXModel(A=A, B=B, nk=nk, residual_std=res.std(axis=0))


def realise(model: ARXModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Block observer-canonical realisation of the ARX model, order p * max(na, nk + nb - 1).

    x_1(t+1) = -A_1 x_1 + x_2 + Bt_1 u,  ...,  x_n(t+1) = -A_n x_1 + Bt_n u,  y = x_1,
    where Bt_i = B_{i-nk+1} (zero outside 1..nb).  Needs nk >= 1 (D = 0)."""
    if model.nk < 1:
        raise ValueError("nk must be at least 1 (the computation delay makes D = 0)")
    p, m = model.B[0].shape
    n = max(model.na, model.nk + model.nb - 1)
    A = np.zeros((p * n, p * n))
    B = np.zeros((p * n, m))
    for i in range(n):
        if i < model.na:
            A[i * p : (i + 1) * p, :p] = -model.A[i]
        if i + 1 < n:
            A[i * p : (i + 1) * p, (i + 1) * p : (i + 2) * p] = np.eye(p)
        j = i + 1 - model.nk  # Bt_{i+1} = B_{i+1-nk+1} -> index j
        if 0 <= j < model.nb:
            B[i * p : (i + 1) * p] = model.B[j]
    C = np.zeros((p, p * n))
    C[:, :p] = np.eye(p)
    return A, B, C, np.zeros((p, m))
