"""Figures of the stabilise stage."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import pole_map, sv_plot


def sensitivity(path: Path, name: str, f_hz: np.ndarray, curves: list[tuple], gate_db: float | None = None,
                target_db: float | None = None, points: list | None = None, sv_limit: tuple | None = None) -> Path:
    """Per-axis peaks of S (what the gate bounds) beside the largest singular values of S and T,
    for each (label, S, T) (the LQGi on the model and on the truth plants shown), with the
    recipe's gate and target; ``points`` and ``sv_limit`` (see :func:`ambdesign.figures.sv_plot`):
    the largest singular value of S on the sweep FRD (the LQGi's and the initial controller's) and
    the MIMO rule's limit on it."""
    return sv_plot(path, f_hz, curves, f"{name}: LQGi output sensitivity S (per axis, gated) and "
                   "complementary sensitivity T", gate_db=gate_db, target_db=target_db, points=points,
                   sv_limit=sv_limit)


def poles(path: Path, poles_z: dict, dt: float | None = None, name: str = "") -> Path:
    """Closed-loop poles (label -> z-plane poles) with the unit circle, a damping grid and a
    zoom on z = 1."""
    return pole_map(path, poles_z, f"{name + ': ' if name else ''}closed-loop poles of the LQGi (z-plane)", dt=dt)
