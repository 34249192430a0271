"""H2 model matching for plant inversion with a delay (thesis eq. 5.37 in H2, M = 1):

    F_R = argmin_{F stable} || z^-d I - G F ||_2^2 + eps^2 || F ||_2^2 .

By transposition (||X||_2 = ||X^T||_2) this is the left-inverse problem for G^T, i.e. the
optimal fixed-lag estimate of a white input w(t - d) from y = G^T w + eps v: a Kalman filter on
[state of G^T, the last d values of w], one discrete Riccati equation (scipy
``solve_discrete_are`` with the noise cross-covariance).  The result is the exact optimum of the
regularised problem (no duality gap); ``eps`` keeps the measurement covariance non-singular and
bounds the filter's gain.  No library offers the fixed-lag smoother as a state space, hence the
construction here.  G must be stable (the closed loops G_ur1, G_ur2 are).
"""

from __future__ import annotations

import control as ct
import numpy as np
import scipy.linalg as sla

from ..numerics import is_schur


def h2_right_inverse(A, B, C, D, dt: float, d: int, eps: float = 1e-3, error: bool = False):
    """Returns (F_R, optimal value J = ||z^-d I - G F||_2^2 + eps^2 ||F||_2^2), and with ``error``
    also the error system E = z^-d I - G F_R (eq. 5.38) in a realisation of order n + p d: (F_R, J, E).

    Why E from here: :func:`ambdesign.invert.matching.error_system` realises E as the delay, G and
    F_R in series, order p d + n + (n + p d), twice this one (its other half is hidden: G's and the
    delay's modes cancel against the copies inside F_R).  By transposition E^T = z^-d I - F_L G^T is
    the estimation error of the fixed-lag filter F_L: with e = x_a - x_hat_a,

        e+ = (A_a - K_p C_a) e + (G_w - K_p D^T) w,   w(t - d) - w_hat = c_s (I - M_f C_a) e - c_s M_f D^T w,

    the same transfer function (``tests/test_invert_h2.py`` compares the two on a grid and their
    H2 and H-infinity norms), and AB13DD, O(order^3) per iteration, runs on half the order (the
    stage's H-infinity norms of the H2 filters' errors were most of its H2 cost)."""
    A, B, C, D = (np.asarray(x, float) for x in (A, B, C, D))
    if not is_schur(A):
        raise ValueError("the H2 right inverse needs a stable G")
    n, m = B.shape
    p = C.shape[0]
    # dual system G^T: input w (p), output y (m): x(t+1) = A^T x + C^T w, y = B^T x + D^T w
    At, Bt, Ct, Dt = A.T, C.T, B.T, D.T
    N = n + p * d
    Aa = np.zeros((N, N))
    Aa[:n, :n] = At
    Gw = np.zeros((N, p))
    Gw[:n] = Bt
    if d:
        Gw[n:n + p] = np.eye(p)
        for j in range(1, d):
            Aa[n + j * p:n + (j + 1) * p, n + (j - 1) * p:n + j * p] = np.eye(p)
    Ca = np.zeros((m, N))
    Ca[:, :n] = Ct
    Qn = Gw @ Gw.T
    Rn = Dt @ Dt.T + eps ** 2 * np.eye(m)
    Sn = Gw @ Dt.T
    P = sla.solve_discrete_are(Aa.T, Ca.T, Qn, Rn, s=Sn)
    Sinn = Ca @ P @ Ca.T + Rn
    Kp = np.linalg.solve(Sinn, (Aa @ P @ Ca.T + Sn).T).T
    Mf = np.linalg.solve(Sinn, Ca @ P).T
    cs = np.zeros((p, N))
    if d:
        cs[:, n + (d - 1) * p:] = np.eye(p)  # w(t - d)
        J = float(np.trace(cs @ (P - Mf @ Sinn @ Mf.T) @ cs.T))
        FL = ct.ss(Aa - Kp @ Ca, Kp, cs @ (np.eye(N) - Mf @ Ca), cs @ Mf, dt)
    else:  # w(t) from y(t): only through D
        raise ValueError("the H2 right inverse needs d >= 1 (G is strictly proper here)")
    # estimator y -> w_hat of G^T, transposed: F_R = F_L^T
    F = ct.ss(FL.A.T, FL.C.T, FL.B.T, FL.D.T, dt)
    if not error:
        return F, J
    Ae, Be = Aa - Kp @ Ca, Gw - Kp @ Dt
    Ce, De = cs @ (np.eye(N) - Mf @ Ca), -cs @ Mf @ Dt
    return F, J, ct.ss(Ae.T, Ce.T, Be.T, De.T, dt)  # E = (E^T)^T


def h2_norm(sys: ct.StateSpace) -> float:
    """||sys||_2 of a stable discrete system from its controllability Gramian."""
    A, B, C, D = (np.asarray(x, float) for x in (sys.A, sys.B, sys.C, sys.D))
    X = sla.solve_discrete_lyapunov(A, B @ B.T)
    # the trace of an exactly zero system can round below 0 (was nan)
    return float(np.sqrt(max(np.trace(C @ X @ C.T + D @ D.T), 0.0)))
