"""Figures of the identify stage."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import bode_grid


def identify_bode(path: Path, name: str, f_model: np.ndarray, H_model: np.ndarray, n_states: int,
                  f_sweep: np.ndarray, P_sweep: np.ndarray, P_truth: np.ndarray | None = None) -> Path:
    """Fig. 2.3: the identified model (``n_states`` states) and, when given, the truth (both
    (F, 4, 4) at ``f_model`` Hz) beside the sine-sweep FRD."""
    curves = [dict(f=f_model, H=H_model, label=f"identified ({n_states} states)", style=dict(lw=1.0)),
              dict(f=f_sweep, H=P_sweep, label="sine-sweep FRD", style=dict(ls="none", marker=".", ms=3))]
    if P_truth is not None:
        curves.append(dict(f=f_model, H=P_truth, label="high-order plant (truth)", style=dict(lw=0.7, ls="--", color="k")))
    return bode_grid(path, curves, f"{name}: identified model vs sine-sweep FRD and truth (Fig. 2.3)")
