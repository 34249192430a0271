"""Target-fault estimators on the GTDF residuals: the thesis's UIO on each virtual plant
(eqs. 3.27-3.34, :func:`virtual_uio_estimator`) where it exists, and otherwise H2 model matching
(thesis eq. 4.13 form, :func:`design_estimator`); :func:`choose_kind` applies the recipe's
``detect.estimator.kind`` per filter.

The thesis's estimator is a UIO on each virtual plant (eqs. 3.27-3.31).  On the bench that
UIO does not exist: the scalar path f_i -> r_i has invariant zeros outside the unit circle
(sampling zeros and non-collocation zeros), so condition (3.30) fails (see ``benchmarks/
detect_existence.py``).  An exact inverse would be unstable; what remains is the best stable
approximate inverse with a lag, i.e. the model-matching problem of eq. 4.13,

    F_i = argmin_{F stable} || [ (z^-d - F G_t) W_f,  F G_n rho_n,  F G_w rho_w ] ||_2,

with G_t = f_i -> r_i (target), G_n = nuisance -> r_i, G_w = sensor noise -> r_i and W_f a
Butterworth low-pass fault weight of bandwidth f_b (first order by default).  In H2 this is exactly a Kalman fixed-lag
smoother (the H2-optimal causal estimate of f_i(t - d) given r_i up to t, the fault modelled as
W_f-filtered white noise), so it is solved by one discrete algebraic Riccati equation (scipy's
``solve_discrete_are`` with the noise cross-covariance, because the sensor noise drives both the
GTDF error and the residual).  No library offers the fixed-lag smoother as a state space, hence
the construction below: one DARE on the lag-free state [e, x_w] and the smoother's gains in
closed form (Anderson & Moore, Optimal Filtering, ch. 7.3; :func:`fixed_lag_smoother`), the same
filter as the DARE on the lag-augmented state (:func:`fixed_lag_estimator_augmented`) at
O(d n^2) instead of O((n + d)^3), with the error at every lag at once (the lag rule's curve).

Error dynamics of filter i (model exact; (3.15)-(3.17)):

    e(t+1) = (A - L C) e + B_i f_i + E_bar d - L w,   r_i = H C e + H w.

The residual is first reduced to the range of H (an orthonormal U with H = U U^T), so that the
measurement covariance is non-singular.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg as sla

from ..numerics import is_schur, spectral_radius


class EstimatorUnavailable(ValueError):
    """The recipe asks for an estimator that does not exist on this model (a user error)."""


#: the estimator kinds a recipe may ask for (``detect.estimator.kind``); ``auto`` chooses per filter
KINDS = ("auto", "virtual_uio", "h2_fixed_lag")


@dataclass
class FaultEstimator:
    """[u, y] -> f_hat_i(t - d): the GTDF residual generator in series with F_i."""

    sys: ct.StateSpace
    F: ct.StateSpace  # r_i (range coordinates U^T r) -> f_hat
    U: np.ndarray  # orthonormal basis of Im H
    delay: int
    bandwidth_hz: float
    h2_error: float  # steady error variance / fault variance under the H2 model (normalised H2 error^2)
    kind: str = "h2_fixed_lag"  # or "virtual_uio"
    reason: str = ""  # why this kind was chosen (the rule and the existence test (3.30))


def _range_basis(H: np.ndarray, tol: float = 1e-8) -> np.ndarray:
    U, s, _ = np.linalg.svd(H)
    return U[:, s > tol * max(s[0], 1e-300)]


def fault_weight(bandwidth_hz: float, order: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """W_f: the analog Butterworth low-pass of ``order`` at ``bandwidth_hz`` under a zero-order
    hold (strictly proper), scaled to unit output variance for white unit input.  Order 1 is the
    first-order lag (1 - a) / (z - a), a = exp(-2 pi f_b dt).  Returns (Aw, Bw, Cw)."""
    import scipy.signal as sig

    wc = 2 * np.pi * bandwidth_hz
    Ac, Bc, Cc, Dc = sig.zpk2ss(*sig.butter(int(order), wc, analog=True, output="zpk"))
    Aw, Bw, Cw, _, _ = sig.cont2discrete((Ac, Bc, Cc, np.zeros_like(Dc)), dt, method="zoh")
    # the zpk realisation is badly scaled (C ~ 1e7 at order 2): balance it first
    Aw, (sc, _) = sla.matrix_balance(Aw, permute=False, separate=True)
    Bw, Cw = Bw / sc[:, None], Cw * sc[None, :]
    X = sla.solve_discrete_lyapunov(Aw, Bw @ Bw.T)
    Cw = Cw / np.sqrt(float((Cw @ X @ Cw.T)[0, 0]))
    return Aw, Bw, Cw


def _fixed_lag_problem(Ab, Bt, Bn, L, H, C, dt, bandwidth_hz, rho_n, rho_w, weight_order):
    """The filtering problem of the fixed-lag smoother without the lag: state s = [e (n), x_w (nw)],
    s(t+1) = As s + G v, r~ = Cs s + Dv v, v = [nu, d (nn), w (p)] with covariance Sig; returns
    (As, Cs, Qn, Rn, Sn, cf, U) with cf the row f = cf s (the fault, W_f's output)."""
    n = Ab.shape[0]
    U = _range_basis(H)
    k = U.shape[1]
    Aw, Bw, Cw = fault_weight(bandwidth_hz, weight_order, dt)
    nw = Aw.shape[0]
    nn, p = Bn.shape[1], C.shape[0]
    ns = n + nw
    As = np.zeros((ns, ns))
    As[:n, :n] = Ab
    As[:n, n:] = Bt @ Cw
    As[n:, n:] = Aw
    G = np.zeros((ns, 1 + nn + p))
    G[:n, 1:1 + nn] = Bn
    G[:n, 1 + nn:] = -L
    G[n:, 0] = Bw[:, 0]
    Cs = np.zeros((k, ns))
    Cs[:, :n] = U.T @ C
    Dv = np.zeros((k, 1 + nn + p))
    Dv[:, 1 + nn:] = U.T
    Sig = sla.block_diag(np.eye(1), rho_n ** 2 * np.eye(nn), rho_w ** 2 * np.eye(p))
    Qn, Rn, Sn = G @ Sig @ G.T, Dv @ Sig @ Dv.T, G @ Sig @ Dv.T
    cf = np.zeros((1, ns))
    cf[0, n:] = Cw[0]
    return As, Cs, (Qn + Qn.T) / 2, (Rn + Rn.T) / 2, Sn, cf, U


@dataclass
class FixedLagSmoother:
    """The Kalman filter of the lag-free problem (:func:`_fixed_lag_problem`) from which every lag's
    fixed-lag smoother follows in closed form (:func:`fixed_lag_smoother`): a-priori covariance P,
    innovation covariance Sinn, predictor gain Kp, the fault row cf, and
    g_j = cf Gamma_j C_s^T Sinn^-1, Gamma_j = P ((A_s - Kp C_s)^T)^j (the gain of the innovation
    nu(t - d + j) in f_hat(t - d | t)), with the error reduction h_j = g_j Sinn g_j^T."""

    As: np.ndarray
    Cs: np.ndarray
    P: np.ndarray
    Sinn: np.ndarray
    Kp: np.ndarray
    cf: np.ndarray
    U: np.ndarray
    g: np.ndarray  # (lags + 1, k): g_0 .. g_lags
    h: np.ndarray  # (lags + 1,)

    def error(self, delay: int) -> float:
        """Normalised steady error variance of f_hat(t - delay | t):
        cf P cf^T - sum_{j=0}^{delay} h_j (Anderson & Moore, Optimal Filtering, ch. 7.3)."""
        return float((self.cf @ self.P @ self.cf.T)[0, 0] - np.sum(self.h[:int(delay) + 1]))

    def errors(self) -> np.ndarray:
        """:meth:`error` at every lag 0 .. len(g) - 1."""
        return float((self.cf @ self.P @ self.cf.T)[0, 0]) - np.cumsum(self.h)


def fixed_lag_smoother(Ab, Bt, Bn, L, H, C, dt: float, *, lags: int, bandwidth_hz: float, rho_n: float, rho_w: float,
                       weight_order: int = 1) -> FixedLagSmoother:
    """:class:`FixedLagSmoother` up to ``lags``: one DARE on the n + nw states of the lag-free
    problem instead of one on the n + nw + d states of the lag-augmented one.

    The lag states q_j = f(t - j) of :func:`fixed_lag_estimator` are neither measured nor fed
    back, so the augmented Riccati's s-block is the lag-free filter's P, and with the filter's
    error e_s(t + 1) = (A_s - Kp C_s) e_s(t) + (noise independent of s(t - j)) the cross
    covariance E[s(t - j) e_s(t)^T] is Gamma_j = P ((A_s - Kp C_s)^T)^j.  Hence (Anderson &
    Moore ch. 7.3, the fixed-lag smoother from the Kalman filter)
    f_hat(t - j | t) = f_hat(t - j | t - 1) + cf Gamma_j C_s^T Sinn^-1 nu(t): the q-rows of the
    augmented predictor gain are g_0 .. g_(d-1), its filtered-output gain is g_d, and the error
    variance at lag d is cf P cf^T - sum_{j<=d} g_j Sinn g_j^T.  Cost O(d n^2) for every lag at once."""
    As, Cs, Qn, Rn, Sn, cf, U = _fixed_lag_problem(Ab, Bt, Bn, L, H, C, dt, bandwidth_hz, rho_n, rho_w, weight_order)
    P = sla.solve_discrete_are(As.T, Cs.T, Qn, Rn, s=Sn)
    Sinn = Cs @ P @ Cs.T + Rn
    Kp = np.linalg.solve(Sinn, (As @ P @ Cs.T + Sn).T).T
    Acl = As - Kp @ Cs
    row = cf @ P  # cf Gamma_0; cf Gamma_(j+1) = (cf Gamma_j) Acl^T
    rows = np.empty((int(lags) + 1, As.shape[0]))
    for j in range(int(lags) + 1):
        rows[j] = row[0]
        row = row @ Acl.T
    g = np.linalg.solve(Sinn, (rows @ Cs.T).T).T  # (cf Gamma_j C_s^T) Sinn^-1, Sinn symmetric
    h = np.einsum("jk,kl,jl->j", g, Sinn, g)
    return FixedLagSmoother(As, Cs, P, Sinn, Kp, cf, U, g, h)


def fixed_lag_estimator(Ab: np.ndarray, Bt: np.ndarray, Bn: np.ndarray, L: np.ndarray, H: np.ndarray, C: np.ndarray,
                        dt: float, *, delay: int, bandwidth_hz: float, rho_n: float, rho_w: float,
                        weight_order: int = 1, smoother: FixedLagSmoother | None = None
                        ) -> tuple[ct.StateSpace, np.ndarray, float]:
    """F_i of the module docstring: inputs U^T r_i, output f_hat(t - delay).

    Ab = A - L C (must be stable), Bt = B_i (n x 1), Bn = E_bar, L the GTDF gain, H the projector.
    ``rho_n`` and ``rho_w`` are the nuisance and noise levels relative to the fault (H2 weights);
    the fault is W_f-filtered white noise (:func:`fault_weight`).  ``delay = 0`` asks for the
    current f(t), a prediction (the target path has a relative degree of two or more).

    The predictor of the lag-augmented state [s, q_1 .. q_d] (q_1(t+1) = f(t), q_(j+1)(t+1) =
    q_j(t)), built from the lag-free Kalman filter in closed form (:func:`fixed_lag_smoother`;
    the same filter as the augmented DARE, :func:`fixed_lag_estimator_augmented`, at O(d n^2)
    instead of O((n + d)^3)); ``smoother`` one already computed for at least ``delay`` lags on the
    same problem.  Returns (F, U, normalised steady error variance)."""
    d = int(delay)
    sm = smoother if smoother is not None and len(smoother.g) > d else fixed_lag_smoother(
        Ab, Bt, Bn, L, H, C, dt, lags=d, bandwidth_hz=bandwidth_hz, rho_n=rho_n, rho_w=rho_w, weight_order=weight_order)
    ns, k = sm.As.shape[0], sm.Cs.shape[0]
    N = ns + d
    Af = np.zeros((N, N))
    Af[:ns, :ns] = sm.As - sm.Kp @ sm.Cs
    Bf = np.zeros((N, k))
    Bf[:ns] = sm.Kp
    Cf, Df = np.zeros((1, N)), np.zeros((1, k))
    if d:
        # q_1(t+1|t) = cf s(t|t-1) + g_0 nu,  q_(j+1)(t+1|t) = q_j(t|t-1) + g_j nu,  nu = r - C_s s(t|t-1)
        Af[ns, :ns] = sm.cf[0] - sm.g[0] @ sm.Cs
        Bf[ns] = sm.g[0]
        for j in range(1, d):
            Af[ns + j, ns + j - 1] = 1.0
            Af[ns + j, :ns] = -sm.g[j] @ sm.Cs
            Bf[ns + j] = sm.g[j]
        Cf[0, N - 1] = 1.0  # f_hat(t - d | t) = q_d(t|t-1) + g_d nu
        Cf[0, :ns] = -sm.g[d] @ sm.Cs
        Df[0] = sm.g[d]
    else:
        Cf[0, :ns] = sm.cf[0] - sm.g[0] @ sm.Cs
        Df[0] = sm.g[0]
    return ct.ss(Af, Bf, Cf, Df, dt), sm.U, sm.error(d)


def fixed_lag_estimator_augmented(Ab: np.ndarray, Bt: np.ndarray, Bn: np.ndarray, L: np.ndarray, H: np.ndarray,
                                  C: np.ndarray, dt: float, *, delay: int, bandwidth_hz: float, rho_n: float,
                                  rho_w: float, weight_order: int = 1) -> tuple[ct.StateSpace, np.ndarray, float]:
    """:func:`fixed_lag_estimator` by one DARE on the lag-augmented state (the construction before
    issue 14's lag study; kept as the reference the closed form is tested against)."""
    n = Ab.shape[0]
    U = _range_basis(H)
    k = U.shape[1]
    Aw, Bw, Cw = fault_weight(bandwidth_hz, weight_order, dt)
    nw = Aw.shape[0]
    d = int(delay)
    nn = Bn.shape[1]
    p = C.shape[0]
    # augmented state xi = [e (n), x_w (nw), q_1..q_d (d)] with q_1(t+1) = f(t); noise v = [nu, d (nn), w (p)]
    N = n + nw + d
    Aa = np.zeros((N, N))
    Aa[:n, :n] = Ab
    Aa[:n, n:n + nw] = Bt @ Cw
    Aa[n:n + nw, n:n + nw] = Aw
    if d:
        Aa[n + nw, n:n + nw] = Cw[0]
        for j in range(1, d):
            Aa[n + nw + j, n + nw + j - 1] = 1.0
    G = np.zeros((N, 1 + nn + p))
    G[:n, 1:1 + nn] = Bn
    G[:n, 1 + nn:] = -L
    G[n:n + nw, 0] = Bw[:, 0]
    Ca = np.zeros((k, N))
    Ca[:, :n] = U.T @ C
    Dv = np.zeros((k, 1 + nn + p))
    Dv[:, 1 + nn:] = U.T
    Sig = sla.block_diag(np.eye(1), rho_n ** 2 * np.eye(nn), rho_w ** 2 * np.eye(p))
    Qn = G @ Sig @ G.T
    Rn = Dv @ Sig @ Dv.T
    Sn = G @ Sig @ Dv.T
    P = sla.solve_discrete_are(Aa.T, Ca.T, (Qn + Qn.T) / 2, (Rn + Rn.T) / 2, s=Sn)  # a-priori covariance
    Sinn = Ca @ P @ Ca.T + Rn
    Kp = np.linalg.solve(Sinn, (Aa @ P @ Ca.T + Sn).T).T  # predictor gain
    M = np.linalg.solve(Sinn, Ca @ P).T  # filtered-estimate gain
    cs = np.zeros((1, N))
    if d:
        cs[0, n + nw + d - 1] = 1.0  # f(t - d)
    else:
        cs[0, n:n + nw] = Cw[0]  # f(t)
    Pf = P - M @ Sinn @ M.T
    err = float((cs @ Pf @ cs.T)[0, 0])
    F = ct.ss(Aa - Kp @ Ca, Kp, cs @ (np.eye(N) - M @ Ca), cs @ M, dt)
    return F, U, err


def filter_smoother(g, dt: float, *, lags: int, bandwidth_hz: float, rho_n: float, rho_w: float,
                    weight_order: int = 1) -> FixedLagSmoother:
    """:func:`fixed_lag_smoother` of filter ``g`` (its error dynamics, module docstring) up to ``lags``;
    ValueError where A - L C is not stable."""
    A, B, C, L, H = g.A, g.B, g.C, g.L, g.H
    Ab = A - L @ C
    if not is_schur(Ab):
        rho = spectral_radius(Ab)
        raise ValueError(f"GTDF {g.index + 1}: A - L C is not stable (spectral radius {rho:.6f}, {g.gain_form} gain)")
    return fixed_lag_smoother(Ab, B[:, [g.index]], np.delete(B, g.index, axis=1), L, H, C, dt, lags=lags,
                              bandwidth_hz=bandwidth_hz, rho_n=rho_n, rho_w=rho_w, weight_order=weight_order)


def design_estimator(g, dt: float, *, delay: int, bandwidth_hz: float, rho_n: float, rho_w: float,
                     reduce_tol: float = 1e-3, weight_order: int = 1,
                     smoother: FixedLagSmoother | None = None) -> FaultEstimator:
    """The estimator of filter ``g`` (a :class:`~ambdesign.detect.gtdf.GTDF`): residual generator
    [u, y] -> r_i, the range reduction U^T and F_i, balanced-truncated to the fewest states whose
    Hankel tail bound 2 sum sigma_k stays below ``reduce_tol`` times the largest Hankel singular
    value.  ``smoother``: the filter's :func:`filter_smoother` for at least ``delay`` lags, if
    already computed."""
    A, B, C, L, H = g.A, g.B, g.C, g.L, g.H
    Ab = A - L @ C
    if not is_schur(Ab):
        rho = spectral_radius(Ab)
        raise ValueError(f"GTDF {g.index + 1}: A - L C is not stable (spectral radius {rho:.6f}, {g.gain_form} gain)")
    F, U, err = fixed_lag_estimator(Ab, B[:, [g.index]], np.delete(B, g.index, axis=1), L, H, C, dt, delay=delay,
                                    bandwidth_hz=bandwidth_hz, rho_n=rho_n, rho_w=rho_w, weight_order=weight_order,
                                    smoother=smoother)
    res = g.residual_filter(dt)
    Ur = ct.ss(res.A, res.B, U.T @ res.C, U.T @ res.D, dt)
    est = F * Ur
    est = reduce_stable(est, reduce_tol)
    return FaultEstimator(sys=est, F=F, U=U, delay=delay, bandwidth_hz=bandwidth_hz, h2_error=err)


def reduce_stable(sys: ct.StateSpace, tol: float) -> ct.StateSpace:
    """Balanced truncation (SLICOT AB09AD via python-control's ``balred``, discrete systems are
    passed to slycot with their own DICO here) to the fewest states with Hankel tail
    2 sum sigma_k below tol times the largest Hankel singular value."""
    import warnings

    import slycot

    A, B, C, D = (np.asarray(x, float) for x in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    if n == 0:
        return sys
    with warnings.catch_warnings():  # asking for order n to get the Hankel values: SLICOT says when fewer are minimal
        warnings.simplefilter("ignore", slycot.exceptions.SlycotResultWarning)
        out = slycot.ab09ad("D", "B", "N", n, B.shape[1], C.shape[0], A, B, C, nr=n, tol=0.0)
    Nr, Ar, Br, Cr, hsv = out
    tail = 2 * np.cumsum(hsv[::-1])[::-1]  # tail[k] = 2 sum_{j>=k} sigma_j
    keep = next((k for k in range(1, n + 1) if k == n or tail[k] <= tol * hsv[0]), n)
    out = slycot.ab09ad("D", "B", "N", n, B.shape[1], C.shape[0], A, B, C, nr=keep, tol=0.0)
    Nr, Ar, Br, Cr = out[0], out[1], out[2], out[3]
    return ct.ss(Ar[:Nr, :Nr], Br[:Nr], Cr[:, :Nr], D, sys.dt)


def error_variance(F: ct.StateSpace, Ab: np.ndarray, Bt: np.ndarray, Bn: np.ndarray, L: np.ndarray, U: np.ndarray,
                   C: np.ndarray, dt: float, *, delay: int, bandwidth_hz: float, rho_n: float, rho_w: float,
                   weight_order: int = 1) -> float:
    """Steady variance of f(t - delay) - f_hat(t) over the fault variance, for any stable
    estimator ``F`` (input U^T r_i, output f_hat) under the H2 model of
    :func:`fixed_lag_estimator` (fault W_f-filtered white noise, nuisance and sensor noise at
    ``rho_n`` and ``rho_w``): the squared H2 norm of the error system of eq. 4.13, by one
    discrete Lyapunov equation.  For the fixed-lag smoother it is that filter's own error
    variance; for the virtual-plant UIO it says what the exact inverse costs in noise."""
    n, nn, p, k = Ab.shape[0], Bn.shape[1], C.shape[0], U.shape[1]
    Aw, Bw, Cw = fault_weight(bandwidth_hz, weight_order, dt)
    nw, d = Aw.shape[0], int(delay)
    AF, BF, CF, DF = (np.asarray(x, float) for x in (F.A, F.B, F.C, F.D))
    nf = AF.shape[0]
    N = n + nw + d + nf
    nv = 1 + nn + p
    Acl, Bcl = np.zeros((N, N)), np.zeros((N, nv))
    Acl[:n, :n] = Ab
    Acl[:n, n:n + nw] = Bt @ Cw
    Bcl[:n, 1:1 + nn] = Bn
    Bcl[:n, 1 + nn:] = -L
    Acl[n:n + nw, n:n + nw] = Aw
    Bcl[n:n + nw, 0] = Bw[:, 0]
    if d:
        Acl[n + nw, n:n + nw] = Cw[0]
        for j in range(1, d):
            Acl[n + nw + j, n + nw + j - 1] = 1.0
    o = n + nw + d
    Cr, Dr = U.T @ C, U.T  # r~ = U^T (C e + w)
    Acl[o:, :n] = BF @ Cr
    Acl[o:, o:] = AF
    Bcl[o:, 1 + nn:] = BF @ Dr
    Ce, De = np.zeros((1, N)), np.zeros((1, nv))
    if d:
        Ce[0, o - 1] = 1.0
    else:
        Ce[0, n:n + nw] = Cw[0]
    Ce[:, :n] -= DF @ Cr
    Ce[:, o:] -= CF
    De[:, 1 + nn:] -= DF @ Dr
    Sig = sla.block_diag(np.eye(1), rho_n ** 2 * np.eye(nn), rho_w ** 2 * np.eye(p))
    X = sla.solve_discrete_lyapunov(Acl, Bcl @ Sig @ Bcl.T)
    return float((Ce @ X @ Ce.T + De @ Sig @ De.T)[0, 0])


def pure_delay(k: int, dt: float) -> ct.StateSpace:
    """z^-k as a k-state shift register (a static 1 for k = 0)."""
    if k == 0:
        return ct.ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[1.0]], dt)
    return ct.ss(np.eye(k, k=-1), np.eye(k, 1), np.eye(1, k, k - 1), [[0.0]], dt)


