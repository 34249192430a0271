"""Figures of the stabilise stage."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import pole_map, sv_plot


def sensitivity(path: Path, name: str, f_hz: np.ndarray, curves: list[tuple], gate_db: float | None = None,
                target_db: float | None = None) -> Path:
    """Per-axis peaks of S (what the gate bounds) beside the largest singular values of S and T,
    for each (label, S, T) (the LQGi on the model and on the truth plants shown), with the
    recipe's gate and target."""
    return sv_plot(path, f_hz, curves, f"{name}: LQGi output sensitivity S (per axis, gated) and "
                   "complementary sensitivity T", gate_db=gate_db, target_db=target_db)


def poles(path: Path, poles_z: dict, dt: float | None = None, name: str = "") -> Path:
    """Closed-loop poles (label -> z-plane poles) with the unit circle, a damping grid and a
    zoom on z = 1."""
    return pole_map(path, poles_z, f"{name + ': ' if name else ''}closed-loop poles of the LQGi (z-plane)", dt=dt)
