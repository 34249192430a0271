"""An LQGi that reproduces the loop of the initial controller (issue 14 §1, stabilise item).

The rig levitated the rotor with an initial controller K_init (``plant.h5``: ``initial``); the
LQGi the search returns must not be worse on the measured FRD than K_init.  The weight search
(:mod:`ambdesign.stabilise.search`) reaches only the controllers an LQR and a Kalman filter give
for its eight weights, which need not come near K_init's loop.  This module finds the gains
(K_0, K_i, L_0) of the LQGi structure of thesis ch. 2.1 (Fig. 6.1,
:class:`ambdesign.stabilise.lqgi.LQGi`) whose loop is closest to K_init's, so that the gain
tuning (:mod:`ambdesign.stabilise.tune`) can start from the initial controller's loop.

"Closest loop" is the first-order change of the output sensitivity S = (I + P K)^-1 (thesis
eq. 6.3's S_o; dS = -S P dK S): the residual at each frequency f_k of the FRD (measured P) and of
the dense design grid (the identified model's P) is

    r_k = S_init(f_k) P(f_k) (K(z_k) - K_init(z_k)) S_init(f_k),

so the controller mismatch counts where it changes the loop (where |P| is small, at high
frequency, it hardly does: K_init's feedthrough, which the strictly proper LQGi cannot have, costs
nothing there).  The sum of |r_k|^2 is minimised over the gains by scipy's trust-region
least squares with the exact Jacobian: with R = (zI - A_c)^-1, R_B = R B_c, C_R = C_c R and the
realisation of :attr:`LQGi.controller`,

    dK = -(I + C_R,x B) dK_0 R_B,x - (I + C_R,x B) dK_i R_B,i - C_R,x dL_0 (C R_B,x + I),

(x the observer rows/columns, i the integrators'), checked against finite differences in
``tests/test_stabilise_initial.py``.  Each block of it is an outer product per point, so the
least-squares problem (F p^2 complex rows, d = (m + p) n + m p gains) reaches scipy only as its
(d + 1)-row QR reduction, built from J^T J, J^T r and |r| without forming J
(:func:`residual_and_gram`, :func:`_compressed`): the trust-region steps are the full problem's
(to rounding), at a (d + 1)-by-d SVD per iteration instead of a (2 F p^2)-by-d one.  The
iterates keep the controller's own poles (those of A - B K_0 - L_0 C) inside the unit circle, as
the initial controller's are: a fit whose response follows K_init's but with an unstable pole
more would wind det(I + P K) as K_init does about one more open-loop unstable pole, an unstable
closed loop (Nyquist criterion); the unconstrained fit does this on the zoo (controller poles at
|z| 2.8).  Nothing here looks at the truth plant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_triangular
from scipy.optimize import least_squares

from ..lti import freqresp
from .lqgi import LQGi
from .tune import _with_gains, axis_db_points, chain_rule, controller_matrices, eig_moduli, sv_db_points

#: iterations (Jacobian evaluations) of the least-squares fit at most
FIT_NFEV = 60
#: every DENSE_STRIDE-th point of the dense design grid is a fit point (with every sweep point)
DENSE_STRIDE = 3
#: the fit keeps the controller's poles (but the integrators') within the largest of this, the
#: initial controller's radius and the start's (times 1 + OWN_SLACK: a start on the bound could
#: not move): the initial controller is stable, and a fit with an unstable pole is not its loop
RHO_CAP = 0.999
OWN_SLACK = 1e-3
#: the residual of a gain set beyond it: the start's norm times this, added to every entry
BARRIER = 10.0
#: the cap pass (:func:`fit_initial` with ``cap_db``): the FRD per-axis sensitivity is held this
#: far (dB) below the initial controller's peak, each dB above it weighing CAP_WEIGHT times the
#: norm of the first pass's start residual (so the cap, not the loop's likeness, decides), at
#: most CAP_NFEV further evaluations
CAP_TARGET_MARGIN_DB = 0.005
CAP_WEIGHT = 100.0
CAP_NFEV = 40
#: the cap pass's hinge weights, as fractions of CAP_WEIGHT, one least-squares pass of at most
#: CAP_NFEV evaluations each from the last one's end, until the FRD peak meets the target
CAP_CONTINUATION = (0.01, 0.1, 1.0)


@dataclass
class FitResult:
    """The fitted LQGi, the relative residual sqrt(sum |r|^2 / sum |r_0|^2) against the start
    (``rel_residual``; 1 is no better than the start), the least-squares cost at the start and
    at the end and the function evaluations used."""

    lqgi: LQGi
    rel_residual: float
    cost_start: float
    cost: float
    nfev: int
    # the cap pass (when given a cap and the first pass's FRD per-axis peak was above it less
    # CAP_TARGET_MARGIN_DB): the FRD peaks (dB) before and after it and its evaluations
    cap_db: float | None = None
    frd_peak_before_cap_db: float | None = None
    frd_peak_db: float | None = None
    cap_nfev: int = 0
    # the MIMO cap (``sv_cap_db``): the FRD's largest singular value of S (dB) before and after the pass
    sv_cap_db: float | None = None
    frd_sv_before_cap_db: float | None = None
    frd_sv_db: float | None = None


def _loop_weights(P: np.ndarray, Kinit: np.ndarray):
    """M = S_init P (F, p, m) and N = S_init (F, p, p) of the initial loop on plant responses P."""
    p = P.shape[1]
    S = np.linalg.inv(np.eye(p)[None] + P @ Kinit)
    return S @ P, S


def _factors(L: LQGi, z: np.ndarray, M: np.ndarray, N: np.ndarray, Kinit: np.ndarray, jac: bool = True):
    """r_k (F, p, p) and (``jac``) the factors (U, V) of the Jacobian's three gain blocks
    [K_0, K_i, L_0]: dr_k / d(block)_ij = -U_k[:, i] V_k[j, :] (module docstring), with
    (U, V) = (M G, R_B,x N), (M G, R_B,i N) and (M C_R,x, H N), G = I + C_R,x B, H = C R_B,x + I.

    Every factor is a function of its own point k alone (the resolvents' LU solves and the small
    products, each per point of a stacked LAPACK/BLAS call), so the points are split into
    contiguous chunks, one a thread (:func:`ambdesign.afc.analysis.run_parallel`, Dask's threaded
    scheduler; numpy's stacked solves and products release the GIL), and the chunks joined in
    order: the same arrays, bit for bit, as one call on every point (tests/test_stabilise_initial.py).
    Issue 19: the fit's solves were 11 of its 26 CPU-s on zoo s0-001, in the one search worker left
    busy while the other search had ended."""
    from ..afc.analysis import run_parallel, threads

    mats = controller_matrices(L)
    cuts = np.array_split(np.arange(len(z)), min(threads(), max(len(z) // CHUNK_MIN_POINTS, 1)))
    parts = run_parallel([(lambda s=slice(c[0], c[-1] + 1): _factors_at(L, mats, z[s], M[s], N[s], Kinit[s], jac))
                          for c in cuts if len(c)])
    if len(parts) == 1:
        return parts[0]
    r = np.concatenate([q[0] for q in parts])
    if not jac:
        return r, None
    return r, tuple(tuple(np.concatenate([q[1][b][j] for q in parts]) for j in range(2)) for b in range(3))


#: the fewest points a thread of :func:`_factors` takes (fewer: one call, no threads)
CHUNK_MIN_POINTS = 64


def _factors_at(L: LQGi, mats: tuple, z: np.ndarray, M: np.ndarray, N: np.ndarray, Kinit: np.ndarray, jac: bool = True):
    """:func:`_factors` on the points ``z`` (one call, this thread); ``mats`` the controller's
    (A_c, B_c, C_c) (:func:`~ambdesign.stabilise.tune.controller_matrices`)."""
    Ac, Bc, Cc = mats
    n, p, m = L.A.shape[0], L.C.shape[0], L.B.shape[1]
    nc = Ac.shape[0]
    Z = z[:, None, None] * np.eye(nc)[None] - Ac[None]
    Rb = np.linalg.solve(Z, np.broadcast_to(Bc, (len(z),) + Bc.shape).astype(complex))  # (F, nc, p)
    K = Cc[None] @ Rb
    r = M @ (K - Kinit) @ N
    if not jac:
        return r, None
    cR = np.swapaxes(np.linalg.solve(np.swapaxes(Z, 1, 2), np.broadcast_to(Cc.T, (len(z),) + Cc.T.shape)
                                     .astype(complex)), 1, 2)  # (F, m, nc)
    cRx = cR[:, :, :n]
    G = np.eye(m)[None] + cRx @ L.B  # (F, m, m)
    H = L.C @ Rb[:, :n, :] + np.eye(p)[None]  # (F, p, p)
    MG = M @ G
    return r, ((MG, Rb[:, :n, :] @ N), (MG, Rb[:, n:, :] @ N), (M @ cRx, H @ N))


def residual_and_jacobian(L: LQGi, z: np.ndarray, M: np.ndarray, N: np.ndarray, Kinit: np.ndarray,
                          jac: bool = True):
    """r_k = M_k (K(z_k) - K_init(z_k)) N_k (complex, (F, p, p)) and, when ``jac``, its Jacobian in
    the gains (F, p, p, d) with the gains ordered [K_0, K_i, L_0] (row-major), from the closed
    forms of the module docstring."""
    r, UV = _factors(L, z, M, N, Kinit, jac)
    if not jac:
        return r, None
    F, p = r.shape[:2]
    return r, np.concatenate([-np.einsum("fai,fjb->fabij", U, V).reshape(F, p, p, -1) for U, V in UV], axis=3)


def residual_and_gram(L: LQGi, z: np.ndarray, M: np.ndarray, N: np.ndarray, Kinit: np.ndarray,
                      vectors: tuple = ()):
    """The residual r of :func:`residual_and_jacobian` (F, p, p) with the Gram matrix
    Re(J^H J) = J_R^T J_R (d, d) of its Jacobian J (J_R = [Re J; Im J], the real least-squares
    problem's) and J_R^T [Re v; Im v] (d,) for r and each complex (F, p, p) array of ``vectors``,
    without forming J.

    Each gain block's Jacobian is an outer product, dr_k / dX_ij = -U_k[:, i] V_k[j, :]
    (:func:`_factors`), so the Gram block of blocks s and t is
    Re sum_k (U_s,k^H U_t,k)_ik (conj(V_s,k) V_t,k^T)_jl: one product over the points of
    (i k)-by-(j l) arrays, O(F d^2 / p^2) instead of the O(F p^2 d^2) of J_R^T J_R, and
    J_R^T [Re v; Im v] = -Re sum_k (U_k^H v_k V_k^H)_ij."""
    r, UV = _factors(L, z, M, N, Kinit)
    F = len(z)
    H = [(np.swapaxes(U, 1, 2).conj(), V.conj()) for U, V in UV]
    rows = []
    for s, (Uh_s, Vc_s) in enumerate(H):
        row = []
        for t, (U_t, V_t) in enumerate(UV):
            if t < s:
                row.append(rows[t][s].T)
                continue
            A, B = Uh_s @ U_t, Vc_s @ np.swapaxes(V_t, 1, 2)  # (F, i, k), (F, j, l)
            i, k, j, l = A.shape[1], A.shape[2], B.shape[1], B.shape[2]
            g = (A.reshape(F, -1).T @ B.reshape(F, -1)).real.reshape(i, k, j, l)
            row.append(g.transpose(0, 2, 1, 3).reshape(i * j, k * l))
        rows.append(row)
    gv = [np.concatenate([-(Uh @ v @ np.swapaxes(Vc, 1, 2)).sum(axis=0).real.ravel() for Uh, Vc in H])
          for v in (r,) + tuple(vectors)]
    return r, np.block(rows), gv


def _compressed(G: np.ndarray, g: np.ndarray, rr: float):
    """The (d + 1)-row least-squares problem (f_c, J_c) with J_c^T J_c = G, J_c^T f_c = g and
    |f_c|^2 = rr, from a full problem's Gram matrix G = J^T J, gradient g = J^T f and |f|^2;
    None when G is not numerically positive definite (Cholesky fails).

    J_c = [R; 0] with G = R^T R (Cholesky), f_c = [q; sqrt(rr - |q|^2)] with R^T q = g: the
    least-squares QR reduction ([J f] = Q [[R, q], [0, rho]], |rho|^2 = |f|^2 - |q|^2).  scipy's
    trust-region reflective method reads a problem only through J^T J, J^T f, |f| and J's column
    norms (the diagonal of G), so its steps on (f_c, J_c) are those on the full problem, at the
    cost of a (d + 1)-by-d SVD per iteration instead of an (F p^2)-by-d one."""
    try:
        R = np.linalg.cholesky(G).T
    except np.linalg.LinAlgError:
        return None
    q = solve_triangular(R, g, trans="T")
    return np.append(q, np.sqrt(max(rr - float(q @ q), 0.0))), np.vstack([R, np.zeros((1, len(g)))])


class _Reduced:
    """fun and jac for scipy's least_squares on the reduced problem of :func:`_compressed`:
    ``normal(x)`` gives (G, g, |f|^2) of the full problem at x and ``full(x)`` its residual and
    Jacobian (f, J), used (through the QR reduction of [J f]) where G's Cholesky fails.  fun
    evaluates both at a point and jac returns the Jacobian of fun's last point (scipy's trf asks
    for it at the point it has just accepted, which is fun's last)."""

    def __init__(self, normal, full):
        self.normal, self.full, self.x, self.J = normal, full, None, None

    def fun(self, x):
        out = _compressed(*self.normal(x))
        if out is None:
            f, J = self.full(x)
            R = np.linalg.qr(np.column_stack([J, f]), mode="r")
            out = R[:, -1], R[:, :-1]
        self.x, self.J = x.copy(), out[1]
        return out[0]

    def jac(self, x):
        if self.x is None or not np.array_equal(x, self.x):
            self.fun(x)
        return self.J


def frd_axis_db(L: LQGi, ds, jac: bool = False):
    """20 log10 |S_ii| of the LQGi's loop at every FRD point and axis (F * p,), the FRD's point
    index major, and (``jac``) its gradient in the gains [K_0, K_i, L_0] (row-major), (F * p, d)."""
    Ac, Bc, Cc = controller_matrices(L)
    F, p = len(ds.f_frd), ds.P_frd.shape[1]
    z = np.repeat(np.exp(2j * np.pi * ds.f_frd * ds.dt), p)
    P = np.repeat(ds.P_frd, p, axis=0)
    v, g = axis_db_points(Ac, Bc, Cc, P, z, np.tile(np.arange(p), F), grad=jac)
    if not jac:
        return v, None
    N = len(v)
    return v, np.hstack([b.reshape(N, -1) for b in chain_rule(L, *g)])


def frd_sigma1_db(L: LQGi, ds, jac: bool = False):
    """20 log10 sigma_1(S_o) of the LQGi's loop at every FRD point (F,), S_o = (I + P_FRD K)^-1, and
    (``jac``) its gradient in the gains [K_0, K_i, L_0] (row-major), (F, d): the MIMO rule's figure
    (:func:`ambdesign.stabilise.robust.sv_peak`) with :func:`ambdesign.stabilise.tune.sv_db_points`'
    exact derivative of a simple largest singular value, d sigma_1 = Re(u_1^H dS v_1)."""
    Ac, Bc, Cc = controller_matrices(L)
    z = np.exp(2j * np.pi * ds.f_frd * ds.dt)
    v, g = sv_db_points(Ac, Bc, Cc, ds.P_frd, z, grad=jac)
    if not jac:
        return v, None
    return v, np.hstack([b.reshape(len(v), -1) for b in chain_rule(L, *g)])


def fit_initial(L0: LQGi, Kinit, ds, max_nfev: int = FIT_NFEV, cap_db: float | None = None,
                all_models: bool = False, sv_cap_db: float | None = None) -> FitResult:
    """The LQGi gains whose loop is closest to the initial controller's (module docstring).

    Parameters
    ----------
    L0 : LQGi
        The start of the fit (the weight search's best design): its A, B, C (the identified
        model) are kept, its gains fitted.
    Kinit : control.StateSpace or (A, B, C, D)
        The initial controller (e = r - y to u), the design model's sample time.
    ds : DesignSet
        FRD (``f_frd``, ``P_frd``), the identified model's response on the dense grid
        (``P_dense[0]``, ``f_dense``) and the sample time.
    max_nfev : int
        Function evaluations of the least-squares fit at most.
    cap_db : float, optional
        The initial controller's FRD per-axis peak (dB).  When the fit's FRD per-axis peak is above
        ``cap_db - CAP_TARGET_MARGIN_DB`` (its loop follows K_init's only to the fit's accuracy, so
        its peak lands a few thousandths of a dB either side of K_init's), a second least-squares
        pass from the fit adds to the residual, at every FRD point and axis, the hinge
        CAP_WEIGHT * |r_0| * max(0, 20 log10 |S_ii| - (cap_db - CAP_TARGET_MARGIN_DB)) (exact
        Jacobian: :func:`frd_axis_db`), so the fit gives up likeness where the cap needs it; the
        hinge's weight rises through :data:`CAP_CONTINUATION` (a pass each) until the peak meets
        the target.
    sv_cap_db : float, optional
        The MIMO rule's limit on the FRD's largest singular value of S (dB; with ``cap_db`` only):
        where the sigma_1 peak after the per-axis cap pass (or the first pass, when that needs
        none) is above ``sv_cap_db - CAP_TARGET_MARGIN_DB``, a further pass from there adds the
        same hinge on 20 log10 sigma_1(S_o) at every FRD point (exact Jacobian: :func:`frd_sigma1_db`)
        and keeps its end only where it lowers the sigma_1 peak, does not raise the per-axis peak
        above both its start and its target, and is stable with every design model (the per-axis
        pass is left bit for bit as it was without ``sv_cap_db``): the fit follows the initial loop only
        to its accuracy, so its sigma_1 lands a few hundredths of a dB either side of the initial
        controller's (zoo-s0-005, s43: 0.011 dB above, which the gain tuning could not remove).
    all_models : bool
        Fit the loop on every design model of ``ds`` (``P_dense``: the model, the mode-shifted
        models, the model identified at speed), each one more log-frequency measure of residual
        where it differs from the model (:data:`DIFFER_REL`), not only on the identified model: the multi-model fit, whose LQGi follows K_init's loop
        where the design models' bending modes sit at speed, so it inherits K_init's robustness
        there (the single-model fit follows it only where the standstill model has its modes;
        see :func:`ambdesign.stabilise.search.search`).

    Returns
    -------
    FitResult
    """
    sub = slice(None, None, DENSE_STRIDE)
    fd, P0 = ds.f_dense[sub], ds.P_dense[0][sub]
    wd = _log_weights(fd)
    # each frequency point weighted by its share of log-frequency (the dense grid is refined at
    # the resonances, the sweep is log-spaced: the FRD and each design model's grid count as one
    # log-frequency measure each); a further design model only where it differs from the model
    # (elsewhere its residual is the model's again: the multi-model fit's cost stays near the
    # single one's)
    keep = [np.ones(len(fd), bool)] + [_differs(Pj[sub], P0) for Pj in (ds.P_dense[1:] if all_models else [])]
    f = np.concatenate([ds.f_frd] + [fd[k] for k in keep])
    z = np.exp(2j * np.pi * f * ds.dt)
    P = np.concatenate([ds.P_frd] + [Pj[sub][k] for Pj, k in zip(ds.P_dense, keep)])
    Ki = freqresp(Kinit, f, ds.dt)
    M, N = _loop_weights(P, Ki)
    w = np.concatenate([_log_weights(ds.f_frd)] + [wd[k] for k in keep])
    sw = np.sqrt(w)[:, None, None]
    blocks = [L0.K0, L0.Ki, L0.L0]
    shapes = [b.shape for b in blocks]
    scale = np.concatenate([np.full(b.size, max(float(np.sqrt(np.mean(b ** 2))), 1e-12)) for b in blocks])
    x0 = np.concatenate([b.ravel() for b in blocks]) / scale

    def gains(x):
        v = x * scale
        out, a = [], 0
        for s in shapes:
            k = int(np.prod(s))
            out.append(v[a:a + k].reshape(s))
            a += k
        return _with_gains(L0, *out)

    def fun(x):
        Lx = gains(x)
        r, _ = residual_and_jacobian(Lx, z, M, N, Ki, jac=False)
        r = (sw * r).ravel()
        r = np.concatenate([r.real, r.imag])
        # a gain set whose controller has an unstable pole (beyond the integrators) is no fit: its
        # loop on the unit circle may follow the initial one, but with an unstable controller pole
        # more the same winding of det(I + P K) is an unstable closed loop (Nyquist).  Its residual is
        # made larger than the start's, so the trust region rejects the step and shrinks.
        return r if _own_radius(Lx) <= own_cap else r + BARRIER * r0_norm / np.sqrt(len(r))

    def jac(x):
        _, J = residual_and_jacobian(gains(x), z, M, N, Ki)
        J = (sw[..., None] * J).reshape(-1, len(x)) * scale[None]
        return np.vstack([J.real, J.imag])

    Mw, ones = sw * M, np.full(M.shape[:1] + (N.shape[2],) * 2, 1 + 1j)

    def normal(x):
        """(J^T J, J^T f, |f|^2) of fun's residual f and jac's J at x (:func:`residual_and_gram`;
        the barrier's shift c adds c J^T 1, J^T 1 = Re(J^H (1 + 1j)) of the stacked real problem)."""
        Lx = gains(x)
        r, G, (g, s1) = residual_and_gram(Lx, z, Mw, N, Ki, (ones,))
        rr = float(np.vdot(r, r).real)
        if _own_radius(Lx) > own_cap:
            c = BARRIER * r0_norm / np.sqrt(2 * r.size)
            g, rr = g + c * s1, rr + 2 * c * float(r.real.sum() + r.imag.sum()) + c * c * 2 * r.size
        return scale[:, None] * G * scale[None], scale * g, rr

    fit = _Reduced(normal, lambda x: (fun(x), jac(x)))

    # the controller's own poles no slower than the start's or the initial controller's (but its
    # integrators): a pole the fit drives to the unit circle is a loop at the edge of stability
    A_i = np.asarray(Kinit.A if hasattr(Kinit, "A") else Kinit[0], float)
    lam = np.linalg.eigvals(A_i)
    lam = lam[np.abs(lam - 1.0) > 1e-6]
    own_cap = max(_own_radius(gains(x0)) * (1 + OWN_SLACK), float(np.abs(lam).max()) if len(lam) else 0.0, RHO_CAP)
    r0_norm = np.inf
    r0 = fun(x0)
    r0_norm = float(np.linalg.norm(r0))
    res = least_squares(fit.fun, x0, jac=fit.jac, method="trf", x_scale="jac", max_nfev=max_nfev, xtol=1e-10, ftol=1e-8)
    c0, c1 = 0.5 * float(r0 @ r0), float(res.cost)
    if c1 >= c0:
        out = FitResult(L0, 1.0, c0, c0, int(res.nfev))
        x1 = x0
    else:
        out = FitResult(gains(res.x), float(np.sqrt(c1 / c0)) if c0 > 0 else 0.0, c0, c1, int(res.nfev))
        x1 = res.x
    if cap_db is None:
        return out
    out.cap_db = float(cap_db)
    out.frd_peak_db = out.frd_peak_before_cap_db = float(frd_axis_db(out.lqgi, ds)[0].max())
    target = cap_db - CAP_TARGET_MARGIN_DB
    if sv_cap_db is not None:
        out.sv_cap_db = float(sv_cap_db)
        out.frd_sv_db = out.frd_sv_before_cap_db = float(frd_sigma1_db(out.lqgi, ds)[0].max())
    x_end = x1
    if out.frd_peak_db > target:  # the per-axis cap pass
        x_end = _cap_pass(out, fun, normal, jac, gains, x1, ds, scale, r0_norm, c0, own_cap, target, None)
    if sv_cap_db is not None and out.frd_sv_db > sv_cap_db - CAP_TARGET_MARGIN_DB:
        # the sigma_1 pass from the per-axis pass's end (the same hinges, sigma_1's added), kept only where it is
        # stable with every design model: a pass from a fit far from the initial loop can trade stability for the
        # cap (zoo-s0-002, s43, both hinges in one pass from the plain fit: sigma_1 10.44 -> 8.49 dB, relative
        # residual 0.19 -> 0.71, unstable on the model, rho 1.0041)
        _cap_pass(out, fun, normal, jac, gains, x_end, ds, scale, r0_norm, c0, own_cap, target,
                  sv_cap_db - CAP_TARGET_MARGIN_DB)
    return out


def _cap_pass(out: FitResult, fun, normal, jac, gains, x0, ds, scale, r0_norm: float, c0: float, own_cap: float,
              target: float, sv_target: float | None):
    """One cap pass of :func:`fit_initial` from ``x0`` (its closures and figures): the hinges on the FRD
    per-axis peak above ``target`` and (``sv_target`` not None) on sigma_1 above ``sv_target``, weighted
    through :data:`CAP_CONTINUATION`; its end replaces ``out``'s fit where it lowers the figure the pass is
    for (the per-axis peak; sigma_1, without the per-axis peak rising above both its start and ``target``,
    and stable with every design model of ``ds``) and keeps the controller's own poles within ``own_cap``.
    Returns the parameter vector of ``out``'s fit after the pass."""
    with_sv = sv_target is not None

    def hinges(x, jac_too: bool):
        """The hinge values (and Jacobian rows): per axis, and sigma_1 where ``with_sv``."""
        v, Jv = frd_axis_db(gains(x), ds, jac=jac_too)
        h, J = [np.maximum(0.0, v - target)], [None if Jv is None else (v > target)[:, None] * Jv]
        if with_sv:
            s1, Js = frd_sigma1_db(gains(x), ds, jac=jac_too)
            h.append(np.maximum(0.0, s1 - sv_target))
            J.append(None if Js is None else (s1 > sv_target)[:, None] * Js)
        return w * np.concatenate(h), (None if not jac_too else w * np.vstack(J) * scale[None])

    def normal_cap(x):  # normal() with the hinge rows'
        G, g, rr = normal(x)
        h, Jh = hinges(x, True)
        return G + Jh.T @ Jh, g + Jh.T @ h, rr + float(h @ h)

    def met(x):
        return (frd_axis_db(gains(x), ds)[0].max() <= target
                and (not with_sv or frd_sigma1_db(gains(x), ds)[0].max() <= sv_target))

    cap = _Reduced(normal_cap, lambda x: (np.concatenate([fun(x), hinges(x, False)[0]]),
                                          np.vstack([jac(x), hinges(x, True)[1]])))

    # a continuation in the hinge's weight: CAP_WEIGHT at once makes the hinge rows outweigh the
    # residual's by orders of magnitude, and the trust region then crawls along the cap (the cap-pass
    # test's fixture at a 0.005 dB miss: rel. residual 0.136 in CAP_NFEV evaluations, 0.0116 by this
    # continuation in 80; scipy's SLSQP under the cap as a constraint, 500 iterations: 0.0116)
    x = x0
    for k in CAP_CONTINUATION:
        w = k * CAP_WEIGHT * r0_norm
        rc = least_squares(cap.fun, x, jac=cap.jac, method="trf", x_scale="jac", max_nfev=CAP_NFEV, xtol=1e-12,
                           ftol=1e-10)
        x, out.cap_nfev = rc.x, out.cap_nfev + int(rc.nfev)
        if met(x):
            break
    Lc = gains(x)
    peak = float(frd_axis_db(Lc, ds)[0].max())
    if with_sv:
        sv = float(frd_sigma1_db(Lc, ds)[0].max())
        Ac, Bc, Cc = controller_matrices(Lc)
        better = (sv < out.frd_sv_db and peak <= max(out.frd_peak_db, target)
                  and all(eig_moduli(Ac, Bc, Cc, P, 1, grad=False)[0][0] < 1.0 for P in ds.models))
    else:
        better = peak < out.frd_peak_db
    if not (better and _own_radius(Lc) <= own_cap):
        return x0
    rr = fun(x)
    out.lqgi, out.frd_peak_db = Lc, peak
    if with_sv:
        out.frd_sv_db = sv
    elif out.sv_cap_db is not None:
        out.frd_sv_db = float(frd_sigma1_db(Lc, ds)[0].max())
    out.cost = 0.5 * float(rr @ rr)
    out.rel_residual = float(np.sqrt(out.cost / c0)) if c0 > 0 else 0.0
    return x


#: a further design model's point is a fit point where its response differs from the model's by
#: more than this (relative, largest singular values).  A hand-set cost cut, not a tuned value: the
#: points where a design model equals the standstill model add nothing the standstill points do not
#: already fit, and dropping them took the fit on zoo-s0-002 from 59 to 35 CPU-s.  It was not chosen
#: on any truth result (zoo-s0-002's truth peak is 8.33 dB without the mask and 9.12 dB with it: the
#: note of session s35 records both)
DIFFER_REL = 0.02


def _differs(Pj: np.ndarray, P0: np.ndarray, rel: float = DIFFER_REL) -> np.ndarray:
    """Points (F,) where ||P_j - P_0|| > rel ||P_0|| (largest singular values)."""
    return (np.linalg.norm(Pj - P0, ord=2, axis=(1, 2))
            > rel * np.maximum(np.linalg.norm(P0, ord=2, axis=(1, 2)), 1e-300))


def _own_radius(L: LQGi) -> float:
    """The spectral radius of the controller's observer block A - B K_0 - L_0 C (its poles but
    the integrators')."""
    return float(np.abs(np.linalg.eigvals(L.A - L.B @ L.K0 - L.L0 @ L.C)).max())


def _log_weights(f: np.ndarray) -> np.ndarray:
    """The log-frequency width each point of the ascending grid ``f`` stands for (sums to the
    grid's log span)."""
    lf = np.log(np.asarray(f, float))
    if len(lf) < 2:
        return np.ones(len(lf))
    edges = np.concatenate([[lf[0]], (lf[1:] + lf[:-1]) / 2, [lf[-1]]])
    return np.diff(edges) / (lf[-1] - lf[0])
