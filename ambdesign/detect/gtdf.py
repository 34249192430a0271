"""Game-theoretic detection filters (thesis ch. 3.2-3.3, 4.3).

- Detection space W_i* of the nuisance inputs (eqs. 3.18-3.23, Algorithm 1) and the residual
  projector H_i = I - C W* [(C W*)^T C W*]^-1 (C W*)^T (3.19).
- Observer gain from the steady state of the game Riccati equation (3.25 / 4.19),
  L_i = 2 gamma M^-1 C^T V^-1 (3.26 / 4.20).  The thesis writes the recursion with A^-1; here it
  is propagated in P = M^-1 without any inverse of A (the bench model's A can be singular):
  with Sigma = A P A^T + (2 gamma)^-1 E_bar N^-1 E_bar^T, the matrix-inversion lemma turns
  (3.25) into P+ = (Sigma^-1 + C^T R C)^-1 = Sigma - Sigma C^T R (I + C Sigma C^T R)^-1 C Sigma,
  R = 2 (gamma V^-1 - H Q H).  :func:`riccati_thesis_form` keeps (3.25) as written, for the
  tests where A is invertible.
- The target-fault estimator: a UIO on the virtual plant (A - L_i C, E_i, H_i C) (3.27-3.31),
  its transfer function G_i(z) (3.32/3.33) and the DC normalisation lambda_i (3.34).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np
import scipy.linalg as sla

from ..numerics import spectral_radius
from .uio import UIO, UIOExistence, design_uio


def _orth(M: np.ndarray, thr: float) -> np.ndarray:
    if M.size == 0:
        return M.reshape(M.shape[0], 0)
    U, s, _ = np.linalg.svd(M, full_matrices=False)
    return U[:, s > thr * max(s[0] if len(s) else 0.0, 1e-300)]


def _null(M: np.ndarray, thr: float) -> np.ndarray:
    """Right null space from the SVD, singular values below thr (relative) counted as zero."""
    _, s, Vt = np.linalg.svd(M)
    smax = s[0] if len(s) else 1.0
    rank = int(np.sum(s > thr * smax))
    return Vt[rank:].T


@dataclass
class DetectionSpace:
    W: np.ndarray  # orthonormal basis of Im W*
    sigma_min_before: float  # smallest singular value of [W N_c] before the iteration
    sigma_min_after: float
    iterations: int
    #: sigma_min of [W* N_c] (relative to the largest) at the start and after each iteration (Fig. 4.5)
    history: list[float] = field(default_factory=list)


def detection_space(A: np.ndarray, C: np.ndarray, E_bar: np.ndarray, thr: float = 1e-6, max_iter: int = 20) -> DetectionSpace:
    """Algorithm 1: grow Im E_bar by A on its part inside Ker C until [W* N_c] has full column
    rank (its smallest singular value above ``thr``, relative to the largest)."""
    W = _orth(E_bar, thr)
    Nc = _null(C, thr)

    def smin(W_):
        K = np.hstack([W_, Nc])
        s = np.linalg.svd(K, compute_uv=False)
        return float(s[-1] / s[0]) if K.shape[1] <= K.shape[0] else 0.0

    s0 = smin(W)
    s = s0
    it = 0
    history = [s0]
    while s < thr and it < max_iter:
        K = np.hstack([W, Nc])
        Nk = _null(K, thr)
        nw = W.shape[1]
        coeff = Nk[:nw]  # W coeff = -N_c (.) : the part of Im W inside Ker C
        E_hat = W @ coeff
        comp = _null(coeff.T, thr)  # complement of Im coeff in R^nw
        E_tilde = W @ comp
        W = _orth(np.hstack([E_tilde, A @ E_hat]), thr)
        s = smin(W)
        history.append(s)
        it += 1
    return DetectionSpace(W=W, sigma_min_before=s0, sigma_min_after=s, iterations=it, history=history)


def stacked_singular_values(W: np.ndarray, C: np.ndarray, thr: float = 1e-6) -> np.ndarray:
    """Singular values of [W N_c] relative to the largest, descending, with one zero for each
    column beyond the row count (those directions are dependent by dimension); N_c a basis of
    Ker C (the quantity of (3.20) and Fig. 4.5)."""
    K = np.hstack([W, _null(C, thr)])
    s = np.linalg.svd(K, compute_uv=False)
    s = s / max(s[0], 1e-300)
    return np.concatenate([s, np.zeros(max(K.shape[1] - K.shape[0], 0))])


def direct_space(A_bar: np.ndarray, E_bar: np.ndarray, thr: float = 1e-6) -> np.ndarray:
    """The direct computation of (3.18): an orthonormal basis of
    Im [E_bar, A_bar E_bar, ..., A_bar^(n-1) E_bar] (A_bar = A - L C), each block normalised
    before the rank decision (relative threshold ``thr``).  Fig. 4.5 sets it against Algorithm 1."""
    blocks, M = [], _orth(E_bar, thr)
    for _ in range(A_bar.shape[0]):
        blocks.append(M)
        M = A_bar @ M
        M = M / np.maximum(np.linalg.norm(M, axis=0), 1e-300)
    return _orth(np.hstack(blocks), thr)


def projector(C: np.ndarray, W: np.ndarray) -> np.ndarray:
    """H = I - CW [(CW)^T CW]^-1 (CW)^T (3.19), via an orthonormal basis of Im CW."""
    U = _orth(C @ W, 1e-10)
    return np.eye(C.shape[0]) - U @ U.T


def convergence_margin(C, H, Q, V, gamma) -> float:
    """Smallest eigenvalue of gamma V^-1 - H Q H: with C of full row rank, C^T (.) C >= 0, the
    sufficient condition of (3.25), holds exactly when this is >= 0."""
    Mx = gamma * np.linalg.inv(V) - H @ Q @ H
    return float(np.min(np.linalg.eigvalsh((Mx + Mx.T) / 2)))


class GTDFDesignError(ValueError):
    """The game Riccati equation (3.25) has no usable steady state on this model with these weights
    (the message says why and which recipe key to change)."""


@dataclass
class RiccatiSolution:
    """Steady state of (3.25) with how it was obtained (recorded in the detect artefact)."""

    P: np.ndarray  # a-posteriori P = M^-1
    solver: str  # "schur" (scipy's generalized Schur method) or "doubling" (SDA + Newton refinement)
    residual: float  # ||F(P) - P|| / ||P||, F one step of the inverse-free recursion (3.25)
    kalman_radius: float  # spectral radius of A - A P C^T R C (the Riccati's own predictor)
    note: str = ""  # why the Schur method was not used, when it was not


def _filter_dare_terms(A, C, E_bar, H, Q, V, N, gamma, eps):
    n = A.shape[0]
    R = 2.0 * (gamma * np.linalg.inv(V) - H @ Q @ H)
    R = (R + R.T) / 2
    Wn = E_bar @ np.linalg.solve(N, E_bar.T) / (2.0 * gamma) + eps * np.eye(n)
    Rinv = np.linalg.inv(R)
    return R, (Wn + Wn.T) / 2, (Rinv + Rinv.T) / 2


def _posterior(S, C, Rinv):
    P = S - S @ C.T @ np.linalg.solve(C @ S @ C.T + Rinv, C @ S)
    return (P + P.T) / 2


def riccati_residual(P, A, C, Wn, Rinv) -> float:
    """Relative residual ||F(P) - P|| / ||P|| of the steady state of (3.25) in its inverse-free
    form (module docstring): F(P) = S - S C^T (C S C^T + R^-1)^-1 C S, S = A P A^T + Wn."""
    Pn = _posterior(A @ P @ A.T + Wn, C, Rinv)
    return float(np.linalg.norm(Pn - P) / max(np.linalg.norm(P), 1e-300))


def dare_doubling(A, C, Wn, Rn, tol: float = 1e-14, max_iter: int = 100, newton_steps: int = 2) -> tuple[np.ndarray, int]:
    """A-priori solution X of the filter DARE X = A X A^T - A X C^T (C X C^T + Rn)^-1 C X A^T + Wn
    (the steady state of (3.25) before the measurement update) by the structure-preserving
    doubling algorithm (Chu, Fan, Lin, Linear Algebra Appl. 396, 2005), followed by Newton
    (Kleinman/Hewer) refinement steps, each a Stein equation on the closed loop A - K C.

    Doubling needs no eigenvalue reordering, so it does not share the failure of the generalized
    Schur method (LAPACK ``tgsen`` refusing to reorder a badly conditioned pencil) on the
    ill-conditioned game Riccati of the GTDF (nuisance weight N^-1 / (2 gamma) about 1e10 against
    a measurement weight about 1e-5).  Its error falls as rho^(2^k), rho the spectral radius of
    the stabilised closed loop, so even rho = 0.9999 needs about 17 doublings.

    Returns (X, doublings); ValueError when the doubling does not settle in ``max_iter`` steps
    (a pencil eigenvalue on the unit circle: no stabilising solution)."""
    n = A.shape[0]
    Ak = np.array(A, float).T  # control form X = Ak^T X (I + G X)^-1 Ak + H
    G = C.T @ np.linalg.solve(Rn, C)
    G = (G + G.T) / 2
    Hk = np.array(Wn, float)
    eye = np.eye(n)
    for k in range(max_iter):
        Mk = eye + G @ Hk
        MA = np.linalg.solve(Mk, Ak)
        MG = np.linalg.solve(Mk, G)
        Hn = Hk + Ak.T @ Hk @ MA
        G = Ak @ MG @ Ak.T + G
        Ak = Ak @ MA
        G, Hn = (G + G.T) / 2, (Hn + Hn.T) / 2
        if not np.all(np.isfinite(Hn)):
            raise ValueError("doubling diverged (no stabilising solution of the game Riccati equation)")
        d = np.linalg.norm(Hn - Hk) / max(np.linalg.norm(Hn), 1e-300)
        Hk = Hn
        if d < tol:
            break
    else:
        raise ValueError(f"doubling did not settle in {max_iter} steps (a pencil eigenvalue on the unit circle: "
                         "no stabilising solution of the game Riccati equation)")
    X = Hk
    for _ in range(newton_steps):  # X = Acl X Acl^T + K Rn K^T + Wn with K from the current X
        K = A @ X @ C.T @ np.linalg.inv(C @ X @ C.T + Rn)
        Acl = A - K @ C
        if spectral_radius(Acl) >= 1.0:
            break
        Xn = sla.solve_discrete_lyapunov(Acl, K @ Rn @ K.T + Wn)
        X = (Xn + Xn.T) / 2
    return X, k + 1


def _schur_dare(A, C, Wn, Rinv) -> np.ndarray:
    """A-priori solution of the filter DARE by scipy's generalized Schur method (balanced)."""
    return sla.solve_discrete_are(A.T, C.T, Wn, Rinv)


