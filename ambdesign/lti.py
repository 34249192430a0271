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


def freqresp_schur(sys, f_hz, dt: float, *, solver: str = "lapack") -> np.ndarray:
    """The same frequency response through one complex Schur form A = Z T Z^H and a triangular
    solve per frequency: O(n^2) per point instead of O(n^3), for long grids on high-order systems
    (dense rechecks, reduction screening).  Backward stable, but on very ill-conditioned (zI - A)
    it can lose digits that :func:`freqresp` keeps; use it for norms, not for the bench plant's
    FRD.

    ``solver="lapack"`` hands the triangular solve to LAPACK (ZTRTRS) directly: scipy's
    ``solve_triangular`` spends more in its argument checks than in the solve on these 20-200
    state systems (the invert stage makes some 37 000 of them).  The call is the one
    ``solve_triangular`` makes for a C-ordered matrix (the transposed, lower-triangular system),
    so the result is bit for bit that of ``solver="scipy"`` (the path before issue 19, kept for
    ``benchmarks/bench_chain.py``).

    Parameters
    ----------
    sys : StateSpace or (A, B, C, D)
        The system, sample time ``dt`` (s).
    f_hz : (F,) array_like
        Frequencies (Hz).
    solver : {"lapack", "scipy"}

    Returns
    -------
    (F, ny, nu) complex array
    """
    z, out, bal = _balanced(sys, f_hz, dt)
    if bal is None:
        return out
    Ab, Bb, Cb, D = bal
    n = Ab.shape[0]
    T, Z = sla.schur(Ab.astype(complex), output="complex")
    Bt = Z.conj().T @ Bb
    Ct = Cb @ Z
    idx = np.diag_indices(n)
    if solver == "scipy":
        for k, zk in enumerate(z):
            M = -T.copy()
            M[idx] += zk
            out[k] = Ct @ sla.solve_triangular(M, Bt, check_finite=False) + D
        return out
    Mt = (-T).T  # (zI - T)^T, Fortran-ordered, its diagonal set per frequency
    diag = np.diagonal(Mt).copy()
    trtrs = sla.lapack.get_lapack_funcs("trtrs", (Mt, Bt))
    for k, zk in enumerate(z):
        Mt[idx] = diag + zk
        x, info = trtrs(Mt, Bt, lower=1, trans=1)
        if info > 0:
            raise np.linalg.LinAlgError(f"singular matrix: resolution failed at diagonal {info - 1}")
        out[k] = Ct @ x + D
    return out


#: largest 1-norm condition number of the eigenvector matrix for which :func:`freqresp_modal`
#: uses the modal form; above it (a near-defective A) it falls back to :func:`freqresp`.  The
#: modal form's error grows like eps * cond(V) beyond the LU solve's, so 1e4 keeps it within
#: four digits of the solve (about 1e-12 relative on the stabilise search's controllers, whose
#: cond(V) is 6 to 200).
MODAL_COND_MAX = 1e4


def freqresp_modal(sys, f_hz, dt: float, cond_max: float = MODAL_COND_MAX) -> np.ndarray:
    """The frequency response C (zI - A)^-1 B + D (as :func:`freqresp`, (F, ny, nu)) on all
    frequencies at once from one eigen-decomposition A = V diag(lambda) V^-1:

        G(z) = (C V) diag(1 / (z - lambda)) (V^-1 B) + D,

    O(n^3 + F ny n nu) instead of F LU solves of order n.  When the eigenvector matrix is
    ill-conditioned (1-norm condition number above ``cond_max``, a near-defective A) or not
    finite, the result is that of :func:`freqresp` (one LU solve per frequency), so the answer is
    never worse than about ``eps * cond_max`` relative to the solve (see :func:`modal_inverse`).

    Parameters
    ----------
    sys : StateSpace or (A, B, C, D)
        The system (discrete when ``dt`` > 0).
    f_hz : (F,) array_like
        Frequencies (Hz).
    dt : float
        Sample time (s); 0 for continuous time (G(j 2 pi f)).
    cond_max : float
        Largest accepted cond(V); see :data:`MODAL_COND_MAX`.

    Returns
    -------
    (F, ny, nu) complex array
    """
    A, B, C, D = matrices(sys)
    f = np.atleast_1d(np.asarray(f_hz, float))
    if A.shape[0] == 0:
        return np.broadcast_to(D.astype(complex), (len(f),) + D.shape).copy()
    lam, V = np.linalg.eig(A)
    Vi = modal_inverse(V, cond_max)
    if Vi is None:
        return freqresp(sys, f_hz, dt)
    CV, VB = C @ V, Vi @ B
    ny, nu = D.shape
    W = (CV.T[:, :, None] * VB[:, None, :]).reshape(len(lam), ny * nu)  # residue of mode k: CV[:, k] VB[k, :]
    return (modal_kernel(lam, f, dt) @ W).reshape(len(f), ny, nu) + D[None]


def modal_inverse(V: np.ndarray, cond_max: float = MODAL_COND_MAX) -> np.ndarray | None:
    """V^-1 of an eigenvector matrix ``V`` when V is finite, invertible and its 1-norm condition
    number ||V||_1 ||V^-1||_1 is at most ``cond_max``; None otherwise: the test by which the modal
    evaluations fall back to the LU solve (the inverse is needed anyway, so the test costs one
    norm, not the SVD of a 2-norm condition number)."""
    if not np.all(np.isfinite(V)):
        return None
    try:
        Vi = np.linalg.inv(V)
    except np.linalg.LinAlgError:
        return None
    ok = np.all(np.isfinite(Vi)) and np.linalg.norm(V, 1) * np.linalg.norm(Vi, 1) <= cond_max
    return Vi if ok else None


def modal_kernel(lam: np.ndarray, f_hz: np.ndarray, dt: float) -> np.ndarray:
    """1 / (z - lambda_k) at z = e^{j 2 pi f dt} (j 2 pi f for dt = 0): the (F, n) matrix that
    maps the residues of the modes ``lam`` to the frequency response."""
    f = np.asarray(f_hz, float)
    z = np.exp(2j * np.pi * f * dt) if dt else 2j * np.pi * f
    return 1.0 / (z[:, None] - lam[None, :])
