"""Refinement of an identified model against the sine-sweep FRD: with the poles (A) fixed, the
input and output matrices are re-fitted by alternating weighted linear least squares,

    min_{B, C}  sum_k || W_k (P_meas(z_k) - C (z_k I - A)^-1 B) ||_F^2,   W_k = 1 / ||P_meas(z_k)||_F,

each half-step linear in the unknown (B given C, then C given B).  The per-frequency weight makes
the fit relative, so the low-frequency band that fixes the rigid-body dynamics counts as much as
the resonances.  Written by hand: no library on the design card fits a MIMO state space to FRD.
"""

from __future__ import annotations

import numpy as np


def refit_bc(A, B, C, D, f_hz: np.ndarray, P_meas: np.ndarray, dt: float, iterations: int = 6):
    """Return (A, B', C', D) with B', C' from the alternating least squares above."""
    A, B, C = (np.asarray(m, float) for m in (A, B, C))
    n = A.shape[0]
    z = np.exp(2j * np.pi * np.asarray(f_hz) * dt)
    R = np.linalg.inv(z[:, None, None] * np.eye(n)[None] - A[None])  # (F, n, n)
    w = 1.0 / np.linalg.norm(P_meas, axis=(1, 2))
    Pw = P_meas * w[:, None, None]

    def lstsq_real(M, rhs):
        Mr = np.vstack([M.real, M.imag])
        rr = np.vstack([rhs.real, rhs.imag])
        return np.linalg.lstsq(Mr, rr, rcond=None)[0]

    for _ in range(iterations):
        # B given C: P_k = (C R_k) B  ->  stack the (p x n) blocks over k
        M = (C[None] @ R) * w[:, None, None]  # (F, p, n)
        B = lstsq_real(M.reshape(-1, n), Pw.reshape(-1, Pw.shape[2]))
        # C given B: P_k^T = (R_k B)^T C^T
        N = (R @ B[None]) * w[:, None, None]  # (F, n, m)
        Ct = lstsq_real(N.transpose(0, 2, 1).reshape(-1, n), Pw.transpose(0, 2, 1).reshape(-1, Pw.shape[1]))
        C = Ct.T
    return A, B, C, np.asarray(D, float)