def virtual_uio_estimator(g, dt: float, *, delay: int, bandwidth_hz: float, rho_n: float, rho_w: float,
                          reduce_tol: float = 1e-3, weight_order: int = 1, reason: str = "") -> FaultEstimator:
    """The thesis's estimator of filter ``g``: the UIO on the virtual plant (3.27-3.31) with the
    lambda normalisation (3.34), lambda_i f_hat_i(t - 1 - s), delayed by z^-(delay - 1 - s) so
    that every estimate of the bank is f_hat_i(t - delay) (s: the relative-degree shifts of the
    UIO, :mod:`ambdesign.detect.uio`).  Needs condition (3.30) and 1 + s <= delay.  The other
    arguments are the H2 model under which :func:`error_variance` rates it (``h2_error``)."""
    if g.uio is None:
        raise ValueError(f"GTDF {g.index + 1}: the virtual-plant UIO does not exist: {g.existence.reason()}")
    lag = 1 + g.existence.shift
    if lag > delay:
        raise ValueError(f"GTDF {g.index + 1}: the virtual-plant UIO estimates f(t - {lag}), later than "
                         f"detect.estimator.delay_samples = {delay}")
    Ab = g.A - g.L @ g.C
    if not is_schur(Ab):
        raise ValueError(f"GTDF {g.index + 1}: A - L C is not stable (spectral radius {spectral_radius(Ab):.6f}, "
                         f"{g.gain_form} gain)")
    U = _range_basis(g.H)
    F = pure_delay(delay - lag, dt) * g.uio_on_residual(dt) * ct.ss([], [], [], U, dt)  # U^T r -> f_hat(t - d)
    err = error_variance(F, Ab, g.B[:, [g.index]], np.delete(g.B, g.index, axis=1), g.L, U, g.C, dt, delay=delay,
                         bandwidth_hz=bandwidth_hz, rho_n=rho_n, rho_w=rho_w, weight_order=weight_order)
    res = g.residual_filter(dt)
    Ur = ct.ss(res.A, res.B, U.T @ res.C, U.T @ res.D, dt)
    est = reduce_stable(F * Ur, reduce_tol)
    return FaultEstimator(sys=est, F=F, U=U, delay=delay, bandwidth_hz=bandwidth_hz, h2_error=err, kind="virtual_uio",
                          reason=reason)