def solve_game_riccati(A, C, E_bar, H, Q, V, N, gamma, eps: float = 0.0, tol: float = 1e-6) -> RiccatiSolution:
    """Steady state P = M^-1 of (3.25), checked.  The inverse-free recursion is the Kalman filter
    Riccati recursion with process noise Sigma_w = (2 gamma)^-1 E_bar N^-1 E_bar^T and
    measurement noise R^-1, R = 2 (gamma V^-1 - H Q H), so its fixed point is the a-posteriori P
    of the filter algebraic Riccati equation.  First scipy's ``solve_discrete_are`` on
    (A^T, C^T) (generalized Schur method); where it fails (the reordering of an ill-conditioned
    pencil, seen on identified models above about 18 states) or returns a solution that is not
    the stabilising one or leaves a residual above ``tol``, the doubling algorithm
    (:func:`dare_doubling`) on the problem scaled by ||R|| (the gain does not change when Sigma_w
    and R^-1 are scaled together).  GTDFDesignError (with the reason) when neither gives a
    stabilising solution within ``tol``.  ``eps`` adds eps I to Sigma_w."""
    R, Wn, Rinv = _filter_dare_terms(A, C, E_bar, H, Q, V, N, gamma, eps)

    def check(P):
        res = riccati_residual(P, A, C, Wn, Rinv)
        rho = spectral_radius(A - A @ P @ C.T @ R @ C)
        psd = np.min(np.linalg.eigvalsh(P)) >= -1e-9 * max(np.linalg.norm(P, 2), 1e-300)
        return res, rho, bool(psd and np.all(np.isfinite(P)))

    note = ""
    try:
        P = _posterior(_schur_dare(A, C, Wn, Rinv), C, Rinv)
        res, rho, ok = check(P)
        if ok and res <= tol and rho < 1.0:
            return RiccatiSolution(P, "schur", res, rho)
        note = (f"Schur solution rejected (residual {res:.2e}, predictor radius {rho:.6f}"
                f"{'' if ok else ', not positive semidefinite'})")
    except (np.linalg.LinAlgError, ValueError) as exc:
        note = f"Schur method failed: {str(exc).splitlines()[0][:160]}"
    s = 1.0 / np.linalg.norm(Rinv, 2)
    try:
        X, _ = dare_doubling(A, C, Wn * s, Rinv * s)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise GTDFDesignError(f"the game Riccati equation (3.25) has no stabilising solution: {note}; {exc}") from exc
    P = _posterior(X / s, C, Rinv)
    res, rho, ok = check(P)
    if not (ok and res <= tol and rho < 1.0):
        raise GTDFDesignError(f"the game Riccati equation (3.25) has no stabilising solution: {note}; doubling gave "
                              f"residual {res:.2e}, predictor radius {rho:.6f}")
    return RiccatiSolution(P, "doubling", res, rho, note)


