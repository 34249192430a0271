"""Figures of the plant stage."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import bode_grid


def plant_bode(path: Path, name: str, f_truth: np.ndarray, P_truth: np.ndarray, f_sweep: np.ndarray,
               P_sweep: np.ndarray) -> Path:
    """Fig. 2.3: the high-order plant (truth, 0 Hz; (F, 4, 4) at ``f_truth`` Hz) beside the
    sine-sweep FRD (at ``f_sweep`` Hz)."""
    return bode_grid(path, [dict(f=f_truth, H=P_truth, label="high-order plant (truth, 0 Hz)", style=dict(lw=0.8)),
                            dict(f=f_sweep, H=P_sweep, label="sine-sweep FRD", style=dict(ls="none", marker=".", ms=3))],
                     f"{name}: open-loop plant, high-order model vs sine-sweep FRD (Fig. 2.3)")