def choose_kind(g, kind: str, delay: int) -> tuple[str, str]:
    """Which estimator filter ``g`` gets under the recipe's ``kind`` (:data:`KINDS`), and why.

    ``auto``: the virtual-plant UIO where condition (3.30) holds and its lag 1 + s fits the bank's
    lag ``delay``, else the H2 fixed-lag estimator; ``virtual_uio`` where that UIO does not exist
    (or does not fit) raises ``ValueError`` with the reason; ``h2_fixed_lag`` always."""
    if kind not in KINDS:
        raise ValueError(f"estimator kind must be one of {KINDS}, not {kind!r}")
    ok, why = g.existence.exists, g.existence.summary()
    lag = 1 + g.existence.shift
    if ok and lag > delay:
        ok, why = False, f"the UIO exists but estimates f(t - {lag}), later than the lag delay_samples = {delay}"
    if kind == "h2_fixed_lag":
        return "h2_fixed_lag", f"recipe: h2_fixed_lag (virtual-plant UIO (3.30): {why})"
    if kind == "virtual_uio":
        if not ok:
            raise EstimatorUnavailable(f"GTDF {g.index + 1}: {why}")
        return "virtual_uio", "recipe: virtual_uio ((3.30) holds)"
    if ok:
        return "virtual_uio", "auto: (3.30) holds, the virtual-plant UIO (3.27-3.34)"
    return "h2_fixed_lag", f"auto: virtual-plant UIO not available ({why}), the H2 fixed-lag estimator"
