"""LQG with integral action (LQGi), thesis ch. 2.1 and Fig. 6.1, closed-loop maps eqs. 6.3/6.4.

Plant model P_n = (A, B, C, 0) (discrete; the computation delay is inside the model).
Controller states: the observer estimate x_hat (Luenberger/Kalman predictor O_0, gain L_0) and the
output integrators x_i:

    x_hat(t+1) = A x_hat + B u + L_0 (y - C x_hat)
    x_i(t+1)   = x_i + (r - y)
    u          = -K_0 x_hat - K_i x_i

K = [K_0 K_i] from a discrete LQR on the model augmented with the integrators,
L_0 = A P C^T (C P C^T + V)^-1 from the filter Riccati equation (scipy solve_discrete_are).
As a block the controller maps the error e = r - y to u (the same convention as the PID).
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg as sla

from ..detect.gtdf import dare_doubling


@dataclass
class LQGi:
    K0: np.ndarray
    Ki: np.ndarray
    L0: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    dt: float

    @property
    def controller(self) -> ct.StateSpace:
        """e = r - y -> u, states [x_hat, x_i] (n + p)."""
        A, B, C, K0, Ki, L = self.A, self.B, self.C, self.K0, self.Ki, self.L0
        n, p = A.shape[0], C.shape[0]
        Ac = np.block([[A - B @ K0 - L @ C, -B @ Ki], [np.zeros((p, n)), np.eye(p)]])
        Bc = np.vstack([-L, np.eye(p)])  # y = -e (with r = 0 at the observer)
        Cc = np.hstack([-K0, -Ki])
        return ct.ss(Ac, Bc, Cc, np.zeros((B.shape[1], p)), self.dt)

    def maps_r1(self) -> ct.StateSpace:
        """[G_ur1; G_yr1] of eq. 6.3: r1 enters the integrators (output summing junction of
        Fig. 6.1); the observer sees consistent u, y so its error stays zero.  States [x, x_i]."""
        A, B, C, K0, Ki = self.A, self.B, self.C, self.K0, self.Ki
        n, p, m = A.shape[0], C.shape[0], B.shape[1]
        Acl = np.block([[A - B @ K0, -B @ Ki], [-C, np.eye(p)]])
        Bcl = np.vstack([np.zeros((n, p)), np.eye(p)])
        Ccl = np.vstack([np.hstack([-K0, -Ki]), np.hstack([C, np.zeros((p, p))])])
        return ct.ss(Acl, Bcl, Ccl, np.zeros((m + p, p)), self.dt)

    def maps_r2(self) -> ct.StateSpace:
        """[G_ur2; G_yr2] of eq. 6.4: r2 adds to the plant input, unseen by the observer;
        states [x, x_i, e = x - x_hat]; the u output is the total input u + r2."""
        A, B, C, K0, Ki, L = self.A, self.B, self.C, self.K0, self.Ki, self.L0
        n, p, m = A.shape[0], C.shape[0], B.shape[1]
        Z = np.zeros
        Acl = np.block([[A - B @ K0, -B @ Ki, B @ K0], [-C, np.eye(p), Z((p, n))], [Z((n, n)), Z((n, p)), A - L @ C]])
        Bcl = np.vstack([B, Z((p, m)), B])
        Ccl = np.vstack([np.hstack([-K0, -Ki, K0]), np.hstack([C, Z((p, p)), Z((p, n))])])
        Dcl = np.vstack([np.eye(m), Z((p, m))])
        return ct.ss(Acl, Bcl, Ccl, Dcl, self.dt)


def design_lqgi(A, B, C, dt: float, *, q_y, q_i, r_u, w_u, v_y, w_state: float = 1e-6, q_dy: float = 0.0,
                riccati: str = "schur") -> LQGi:
    """LQR weights: x^T C^T Q_y C x + q_dy |C (A - I) x|^2 + x_i^T Q_i x_i + u^T R u with
    diagonal Q_y = diag(q_y), Q_i = diag(q_i), R = diag(r_u) (scalars broadcast; y in um, u in V,
    x_i in um samples); the q_dy term weighs the free-response output increment per sample, a
    velocity (damping) weight.
    Kalman weights: process noise B diag(w_u) B^T + w_state I, measurement noise diag(v_y) um^2.

    ``riccati`` "schur" solves both Riccati equations by scipy's ``solve_discrete_are`` (the
    ordered QZ of the symplectic pencil: the design of record); "doubling" by
    :func:`solve_dare_doubling` (about 3 times cheaper, the same gains within 1e-8 relative; for
    the weight search's inner Nelder-Mead evaluations, whose results only steer the search:
    :func:`ambdesign.stabilise.search.evaluate`)."""
    solve = sla.solve_discrete_are if riccati == "schur" else solve_dare_doubling
    A, B, C = (np.asarray(m, float) for m in (A, B, C))
    n, m = B.shape
    p = C.shape[0]
    dg = lambda v, k: np.diag(np.broadcast_to(np.asarray(v, float), (k,)))  # noqa: E731
    Qy = dg(q_y, p)
    Aa = np.block([[A, np.zeros((n, p))], [-C, np.eye(p)]])
    Ba = np.vstack([B, np.zeros((p, m))])
    Cv = C @ (A - np.eye(n))
    Qa = sla.block_diag(C.T @ Qy @ C + q_dy * Cv.T @ Cv + 1e-9 * np.max(Qy) * np.eye(n), dg(q_i, p))
    Qa = (Qa + Qa.T) / 2
    Ra = dg(r_u, m)
    X = solve(Aa, Ba, Qa, Ra)
    K = np.linalg.solve(Ra + Ba.T @ X @ Ba, Ba.T @ X @ Aa)
    W = B @ dg(w_u, m) @ B.T + w_state * np.eye(n)
    W = (W + W.T) / 2
    V = dg(v_y, p)
    Pf = solve(A.T, C.T, W, V)
    L = A @ Pf @ C.T @ np.linalg.inv(C @ Pf @ C.T + V)
    return LQGi(K0=K[:, :n], Ki=K[:, n:], L0=L, A=A, B=B, C=C, dt=dt)


#: the most doublings :func:`solve_dare_doubling` runs before it hands the equation to the Schur
#: solver.  The error falls as rho^(2^k), rho the closed-loop radius, so 24 settle loops up to
#: rho = 1 - 2e-6 (the bench's equations take 8 to 19); nearer the unit circle, where scipy's
#: Schur solver may refuse the pencil, the Schur solver decides.  With 40, the doubling accepted
#: weight sets that scipy refuses on tests/test_stabilise_initial.py's plant (loops at 1 - 1e-8),
#: and a polish there took other steps (its design 1e-5 dB off)
DOUBLING_MAX_IT = 24


def solve_dare_doubling(A, B, Q, R, max_it: int = DOUBLING_MAX_IT) -> np.ndarray:
    """The stabilising solution X of the discrete algebraic Riccati equation

        X = A^T X A - A^T X B (R + B^T X B)^-1 B^T X A + Q

    by the structured doubling algorithm (Chu, Fan and Lin 2005, SDA), the detection stage's
    :func:`ambdesign.detect.gtdf.dare_doubling` on the dual (filter) form (A^T, B^T), without its
    Newton refinement: X = A^T X (I + G X)^-1 A + Q with G = B R^-1 B^T, and with A_0 = A,
    G_0 = G, H_0 = Q, W = I + G_k H_k,

        A_k+1 = A_k W^-1 A_k,  G_k+1 = G_k + A_k W^-1 G_k A_k^T,  H_k+1 = H_k + A_k^T H_k W^-1 A_k,

    H_k -> X quadratically (the error as rho(A - B K)^(2^k)).  Only n x n solves and products, no
    QZ of the 2n x 2n pencil: about 3 times cheaper than scipy's ``solve_discrete_are`` on the
    search's 20 to 28 state models, with the same gains within 1e-8 relative (the bench's
    random weight sets: median 4e-13, largest 7e-9 of 400).  When it does not settle in
    ``max_it`` doublings (a closed loop near the unit circle, :data:`DOUBLING_MAX_IT`), or
    diverges (no stabilising solution), the equation goes to ``solve_discrete_are``, which
    raises as it would have (so a candidate is refused for the same reasons).

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    Q : (n, n) symmetric array
    R : (m, m) symmetric positive-definite array

    Returns
    -------
    (n, n) array, symmetric.
    """
    A, B = np.asarray(A, float), np.asarray(B, float)
    try:
        return dare_doubling(A.T, B.T, Q, R, max_iter=max_it, newton_steps=0)[0]
    except (ValueError, np.linalg.LinAlgError):
        return sla.solve_discrete_are(A, B, Q, R)