def steady_state(A, C, E_bar, H, Q, V, N, gamma, eps: float = 0.0) -> np.ndarray:
    """Steady state P = M^-1 of (3.25) (:func:`solve_game_riccati`, its P only).  Needs R > 0,
    i.e. the convergence condition of (3.25) strictly; ``eps`` adds eps I to Sigma_w where
    (A, E_bar) leaves unstable modes unexcited."""
    return solve_game_riccati(A, C, E_bar, H, Q, V, N, gamma, eps=eps).P


def riccati(A, C, E_bar, H, Q, V, N, gamma, tol: float = 1e-12, max_iter: int = 20000, P0=None):
    """Iterate (3.25) in the inverse-free form of the module docstring (reference for tests)."""
    n = A.shape[0]
    R = 2.0 * (gamma * np.linalg.inv(V) - H @ Q @ H)
    R = (R + R.T) / 2
    Wn = E_bar @ np.linalg.solve(N, E_bar.T) / (2.0 * gamma)
    P = np.eye(n) if P0 is None else P0
    for it in range(max_iter):
        S = A @ P @ A.T + Wn
        CS = C @ S
        Pn = S - CS.T @ R @ np.linalg.solve(np.eye(C.shape[0]) + CS @ C.T @ R, CS)
        Pn = (Pn + Pn.T) / 2
        if np.linalg.norm(Pn - P) <= tol * max(np.linalg.norm(Pn), 1e-300):
            return Pn, it + 1
        P = Pn
    raise ValueError(f"game Riccati recursion did not converge in {max_iter} steps")


def riccati_thesis_form(A, C, E_bar, H, Q, V, N, gamma, steps: int, M0=None):
    """(3.25) as printed, with A_hat = A^-1 (A must be invertible); returns M after ``steps``."""
    Ah = np.linalg.inv(A)
    n = A.shape[0]
    M = np.eye(n) if M0 is None else M0
    Th = 2.0 * C.T @ (gamma * np.linalg.inv(V) - H @ Q @ H) @ C
    for _ in range(steps):
        S = Ah.T @ M @ Ah
        M = S + Th - S @ E_bar @ np.linalg.solve(2 * gamma * N + E_bar.T @ S @ E_bar, E_bar.T @ S)
        M = (M + M.T) / 2
    return M


@dataclass
class GTDF:
    index: int  # target channel (0-based)
    H: np.ndarray
    L: np.ndarray
    space: DetectionSpace
    convergence_margin: float
    uio: UIO | None
    existence: UIOExistence
    lam: float  # DC normalisation lambda_i of (3.34)
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    L_printed: np.ndarray | None = None  # 2 gamma M^-1 C^T V^-1 of (3.26) as printed
    rho_printed: float = np.nan  # spectral radius of A - L_printed C
    gain_form: str = "predictor"
    #: the weight Q the filter was designed with (the recipe's, or lower by the ``largest_stable`` rule)
    q: float = np.nan
    q_halvings: int = 0  # times the rule halved the recipe's q
    riccati: RiccatiSolution | None = None
    rho_limit: float = np.nan  # spectral radius of A - L C at Q = 0 (the Kalman limit of the game, stable)

    def residual_filter(self, dt: float) -> ct.StateSpace:
        """Inputs [u, y] -> projected residual r_i = H (y - C x_hat_i) (3.15-3.17)."""
        A, B, C, L, H = self.A, self.B, self.C, self.L, self.H
        return ct.ss(A - L @ C, np.hstack([B, L]), -H @ C, np.hstack([np.zeros((C.shape[0], B.shape[1])), H]), dt)

    def uio_on_residual(self, dt: float) -> ct.StateSpace:
        """Input the projected residual r_i (p), output lambda_i f_hat_i(t - 1 - shift): the UIO
        (3.28) on the virtual plant (3.27) with the estimate (3.31) scaled by lambda_i (3.34)."""
        if self.uio is None:
            raise ValueError(f"no UIO on virtual plant {self.index + 1}: {self.existence.reason()}")
        est = self.uio.estimator(dt)  # inputs [u_virtual (1, zero), r]
        return ct.ss(est.A, est.B[:, 1:], self.lam * est.C, self.lam * est.D[:, 1:], dt)

    def estimator(self, dt: float) -> ct.StateSpace:
        """Inputs [u, y] -> lambda_i f_hat_i (eq. 3.34): the residual filter followed by the UIO
        on the virtual plant."""
        return self.uio_on_residual(dt) * self.residual_filter(dt)

    def G_i(self, dt: float = 1.0) -> ct.StateSpace:
        """f_i -> f_hat_i (before lambda): the virtual plant (3.27) in series with its UIO, the
        transfer function (3.32)/(3.33)."""
        Ab = self.A - self.L @ self.C
        Cb = self.H @ self.C
        Ei = self.B[:, [self.index]]
        vp = ct.ss(Ab, Ei, Cb, np.zeros((Cb.shape[0], 1)), dt)
        est = self.uio.estimator(dt)
        est = ct.ss(est.A, est.B[:, 1:], est.C, est.D[:, 1:], dt)
        return est * vp


