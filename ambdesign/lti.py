"""Small LTI helpers shared by every stage."""

from __future__ import annotations

import control as ct
import numpy as np
import scipy.linalg as sla


def matrices(sys) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    if isinstance(sys, ct.StateSpace):
        return tuple(np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    return tuple(np.atleast_2d(np.asarray(m, float)) for m in sys)


def _balanced(sys, f_hz, dt: float):
    """Shared set-up of the two evaluations: the points z, the output array (filled with D for a
    static system) and the diagonally scaled (A, B, C) (LAPACK gebal, no permutation)."""
    A, B, C, D = matrices(sys)
    f = np.atleast_1d(np.asarray(f_hz, float))
    z = np.exp(2j * np.pi * f * dt) if dt else 2j * np.pi * f
    out = np.empty((len(f), C.shape[0], B.shape[1]), complex)
    if A.shape[0] == 0:
        out[:] = D
        return z, out, None
    Ab, (sc, _) = sla.matrix_balance(A, permute=False, separate=True)
    return z, out, (Ab, B / sc[:, None], C * sc[None, :], D)


def freqresp(sys, f_hz, dt: float, chunk: int = 64) -> np.ndarray:
    """Frequency response G(e^{j 2 pi f dt}) = C (zI - A)^-1 B + D as an (F, ny, nu) array
    (for dt = 0, G(j 2 pi f)).

    Diagonal state scaling (LAPACK gebal, no permutation), then one backward-stable LU solve per
    frequency, stacked.  Written here because python-control's evaluation (and a Hessenberg
    reduction) loses five to six digits on the 100-state bench plant, whose (zI - A) has a
    condition number near 1e12; this keeps 1e-14 against a 40-digit mpmath solve."""
    z, out, bal = _balanced(sys, f_hz, dt)
    if bal is None:
        return out
    Ab, Bb, Cb, D = bal
    n = Ab.shape[0]
    eye = np.eye(n)
    for a in range(0, len(z), chunk):
        zz = z[a : a + chunk]
        M = zz[:, None, None] * eye[None] - Ab[None]
        X = np.linalg.solve(M, np.broadcast_to(Bb, (len(zz),) + Bb.shape).astype(complex))
        out[a : a + chunk] = Cb[None] @ X + D[None]
    return out


def freqresp_schur(sys, f_hz, dt: float) -> np.ndarray:
    """The same frequency response through one complex Schur form A = Z T Z^H and a triangular
    solve per frequency: O(n^2) per point instead of O(n^3), for long grids on high-order systems
    (dense rechecks, reduction screening).  Backward stable, but on very ill-conditioned (zI - A)
    it can lose digits that :func:`freqresp` keeps; use it for norms, not for the bench plant's
    FRD."""
    z, out, bal = _balanced(sys, f_hz, dt)
    if bal is None:
        return out
    Ab, Bb, Cb, D = bal
    n = Ab.shape[0]
    T, Z = sla.schur(Ab.astype(complex), output="complex")
    Bt = Z.conj().T @ Bb
    Ct = Cb @ Z
    for k, zk in enumerate(z):
        M = -T.copy()
        M[np.diag_indices(n)] += zk
        out[k] = Ct @ sla.solve_triangular(M, Bt, check_finite=False) + D
    return out
