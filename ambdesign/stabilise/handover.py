"""The lift-off -> LQGi hand-over: its transient predicted on the identified model, and the rule
that chooses the hand-over duration ``handover_s`` from it (issues 14, 18).

Both LQGi controllers (thesis ch. 2.1, states [x_hat, x_i], x_i(t+1) = x_i + e) run on the same
error e = r - y from the start of the lift, so their integrators hold the same sum z = sum(e).
After the lift has settled (e = 0) each controller sits in its steady state for that z,

    x_hat = (I - A_11)^-1 A_12 z,    u = C_c x = G z,

and the lift-off LQGi's steady command is the one that holds the levitated rotor at the centre,
u_g (the standstill command of the experiment records: G_lift z = u_g).  The LQGi's steady command
G_lqgi z differs from it by

    du = (I - G_lqgi G_lift^-1) u_g,

the bump the blend u = (1 - s) u_lift + s u_LQGi (raised-cosine s over handover_s, as verify's
``liftoff_lqgi`` and the deployed code) feeds into the loop.  The prediction simulates that blend on
the identified model (deviation from the levitated operating point, noise-free) from those steady
states and takes verify's measure: the largest change of any output from its value at the hand-over
start over the blend and 0.1 s after it.  Everything used is rig-visible (the identified model, the
two designed controllers, the records' mean command); the truth plant is not read.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from ..numerics import HANDOVER_TAIL_S, handover_transient, smooth_ramp

#: the hand-over window after the blend that verify's ``handover_transient`` measures (s)
TAIL_S = HANDOVER_TAIL_S  # verify's window (ambdesign.numerics)


def integrator_split(K: ct.StateSpace) -> int:
    """Number ``p`` of output integrators of an LQGi controller (the last ``p`` states, one per
    error input, x_i(t+1) = x_i + e); raises ValueError for another structure."""
    A, B = np.asarray(K.A, float), np.asarray(K.B, float)
    p = B.shape[1]
    n = A.shape[0] - p
    if n < 0 or not (np.allclose(A[n:, :n], 0.0) and np.allclose(A[n:, n:], np.eye(p)) and np.allclose(B[n:], np.eye(p))):
        raise ValueError("the controller is not an LQGi with output integrators as its last states")
    return p


def steady_state(K: ct.StateSpace, z: np.ndarray) -> np.ndarray:
    """Steady state of the LQGi controller ``K`` with integrator states ``z`` and zero error:
    x_hat = (I - A_11)^-1 A_12 z (thesis ch. 2.1 controller, e = 0), x = [x_hat, z]."""
    p = integrator_split(K)
    A = np.asarray(K.A, float)
    n = A.shape[0] - p
    xh = np.linalg.solve(np.eye(n) - A[:n, :n], A[:n, n:] @ z)
    return np.concatenate([xh, z])


def dc_integral_gain(K: ct.StateSpace) -> np.ndarray:
    """G with u = G z in the steady state of :func:`steady_state` (columns: unit z per integrator)."""
    p = integrator_split(K)
    C = np.asarray(K.C, float)
    return np.column_stack([C @ steady_state(K, np.eye(p)[:, j]) for j in range(p)])


def predict(model, K_lift: ct.StateSpace, K_lqgi: ct.StateSpace, u_g: np.ndarray, handover_s: float, dt: float,
            tail_s: float = TAIL_S, full: bool = False):
    """Predicted hand-over transient (um) on the identified ``model`` (A, B, C, D) (u V -> y um).

    Parameters
    ----------
    model : tuple
        Identified (A, B, C, D), in deviation from the levitated operating point.
    K_lift, K_lqgi : control.StateSpace
        The lift-off LQGi and the LQGi (e -> u), states [x_hat, x_i].
    u_g : ndarray, shape (4,)
        Command (V) that holds the levitated rotor at the centre at standstill.
    handover_s, dt : float
        Blend duration and sample time (s).
    tail_s : float
        Window after the blend (s), as verify's ``handover_transient``.
    full : bool
        Also return the predicted outputs y (n x 4, um) and the bump du (V).

    Returns
    -------
    float, or (float, ndarray, ndarray) when ``full``
        max_k,i |y_i(k) - y_i(0)| over the blend and ``tail_s`` after it.
    """
    A, B, C, D = (np.asarray(x, float) for x in model)
    for K in (K_lift, K_lqgi):
        if np.abs(np.asarray(K.D, float)).max(initial=0.0) > 0:
            raise ValueError("the hand-over prediction needs strictly proper controllers (an LQGi has D = 0)")
    u_g = np.asarray(u_g, float)
    G_lift, G_lqgi = dc_integral_gain(K_lift), dc_integral_gain(K_lqgi)
    z = np.linalg.solve(G_lift, u_g)
    xl, xq = steady_state(K_lift, z), steady_state(K_lqgi, z)
    Al, Bl, Cl = (np.asarray(x, float) for x in (K_lift.A, K_lift.B, K_lift.C))
    Aq, Bq, Cq = (np.asarray(x, float) for x in (K_lqgi.A, K_lqgi.B, K_lqgi.C))
    n_ho = max(1, int(round(handover_s / dt)))
    n = n_ho + int(round(tail_s / dt))
    s = smooth_ramp(n, n_ho)
    xp = np.zeros(A.shape[0])
    y = np.empty((n, C.shape[0]))
    for k in range(n):
        du = (1.0 - s[k]) * (Cl @ xl) + s[k] * (Cq @ xq) - u_g
        yk = C @ xp + D @ du
        y[k] = yk
        e = -yk
        xp = A @ xp + B @ du
        xl = Al @ xl + Bl @ e
        xq = Aq @ xq + Bq @ e
    peak = handover_transient(y, 0, n)
    return (peak, y, u_g - G_lqgi @ z) if full else peak


@dataclass
class HandoverChoice:
    """The hand-over duration the rule chose and its record."""

    handover_s: float
    predicted_um: float
    target_um: float
    rule: str  # "predicted" or "recipe"
    ladder_s: tuple
    predicted_ladder_um: tuple
    bump_v: np.ndarray  # predicted LQGi - lift-off command mismatch at the hand-over (V)

    def metrics(self) -> dict:
        """stabilise.h5's record of the rule (None where there is no prediction)."""
        known = bool(np.isfinite(self.predicted_um))
        return {
            "handover_s": self.handover_s,
            "handover_rule": int(self.rule == "predicted"),  # 1 the predicted-transient rule, 0 the recipe's value
            "handover_transient_predicted_um": float(self.predicted_um) if known else None,
            "handover_transient_target_um": self.target_um,
            "handover_target_met": int(self.predicted_um <= self.target_um) if known else None,
            "handover_bump_v_max": float(np.abs(self.bump_v).max()) if known else None,
            "handover_rungs_tried": len(self.ladder_s),
        }


def choose(model, K_lift, K_lqgi, u_g, dt: float, handover_s: float, rule: str, ladder: tuple,
           target_um: float) -> HandoverChoice:
    """The hand-over duration: with ``rule`` "predicted", the shortest of ``handover_s`` x ``ladder``
    whose :func:`predict` transient is within ``target_um`` (the longest rung when none is; the
    stage logs it); with "recipe", ``handover_s`` itself (its prediction recorded)."""
    rungs = tuple(round(float(handover_s * f), 9) for f in ladder) if rule == "predicted" else (float(handover_s),)
    preds, bump = [], None
    for T in rungs:
        peak, _, bump = predict(model, K_lift, K_lqgi, u_g, T, dt, full=True)
        preds.append(peak)
        if peak <= target_um:
            break
    return HandoverChoice(rungs[len(preds) - 1], preds[-1], target_um, rule, rungs[:len(preds)], tuple(preds), bump)