def G_i_closed_form(g: "GTDF", z: np.ndarray) -> np.ndarray:
    """Eq. (3.33) evaluated at the points z, with E_i replaced by A_bar^s E_i and a further
    z^-s when the UIO took s relative-degree shifts (see :mod:`ambdesign.detect.uio`)."""
    u = g.uio
    Ab = g.A - g.L @ g.C
    Cb = g.H @ g.C
    Es = u.E
    CEp = np.linalg.pinv(Cb @ Es)
    n = Ab.shape[0]
    out = []
    for zk in np.atleast_1d(z):
        X = np.linalg.solve(zk * np.eye(n) - Ab, Es)
        term1 = CEp @ Cb @ X
        inner = Cb @ Ab @ np.linalg.solve(zk * np.eye(n) - u.F, u.K) + Cb @ Ab @ u.G
        out.append(zk ** (-u.shift) * (term1 - CEp @ inner @ (Cb @ X) / zk)[0, 0])
    return np.array(out)


def _game_gain(A, C, E_bar, H, q, V, N, gamma, eps, gain_form):
    """The game filter's Riccati solution (3.25) at Q = q I, V I, N I (:func:`solve_game_riccati`)
    and its gain: the printed L = 2 gamma P C^T V^-1 of (3.26), in predictor form A L where
    ``gain_form`` asks for it; with the convergence margin and the printed gain for the record."""
    p, m1 = C.shape[0], E_bar.shape[1]
    Qm, Vm, Nm = q * np.eye(p), V * np.eye(p), N * np.eye(m1)
    sol = solve_game_riccati(A, C, E_bar, H, Qm, Vm, Nm, gamma, eps=eps)
    L_printed = 2.0 * gamma * sol.P @ C.T @ np.linalg.inv(Vm)  # (3.26)
    if gain_form == "predictor":
        L = A @ L_printed
    elif gain_form == "printed":
        L = L_printed
    else:
        raise ValueError(f"gain_form must be 'predictor' or 'printed', not {gain_form!r}")
    return sol, L_printed, L, convergence_margin(C, H, Qm, Vm, gamma)


def stable_enough(rho: float, rho_limit: float) -> bool:
    """The ``largest_stable`` rule's test: A - L C Schur and slower than the Q = 0 limit by at most
    half of that limit's distance to the unit circle, rho <= 1 - (1 - rho_0) / 2 (the term
    -H Q H of (3.25), which the gain (3.26) leaves out, may spend at most half of the stability
    margin of the game's Kalman limit)."""
    return rho < 1.0 and rho <= 1.0 - 0.5 * (1.0 - rho_limit)


def design_gtdf(A, B, C, i: int, *, gamma: float, Q: float, V: float, N: float, thr: float = 1e-6,
                uio_q: float = 1.0, uio_r: float = 1e-3, eps: float = 0.0, gain_form: str = "predictor",
                max_iter: int = 20, q_rule: str = "fixed", max_halvings: int = 20) -> GTDF:
    """The i-th filter of the bank: target B[:, i], nuisance the other columns of B.

    Gain.  M^-1 from (3.25) is the covariance *after* the measurement update (M(t+1) already
    holds the term 2 C^T (.) C), so L = 2 gamma M^-1 C^T V^-1 of (3.26) is a measurement-update
    gain: the filter it belongs to is x(t|t) = x(t|t-1) + L (y - C x(t|t-1)), whose one-step
    predictor x(t+1|t) = A x(t|t-1) + B u + A L (y - C x(t|t-1)) has the error matrix
    A (I - L C).  (Were L the Kalman gain M^-1 C^T R, R = 2 (gamma V^-1 - H Q H), the Riccati
    theory would make A (I - L C) stable; the game gain drops the -2 M^-1 C^T H Q H term, so
    stability holds only approximately, for Q well below gamma / V, and must be checked.)
    ``gain_form="predictor"`` (default) builds the residual generator with A L; ``"printed"``
    uses L in x(t+1) = A x + B u + L (y - C x) exactly as the thesis writes it (on the bench
    models stable only at Q = gamma, N = 1; see ``benchmarks/detect_tuning.py`` and the detect
    stage's ``gtdf_printed_rho`` metric).

    Weight Q.  ``q_rule="fixed"`` designs with ``Q``.  ``"largest_stable"`` keeps ``Q`` wherever
    its A - L C is Schur stable (the stage's gate: every recipe that passed before designs the
    same filter, bit for bit), and otherwise designs with the largest Q * 2^-k (k = 1 ..
    ``max_halvings``) whose A - L C passes :func:`stable_enough` against the Q = 0 limit (where
    (3.26) is the Kalman gain of (3.25), stable by the Riccati theory), so that a backed-off
    filter does not sit on the stability edge.  It acts on models where the game gain
    over-corrects (identified models above about 18 states, soft zoo spindles: spectral radius
    1.3-1.6 at the thesis ratio Q / gamma = 0.1).  The rule sees only the design model.
    GTDFDesignError when no k passes."""
    A, B, C = (np.asarray(m, float) for m in (A, B, C))
    E_bar = np.delete(B, i, axis=1)
    space = detection_space(A, C, E_bar, thr, max_iter=max_iter)
    H = projector(C, space.W)
    if q_rule not in ("fixed", "largest_stable"):
        raise ValueError(f"q_rule must be 'fixed' or 'largest_stable', not {q_rule!r}")
    rho_limit = np.nan
    if q_rule == "largest_stable":
        lim = _game_gain(A, C, E_bar, H, 0.0, V, N, gamma, eps, gain_form)
        rho_limit = spectral_radius(A - lim[2] @ C)
    k = 0
    while True:
        q = Q * 0.5**k
        sol, L_printed, L, margin = _game_gain(A, C, E_bar, H, q, V, N, gamma, eps, gain_form)
        rho = spectral_radius(A - L @ C)
        if q_rule == "fixed" or (rho < 1.0 if k == 0 else stable_enough(rho, rho_limit)):
            break
        k += 1
        if k > max_halvings:
            raise GTDFDesignError(
                f"GTDF {i + 1}: no Q = {Q:g} * 2^-k (k <= {max_halvings}) gives A - L C within half the stability margin "
                f"of the Q = 0 limit (spectral radius {rho_limit:.6f}); last tried Q = {q:.3g}: {rho:.6f}")
    rho_printed = spectral_radius(A - L_printed @ C)
    Ab, Cb, Ei = A - L @ C, H @ C, B[:, [i]]
    uio, ex = design_uio(Ab, np.zeros((A.shape[0], 1)), Cb, Ei, q=uio_q, r=uio_r, tol=thr)
    g = GTDF(index=i, H=H, L=L, space=space, convergence_margin=margin, uio=uio, existence=ex, lam=1.0, A=A, B=B, C=C,
             L_printed=L_printed, rho_printed=rho_printed, gain_form=gain_form, q=q, q_halvings=k, riccati=sol,
             rho_limit=rho_limit)
    if uio is not None:
        dc = _dc(g.G_i())
        g.lam = float(1.0 / dc) if abs(dc) > 1e-12 else 1.0
    return g


