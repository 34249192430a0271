"""Disturbance-observer-based control in the Youla parameterisation (thesis ch. 4.1-4.3).

The LQGi is an observer-based (FOSO) controller; any stable Q added on an observer residual keeps
the nominal loop stable (Fig. 4.2, eq. 4.8).  The disturbance estimate d_hat = Q r enters as
u = u_LQGi - diag(alpha) d_hat (Figs. 4.3/4.4), alpha from the detection logic.  Two estimators:

- ``q0``: the full MIMO Q_0 of eq. 4.9 on the observer residual r_0 = y - C x_hat_0 (E_0: d -> r_0,
  eq. 4.6/4.7, with the LQGi's own observer gain L_0);
- ``bank``: the decoupled filters F_i of eq. 4.13 on the GTDF residuals of ``detect.h5``
  (E_i: d_i -> U_i^T r_i; scalar, since rank H_i = 1 here).

Both by H-infinity model matching with m = 1, solved by SLICOT SB10DD with gamma bisection on

    z1 = W (d - F y),   z2 = W_u F y,   y = E d + rho n,

W a sum of resonant peaks at the disturbance frequencies and W_u a second-order high-pass
penalising F above f_u (robustness to the bending modes the identified model lacks: the 3.5 kHz
mode destabilised designs with a first-order W_u).
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
import slycot

from ..detect.bank import parallel
from ..detect.estimator import reduce_stable
from ..numerics import gamma_iteration, is_schur


def weights(tones_hz, peak: float, zeta: float, wu: float, fu_hz: float, ratio: float, dt: float):
    s = ct.tf("s")
    Wc = sum(peak * 2 * zeta * (2 * np.pi * f) * s / (s ** 2 + 2 * zeta * (2 * np.pi * f) * s + (2 * np.pi * f) ** 2)
             for f in tones_hz)
    W = ct.c2d(ct.ss(Wc), dt, "tustin")
    Wu = ct.c2d(ct.ss(wu * ((s / (2 * np.pi * fu_hz) + 1) / (s / (2 * np.pi * fu_hz * np.sqrt(ratio)) + 1)) ** 2), dt, "tustin")
    return W, Wu


def hinf_estimator(E: ct.StateSpace, W, Wu, rho: float, dt: float, rtol: float = 1e-3) -> tuple[ct.StateSpace, float, float]:
    """min ||[W (d - F y); W_u F y]||_inf over stable F, y = E d + rho n (E: q inputs, p
    outputs; the SISO weights on every channel).  Returns (F, gamma, largest infeasible gamma)."""
    q, p = E.ninputs, E.noutputs
    blocks = ct.append(*([W] * q + [W] * q + [Wu] * q), E, ct.ss([], [], [], np.eye(p), dt))
    Iq, Ip = np.eye(q), np.eye(p)
    Zqp, Zpq, Zqq = np.zeros((q, p)), np.zeros((p, q)), np.zeros((q, q))
    Min = np.block([[Iq, Zqp, Zqq], [Zqq, Zqp, Iq], [Zqq, Zqp, Iq], [Iq, Zqp, Zqq], [Zpq, Ip, Zpq]])  # [d,u,u,d,n]
    Mout = np.block([[Iq, -Iq, Zqq, Zqp, Zqp], [Zqq, Zqq, Iq, Zqp, Zqp], [Zpq, Zpq, Zpq, Ip, rho * Ip]])
    A, B, C, D = blocks.A, blocks.B @ Min, Mout @ blocks.C, Mout @ blocks.D @ Min
    n = A.shape[0]

    def attempt(g):
        try:
            out = slycot.sb10dd(n, 2 * q + p, 2 * q + p, q, p, g, A, B, C, D)
        except slycot.exceptions.SlycotError:
            return None
        if not is_schur(out[1]):
            return None  # an unstable F is no Youla parameter
        return out[1:5]

    Kb, hi, lo = gamma_iteration(attempt, rtol, what="DOBC synthesis")
    return ct.ss(*Kb, dt), hi, lo


def observer_residual(A, B, C, L0, dt) -> tuple[ct.StateSpace, ct.StateSpace]:
    """r_0 = y - C x_hat_0 (4.3, 4.4) split in its u part (strictly proper) and its y part, so the
    DOBC loop u -> r_0 -> d_hat -> u has no algebraic loop in the simulator."""
    Ao = A - L0 @ C
    Ru = ct.ss(Ao, B, -C, np.zeros((C.shape[0], B.shape[1])), dt)
    Ry = ct.ss(Ao, L0, -C, np.eye(C.shape[0]), dt)
    return Ru, Ry


@dataclass
class DOBC:
    kind: str
    Q: ct.StateSpace  # r -> d_hat (4 outputs)
    Ru: ct.StateSpace  # u -> r (strictly proper)
    Ry: ct.StateSpace  # y -> r
    gamma: float
    gamma_infeasible: float
    orders: list

    def estimator(self) -> ct.StateSpace:
        """[u, y] -> d_hat as one system (for analysis); R_u and R_y share their state (both
        designs build them from one observer per residual)."""
        return self.Q * ct.ss(self.Ru.A, np.hstack([self.Ru.B, self.Ry.B]), self.Ru.C,
                              np.hstack([self.Ru.D, self.Ry.D]), self.Ru.dt)


def design_q0(A, B, C, L0, dt, W, Wu, rho, reduce_tol) -> DOBC:
    E0 = ct.ss(A - L0 @ C, B, C, np.zeros((C.shape[0], B.shape[1])), dt)
    Q0, g, lo = hinf_estimator(E0, W, Wu, rho, dt)
    Q0r = reduce_stable(Q0, reduce_tol)
    Ru, Ry = observer_residual(A, B, C, L0, dt)
    return DOBC("q0", Q0r, Ru, Ry, g, lo, [Q0.nstates, Q0r.nstates])


def design_bank(A, B, C, dt, residual_generators, W, Wu, rho, reduce_tol) -> DOBC:
    """F_i on each GTDF residual (4.13); residual_generators: [u, y] -> U_i^T r_i (1 output each)."""
    import scipy.linalg as sla

    Fs, gs, los, orders = [], [], [], []
    for i, R in enumerate(residual_generators):
        Pm = ct.ss(A, B[:, [i]], C, np.zeros((C.shape[0], 1)), dt)
        Ei = ct.minreal(ct.ss(R.A, R.B[:, B.shape[1]:], R.C, R.D[:, B.shape[1]:], dt) * Pm, verbose=False)
        F, g, lo = hinf_estimator(Ei, W, Wu, rho, dt)
        Fr = reduce_stable(F, reduce_tol)
        Fs.append(Fr)
        gs.append(g)
        los.append(lo)
        orders.append(Fr.nstates)
    Q = ct.ss(sla.block_diag(*[F.A for F in Fs]), sla.block_diag(*[F.B for F in Fs]), sla.block_diag(*[F.C for F in Fs]),
              sla.block_diag(*[F.D for F in Fs]), dt)
    m = B.shape[1]
    Ru = parallel([ct.ss(R.A, R.B[:, :m], R.C, R.D[:, :m], dt) for R in residual_generators])
    Ry = parallel([ct.ss(R.A, R.B[:, m:], R.C, R.D[:, m:], dt) for R in residual_generators])
    return DOBC("bank", Q, Ru, Ry, float(max(gs)), float(max(los)), orders)


def closed_loop_poles(plant, K: ct.StateSpace, dobc: DOBC, alpha) -> np.ndarray:
    """Poles of the plant (A, B, C, D) with u = K(-y) - diag(alpha) Q (R_u u + R_y y)."""
    A, B, C, D = plant
    dt = K.dt
    est = dobc.estimator()
    al = np.diag(np.asarray(alpha, float))
    Qa = ct.ss(est.A, est.B, al @ est.C, al @ est.D, dt)
    m = B.shape[1]
    Qu = ct.ss(Qa.A, Qa.B[:, :m], Qa.C, Qa.D[:, :m], dt)
    Qy = ct.ss(Qa.A, Qa.B[:, m:], Qa.C, Qa.D[:, m:], dt)
    inner = ct.feedback(ct.ss([], [], [], np.eye(m), dt), Qu)  # (I + Q_u)^-1
    return np.asarray(ct.feedback(ct.ss(A, B, C, D, dt), inner * (K + Qy)).poles())


def estimation_maps(dobc: DOBC, A, B, C, f_hz, dt) -> np.ndarray:
    """d -> d_hat on the design model (the residual does not depend on u there): (F, 4, 4)."""
    from ..lti import freqresp

    est = dobc.estimator()
    P = freqresp((A, B, C, np.zeros((C.shape[0], B.shape[1]))), f_hz, dt)
    H = freqresp(est, f_hz, dt)
    m = B.shape[1]
    return H[:, :, m:] @ P  # u = 0 on the model (the residual does not see u): d_hat = Q R_y P d


def frozen_alphas(alpha_grid) -> list[np.ndarray]:
    """The frozen activations of the safety gate: every alpha in {0, 1}^4, then alpha = a (1, 1, 1, 1)
    for each a of ``alpha_grid`` (between 0 and 1)."""
    import itertools

    return [np.array(a, float) for a in itertools.product((0.0, 1.0), repeat=4)] + [np.full(4, a) for a in alpha_grid]


def loop_radius(plant, K: ct.StateSpace, dobc: DOBC, alpha) -> float:
    """Spectral radius of the LQGi + DOBC loop with the activation frozen at ``alpha`` (see
    :func:`closed_loop_poles`); below 1 when the loop is stable."""
    return float(np.max(np.abs(closed_loop_poles(plant, K, dobc, alpha))))


def worst_frozen_radius(plants: dict, K: ct.StateSpace, dobc: DOBC, alphas) -> dict:
    """The safety gate's number: for each plant (name -> (A, B, C, D)) the largest loop spectral
    radius over the frozen activations ``alphas`` (ch. 4.4: the switched DOBC is stable for every
    frozen alpha)."""
    return {k: max(loop_radius(P, K, dobc, a) for a in alphas) for k, P in plants.items()}


@dataclass
class DOBCAssessment:
    """The estimation quality and nominal loop of one DOBC design on the design model (Fig. 4.9).

    Attributes
    ----------
    f_hz : (F,) array
        The frequency grid (Hz).
    target, nuisance : (F, 4) arrays
        |1 - G_dd_ii| and max_j!=i |G_dd_ij| over the frequency grid (d -> d_hat).
    error_db_target, error_db_target_at_tones, error_db_nuisance : float
        Worst target error in the band, at the tones, worst nuisance in the band (dB).
    rho_alpha1 : dict
        plant name -> loop spectral radius with every channel on (alpha = 1).
    """

    f_hz: np.ndarray
    target: np.ndarray
    nuisance: np.ndarray
    error_db_target: float
    error_db_target_at_tones: float
    error_db_nuisance: float
    rho_alpha1: dict


def assess(dobc: DOBC, A, B, C, dt: float, tones_hz, band_hz, plants: dict, K: ct.StateSpace,
           n_freq: int = 300) -> DOBCAssessment:
    """Estimation maps of ``dobc`` on the model (A, B, C; sample time dt, s) over ``n_freq``
    log-spaced frequencies from 1 Hz to 0.99 Nyquist and at ``tones_hz``, their worst values inside
    ``band_hz`` = (lo, hi) (Hz), and the alpha = 1 loop radius with each of ``plants``
    (name -> (A, B, C, D)) under the LQGi ``K``."""
    f = np.geomspace(1.0, 0.5 / dt * 0.99, n_freq)
    band = (f >= band_hz[0]) & (f <= band_hz[1])
    H = estimation_maps(dobc, A, B, C, f, dt)
    Ht = estimation_maps(dobc, A, B, C, np.asarray(tones_hz, float), dt)
    tgt = np.abs(1 - np.einsum("fii->fi", H))
    nui = np.array([[np.abs(np.delete(H[k, i], i)).max() for i in range(4)] for k in range(len(f))])
    return DOBCAssessment(f, tgt, nui, float(20 * np.log10(tgt[band].max())),
                          float(20 * np.log10(np.abs(1 - np.einsum("fii->fi", Ht)).max())),
                          float(20 * np.log10(nui[band].max())),
                          {k: loop_radius(P, K, dobc, np.ones(4)) for k, P in plants.items()})
