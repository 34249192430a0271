"""Fixed-structure tuning of the LQGi gains on the rig-visible design score (issue 14 §1).

The weight search (:mod:`ambdesign.stabilise.search`) reaches only the controllers an LQR and a
Kalman filter give for its eight weights.  This module keeps the LQGi structure of thesis
ch. 2.1 (Fig. 6.1; :class:`ambdesign.stabilise.lqgi.LQGi`),

    x_hat(t+1) = A x_hat + B u + L_0 (y - C x_hat),  x_i(t+1) = x_i + (r - y),  u = -K_0 x_hat - K_i x_i,

and tunes the gains ``K_0`` (m x n), ``K_i`` (m x p) and ``L_0`` (n x p) themselves, as a
structured H-infinity tuner does, on the same score the weight search ranks by: the worst
per-axis output-sensitivity peak (diag of S_o = (I + P K)^-1, ISO 14839-3) over the measured FRD
and every design model (the model, the mode-shifted models, the model identified at speed), with
the sensitivity bandwidth goal, closed-loop stability on every design model (spectral radius) and
the Nyquist consistency on the FRD as constraints.  One more constraint keeps the tuning to what
the rig confirms: on the band where the sweep FRD contradicts the model (relative error above 1)
or does not reach (above its top frequency), the controller's gain (largest singular value of
K) may not rise above the start's (:func:`unconfirmed_band`): there the model's peaks are not the
plant's, and gain added to shape them is gain on dynamics nobody measured.  And, when the
search gives one (issue 14, zoo-s0-002), a cap on the worst-direction sensitivity on the FRD:
20 log10 sigma_1(S_o(z_k)) at the sweep points no higher than the initial controller's peak (or
the recipe's target, the larger), so that the per-axis score is not bought with cross-coupled
robustness (:func:`sv_db_points`; the rule is :func:`ambdesign.stabilise.search.search`'s).

Why this optimiser: the score is a max over thousands of frequency points, nonsmooth where two
peaks trade places, in 8 n + 16 gains (160 on an 18-state model), too many for a derivative-free
method.  The epigraph form -- minimise t subject to 20 log10 |S_ii(z_k)| <= t at the local maxima
of every curve -- is smooth in (gains, t), and its gradients are exact and cheap (below), so a
sequential quadratic programme (scipy's SLSQP) solves it.  Each SLSQP solve is one step of a
trust region: the frequency points are chosen at the current gains, the gains may move within a
box of half-width ``delta`` (relative to each gain block's RMS size), and the step is accepted
only when the design score evaluated exactly as the weight search does (every grid point, every
model, :func:`ambdesign.stabilise.search.score_lqgi`) improves and the design is feasible; then
the box grows, else it shrinks.  So the result is never worse than the start.

Gradients.  With K(z) = C_c (zI - A_c)^-1 B_c and R = (zI - A_c)^-1, any figure whose
differential is Re tr(Y dK) has gradients Re((R B_c Y)^T) in C_c, Re((R B_c Y C_c R)^T) in A_c and
Re((Y C_c R)^T) in B_c: for 20 log10 sigma_1(K), Y = (20 / ln 10) v_1 u_1^H / sigma_1; for 20 log10 |S_ii|, Y = -(20 / ln 10) S e_i e_i^T S P / S_ii (from
dS = -S P dK S); for 20 log10 sigma_1(S) with S = U Sigma V^H, Y = -(20 / ln 10) S v_1 u_1^H S P / sigma_1
(d sigma_1 = Re(u_1^H dS v_1), a simple largest singular value); for the Nyquist phase of det(I + P K) on the FRD against the model,
Y = -j (180 / pi) (S P |_FRD - S P |_model).  A closed-loop eigenvalue lambda with right and left
eigenvectors v, w has d|lambda| = Re(conj(lambda) w^H dA_cl v / (|lambda| w^H v)).  The chain rule
through A_c = [[A - B K_0 - L_0 C, -B K_i], [0, I]], B_c = [-L_0; I], C_c = [-K_0, -K_i] gives the
gains' gradients (checked against finite differences in ``tests/test_stabilise_tune.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.optimize import minimize

from ..lti import freqresp
from .lqgi import LQGi
from .robust import resonance_grid

DB = 20.0 / np.log(10.0)
#: -3 dB: the sensitivity bandwidth is the first frequency where the worst axis reaches it
BW_DB = 20 * np.log10(1 / np.sqrt(2))
#: peaks within this many dB of the current worst one are constrained (local maxima and their
#: grid neighbours); farther ones cannot become the worst within one trust-region step
WINDOW_DB = 6.0
#: local maxima per axis and design model constrained at most (the highest)
PEAKS_PER_AXIS = 8
#: closed-loop eigenvalues per design model constrained (the largest moduli)
N_EIG = 8
#: trust region: initial, largest and smallest half-width of the box, relative to the RMS size
#: of each gain block; SLSQP iterations per step; the improvement (dB) a step must bring
DELTA0, DELTA_MAX, DELTA_MIN = 0.2, 1.0, 1e-3
SQP_ITER = 12
TOL_DB = 1e-3
#: margins of the local problem's hard constraints against SLSQP's small violations, which the
#: exact score punishes in steps (a bandwidth one grid point short, an infeasible design): the
#: sensitivity below the bandwidth goal (dB) and the Nyquist phase (deg)
BW_MARGIN_DB, NY_MARGIN_DEG = 0.01, 0.5
#: margin (dB) of the local problem's cap on the FRD per-axis sensitivity (the initial
#: controller's FRD peak, when the tuning is given one: see :func:`tune_gains`)
CAP_MARGIN_DB = 0.01
#: dB of the local objective per dB of the FRD cap's slack, and the exact score's penalty
#: (:data:`ambdesign.stabilise.search.CAP_PENALTY`): the rule is "never worse than the initial
#: controller on the FRD" first, the design score second (10 left a design 0.002 dB above the cap
#: in tests/test_stabilise_initial.py)
CAP_PENALTY = 100.0
#: how far (dB) the tuned controller's gain may exceed the start's on the unconfirmed band
#: (:func:`unconfirmed_band`): rounding of SLSQP's constraint satisfaction, nothing more
GAIN_TOL_DB = 0.05


@dataclass
class TuneResult:
    """The tuned gains (``lqgi``, the start when no step improved) and the record of the tuning:
    design scores (dB) at the start and at the end, trust-region steps run and accepted, exact
    score evaluations and SLSQP evaluations of the local problems."""

    lqgi: LQGi
    score_start: float
    score: float
    steps: int
    accepted: int
    evals: int
    sqp_evals: int
    weight_search_score: float = float("nan")  # the start's score as the weight search ranked it (dB)


def _with_gains(L: LQGi, K0, Ki, L0) -> LQGi:
    return LQGi(K0=K0, Ki=Ki, L0=L0, A=L.A, B=L.B, C=L.C, dt=L.dt)


def controller_matrices(L: LQGi):
    """(A_c, B_c, C_c) of the LQGi (the realisation of :attr:`LQGi.controller`, e -> u)."""
    K = L.controller
    return np.asarray(K.A), np.asarray(K.B), np.asarray(K.C)


def chain_rule(L: LQGi, GA: np.ndarray, GB: np.ndarray, GC: np.ndarray):
    """Gradients in (K_0, K_i, L_0) from gradients in the controller's (A_c, B_c, C_c), each
    stacked over a leading axis (N, ...): see the module docstring."""
    n = L.A.shape[0]
    Bt, Ct = L.B.T, L.C.T
    gK0 = -Bt @ GA[:, :n, :n] - GC[:, :, :n]
    gKi = -Bt @ GA[:, :n, n:] - GC[:, :, n:]
    gL = -GA[:, :n, :n] @ Ct - GB[:, :n, :]
    return gK0, gKi, gL


def trace_gradients(Ac, Bc, Cc, z: np.ndarray, Y: np.ndarray, Rb: np.ndarray | None = None,
                    cR: np.ndarray | None = None):
    """Gradients of Re tr(Y_k dK(z_k)) in (A_c, B_c, C_c) for each point k.

    Parameters
    ----------
    Ac, Bc, Cc : arrays (nc, nc), (nc, p), (m, nc)
        Controller realisation (no feedthrough).
    z : (N,) complex
        Points e^{j 2 pi f dt}.
    Y : (N, p, m) complex
        The figures' differential coefficients.

    Rb : (N, nc, p) complex, optional
        (z_k I - A_c)^-1 B_c when the caller has it (see :func:`_K`).
    cR : (N, m, nc) complex, optional
        C_c (z_k I - A_c)^-1 when the caller has it (see :func:`resolvents`).

    Returns
    -------
    GA (N, nc, nc), GB (N, nc, p), GC (N, m, nc): real arrays.
    """
    if Rb is None:
        Rb = resolvents(Ac, Bc, Cc, z, left=False)[0]
    if cR is None:
        cR = _left_resolvent(Ac, Cc, z)
    RbY = Rb @ Y
    GC = np.swapaxes(RbY, 1, 2).real
    GA = np.swapaxes(RbY @ cR, 1, 2).real
    GB = np.swapaxes(Y @ cR, 1, 2).real
    return GA, GB, GC


def resolvents(Ac, Bc, Cc, z, left: bool = True):
    """(z_k I - A_c)^-1 B_c (N, nc, p) and (``left``) C_c (z_k I - A_c)^-1 (N, m, nc), else None.

    One LU solve per point and side; numpy's batched solve treats every point on its own, so
    the values at a point do not depend on which other points share the call (what lets
    :meth:`_Local._eval` solve once on the union of its constraint points)."""
    M = z[:, None, None] * np.eye(Ac.shape[0])[None] - Ac[None]
    Rb = np.linalg.solve(M, np.broadcast_to(Bc, (len(z),) + Bc.shape).astype(complex))
    return Rb, (_left_resolvent(Ac, Cc, z) if left else None)


def _left_resolvent(Ac, Cc, z):
    """C_c (z_k I - A_c)^-1 (N, m, nc): one LU solve per point of the transposed system."""
    M = z[:, None, None] * np.eye(Ac.shape[0])[None] - Ac[None]
    return np.swapaxes(np.linalg.solve(np.swapaxes(M, 1, 2), np.broadcast_to(Cc.T, (len(z),) + Cc.T.shape)
                                       .astype(complex)), 1, 2)


def _K(Ac, Bc, Cc, z, with_rb: bool = False):
    """K(z_k) = C_c (z_k I - A_c)^-1 B_c (N, m, p), and (``with_rb``) the resolvent times B_c."""
    Rb = resolvents(Ac, Bc, Cc, z, left=False)[0]
    return (Cc[None] @ Rb, Rb) if with_rb else Cc[None] @ Rb


def _at(Ac, Bc, Cc, z, res):
    """(K(z_k), Rb, cR) from the resolvents ``res`` = (Rb, cR) at the points when given, else solved."""
    if res is None:
        Kz, Rb = _K(Ac, Bc, Cc, z, with_rb=True)
        return Kz, Rb, None
    return Cc[None] @ res[0], res[0], res[1]


def axis_db_points(Ac, Bc, Cc, P: np.ndarray, z: np.ndarray, axis: np.ndarray, grad: bool = True, res=None):
    """20 log10 |S_ii(z_k)| of the loop with plant responses ``P`` (N, p, m) at points ``z`` (N,)
    on axes ``axis`` (N,), and (when ``grad``) its gradients in (A_c, B_c, C_c); ``res`` the
    resolvents (Rb, cR) at ``z`` (:func:`resolvents`) when the caller has them."""
    Kz, Rb, cR = _at(Ac, Bc, Cc, z, res)
    p = P.shape[1]
    S = np.linalg.inv(np.eye(p)[None] + P @ Kz)
    k = np.arange(len(z))
    Sii = S[k, axis, axis]
    val = DB * np.log(np.abs(Sii))
    if not grad:
        return val, None
    SP = S @ P
    Y = -DB * S[k, :, axis][:, :, None] * SP[k, axis, :][:, None, :] / Sii[:, None, None]
    return val, trace_gradients(Ac, Bc, Cc, z, Y, Rb, cR)


def sv_db_points(Ac, Bc, Cc, P: np.ndarray, z: np.ndarray, grad: bool = True, res=None):
    """20 log10 sigma_1(S_o(z_k)), the largest singular value of S_o = (I + P K)^-1 of the loop with
    plant responses ``P`` (N, p, m) at points ``z`` (N,), and (when ``grad``) its gradients in
    (A_c, B_c, C_c): Y = -(20 / ln 10) S v_1 u_1^H S P / sigma_1 (module docstring); ``res`` as in
    :func:`axis_db_points`."""
    Kz, Rb, cR = _at(Ac, Bc, Cc, z, res)
    p = P.shape[1]
    S = np.linalg.inv(np.eye(p)[None] + P @ Kz)
    U, sv, Vh = np.linalg.svd(S)
    val = DB * np.log(sv[:, 0])
    if not grad:
        return val, None
    Sv = S @ Vh[:, 0, :].conj()[:, :, None]  # S v_1 (N, p, 1)
    uSP = U[:, :, 0].conj()[:, None, :] @ S @ P  # u_1^H S P (N, 1, m)
    Y = -DB * Sv * uSP / sv[:, 0, None, None]
    return val, trace_gradients(Ac, Bc, Cc, z, Y, Rb, cR)


def nyquist_points(Ac, Bc, Cc, P_meas, P_model, z, grad: bool = True, res=None):
    """Phase (deg) of det(I + P K) on the FRD against the model's at the FRD points, and its
    gradients in (A_c, B_c, C_c) (see :func:`ambdesign.stabilise.robust.nyquist_consistency_deg`);
    ``res`` as in :func:`axis_db_points`."""
    Kz, Rb, cR = _at(Ac, Bc, Cc, z, res)
    p = P_meas.shape[1]
    I = np.eye(p)[None]
    Dm, Dn = I + P_meas @ Kz, I + P_model @ Kz
    phi = np.degrees(np.angle(np.linalg.det(Dm) / np.linalg.det(Dn)))
    if not grad:
        return phi, None
    Y = -1j * np.degrees(1.0) * (np.linalg.solve(Dm, P_meas) - np.linalg.solve(Dn, P_model))
    return phi, trace_gradients(Ac, Bc, Cc, z, Y, Rb, cR)


def eig_moduli(Ac, Bc, Cc, P: tuple, k: int, grad: bool = True):
    """The ``k`` largest closed-loop eigenvalue moduli of design model ``P`` = (A, B, C, D) with the
    controller (u = C_c x_c, e = -y), and their gradients in (A_c, B_c, C_c)."""
    Ap, Bp, Cp = (np.asarray(M, float) for M in P[:3])
    n = Ap.shape[0]
    Acl = np.block([[Ap, Bp @ Cc], [-Bc @ Cp, Ac]])
    if not grad:
        return np.sort(np.abs(np.linalg.eigvals(Acl)))[::-1][:k], None
    lam, vl, vr = sla.eig(Acl, left=True, right=True)
    idx = np.argsort(-np.abs(lam))[:k]
    lam, vl, vr = lam[idx], vl[:, idx], vr[:, idx]
    c = np.conj(lam) / (np.abs(lam) * np.einsum("ik,ik->k", vl.conj(), vr))
    G = (c[:, None, None] * vl.conj().T[:, :, None] * vr.T[:, None, :]).real
    GC = Bp.T[None] @ G[:, :n, n:]
    GB = -G[:, n:, :n] @ Cp.T[None]
    return np.abs(lam), (G[:, n:, n:], GB, GC)


def unconfirmed_band(ds, rel_err_max: float = 1.0) -> np.ndarray:
    """Indices of the dense grid where no rig data confirm the model: above the sweep's top
    frequency, and where the nearest sweep point has a relative model error
    ||P_FRD - P_model|| / ||P_FRD|| (largest singular values) above ``rel_err_max`` (1: the model's
    error there is as large as the measured response itself, so it says nothing of the loop)."""
    err = (np.linalg.norm(ds.P_frd - ds.P_model_at_frd, ord=2, axis=(1, 2))
           / np.maximum(np.linalg.norm(ds.P_frd, ord=2, axis=(1, 2)), 1e-300))
    near = np.abs(np.log(ds.f_dense)[:, None] - np.log(ds.f_frd)[None]).argmin(axis=1)
    return np.nonzero((ds.f_dense > ds.f_frd.max()) | (err[near] > rel_err_max))[0]


def gain_db_points(Ac, Bc, Cc, z: np.ndarray, grad: bool = True, res=None):
    """20 log10 of the largest singular value of K(z_k), and its gradients in (A_c, B_c, C_c)
    (d sigma_1 = Re(u_1^H dK v_1)); ``res`` as in :func:`axis_db_points`."""
    Kz, Rb, cR = _at(Ac, Bc, Cc, z, res)
    U, sv, Vh = np.linalg.svd(Kz)
    val = DB * np.log(sv[:, 0])
    if not grad:
        return val, None
    Y = DB * Vh[:, 0, :].conj()[:, :, None] * U[:, :, 0].conj()[:, None, :] / sv[:, 0, None, None]
    return val, trace_gradients(Ac, Bc, Cc, z, Y, Rb, cR)


def _local_maxima(d: np.ndarray, floor: float, top: int) -> np.ndarray:
    """Indices of the local maxima of ``d`` (F,) above ``floor``, the ``top`` highest, with
    their grid neighbours."""
    F = len(d)
    left = np.r_[-np.inf, d[:-1]]
    right = np.r_[d[1:], -np.inf]
    mx = np.nonzero((d >= left) & (d >= right) & (d > floor))[0]
    mx = mx[np.argsort(-d[mx])][:top]
    return np.unique(np.clip(np.concatenate([mx - 1, mx, mx + 1]), 0, F - 1))


class _Local:
    """The epigraph problem at the current gains: variables [x, t] with x the gains' offset from
    the current ones relative to each block's RMS size."""

    def __init__(self, L: LQGi, ds, bw_min: float, rho_cap: float, frd_cap_db: float | None = None,
                 sv_cap_db: float | None = None):
        self.L, self.ds, self.bw_min, self.rho_cap, self.frd_cap_db = L, ds, bw_min, rho_cap, frd_cap_db
        self.sv_cap_db = sv_cap_db
        # the auxiliary variables after the gains: t, then the slack of each cap given (the per-axis
        # FRD cap's "cap", the worst-direction FRD cap's "sv"), each >= 0 at CAP_PENALTY dB per dB
        self.aux = ["t"] + (["cap"] if frd_cap_db is not None else []) + (["sv"] if sv_cap_db is not None else [])
        self.n_aux = len(self.aux)
        self.cap_excess, self.sv_excess = 0.0, 0.0
        self.shapes = [L.K0.shape, L.Ki.shape, L.L0.shape]
        self.scale = [max(float(np.sqrt(np.mean(M ** 2))), 1e-12) for M in (L.K0, L.Ki, L.L0)]
        self.sizes = [int(np.prod(s)) for s in self.shapes]
        self.d = sum(self.sizes)
        self.col = {a: self.d + k for k, a in enumerate(self.aux)}  # the columns of the auxiliary variables
        self.z_frd = np.exp(2j * np.pi * ds.f_frd * ds.dt)
        self.z_dense = np.exp(2j * np.pi * ds.f_dense * ds.dt)
        self.groups: list = []
        self.ny = bool(np.isfinite(ds.nyquist_max_deg))
        self._cache = (None, None)
        self.ny_idx = np.zeros(0, int)
        self.band = unconfirmed_band(ds)  # where the controller's gain may not rise above the start's
        self.gain0 = gain_db_points(*controller_matrices(L), self.z_dense[self.band], grad=False)[0]

    def radius(self, L: LQGi) -> float:
        """The largest closed-loop spectral radius over the design models (SLSQP may stop at its
        iteration limit outside the constraints: a step is kept only within ``rho_cap``)."""
        M = controller_matrices(L)
        return max(eig_moduli(*M, P, 1, grad=False)[0][0] for P in self.ds.models)

    def gain_excess(self, L: LQGi) -> np.ndarray:
        """20 log10 sigma_1(K) - 20 log10 sigma_1(K_start) (dB) on the unconfirmed band."""
        return gain_db_points(*controller_matrices(L), self.z_dense[self.band], grad=False)[0] - self.gain0

    def gains(self, x):
        out, a = [], 0
        for M, s, n, sc in zip((self.L.K0, self.L.Ki, self.L.L0), self.shapes, self.sizes, self.scale):
            out.append(M + sc * x[a:a + n].reshape(s))
            a += n
        return _with_gains(self.L, *out)

    def select(self, L: LQGi, t_now: float) -> None:
        """The constrained points at gains ``L``: local maxima within :data:`WINDOW_DB` of the
        worst peak (``t_peak``, or the score ``t_now`` when lower) on every design model and axis, the FRD points within it, the
        bandwidth points (below ``bw_min`` on the FRD and the model, within 2 dB of -3 dB), the FRD
        points whose Nyquist phase is beyond half its bound, every point of the unconfirmed band
        (the controller-gain guard) and the points across each loop's own resonances."""
        ds = self.ds
        Ac, Bc, Cc = controller_matrices(L)
        groups = []
        Kd = freqresp((Ac, Bc, Cc, np.zeros((Cc.shape[0], Bc.shape[1]))), ds.f_dense, ds.dt)
        Kf = _K(Ac, Bc, Cc, self.z_frd)
        curves = [("frd", ds.P_frd, self.z_frd, ds.f_frd, Kf)] + [
            (f"model{j}", P, self.z_dense, ds.f_dense, Kd) for j, P in enumerate(ds.P_dense)]
        for j, m in enumerate(ds.models):  # each loop's own resonances (see score_lqgi(refine=True))
            lam = np.linalg.eigvals(np.block([[m[0], m[1] @ Cc], [-Bc @ m[2], Ac]]))
            fr = resonance_grid(np.zeros(0), lam, ds.dt)
            if len(fr):
                zr = np.exp(2j * np.pi * fr * ds.dt)
                curves.append((f"loop{j}", freqresp(m, fr, ds.dt), zr, fr, _K(Ac, Bc, Cc, zr)))
        dd = []
        for name, P, z, f, Kz in curves:
            S = np.linalg.inv(np.eye(P.shape[1])[None] + P @ Kz)
            dd.append(DB * np.log(np.abs(np.diagonal(S, axis1=1, axis2=2))))  # (F, p)
        # the window is about the worst peak itself: the score t_now may hold the bandwidth's and
        # the FRD cap's penalties besides, and a window below every peak constrains none
        self.t_peak = float(max(d.max() for d in dd))
        if self.frd_cap_db is not None:  # the FRD's excess over the cap now (the slack's start)
            self.cap_excess = max(0.0, float(dd[0].max()) - self.frd_cap_db + CAP_MARGIN_DB)
        if self.sv_cap_db is not None:  # the worst direction on the FRD: every point within the window of its cap
            sv = sv_db_points(Ac, Bc, Cc, ds.P_frd, self.z_frd, grad=False)[0]
            self.sv_excess = max(0.0, float(sv.max()) - self.sv_cap_db + CAP_MARGIN_DB)
            near = np.nonzero(sv > self.sv_cap_db - WINDOW_DB)[0]
            if len(near):
                groups.append(("sv", ds.P_frd[near], self.z_frd[near], None, None))
        floor = min(t_now, self.t_peak) - WINDOW_DB
        for (name, P, z, f, Kz), d in zip(curves, dd):
            p = P.shape[1]
            for i in range(p):
                idx = (_local_maxima(d[:, i], floor, PEAKS_PER_AXIS) if name.startswith("model")
                       else np.nonzero(d[:, i] > floor)[0])
                if len(idx):
                    groups.append(("peak", P[idx], z[idx], np.full(len(idx), i), None))
                if name == "frd" and self.frd_cap_db is not None:  # the initial controller's FRD peak
                    cap = np.nonzero(d[:, i] > self.frd_cap_db - WINDOW_DB)[0]
                    if len(cap):
                        groups.append(("cap", P[cap], z[cap], np.full(len(cap), i), None))
                if name in ("frd", "model0"):
                    low = np.nonzero((f < self.bw_min) & (d[:, i] > BW_DB - 2.0))[0]
                    if len(low):  # below -3 dB; with an FRD cap (the start may be the fit to the initial
                        # controller's loop, short of the goal by construction) no higher than now where it
                        # is above: a start forced to climb to the goal began infeasible, and SLSQP wandered
                        # off to meet it.  Without a cap the goal is forced (tests/test_stabilise_tune.py)
                        lim = BW_DB - BW_MARGIN_DB
                        groups.append(("bw", P[low], z[low], np.full(len(low), i),
                                       lim if self.frd_cap_db is None else np.maximum(lim, d[low, i])))
        if self.ny:  # the Nyquist phase where it is beyond half its bound
            phi = nyquist_points(Ac, Bc, Cc, ds.P_frd, ds.P_model_at_frd, self.z_frd, grad=False)[0]
            self.ny_idx = np.nonzero(np.abs(phi) > ds.nyquist_max_deg / 2)[0]
        if len(self.band):  # the controller-gain guard at every point of the band (at the start the
            # excess is 0 everywhere, so no subset of local maxima would do)
            groups.append(("gain", self.gain0, self.z_dense[self.band], None, None))
        self.groups = groups
        # the union of every group's points (and the Nyquist points): _eval solves the resolvents once
        # there and each group takes its rows (the same values as its own solve: see resolvents)
        zs = [g[2] for g in groups] + ([self.z_frd[self.ny_idx]] if self.ny and len(self.ny_idx) else [])
        if zs:
            self.z_union, inv = np.unique(np.concatenate(zs), return_inverse=True)
            cuts = np.cumsum([len(z) for z in zs])[:-1]
            self.rows = np.split(inv.ravel(), cuts)
        else:
            self.z_union, self.rows = np.zeros(0, complex), []
        self._cache = (None, None)

    def _eval(self, x):
        if self._cache[0] is not None and np.array_equal(self._cache[0], x):
            return self._cache[1]
        d = self.d
        L = self.gains(x[:d])
        Ac, Bc, Cc = controller_matrices(L)
        Rb_u, cR_u = resolvents(Ac, Bc, Cc, self.z_union)
        vals, grads = [], []
        col = self.col
        for (kind, P, z, ax, lim), r in zip(self.groups, self.rows):
            res = (Rb_u[r], cR_u[r])
            if kind == "gain":  # P holds the start's gain (dB) at these points
                v, g = gain_db_points(Ac, Bc, Cc, z, res=res)
                vals.append(P - v)
            elif kind == "sv":  # sigma_1(S) on the FRD below its cap, less the margin, plus the slack
                v, g = sv_db_points(Ac, Bc, Cc, P, z, res=res)
                vals.append(self.sv_cap_db - CAP_MARGIN_DB + x[col["sv"]] - v)
            else:
                v, g = axis_db_points(Ac, Bc, Cc, P, z, ax, res=res)
                vals.append((x[d] - v) if kind == "peak" else (self.frd_cap_db - CAP_MARGIN_DB + x[col["cap"]] - v)
                            if kind == "cap" else (lim - v))
            grads.append((g, -1.0, col["t"] if kind == "peak" else col.get(kind) if kind in ("cap", "sv") else None))
        if self.ny and len(self.ny_idx):
            j, r = self.ny_idx, self.rows[len(self.groups)]
            phi, g = nyquist_points(Ac, Bc, Cc, self.ds.P_frd[j], self.ds.P_model_at_frd[j], self.z_frd[j],
                                    res=(Rb_u[r], cR_u[r]))
            ny = self.ds.nyquist_max_deg - NY_MARGIN_DEG
            vals += [ny - phi, ny + phi]
            grads += [(g, -1.0, None), (g, 1.0, None)]
        for P in self.ds.models:
            r, g = eig_moduli(Ac, Bc, Cc, P, N_EIG)
            vals.append(self.rho_cap - r)
            grads.append((g, -1.0, None))
        c = np.concatenate(vals)
        J = np.zeros((len(c), d + self.n_aux))
        a = 0
        for (GA, GB, GC), sign, aux in grads:  # aux: the column of the auxiliary variable in the row, or None
            N = GA.shape[0]
            blocks = chain_rule(L, GA, GB, GC)
            J[a:a + N, :self.d] = sign * np.hstack([(sc * g).reshape(N, -1) for g, sc in zip(blocks, self.scale)])
            if aux is not None:
                J[a:a + N, aux] = 1.0
            a += N
        self._cache = (x.copy(), (c, J))
        return c, J

    def solve(self, x0: np.ndarray, t0: float, delta: float, maxiter: int):
        """One SLSQP solve of the local epigraph problem from (x0, t0) within the box x0 +- delta."""
        self.nfev = 0

        def cons(x):
            self.nfev += 1
            return self._eval(x)[0]

        bounds = [(a - delta, a + delta) for a in x0] + [(None, None)]
        obj = np.r_[np.zeros(self.d), 1.0]
        v0 = np.r_[x0, t0]
        for a in self.aux[1:]:  # each cap's slack s >= 0, at CAP_PENALTY dB per dB (the exact score's)
            bounds.append((0.0, None))
            obj = np.r_[obj, CAP_PENALTY]
            v0 = np.r_[v0, self.cap_excess if a == "cap" else self.sv_excess]
        res = minimize(lambda v: obj @ v, v0, jac=lambda v: obj,
                       method="SLSQP", bounds=bounds,
                       constraints=[{"type": "ineq", "fun": cons, "jac": lambda x: self._eval(x)[1]}],
                       options=dict(maxiter=maxiter, ftol=1e-4))
        return res.x[:self.d], self.nfev