def _dc(sys: ct.StateSpace) -> float:
    """Gain at z = 1 by a linear solve (stable or not, no pole at 1)."""
    A, B, C, D = (np.asarray(x, float) for x in (sys.A, sys.B, sys.C, sys.D))
    return float((C @ np.linalg.solve(np.eye(A.shape[0]) - A, B) + D)[0, 0])


# ------------------------------------------------------------ weights from rig-visible data ----
def sensor_noise_variance(arx_A, residual_std) -> tuple[float, np.ndarray]:
    """Sensor-noise variance V (um^2) of the game (3.24) from the identification's ARX fit.

    The ARX equation y(t) + sum_k A_k y(t-k) = sum_j B_j u(t-nk-j) + e(t) fitted to records whose
    outputs carry white sensor noise w (variance sigma^2 per channel, independent channels) on
    a noise-free plant response leaves, where the fit is right, the equation error
    e(t) = w(t) + sum_k A_k w(t-k), a moving average of w, whose variance on output c is

        var e_c = sigma^2 (1 + sum_k ||A_k[c, :]||^2).

    So sigma_c^2 = residual_std_c^2 / (1 + sum_k ||A_k[c, :]||^2); V is their mean.  Process
    noise or model error would raise the residual above this, so the estimate is an upper bound
    of the sensor noise (the bench and zoo records give 0.050-0.052 um against the 0.05 um they
    were simulated with).

    Parameters
    ----------
    arx_A : (na, p, p) array
        A_1 .. A_na of the ARX (``identify.h5`` group ``arx``).
    residual_std : (p,) array
        RMS of each output's ARX residual (um).

    Returns
    -------
    V : float
        Mean of sigma_c^2 (um^2).
    sigma : (p,) array
        sigma_c per channel (um).
    """
    A = np.asarray(arx_A, float)
    g = 1.0 + (A**2).sum(axis=(0, 2)) if A.size else np.ones(len(residual_std))
    sigma = np.asarray(residual_std, float) / np.sqrt(g)
    return float(np.mean(sigma**2)), sigma


@dataclass
class DecouplingSource:
    """A plant response on which a filter's decoupling is scored: per volt of actuator fault, the
    plant input ``Uf`` (F, m, m) and output ``Yf`` (F, p, m) at ``f_hz`` (F,) (the loop closed with
    the LQGi; :func:`ambdesign.detect.robust.decoupling_sources`)."""

    name: str
    f_hz: np.ndarray
    Uf: np.ndarray
    Yf: np.ndarray


def residual_decoupling_db(g: "GTDF", dt: float, src: DecouplingSource) -> float:
    """The filter's decoupling over the band of ``src``, dB:

        20 log10( min_w ||T(w) e_i||  /  max_w sum_{j != i} ||T(w) e_j|| ),

    T(w) the fault -> residual response r_i = H_i (y - C x_hat_i) (3.15-3.17) of the filter on
    the source's loop: the weakest target response over the strongest summed leak of the other
    channels.  It is the ratio the thresholds see: with the floor eps_i = a max_w sum_j ||T e_j||
    (:mod:`ambdesign.detect.robust`, triangle bound) the smallest target fault the threshold
    flags is eps_i / min_w ||T e_i|| = a 10^(-decoupling / 20)."""
    target, leak = residual_target_and_leak(g, dt, src)
    return float(20.0 * np.log10(max(target, 1e-300) / max(leak, 1e-300)))


