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
estimates f one sample later (``shift``).  Each shift is taken when C E is numerically zero
(absolute rule: every singular value below ``tol``) or, with ``shift_tol`` > 0, small against
the next Markov parameter (relative rule, :func:`ce_negligible`):

    ||C E||_2 <= shift_tol ||C A E||_2,

and recorded.  The relative rule is for an identified model: a balanced truncation of a plant
with C B = 0 keeps a residue of C B (zoo s0-003: ||C B_12|| 3.9e-4 against ||C A B_12|| 0.218,
ratio 1.8e-3) that passes the absolute test, so that (3.10) builds G = E (CE)^+ on a near-zero
C E: a gain of 1 / sigma_min(CE) that sends A_1 = T A (3.12) unstable modes (|z| 78 there) and
fails (3.9)(ii).  Neglecting C E after the shift leaves the shifted model y = C x' + (C E) f(t-1)
whose effect on the estimate is, exactly, H_y(z) (C E) z^-1 f (H_y the y-path of (3.14)): the
shift stands only where that gain is at most ``shift_tol`` at every frequency
(:func:`neglected_error`), else it is refused and recorded.  The ratio alone does not bound it:
H_y inverts the fault path, and on s0-003 the 1.8e-3 residue moves the estimate by 0.66 of the
fault at 4-13 Hz (14 at the worst frequency): the residue is an invariant zero pair of the model's
fault path (|z| 78, 5.53) that no exact UIO of that model inverts stably.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np
import scipy.linalg as sla

from ..numerics import markov_ratio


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
    """Condition (3.9) on (A, A^shift E, C).  ``ce_ratio``: ||C E||_2 / ||C A E||_2 of the
    unshifted E (the relative rule's reading, :func:`ce_negligible`); ``shift_rule``: which rule
    took the shifts (``none``, ``absolute`` or ``relative``)."""

    rank_ce: int
    rank_e: int
    shift: int
    undetectable: list[complex] = field(default_factory=list)
    ce_ratio: float = float("nan")
    shift_rule: str = "none"
    neglect_error: float = float("nan")  # :func:`neglected_error` of the relative rule's shift (nan: none taken)
    shift_refused: bool = False  # the relative rule's shift refused: neglect_error above shift_tol

    @property
    def rank_ok(self) -> bool:
        return self.rank_ce == self.rank_e

    @property
    def exists(self) -> bool:
        return self.rank_ok and not self.undetectable

    def reason(self) -> str:
        return self._reason() + (f"; the relative shift refused: neglecting C E (||C E|| / ||C A E|| {self.ce_ratio:.2g}) "
                                 f"moves the estimate by {self.neglect_error:.3g} of the fault" if self.shift_refused else "")

    def _reason(self) -> str:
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


def ce_negligible(A, C, E, tol: float, shift_tol: float = 0.0) -> str | None:
    """Which rule finds C E zero, or None: ``absolute`` when rank(C E) = 0 at ``tol`` (condition
    (3.9)(i) cannot hold), ``relative`` when ||C E||_2 <= ``shift_tol`` ||C A E||_2 (module doc)."""
    if numerical_rank(C @ E, tol) == 0:
        return "absolute"
    if shift_tol > 0 and markov_ratio(A, C, E) <= shift_tol:
        return "relative"
    return None


def check_existence(A, C, E, tol: float = 1e-6, max_shift: int = 3,
                    shift_tol: float = 0.0) -> tuple[UIOExistence, np.ndarray]:
    """Condition (3.9) (thesis ch. 3.1: (i) rank(CE) = rank(E), (ii) (C, A_1) detectable with
    A_1 of (3.12)), after shifting E -> A E while :func:`ce_negligible` finds C E zero (module
    doc); ``shift_tol`` 0 is the absolute rule alone.  Returns the existence record and A^shift E
    (n, m)."""
    Es = np.asarray(E, float)
    shift, rules = 0, []
    ratio = markov_ratio(A, C, Es)
    while shift < max_shift and numerical_rank(Es, tol) > 0:
        rule = ce_negligible(A, C, Es, tol, shift_tol)
        if rule is None:
            break
        rules.append(rule)
        Es = A @ Es
        shift += 1
    r_ce, r_e = numerical_rank(C @ Es, tol), numerical_rank(Es, tol)
    ex = UIOExistence(rank_ce=r_ce, rank_e=r_e, shift=shift, ce_ratio=ratio,
                      shift_rule="relative" if "relative" in rules else ("absolute" if rules else "none"))
    if ex.rank_ok:
        CE = C @ Es
        G = Es @ np.linalg.solve(CE.T @ CE, CE.T)
        A1 = (np.eye(A.shape[0]) - G @ C) @ A
        ex.undetectable = unobservable_unstable_modes(A1, C)
    return ex, Es


