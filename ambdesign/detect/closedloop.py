"""Closed-loop fault experiments for the detection bank (thesis ch. 3.4): the LQGi holds the
rotor, additive actuator faults enter at the plant input (u_plant = u_cmd + f), and the bank
reads what a real-time target would read, the commanded u (minus the levitation operating
point u_0) and the measured y.

The bank does not feed back, so its filters are run on the logged (u_cmd, y) after the loop:
sample for sample the same as running them in the loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from ..bench import experiments as ex
from ..sim.engine import Diagram
from .decision import weighted_norm


def fault_signals(faults, n: int, dt: float, onset_s: float, m: int = 4) -> np.ndarray:
    """(n x m) multi-tone faults (``FaultSignal`` list), zero before ``onset_s``."""
    t = np.arange(n) * dt
    f = np.zeros((n, m))
    on = t >= onset_s
    for fs in faults:
        ph = np.deg2rad(fs.phase_deg) if fs.phase_deg is not None else np.zeros(len(fs.tones_hz))
        for fk, ak, pk in zip(fs.tones_hz, fs.amplitude_v, ph):
            f[on, fs.channel - 1] += ak * np.sin(2 * np.pi * fk * (t[on] - onset_s) + pk)
    return f


@dataclass
class LoopLog:
    u_cmd: np.ndarray  # controller output (what the bank reads)
    y: np.ndarray  # measured output (with noise)
    fault: np.ndarray
    gap: np.ndarray


def run_loop(plant, K: ct.StateSpace, n: int, dt: float, substeps: int, noise_std_um: float, seed: int,
             fault: np.ndarray | None = None, x0: dict | None = None, speed_hz: np.ndarray | float = 0.0) -> LoopLog:
    """``plant`` is the bench Spindle (nonlinear truth) or a linear (A, B, C, D); ``speed_hz``
    (Hz, a constant or per sample) spins the Spindle, with its unbalance and runout."""
    fault = np.zeros((n, 4)) if fault is None else fault
    rec = ex.truth_loop(plant, K, dt, substeps, n, u_extra=fault, noise_std_um=noise_std_um, seed=seed, x0=x0,
                        speed_hz=speed_hz)
    return LoopLog(rec.u - fault, rec.y, fault, rec.gap)


def apply(sys: ct.StateSpace, inputs: np.ndarray) -> np.ndarray:
    """Run a discrete LTI system on an (n x k) input record from zero state."""
    d = Diagram(sys.dt)
    d.exogenous("in", inputs)
    d.lti("sys", sys, ["in"], ["out"])
    return d.run(inputs.shape[0], log=["out"])["out"]


def bank_inputs(log: LoopLog, u0: np.ndarray) -> np.ndarray:
    return np.hstack([log.u_cmd - u0[None, :], log.y])


def decisions(residuals: np.ndarray, sizes: list[int], eps: np.ndarray, window: int, dt: float, norm_window: int = 1):
    """beta_i (threshold on ||r_i||, eq. 4.21) and alpha_i = T(z) beta_i for each filter.

    ``norm_window`` > 1 takes the norm over the last ``norm_window`` samples,
    ||r_i||(t) = sqrt(mean_{s in window} |r_i(s)|^2), instead of the instantaneous one: with a
    rank-one projector the residual is a scalar and a sinusoidal fault drives it through zero twice
    a period, so the instantaneous beta chatters (alpha averaged 0.94-0.98 at 40 and 80 Hz); a
    window of half the slowest period makes the norm of a steady sinusoid constant."""
    offs = np.concatenate([[0], np.cumsum(sizes)])
    norms = np.column_stack([weighted_norm(residuals[:, offs[i]:offs[i + 1]]) for i in range(len(sizes))])
    if norm_window > 1:
        w = int(norm_window)
        norms = np.sqrt(np.column_stack([np.convolve(norms[:, i] ** 2, np.full(w, 1.0 / w))[: len(norms)]
                                         for i in range(norms.shape[1])]))
    beta = (norms >= eps[None, :]).astype(float)
    # T(z) of (4.21) from zero state, as a convolution (same numbers as ``moving_average``)
    k = int(window)
    alpha = np.column_stack([np.convolve(beta[:, i], np.full(k, 1.0 / k))[: len(beta)] for i in range(len(sizes))])
    return norms, beta, alpha