@dataclass
class NoiseLoop:
    """The sensor-noise path of the closed loop on the identified model (rig-visible): sensor noise
    w (p, white, variance ``V`` um^2 per channel, :func:`sensor_noise_variance`) at the measured
    output, u = -K y_meas, to the filter inputs [u, y_meas], as the state space (A, B, C, D) of
    :func:`ambdesign.detect.robust.noise_loop`; and how the decision reads the residual: the norm
    window W (``norm_window``, samples) and the per-window false-alarm probability ``p_window``
    the noise part of the threshold is predicted at (:func:`predicted_noise_threshold`)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    V: float
    norm_window: int
    p_window: float
    weight: np.ndarray | None = None  # R_i of eq. 4.21 (None: the identity)


def noise_to_residual(g: "GTDF", dt: float, loop: NoiseLoop):
    """(A, B, C, D) from the sensor noise w to the projected residual r_i = H_i (y_meas - C x_hat_i)
    (3.15-3.17) of filter ``g`` running in the closed loop ``loop`` (weighted by the Cholesky
    factor of R_i where ``loop.weight`` is set, so that ||r|| is ||r_i||_{R_i} of eq. 4.21)."""
    R = g.residual_filter(dt)
    Af, Bf, Cf, Df = (np.asarray(x, float) for x in (R.A, R.B, R.C, R.D))
    Al, Bl, Cl, Dl = loop.A, loop.B, loop.C, loop.D
    nl, nf = Al.shape[0], Af.shape[0]
    A = np.block([[Al, np.zeros((nl, nf))], [Bf @ Cl, Af]])
    B = np.vstack([Bl, Bf @ Dl])
    C = np.hstack([Df @ Cl, Cf])
    D = Df @ Dl
    if loop.weight is not None:
        S = np.linalg.cholesky((loop.weight + loop.weight.T) / 2).T
        C, D = S @ C, S @ D
    return A, B, C, D


def residual_autocovariance(A, B, C, D, V: float, lags: int) -> np.ndarray:
    """R(tau) = E[r(t + tau) r(t)^T], tau = 0 .. lags - 1, of the stable system (A, B, C, D) driven
    by white noise of covariance V I: with X = A X A^T + V B B^T (one discrete Lyapunov equation),
    R(0) = C X C^T + V D D^T and R(tau) = C A^tau X C^T + V C A^(tau-1) B D^T for tau >= 1."""
    X = sla.solve_discrete_lyapunov(A, V * B @ B.T)
    out = np.empty((lags, C.shape[0], C.shape[0]))
    out[0] = C @ X @ C.T + V * D @ D.T
    F, G = A @ X @ C.T, V * B @ D.T  # A^tau X C^T and A^(tau-1) B V D^T, advanced in step
    for tau in range(1, lags):
        out[tau] = C @ F + C @ G
        F, G = A @ F, A @ G
    return out


@dataclass
class NoiseThreshold:
    """The predicted noise part of a threshold (:func:`predicted_noise_threshold`): the residual's
    RMS norm ``rms``, the effective degrees of freedom ``dof`` of its windowed mean square, the
    factor ``kappa`` = eps / rms and ``eps``."""

    rms: float
    dof: float
    kappa: float
    eps: float


def predicted_noise_threshold(g: "GTDF", dt: float, loop: NoiseLoop) -> NoiseThreshold:
    """The noise part of the detection threshold of filter ``g``, predicted from the sensor-noise
    variance V through the residual filter (thesis ch. 3, eqs. 3.15-3.17, the residual
    r_i = H_i (y - C x_hat_i) in the closed loop, and the decision (4.21) on its windowed norm).

    Sensor noise w (white, V I) gives the residual a stationary Gaussian law with autocovariance
    R(tau) (:func:`residual_autocovariance`).  The decision reads the mean square over the last W
    samples, z = (1/W) sum_{s < W} ||r(t - s)||^2, whose mean and variance are (Isserlis)

        E z = tr R(0),   Var z = (2 / W^2) sum_{|tau| < W} (W - |tau|) tr(R(tau) R(tau)^T),

    so z is close to (E z) chi^2_nu / nu with nu = 2 (E z)^2 / Var z (Satterthwaite).  The
    threshold that a healthy window exceeds with probability p = ``loop.p_window`` (the decision's
    false-alarm rate per residual times the window length, windows taken as independent) is
    eps^2 = E z * chi^2_nu^-1(1 - p) / nu.  It is a model prediction, used only to rank weight
    candidates (:func:`choose_weights`); the stage's thresholds still come from the healthy
    records (:mod:`ambdesign.detect.decision`)."""
    from scipy import stats

    A, B, C, D = noise_to_residual(g, dt, loop)
    rho = spectral_radius(A)
    if not rho < 1.0:
        raise ValueError(f"GTDF {g.index + 1}: the noise loop with the filter is not stable (spectral radius {rho:.6f}): "
                         "no stationary noise threshold")
    W = int(loop.norm_window)
    Rt = residual_autocovariance(A, B, C, D, loop.V, W)
    m = float(np.trace(Rt[0]))
    tr2 = np.einsum("tij,tij->t", Rt, Rt)
    w = W - np.arange(W)
    var = 2.0 / W**2 * (W * tr2[0] + 2.0 * np.sum(w[1:] * tr2[1:]))
    nu = 2.0 * m * m / max(var, 1e-300)
    kappa = float(np.sqrt(stats.chi2.isf(loop.p_window, nu) / nu))
    return NoiseThreshold(float(np.sqrt(m)), float(nu), kappa, float(kappa * np.sqrt(m)))


def residual_target_and_leak(g: "GTDF", dt: float, src: DecouplingSource) -> tuple[float, float]:
    """min_w ||T(w) e_i|| and max_w sum_{j != i} ||T(w) e_j|| of :func:`residual_decoupling_db` (per
    volt of actuator fault)."""
    from ..lti import freqresp

    R = freqresp(g.residual_filter(dt), src.f_hz, dt)
    m = src.Uf.shape[2]
    T = R[:, :, :m] @ src.Uf + R[:, :, m:] @ src.Yf
    n = np.linalg.norm(T, axis=1)
    i = g.index
    leak = n.sum(axis=1) - n[:, i]
    return float(n[:, i].min()), float(leak.max())


def detectability_db(target: float, leak: float, fault_v: float, eps_noise: float) -> float:
    """-20 log10 of the smallest detectable fault (V) on the filter's own channel:

        f_min = max(a * leak, eps_noise) / target,

    the threshold eps_i = max(eps_noise, a * max_w sum_j ||T e_j||) of the stage
    (:mod:`ambdesign.detect.robust`, the frd_leak floor at isolation fault a) over the weakest
    target response min_w ||T e_i||.  Without noise (eps_noise = 0) it is the decoupling of
    :func:`residual_decoupling_db` minus 20 log10 a."""
    return float(-20.0 * np.log10(max(max(fault_v * leak, eps_noise), 1e-300) / max(target, 1e-300)))


#: the decoupling written for a candidate the rule did not admit (so not scored), dB
NOT_SCORED_DB = -999.0


@dataclass
class WeightCandidate:
    """One weight set of the rule (:func:`choose_weights`): N, rho = Q V / gamma, the spectral
    radius of A - L C, whether the rule admits it and why not, and its decoupling per source (dB)."""

    step: str  # "n" (N at Q = 0) or "q" (Q / gamma at the chosen N)
    N: float
    rho: float
    radius: float = np.nan
    admissible: bool = False
    why: str = ""
    decoupling_db: dict = field(default_factory=dict)
    #: -20 log10 of the smallest detectable fault per source (:func:`detectability_db`), with the noise
    #: part of the threshold predicted from V (``noise``, :class:`NoiseThreshold`); empty without a noise loop
    detectability_db: dict = field(default_factory=dict)
    noise: "NoiseThreshold | None" = None

    def row(self, names, noisy: bool = False) -> list:
        """The candidate's metric row (:data:`CANDIDATE_COLUMNS`, the decoupling per source, and with
        ``noisy`` the predicted noise threshold and the detectability per source)."""
        r = self.radius if np.isfinite(self.radius) else -1.0
        out = [self.N, self.rho, r, float(self.admissible)] + [self.decoupling_db.get(k, NOT_SCORED_DB) for k in names]
        if noisy:
            eps = self.noise.eps if self.noise is not None else -1.0
            out += [eps] + [self.detectability_db.get(k, NOT_SCORED_DB) for k in names]
        return out


def best_by_decoupling(cands: list[WeightCandidate], names, tol_db: float, measured: str = "frd",
                       key: str = "decoupling_db") -> list[WeightCandidate]:
    """The admissible candidates of least regret: on each source s (of ``names``) a candidate's
    regret is the best decoupling any admissible candidate reaches on s minus its own, and the
    survivors are those whose largest regret is within ``tol_db`` of the least, ties broken by
    the next largest regret, and so on (a minimax with tolerance, by successive filtering, so that
    it is well defined).  The regret, not the decoupling itself, so that a source where no weight
    decouples (the model at speed of a spindle whose dynamics move far with speed: -15 dB on
    zoo-s0-000 for every candidate) does not outvote the sources where the weights matter.

    No model counts for more decoupling than the rig has measured: where the source ``measured``
    (the sweep FRD) is among ``names``, every other source's decoupling is capped at the best
    the FRD shows over the admissible candidates.  (On the identified model the projector H
    blocks the nuisance by construction, and what is left, 40-110 dB on the bench, is the
    conditioning of the Riccati solution, not a property a rig could confirm.)

    ``key`` names the per-source score of the candidates: ``decoupling_db`` or ``detectability_db``
    (-20 log10 of the smallest detectable fault, noise included, :func:`detectability_db`)."""
    keep = [c for c in cands if c.admissible]
    if not keep:
        return keep
    cap = max(getattr(c, key)[measured] for c in keep) if measured in names else np.inf

    def score(c, k):
        v = getattr(c, key)[k]
        return v if k == measured else min(v, cap)

    best = {k: max(score(c, k) for c in keep) for k in names}
    regret = {id(c): sorted((best[k] - score(c, k) for k in names), reverse=True) for c in keep}
    for lvl in range(len(names)):
        key = [regret[id(c)][lvl] for c in keep]
        least = min(key)
        keep = [c for c, v in zip(keep, key) if v <= least + tol_db]
    return keep


@dataclass
class WeightChoice:
    """What :func:`choose_weights` chose for one filter, with every candidate's criterion."""

    N: float
    q: float
    rho: float
    candidates: list[WeightCandidate]
    sources: list[str]