def _build(A, B, C, Es, shift: int, q: float, r: float) -> UIO:
    """The observer matrices (3.10)-(3.13), (3.8) on (A, Es, C)."""
    n = A.shape[0]
    CE = C @ Es
    G = Es @ np.linalg.solve(CE.T @ CE, CE.T)  # (3.10)
    T = np.eye(n) - G @ C  # (3.11)
    A1 = T @ A  # (3.12)
    X = sla.solve_discrete_are(A1.T, C.T, q * np.eye(n), r * np.eye(C.shape[0]))
    K1 = (np.linalg.solve(r * np.eye(C.shape[0]) + C @ X @ C.T, C @ X @ A1.T)).T  # dual LQR gain
    F = A1 - K1 @ C  # (3.13)
    K = K1 + F @ G  # K = K_1 + K_2, K_2 = F G (3.8)
    return UIO(F=F, T=T, K=K, G=G, E=Es, shift=shift, A=A, B=B, C=C)


def neglected_error(uio: UIO, E: np.ndarray) -> float:
    """The shifted UIO's estimate error on the model it neglects C A^k E in (k < shift), as a gain:
    the H-infinity norm of H_y(z) D(z), D(z) = sum_{k < shift} C A^k E z^-(k+1) (p, m), H_y the
    (3.14) estimator's y -> f_hat path (python-control's ``linfnorm``, SLICOT AB13DD: the peak over
    every frequency, which a frequency grid can miss on a lightly damped observer).

    After s shifts the model is, exactly, x'(t+1) = A x' + B u + A^s E f(t-s), y = C x' + D(z) f
    with x' = x - sum_{k<s} A^k E f(t-1-k); the UIO is exact for D = 0 and linear, so on the model
    f_hat - f(delayed) = H_y(z) D(z) f: the error relative to the fault, for every fault and from
    any state.  ``E`` (n, m) the unshifted fault input; inf where the estimator is not stable."""
    A, C = uio.A, uio.C
    est = uio.estimator(1.0)
    m, mf = uio.B.shape[1], E.shape[1]
    Hy = ct.ss(est.A, est.B[:, m:], est.C, est.D[:, m:], 1.0)
    s = uio.shift
    # D(z) as a delay line: state [f(t-1); ...; f(t-s)], output sum_k C A^k E f(t-1-k)
    Ad = np.zeros((s * mf, s * mf))
    Ad[mf:, :-mf] = np.eye((s - 1) * mf)
    Bd = np.vstack([np.eye(mf), np.zeros(((s - 1) * mf, mf))])
    Cd = np.hstack([C @ np.linalg.matrix_power(A, k) @ E for k in range(s)])
    D = ct.ss(Ad, Bd, Cd, np.zeros((C.shape[0], mf)), 1.0)
    if np.max(np.abs(np.linalg.eigvals(est.A)), initial=0.0) >= 1.0:
        return float("inf")
    return float(ct.linfnorm(ct.series(D, Hy))[0])


def design_uio(A, B, C, E, *, q: float = 1.0, r: float = 1e-3, tol: float = 1e-6,
               shift_tol: float = 0.0) -> tuple[UIO | None, UIOExistence]:
    """The UIO of eqs. 3.10-3.13 with K_1 from a discrete LQR on the dual pair (A_1^T, C^T)
    (state weight q I, output weight r I); ``None`` (with the failed condition) when (3.9) fails.
    ``tol``, ``shift_tol``: the shift rules of :func:`check_existence`.  A shift the relative rule
    took stands only if the estimate error it causes on the model, :func:`neglected_error`, is at
    most ``shift_tol`` (the fault's share); otherwise the shift is refused (recorded in
    ``neglect_error``, ``shift_refused``) and the UIO is the one without it, which may not exist."""
    A, B, C = (np.asarray(m, float) for m in (A, B, C))
    E = np.asarray(E, float)
    ex, Es = check_existence(A, C, E, tol, shift_tol=shift_tol)
    uio = _build(A, B, C, Es, ex.shift, q, r) if ex.exists else None
    if ex.shift_rule == "relative" and uio is not None:
        err = neglected_error(uio, E)
        if err > shift_tol:  # not a UIO of the model to the fault's share shift_tol: refused
            ex, Es = check_existence(A, C, E, tol)
            ex.shift_refused, ex.shift_rule = True, "relative_refused"
            uio = _build(A, B, C, Es, ex.shift, q, r) if ex.exists else None
        ex.neglect_error = err
    return uio, ex
