"""Closed-loop verification scenarios on the truth plant (thesis ch. 3.4, 4.5, 6.4).

Each scenario returns a :class:`ScenarioResult`: gates (pass/fail with the measured value and
its limit), metrics, and decimated time series for the figures.  A gate compares one measured
number with one limit; nothing here tunes anything.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np

from ..bench import experiments as ex
from ..bench import truth
from ..bench.spindle import Spindle
from ..recipe import LevitateScenario


@dataclass
class Gate:
    value: float
    limit: float
    op: str  # "<" or "<=" or ">" or ">="
    unit: str = ""

    @property
    def passed(self) -> bool:
        v, lim = self.value, self.limit
        return bool({"<": v < lim, "<=": v <= lim, ">": v > lim, ">=": v >= lim}[self.op])

    def as_dict(self) -> dict:
        return dict(passed=self.passed, value=float(self.value), limit=float(self.limit), op=self.op, unit=self.unit)


@dataclass
class ScenarioResult:
    name: str
    gates: dict[str, Gate]
    metrics: dict[str, float]
    series: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(g.passed for g in self.gates.values())


def smooth_ramp(n: int, n_ramp: int) -> np.ndarray:
    """0 -> 1 over n_ramp samples with zero slope at both ends (raised cosine), then 1."""
    s = np.ones(n)
    k = np.arange(min(n, n_ramp))
    s[: len(k)] = 0.5 - 0.5 * np.cos(np.pi * k / max(n_ramp, 1))
    return s


def levitate(sc: LevitateScenario, sp: Spindle, K: ct.StateSpace, dt: float, substeps: int, noise_std_um: float,
             u_lim: float, decimate: int = 10) -> ScenarioResult:
    """Lift from rest on the touchdown bearings (gravity side) to the centre with the initial
    controller, then hold for ``hold_s`` with sensor noise."""
    n_lift = int(round(sc.lift_s / dt))
    n = n_lift + int(round(sc.hold_s / dt))
    x0 = truth.initial_state(sp, -sp.clearance_m)
    # sensor reading at rest (noise-free) is where the reference starts
    y0 = np.zeros(4)
    truth.spindle_output(*truth.pack(sp, dt, substeps), x0, np.zeros(4), 0.0, y0, np.zeros(4), np.zeros(2))
    ref = np.outer(1.0 - smooth_ramp(n, n_lift), y0)
    rec = ex.truth_loop(sp, K, dt, substeps, n, ref=ref, noise_std_um=noise_std_um, seed=sc.seed, x0={"plant": x0})
    clearance_um = sp.clearance_m * 1e6
    contact = (rec.gap >= clearance_um).any(axis=1)
    # lifted: both touchdown gaps clear of the clearance by the lift margin
    free = np.nonzero((rec.gap < clearance_um - sc.lift_margin_um).all(axis=1))[0]
    lift_idx = int(free[0]) if len(free) else n
    after = contact[lift_idx:]
    hold = slice(n_lift, n)
    tail = slice(max(n_lift, n - int(round(0.5 / dt))), n)
    gates = {
        "lifted": Gate(float(lift_idx < n), 1.0, ">="),
        "touchdowns_after_lift": Gate(float(after.sum()), 0.0, "<=", "samples"),
        "max_gap_after_lift_um": Gate(float(rec.gap[lift_idx:].max()) if lift_idx < n else np.inf, clearance_um, "<", "um"),
        "max_command_v": Gate(float(np.abs(rec.u).max()), u_lim, "<", "V"),
        "max_current_fraction": Gate(float(np.abs(rec.i).max() / sp.i_lim), 1.0, "<"),
        "final_position_error_um": Gate(float(np.abs(rec.y[tail].mean(axis=0)).max()), sc.centre_tolerance_um, "<", "um"),
    }
    metrics = {
        "lift_time_s": lift_idx * dt,
        "hold_position_rms_um": float(np.sqrt(np.mean(rec.y[hold] ** 2))),
        "final_position_error_um": float(np.abs(rec.y[tail].mean(axis=0)).max()),
        "max_command_v": float(np.abs(rec.u).max()),
        "max_current_a": float(np.abs(rec.i).max()),
    }
    sl = slice(None, None, decimate)
    series = dict(t=np.arange(n)[sl] * dt, y=rec.y[sl], u=rec.u[sl], gap=rec.gap[sl], i=rec.i[sl], ref=ref[sl])
    return ScenarioResult(sc.name, gates, metrics, series)