def choose_weights(A, B, C, dt: float, i: int, sources: list[DecouplingSource], *, gamma: float, V: float,
                   N_phys: float, n_decades: int = 6, rho_max: float = 0.5, rho_halvings: int = 7,
                   tol_db: float = 0.5, noise: NoiseLoop | None = None, fault_v: float | None = None,
                   **kw) -> tuple["GTDF", WeightChoice]:
    """The weights of GTDF i chosen on rig-visible data (issue 14), the game (3.24)-(3.26) with V
    given (the measured sensor-noise variance, :func:`sensor_noise_variance`).

    Only N V and rho = Q V / gamma set the gain (scaling Sigma_w = E_bar N^-1 E_bar^T / (2 gamma)
    and R^-1 = V (I - rho H)^-1 / (2 gamma) of (3.25) together leaves L unchanged), and (3.25)
    converges for rho < 1.  Two steps, each scored by the filter's decoupling
    (:func:`residual_decoupling_db`) on every source (the identified model, the model identified
    at speed, the sweep FRD, each in closed loop with the LQGi, over ``detect.band_hz``):

    1. N: N_phys 10^-k, k = 0 .. ``n_decades``, at Q = 0 (the Kalman limit of the game, stable
       by the Riccati theory).  N_phys = 2 / a^2 weights nuisance faults of the isolation size a
       (a sinusoid's variance a^2 / 2), the physical reading of (3.24); smaller N lets the filter
       treat the nuisance as larger and block it harder.  Admissible: the Riccati equation has a
       stabilising solution and A - L C is Schur.
    2. Q / gamma at that N: rho = ``rho_max`` 2^-k, k = 0 .. ``rho_halvings``, and 0.  Admissible:
       the Riccati solution exists and A - L C passes :func:`stable_enough` against the Q = 0
       limit (the ``largest_stable`` test).

    In each step the choice is among :func:`best_by_decoupling` (the least regret over the
    sources against the best decoupling each source allows, each model's decoupling capped at
    the best the FRD measured, ties within ``tol_db`` by the next largest regret); its tie-break: in step 1 the largest N (the
    weight closest to the physical one), in step 2 the largest rho (the strongest nuisance
    rejection the decoupling allows).  GTDFDesignError when no candidate is admissible.

    With the sensor-noise path ``noise`` (:class:`NoiseLoop`) and the isolation fault ``fault_v``
    (the a of the frd_leak floor) the score is not the decoupling but the smallest detectable
    fault on the filter's own channel (:func:`detectability_db`): the threshold is the larger of
    the noise part, predicted from V through the residual filter in the closed loop on the
    identified model (:func:`predicted_noise_threshold`, the same on every source), and a times
    the summed cross-leak on the source, over the weakest target response on that source.  A
    weight that blocks the nuisance harder than the noise lets the threshold fall no longer
    helps, and one that weakens the target response then costs detectability: the criterion
    sees both (issue 14: zoo-s0-001's noise-set channels 2 and 4).

    Returns the filter at the chosen (N, Q) and the :class:`WeightChoice` (every candidate).
    """
    if noise is not None and fault_v is None:
        raise ValueError("choose_weights: a noise loop needs the isolation fault fault_v")
    key = "decoupling_db" if noise is None else "detectability_db"
    names = [s.name for s in sources]
    cands: list[WeightCandidate] = []
    built = {}

    def trial(step, N, rho, rho_limit=None):
        c = WeightCandidate(step, float(N), float(rho))
        try:
            g = design_gtdf(A, B, C, i, gamma=gamma, Q=rho * gamma / V, V=V, N=N, q_rule="fixed", **kw)
        except (GTDFDesignError, ValueError, np.linalg.LinAlgError) as exc:
            c.why = f"no Riccati solution: {str(exc)[:120]}"
            cands.append(c)
            return c
        c.radius = spectral_radius(g.A - g.L @ g.C)
        ok = c.radius < 1.0 if rho_limit is None else stable_enough(c.radius, rho_limit)
        c.admissible, c.why = ok, "" if ok else "A - L C unstable" if c.radius >= 1.0 else "A - L C too slow (stable_enough)"
        if ok:
            tl = {s.name: residual_target_and_leak(g, dt, s) for s in sources}
            c.decoupling_db = {k: float(20.0 * np.log10(max(t, 1e-300) / max(lk, 1e-300))) for k, (t, lk) in tl.items()}
            if noise is not None:
                c.noise = predicted_noise_threshold(g, dt, noise)
                c.detectability_db = {k: detectability_db(t, lk, fault_v, c.noise.eps) for k, (t, lk) in tl.items()}
            built[(c.step, c.N, c.rho)] = g
        cands.append(c)
        return c

    for k in range(n_decades + 1):
        trial("n", N_phys * 10.0**-k, 0.0)
    best = best_by_decoupling([c for c in cands if c.step == "n"], names, tol_db, key=key)
    if not best:
        raise GTDFDesignError(f"GTDF {i + 1}: no N = {N_phys:.3g} * 10^-k (k <= {n_decades}) gives a stabilising game "
                              f"Riccati solution (3.25) at Q = 0 with V = {V:.3g}")
    N = max(best, key=lambda c: c.N).N
    g0 = built[("n", N, 0.0)]
    rho_limit = g0.rho_limit if np.isfinite(g0.rho_limit) else spectral_radius(g0.A - g0.L @ g0.C)
    for k in range(rho_halvings + 1):
        trial("q", N, rho_max * 0.5**k, rho_limit)
    c0 = next(c for c in cands if c.step == "n" and c.N == N)
    cq = WeightCandidate("q", N, 0.0, spectral_radius(g0.A - g0.L @ g0.C), True, "", dict(c0.decoupling_db),
                         dict(c0.detectability_db), c0.noise)
    cands.append(cq)
    built[("q", N, 0.0)] = g0
    best = best_by_decoupling([c for c in cands if c.step == "q"], names, tol_db, key=key)
    rho = max(best, key=lambda c: c.rho).rho
    g = built[("q", N, rho)]
    g.rho_limit = rho_limit
    return g, WeightChoice(N, rho * gamma / V, rho, cands, names)


