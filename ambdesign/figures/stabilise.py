"""Figures of the stabilise stage."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import pole_map, sv_plot


def sensitivity(path: Path, name: str, f_hz: np.ndarray, curves: list[tuple]) -> Path:
    """Max/min singular values of S and T for each (label, S, T) (the LQGi on the model and on
    the truth plants shown)."""
    return sv_plot(path, f_hz, curves,
                   f"{name}: LQGi output sensitivity S and complementary sensitivity T (max singular value)")


def poles(path: Path, poles_z: dict) -> Path:
    """Closed-loop poles (label -> z-plane poles) beside the unit circle."""
    return pole_map(path, poles_z, "closed-loop poles (z-plane)")
