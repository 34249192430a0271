"""The compiled ``amb_step`` in closed loop with the truth plant, in place of the Python controller.

The loop does per sample what the simulator's kernel does with the spindle block
(:mod:`ambdesign.sim.engine`): the exogenous values, the spindle's outputs, the controller, then
the spindle advanced with this sample's command (which it holds over the next sample: the
computation delay).  The spindle functions are the simulator's own (``bench.truth``); only the
controller is replaced.  A plant input u_plant = u + u_extra (faults, disturbances) and an
external force f_ext are exogenous, as in verify.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..bench import truth
from .binding import Controller


@dataclass
class LoopLog:
    u: np.ndarray  # the controller's command
    y: np.ndarray
    gap: np.ndarray
    i: np.ndarray
    status: dict  # per-sample beta, alpha, d_hat, f_hat (n x 4), handover (n,)


def run(ctrl: Controller, sp, dt: float, substeps: int, n: int, *, noise: np.ndarray, x0_plant: np.ndarray,
        f_ext: np.ndarray | None = None, u_extra: np.ndarray | None = None, ref: np.ndarray | None = None,
        speed: np.ndarray | None = None, angle: np.ndarray | None = None, events: dict | None = None,
        record_status: bool = True) -> LoopLog:
    """``events``: sample index -> callable(ctrl) run before that sample's step (mode changes,
    hand-over start)."""
    speed = np.zeros(n) if speed is None else np.asarray(speed, float)
    angle = np.zeros(n) if angle is None else np.asarray(angle, float)
    f_ext = np.zeros((n, 4)) if f_ext is None else np.asarray(f_ext, float)
    u_extra = np.zeros((n, 4)) if u_extra is None else np.asarray(u_extra, float)
    spf, sph = truth.pack(sp, dt, substeps, max_speed_hz=float(np.max(speed)))
    spx = np.asarray(x0_plant, float).copy()
    yv, cv, gv = np.empty(4), np.empty(4), np.empty(2)
    U, Y, G, I = (np.zeros((n, 4)), np.zeros((n, 4)), np.zeros((n, 2)), np.zeros((n, 4)))
    keys = ("beta", "alpha", "d_hat", "f_hat")
    S = {k: np.zeros((n, 4)) for k in keys}
    S["handover"] = np.zeros(n)
    events = events or {}
    up = np.empty(4)
    nzs = np.ascontiguousarray(noise, float)
    for k in range(n):
        if k in events:
            events[k](ctrl)
        if ref is not None:
            ctrl.set_reference(ref[k])
        truth.spindle_output(spf, sph, spx, nzs[k], angle[k], yv, cv, gv)
        u = ctrl.step(yv, angle[k], speed[k])
        for r in range(4):
            up[r] = u[r] + u_extra[k, r]
        truth.spindle_update(spf, sph, spx, up, f_ext[k], speed[k], angle[k])
        U[k], Y[k], G[k], I[k] = u, yv, gv, cv
        if record_status:
            st = ctrl.st
            S["beta"][k] = st.beta[:]
            S["alpha"][k] = st.alpha[:]
            S["d_hat"][k] = st.d_hat[:]
            S["f_hat"][k] = st.f_hat[:]
            S["handover"][k] = st.handover
    return LoopLog(U, Y, G, I, S)
