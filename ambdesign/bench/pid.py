"""The initial decentralised PID of thesis ch. 2.1 (the controller that levitates the rotor
before any model exists): one PID per sensor axis x1, y1, x2, y2, followed by the fixed rotation
from sensor (x, y) to actuator (v, w) coordinates at each bearing."""

from __future__ import annotations

import control as ct
import numpy as np
import scipy.linalg as sla

from ..recipe import AxisPID, PIDSpec
from .spindle import rot45


def axis_pid(g: AxisPID, dt: float) -> ct.StateSpace:
    """C(s) = kp + ki/s + kd s / (1 + s/w_d), discretised by Tustin (bilinear) at dt."""
    wd = 2 * np.pi * g.derivative_lowpass_hz
    s = ct.tf("s")
    C = g.kp_v_per_um + g.kd_v_s_per_um * s / (1 + s / wd)
    if g.ki_v_per_um_s > 0:
        C = C + g.ki_v_per_um_s / s
    return ct.c2d(ct.ss(C), dt, method="tustin")


def decentralised(front: ct.StateSpace, rear: ct.StateSpace, sensor_to_actuator_deg: float, dt: float) -> ct.StateSpace:
    """One SISO controller per sensor axis (front for x1, y1; rear for x2, y2), then the fixed
    rotation from sensor (x, y) to actuator (v, w) coordinates at each bearing: e -> u, 4x4."""
    axes = [front, front, rear, rear]
    A = sla.block_diag(*[a.A for a in axes])
    B = sla.block_diag(*[a.B for a in axes])
    C = sla.block_diag(*[a.C for a in axes])
    D = sla.block_diag(*[a.D for a in axes])
    R = rot45(sensor_to_actuator_deg)
    T = sla.block_diag(R, R)
    return ct.ss(A, B, T @ C, T @ D, dt, inputs=[f"e{i}" for i in range(1, 5)], outputs=[f"u{i}" for i in range(1, 5)])


def pid_controller(spec: PIDSpec, dt: float) -> ct.StateSpace:
    """Error e = r - y (um, sensor axes) -> command u (V, actuator axes v/w), 4x4."""
    return decentralised(axis_pid(spec.front, dt), axis_pid(spec.rear, dt), spec.sensor_to_actuator_deg, dt)