def tune_gains(L: LQGi, ds, bw_min: float, score, steps: int, log=lambda s: None,
               frd_cap_db: float | None = None, delta0: float = DELTA0, sv_cap_db: float | None = None,
               stop_db: float | None = None) -> TuneResult:
    """Tune the gains of ``L`` on the design set ``ds`` (a :class:`ambdesign.stabilise.search.DesignSet`)
    by the trust-region SQP of the module docstring.

    Parameters
    ----------
    L : LQGi
        The start (the weight search's best design; feasible).
    ds : DesignSet
        FRD, design models and grids.
    bw_min : float
        Bandwidth goal (Hz) of the score.
    score : callable
        LQGi -> (feasible, score in dB): the exact design score (the weight search's, on grids
        refined at each loop's resonances: :func:`ambdesign.stabilise.search.score_lqgi`).
    steps : int
        Trust-region steps at most (each one SLSQP solve of at most :data:`SQP_ITER` iterations).
    frd_cap_db : float, optional
        A cap on the per-axis sensitivity on the FRD (dB; the initial controller's FRD peak): a
        hard constraint of each local problem (less :data:`CAP_MARGIN_DB`); ``score`` is expected
        to punish a design above it (see :func:`ambdesign.stabilise.search.tune`).
    sv_cap_db : float, optional
        A cap on the largest singular value of S_o on the FRD (dB; the MIMO rule of
        :func:`ambdesign.stabilise.search.search`), the same way: a constraint of each local
        problem at every sweep point within :data:`WINDOW_DB` of it, with its own slack.
    stop_db : float, optional
        The design-score target (dB): the tuning stops at the first accepted step that meets it
        (its job is the target; further steps trade robustness nobody measured for score).

    Returns
    -------
    TuneResult
        Never worse than the start: a step is kept only when the exact score improves.
    """
    feasible, s0 = score(L)
    if not feasible:
        raise ValueError("the gain tuning needs a feasible start")
    # the stability constraint: no eigenvalue of any design loop beyond the start's largest
    # (the integrators sit near 1), nor beyond 1 - 1e-6 unless the start is (a loop of low
    # bandwidth, like the fit to a soft initial controller, has its integrators within 1e-7 of 1:
    # a cap below the start made its local problem infeasible from the start)
    Ac, Bc, Cc = controller_matrices(L)
    rho0 = max(eig_moduli(Ac, Bc, Cc, P, 1, grad=False)[0][0] for P in ds.models)
    prob = _Local(L, ds, bw_min, rho_cap=max(min(max(rho0, 1 - 1e-3), 1 - 1e-6), rho0), frd_cap_db=frd_cap_db,
                  sv_cap_db=sv_cap_db)
    x, cur, delta = np.zeros(prob.d), s0, delta0
    n_eval, n_sqp, accepted, k = 1, 0, 0, 0
    for k in range(1, steps + 1):
        Lc = prob.gains(x)
        prob.select(Lc, cur)
        x_new, nfev = prob.solve(x, min(cur, prob.t_peak), delta, SQP_ITER)
        n_sqp += nfev
        Ln = prob.gains(x_new)
        feas, s = score(Ln)
        feas = feas and (not len(prob.band) or prob.gain_excess(Ln).max() <= GAIN_TOL_DB) and prob.radius(Ln) <= prob.rho_cap + 1e-6
        n_eval += 1
        if feas and s < cur - TOL_DB:
            log(f"gain tuning step {k}: {cur:.2f} -> {s:.2f} dB (box {delta:.3g})")
            x, cur, accepted, delta = x_new, s, accepted + 1, min(2 * delta, DELTA_MAX)
            if stop_db is not None and cur <= stop_db:
                break
        else:
            delta /= 4
            if delta < DELTA_MIN:
                break
    return TuneResult(prob.gains(x), s0, cur, k, accepted, n_eval, n_sqp)