#: columns of each row of the metric ``gtdf_weight_candidates_<i>`` (flattened, one row per candidate)
CANDIDATE_COLUMNS = ("step (0: N at Q = 0, 1: Q / gamma)", "N", "rho = Q V / gamma",
                     "spectral radius of A - L C (-1: no Riccati solution)", "admissible")


def weight_metrics(choices, data, spec) -> dict:
    """detect.h5 metrics of ``detect.gtdf.weights_rule`` (``spec`` the recipe's GTDFSpec): the rule,
    and where it chose (``choices`` the bank's :class:`WeightChoice` list, ``data`` its
    :class:`~ambdesign.detect.bank.WeightData`): V and its source, the sensor-noise estimate, N_phys,
    per filter N, rho = Q V / gamma and the decoupling of the choice per source (dB), and every
    candidate's row (:data:`CANDIDATE_COLUMNS`, then the decoupling per source; :data:`NOT_SCORED_DB`
    where not admissible)."""
    if not choices:
        return {"gtdf_weights_rule": "fixed", "gtdf_v": float(spec.v), "gtdf_n": float(spec.n)}
    names = choices[0].sources
    chosen = [next(c for c in ch.candidates if c.step == "q" and c.rho == ch.rho) for ch in choices]
    noisy = chosen[0].noise is not None
    cols = CANDIDATE_COLUMNS + tuple(f"decoupling {k} (dB)" for k in names)
    if noisy:
        cols += ("predicted noise threshold (-1: not admissible)",) + tuple(
            f"-20 log10 smallest detectable fault {k} (dB re 1 V)" for k in names)
    out = {"gtdf_weights_rule": "model_decoupling", "gtdf_v": float(data.V), "gtdf_v_source": data.v_source,
           "gtdf_sensor_noise_std_um": [float(x) for x in data.sigma_um], "gtdf_n_phys": float(data.N_phys),
           "gtdf_n": [float(c.N) for c in choices], "gtdf_rho": [float(c.rho) for c in choices],
           "gtdf_decoupling_sources": ",".join(names),
           "gtdf_weights_criterion": "smallest_detectable_fault" if noisy else "decoupling",
           "gtdf_candidate_columns": ", ".join(cols)}
    for s in names:
        out[f"gtdf_decoupling_db_{s}"] = [float(c.decoupling_db[s]) for c in chosen]
    if noisy:
        out["gtdf_noise_threshold_predicted"] = [float(c.noise.eps) for c in chosen]
        out["gtdf_noise_residual_rms_predicted"] = [float(c.noise.rms) for c in chosen]
        out["gtdf_noise_threshold_kappa"] = [float(c.noise.kappa) for c in chosen]
        out["gtdf_noise_dof"] = [float(c.noise.dof) for c in chosen]
        for s in names:
            out[f"gtdf_detectable_fault_predicted_v_{s}"] = [float(10.0 ** (-c.detectability_db[s] / 20.0)) for c in chosen]
    for i, ch in enumerate(choices, start=1):
        out[f"gtdf_weight_candidates_{i}"] = [float(x) for c in ch.candidates
                                              for x in [float(c.step == "q")] + c.row(names, noisy)]
    return out
