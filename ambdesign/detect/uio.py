"""Unknown input observers (thesis ch. 3.1, eqs. 3.1-3.14; reused on the virtual plants of
ch. 3.3, eqs. 3.27-3.31).

Plant x(t+1) = A x + B u + E f, y = C x.  Observer (3.2):

    z(t+1) = F z + T B u + K y,   x_hat = z + G y,

with G = E [(CE)^T CE]^-1 (CE)^T (3.10), T = I - G C (3.11), A_1 = T A (3.12),
F = A_1 - K_1 C (3.13), K = K_1 + F G (3.8), so that e(t+1) = F e(t) (3.4) whatever f is.
Existence (3.9): rank(CE) = rank(E) and (C, A_1) detectable.  The one-step-delayed estimate is
f_hat(t-1) = (CE)^+ [y(t) - C A x_hat(t-1) - C B u(t-1)] (3.14).

Relative degree two.  With the computation delay and the hold, C B = 0 on this plant, so
rank(CE) = 0 for actuator faults and (3.9)(i) fails.  Since C E = 0, x' = x - E f(t-1) obeys
x'(t+1) = A x' + B u + (A E) f(t-1), y = C x' exactly; the UIO is then built on (A, AE, C) and
estimates f one sample later (``shift``).  Each shift is taken only when C E is numerically
zero (``tol``), and recorded.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np
import scipy.linalg as sla


def numerical_rank(M: np.ndarray, tol: float) -> int:
    """Number of singular values above tol times the largest (and above tol absolutely for a
    zero matrix)."""
    if M.size == 0:
        return 0
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > tol * max(s[0], 1.0)))


def unobservable_unstable_modes(A: np.ndarray, C: np.ndarray, tol: float = 1e-8) -> list[complex]:
    """Eigenvalues with |z| >= 1 that fail the PBH test rank [zI - A; C] = n (undetectable modes)."""
    n = A.shape[0]
    bad = []
    for z in np.linalg.eigvals(A):
        if abs(z) >= 1 - 1e-9:
            M = np.vstack([z * np.eye(n) - A, C])
            s = np.linalg.svd(M, compute_uv=False)
            if s[-1] < tol * max(s[0], 1.0):
                bad.append(complex(z))
    return bad


@dataclass
class UIOExistence:
    rank_ce: int
    rank_e: int
    shift: int
    undetectable: list[complex] = field(default_factory=list)

    @property
    def rank_ok(self) -> bool:
        return self.rank_ce == self.rank_e

    @property
    def exists(self) -> bool:
        return self.rank_ok and not self.undetectable

    def reason(self) -> str:
        if not self.rank_ok:
            return f"rank(CE) = {self.rank_ce} < rank(E) = {self.rank_e} (condition 3.9 i)"
        if self.undetectable:
            hz = ", ".join(f"|z|={abs(z):.4f}" for z in self.undetectable[:6])
            return f"(C, A_1) not detectable (condition 3.9 ii): {len(self.undetectable)} undetectable modes ({hz})"
        return "exists"

    def summary(self) -> str:
        """:meth:`reason` with the modes summarised (count, largest |z| to 3 digits): a stable
        text for a metric."""
        if self.rank_ok and self.undetectable:
            big = max(abs(z) for z in self.undetectable)
            return (f"(C, A_1) not detectable (condition 3.9 ii): {len(self.undetectable)} undetectable modes, "
                    f"largest |z| = {big:.3g}")
        return self.reason()


@dataclass
class UIO:
    F: np.ndarray
    T: np.ndarray
    K: np.ndarray
    G: np.ndarray
    E: np.ndarray  # the input matrix the observer decouples (A^shift E)
    shift: int
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray

    def estimator(self, dt: float = 1.0) -> ct.StateSpace:
        """Inputs [u, y], output f_hat(t - 1 - shift) of eq. 3.14, as one discrete state space
        with states [z, z(t-1), y(t-1), u(t-1)]."""
        A, B, C, F, T, K, G, E = self.A, self.B, self.C, self.F, self.T, self.K, self.G, self.E
        n, m = B.shape
        p = C.shape[0]
        CEp = np.linalg.pinv(C @ E)
        Z = np.zeros
        nx = 2 * n + p + m
        Ao = Z((nx, nx))
        Ao[:n, :n] = F
        Ao[n : 2 * n, :n] = np.eye(n)
        Bo = Z((nx, m + p))
        Bo[:n, :m] = T @ B
        Bo[:n, m:] = K
        Bo[2 * n : 2 * n + p, m:] = np.eye(p)
        Bo[2 * n + p :, :m] = np.eye(m)
        Co = np.hstack([Z((E.shape[1], n)), -CEp @ C @ A, -CEp @ C @ A @ G, -CEp @ C @ B])
        Do = np.hstack([Z((E.shape[1], m)), CEp])
        return ct.ss(Ao, Bo, Co, Do, dt)


def check_existence(A, C, E, tol: float = 1e-6, max_shift: int = 3) -> tuple[UIOExistence, np.ndarray]:
    """Condition (3.9), after shifting E -> A E while C E is numerically zero (see module doc)."""
    Es = np.asarray(E, float)
    shift = 0
    while shift < max_shift and numerical_rank(C @ Es, tol) == 0 and numerical_rank(Es, tol) > 0:
        Es = A @ Es
        shift += 1
    r_ce, r_e = numerical_rank(C @ Es, tol), numerical_rank(Es, tol)
    ex = UIOExistence(rank_ce=r_ce, rank_e=r_e, shift=shift)
    if ex.rank_ok:
        CE = C @ Es
        G = Es @ np.linalg.solve(CE.T @ CE, CE.T)
        A1 = (np.eye(A.shape[0]) - G @ C) @ A
        ex.undetectable = unobservable_unstable_modes(A1, C)
    return ex, Es


def design_uio(A, B, C, E, *, q: float = 1.0, r: float = 1e-3, tol: float = 1e-6) -> tuple[UIO | None, UIOExistence]:
    """The UIO of eqs. 3.10-3.13 with K_1 from a discrete LQR on the dual pair (A_1^T, C^T)
    (state weight q I, output weight r I); ``None`` (with the failed condition) when (3.9) fails."""
    A, B, C = (np.asarray(m, float) for m in (A, B, C))
    ex, Es = check_existence(A, C, E, tol)
    if not ex.exists:
        return None, ex
    n = A.shape[0]
    CE = C @ Es
    G = Es @ np.linalg.solve(CE.T @ CE, CE.T)  # (3.10)
    T = np.eye(n) - G @ C  # (3.11)
    A1 = T @ A  # (3.12)
    X = sla.solve_discrete_are(A1.T, C.T, q * np.eye(n), r * np.eye(C.shape[0]))
    K1 = (np.linalg.solve(r * np.eye(C.shape[0]) + C @ X @ C.T, C @ X @ A1.T)).T  # dual LQR gain
    F = A1 - K1 @ C  # (3.13)
    K = K1 + F @ G  # K = K_1 + K_2, K_2 = F G (3.8)
    return UIO(F=F, T=T, K=K, G=G, E=Es, shift=ex.shift, A=A, B=B, C=C), ex
