"""The initial controller (the one that levitates the rotor before any model exists, thesis
ch. 2.1): the decentralised PID, a per-axis filter chain as vendor controllers carry (PID,
lead-lag, second-order low-pass, notch) with the sensor-to-actuator rotation, or any discrete
state space from a file.  Always returned in the error convention e = r - y (um) -> u (V)."""

from __future__ import annotations

import control as ct
import numpy as np

from ..errors import DataError
from ..recipe import ChainController, ExperimentSpec, FileController
from .fileplant import load_state_space
from .pid import decentralised, pid_controller


def _stage_tf(st):
    s = ct.tf("s")
    if st.type == "pid":
        wd = 2 * np.pi * st.derivative_lowpass_hz
        G = st.kp_v_per_um + st.kd_v_s_per_um * s / (1 + s / wd)
        if st.ki_v_per_um_s > 0:
            G = G + st.ki_v_per_um_s / s
        return G, None
    if st.type == "lead_lag":
        return st.gain * (1 + s / (2 * np.pi * st.f_zero_hz)) / (1 + s / (2 * np.pi * st.f_pole_hz)), None
    if st.type == "lowpass2":
        w = 2 * np.pi * st.f_hz
        return w**2 / (s**2 + 2 * st.zeta * w * s + w**2), w
    if st.type == "notch":
        w = 2 * np.pi * st.f_hz
        return (s**2 + 2 * st.zeta_zero * w * s + w**2) / (s**2 + 2 * st.zeta_pole * w * s + w**2), w
    return ct.tf([st.k], [1]), None


def axis_chain(stages, dt: float) -> ct.StateSpace:
    """Series product of the stages, each discretised by Tustin (pre-warped at its frequency)."""
    out = None
    for st in stages:
        G, w = _stage_tf(st)
        Gd = ct.c2d(ct.ss(G), dt, method="tustin", prewarp_frequency=w) if w else ct.c2d(ct.ss(G), dt, method="tustin")
        out = Gd if out is None else Gd * out
    return out


def chain_controller(spec: ChainController, dt: float) -> ct.StateSpace:
    return decentralised(axis_chain(spec.front, dt), axis_chain(spec.rear, dt), spec.sensor_to_actuator_deg, dt)


def file_controller(spec: FileController, dt: float) -> ct.StateSpace:
    A, B, C, D, fdt = load_state_space(spec.path, what="controller", system=spec.system)
    if abs(fdt - dt) > 1e-12 * dt:
        raise DataError(f"{spec.path}: controller dt = {fdt} s but the recipe's dt_s = {dt} s")
    conv = spec.input
    if conv is None and str(spec.path).lower().endswith((".h5", ".hdf5")):
        import h5py

        with h5py.File(spec.path, "r") as f:
            g = f[spec.system] if spec.system and spec.system in f else f
            conv = g.attrs.get("input", f.attrs.get("input"))
            conv = conv.decode() if isinstance(conv, bytes) else conv
    if conv not in ("error", "measurement"):
        raise DataError(f"{spec.path}: the controller's sign convention is not stated: set "
                        "experiment.controller.input to 'error' (e = r - y -> u) or 'measurement' (y -> u)")
    if conv == "measurement":  # u = K y = K (-e)
        B, D = -B, -D
    return ct.ss(A, B, C, D, dt)


def initial_controller(exp: ExperimentSpec, dt: float) -> ct.StateSpace:
    c = exp.controller
    if c is None:
        return pid_controller(exp.pid, dt)
    if isinstance(c, ChainController):
        return chain_controller(c, dt)
    return file_controller(c, dt)
