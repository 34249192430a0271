"""H-infinity model matching for plant inversion with a delay (thesis eqs. 5.36-5.38):

    F_R = argmin_{F stable} || z^-d I - G F ||_inf,     E = z^-d I - G F   (Definition 2)

solved as a discrete H-infinity synthesis (SLICOT SB10DD through slycot) of the generalised
plant  z = [w(t - d) - G u; eps u],  y = w,  u = F y,  with bisection on gamma.  The small
eps makes D12 full column rank, as SB10DD requires; it only bounds the filter's gain.

Certificate.  Any stable F leaves E analytic in |z| > 1 with the tangential interpolation
constraints  v_i^* E(z_i) = z_i^-d v_i^*  at every zero z_i of G outside the unit circle
(v_i^* G(z_i) = 0), and E(inf) = 0 when G is strictly proper.  The smallest norm any such E can
have is the Nevanlinna-Pick bound sqrt(lambda_max(Q^-1 R)) (in w = 1/z), a lower bound for the
optimum that owes nothing to the synthesis.  The single-zero floor max |z_i|^-d is reported too.
The achieved norm is re-checked exactly (SLICOT AB13DD, through python-control's ``norm``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg as sla
import slycot

from ..lti import freqresp_schur
from ..numerics import SYNTHESIS_MARGIN, gamma_iteration, is_schur


#: The gamma bisection takes gammas below (1 - this) times the Nevanlinna-Pick bound as
#: infeasible without a synthesis (the bound is a generalised eigenvalue, exact to far better than
#: this; the margin keeps a rounding of the bound from ever skipping a feasible gamma).
PICK_SKIP_RTOL = 1e-6


@dataclass
class InverseResult:
    F: ct.StateSpace
    d: int
    achieved_norm: float  # ||E||_inf of the synthesised (unreduced) filter, exact
    gamma_feasible: float
    gamma_infeasible: float  # largest gamma proved infeasible (regularised problem; by the synthesis or the bound)
    pick_bound: float  # certified lower bound on the optimum
    floor: float  # max |z_i|^-d over the zeros outside the unit circle
    seconds: float
    F_reduced: ct.StateSpace | None = None
    reduced_norm: float = np.nan

    @property
    def gap_percent(self) -> float:
        return 100.0 * (self.achieved_norm / self.pick_bound - 1.0)


def delay_ref(d: int, dt: float) -> ct.StateSpace:
    """z^-d as a SISO state space (the reference of eq. 5.37 with M = 1)."""
    return ct.ss(np.eye(d, k=-1), np.eye(d, 1), np.eye(1, d, d - 1), [[0.0]], dt)


def zero_phase_lowpass_ref(d: int, cutoff_hz: float, taps: int, dt: float, highpass: bool = False) -> ct.StateSpace:
    """M(z) z^-d with the zero-phase low-pass M = N(z) N(z^-1) of Remark 5 (N a linear-phase FIR
    of ``taps`` taps, scipy ``firwin``, N(1) = 1), causal when d >= taps - 1; ``highpass`` gives
    1 - M instead (M(1) = 0, for plants with zeros at z = 1)."""
    import scipy.signal as sig

    if d < taps - 1:
        raise ValueError(f"the zero-phase M needs d >= taps - 1 = {taps - 1} (got d = {d})")
    n = sig.firwin(taps, cutoff_hz, fs=1.0 / dt)
    n = n / n.sum()
    h = np.convolve(n, n)  # M z^-(taps-1): causal, symmetric, 2 taps - 1 long
    if highpass:
        h = -h
        h[taps - 1] += 1.0
    full = np.concatenate([np.zeros(d - (taps - 1)), h])  # impulse response of M z^-d
    L = len(full)
    # FIR as a shift register: x(t+1) = S x + e1 w, y = c x + full[0] w
    A = np.eye(L - 1, k=-1)
    B = np.eye(L - 1, 1)
    C = full[1:][None, :]
    return ct.ss(A, B, C, [[full[0]]], dt)


def dc_blocker_ref(d: int, corner_hz: float, dt: float) -> ct.StateSpace:
    """M(z) z^-d with the first-order DC blocker M = (1 + a)/2 (z - 1)/(z - a), a = e^{-2 pi f_c dt}:
    M(1) = 0, |M(-1)| = 1, |M| > 0.99 above 7 f_c, phase f_c / f rad well above f_c.  The reference
    of eq. 5.37 for plants with zeros at z = 1 (configuration 2), where M = 1 has no H-infinity optimum."""
    a = float(np.exp(-2 * np.pi * corner_hz * dt))
    M = ct.ss(ct.tf([(1 + a) / 2, -(1 + a) / 2], [1.0, -a], dt))
    return ct.ss(M * delay_ref(d, dt))


def _generalised_plant(A, B, C, D, d: int, eps: float, ref: ct.StateSpace | None = None):
    nG, m = B.shape
    p = C.shape[0]
    if p != m:
        raise ValueError("the right inverse needs a square plant")
    if ref is None:
        ref = delay_ref(d, 1.0)
    Ar, Br, Cr, Dr = (np.asarray(x, float) for x in (ref.A, ref.B, ref.C, ref.D))
    if np.any(Dr):
        raise ValueError("the reference M z^-d must be strictly proper")
    S = np.kron(np.eye(p), Ar)
    Ew = np.kron(np.eye(p), Br)
    Sout = np.kron(np.eye(p), Cr)
    Ag = sla.block_diag(A, S)
    n = Ag.shape[0]
    Bg = np.zeros((n, 2 * p))
    Bg[nG:, :p] = Ew
    Bg[:nG, p:] = B
    Cg = np.zeros((3 * p, n))
    Cg[:p, :nG] = -C
    Cg[:p, nG:] = Sout
    Dg = np.zeros((3 * p, 2 * p))
    Dg[:p, p:] = -D
    Dg[p : 2 * p, p:] = eps * np.eye(p)
    Dg[2 * p :, :p] = np.eye(p)
    return Ag, Bg, Cg, Dg


def _synthesise(P, p: int, gamma: float):
    Ag, Bg, Cg, Dg = P
    try:
        out = slycot.sb10dd(Ag.shape[0], 2 * p, 3 * p, p, p, gamma, Ag, Bg, Cg, Dg)
    except slycot.exceptions.SlycotError:
        return None
    Ak = out[1]
    # the open-loop interconnection is internally stable only with a stable filter; near the
    # optimum the Riccati solutions lose conditioning and SB10DD can return an unstable one
    if not is_schur(Ak, SYNTHESIS_MARGIN):
        return None
    return out[1:5]


def zeros_outside(A, B, C, D, tol: float = 1e-9):
    """Invariant zeros of a square (A, B, C, D) with |z| > 1, with their left directions."""
    n = A.shape[0]
    z = np.asarray(ct.ss(A, B, C, D, 1.0).zeros())  # finite invariant zeros (SLICOT AB08ND)
    z = z[np.isfinite(z) & (np.abs(z) > 1.0 + 1e-9)]
    pts, dirs = [], []
    for z0 in z:
        if any(abs(z0 - q) < 1e-6 * abs(z0) for q in pts):
            continue
        G0 = C @ np.linalg.solve(z0 * np.eye(n) - A, B) + D
        U, s, _ = np.linalg.svd(G0)
        k = max(1, int(np.sum(s < max(tol, 1e-7) * s[0])))
        pts.append(z0)
        dirs.append(U[:, -k:])
    return pts, dirs


def pick_bound(A, B, C, D, d: int, ref: ct.StateSpace | None = None) -> tuple[float, float]:
    """(Nevanlinna-Pick lower bound, single-zero floor) for min ||R I - G F||_inf, R = z^-d or
    the given strictly proper SISO reference M z^-d."""
    pts, dirs = zeros_outside(A, B, C, D)

    def r_at(z0):
        if ref is None:
            return (1.0 / z0) ** d
        Ar, Br, Cr, Dr = (np.asarray(x, float) for x in (ref.A, ref.B, ref.C, ref.D))
        return complex((Cr @ np.linalg.solve(z0 * np.eye(Ar.shape[0]) - Ar, Br) + Dr)[0, 0])
    if not pts:
        return 0.0, 0.0
    w, V, eta = [], [], []
    for z0, U in zip(pts, dirs):
        for j in range(U.shape[1]):
            w.append(1.0 / z0)
            V.append(U[:, j])
            eta.append(r_at(z0))
    if np.allclose(D, 0):  # E(inf) = 0: at w = 0 the whole of E vanishes
        for j in range(C.shape[0]):
            w.append(0.0)
            V.append(np.eye(C.shape[0])[:, j])
            eta.append(0.0)
    w, V, eta = np.array(w), np.array(V).T, np.array(eta)
    G = V.conj().T @ V
    den = 1.0 - np.conj(w)[:, None] * w[None, :]
    Q = G / den
    R = (np.conj(eta)[:, None] * eta[None, :]) * G / den
    lam = np.max(np.real(sla.eigvals(R, Q)))
    floor = float(np.max([abs(r_at(z0)) for z0 in pts]))
    return float(np.sqrt(max(lam, 0.0))), floor


def error_system(G: ct.StateSpace, F: ct.StateSpace, d: int, ref: ct.StateSpace | None = None) -> ct.StateSpace:
    """E = R I - G F (5.38), R = z^-d or the given SISO reference M z^-d."""
    p = G.noutputs
    if ref is None:
        delay = ct.ss(np.eye(p * d, k=-p), np.vstack([np.eye(p), np.zeros((p * (d - 1), p))]),
                      np.hstack([np.zeros((p, p * (d - 1))), np.eye(p)]), np.zeros((p, p)), G.dt)
    else:
        r = ct.ss(ref.A, ref.B, ref.C, ref.D, G.dt)
        delay = ct.append(*([r] * p))
    return delay - G * F


def hinf_norm(sys: ct.StateSpace) -> float:
    """||sys||_inf by SLICOT AB13DD (python-control's ``linfnorm``); inf when unstable.  Not
    ``ct.norm``: it returns inf for any pole within 1e-5 of the circle, and configuration 2's
    filters keep stable poles at 1 - 5e-6 that G_ur2's zeros at z = 1 hide."""
    if not is_schur(sys.A):
        return float("inf")
    return float(ct.linfnorm(sys)[0])


def right_inverse(A, B, C, D, dt: float, d: int, *, eps: float = 1e-6, rtol: float = 1e-4,
                  reduce_tol: float | None = 0.01, ref: ct.StateSpace | None = None) -> InverseResult:
    """Solve (5.37) with M = 1 by H-infinity synthesis and gamma bisection (relative width
    ``rtol``); then, with ``reduce_tol``, balanced-truncate F to the lowest order whose error
    norm stays within (1 + reduce_tol) of the achieved one.

    The bisection attempts every gamma it visits above the Nevanlinna-Pick bound: the predicted
    search of :func:`ambdesign.numerics.gamma_iteration` (steered by 1 / rho(X Z), as the DOBC
    estimator's can be) made more SB10DD calls here on the bench (70 against 45 over the five
    delays of configuration 1, the same filters): with eps = 1e-6 the indicator is far from
    linear next to the optimum, and the bound already sits within 2e-5 of it."""
    if d < 1:
        raise ValueError("the delay d must be at least one sample")
    t0 = time.perf_counter()
    A, B, C, D = (np.asarray(x, float) for x in (A, B, C, D))
    p = C.shape[0]
    P = _generalised_plant(A, B, C, D, d, eps, ref)
    bound, floor = pick_bound(A, B, C, D, d, ref)
    # the closed loop [E; eps F] of any stable F has norm >= ||E|| >= the bound: no gamma below it is
    # feasible, and the bisection skips the syntheses there (PICK_SKIP_RTOL: the bound's own rounding)
    K, hi, lo = gamma_iteration(lambda g: _synthesise(P, p, g), rtol, what="H-infinity right inverse",
                                infeasible_below=bound * (1.0 - PICK_SKIP_RTOL))
    Ak, Bk, Ck, Dk = K
    F = ct.ss(Ak, Bk, Ck, Dk, dt)
    G = ct.ss(A, B, C, D, dt)
    achieved = hinf_norm(error_system(G, F, d, ref))
    res = InverseResult(F=F, d=d, achieved_norm=achieved, gamma_feasible=hi, gamma_infeasible=lo,
                        pick_bound=bound, floor=floor, seconds=time.perf_counter() - t0)
    if reduce_tol is not None:
        res.F_reduced, res.reduced_norm = _reduce(G, F, d, achieved * (1 + reduce_tol), ref)
        res.seconds = time.perf_counter() - t0
    return res


def _grid_norm(E: ct.StateSpace, f: np.ndarray) -> float:
    return float(np.linalg.svd(freqresp_schur(E, f, E.dt), compute_uv=False)[:, 0].max())


def _reduce(G, F, d, limit, ref=None):
    """Lowest-order balanced truncation of the stable F (SLICOT AB09AD) within the error limit.

    The bisection over the order screens each candidate on a 600-point grid (cheap); the order
    it settles on is then checked with the exact norm (AB13DD) and raised until that passes."""
    n = F.nstates
    f = np.concatenate([np.geomspace(0.1, 0.5 / G.dt, 400), np.linspace(0, 0.5 / G.dt, 200)])

    def trunc(k):
        nr, Ar, Br, Cr, _ = slycot.ab09ad("D", "B", "S", n, F.ninputs, F.noutputs, F.A.copy(), F.B.copy(), F.C.copy(),
                                       nr=k, tol=0.0)
        return ct.ss(Ar[:nr, :nr], Br[:nr], Cr[:, :nr], F.D, F.dt)

    lo, hi = 1, n
    while lo < hi:
        mid = (lo + hi) // 2
        try:
            ok = _grid_norm(error_system(G, trunc(mid), d, ref), f) <= limit
        except Exception:
            ok = False
        if ok:
            hi = mid
        else:
            lo = mid + 1
    for k in range(lo, n + 1):
        try:
            Fr = trunc(k) if k < n else F
            e = hinf_norm(error_system(G, Fr, d, ref))
        except Exception:
            continue
        if e <= limit or k == n:
            return Fr, e
    return F, hinf_norm(error_system(G, F, d, ref))
