"""Figures of the detect stage (Figs. 4.6-4.8).  Each title says what is shown, the thesis figure
is its subtitle (:func:`ambdesign.figures.suptitle`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import magnitude_panels

_SV = "max singular value (dB um/V)"


def algorithm1(path: Path, name: str, f_hz: np.ndarray, before: list, after: list, iterations: int) -> Path:
    """Fig. 4.6: fault -> residual r_1 of GTDF 1 before and after Algorithm 1 (curves:
    (label, |.|, style))."""
    return magnitude_panels(path, f_hz, [
        dict(title="W* = Im E_bar (before Algorithm 1)", curves=before, ylabel=_SV),
        dict(title=f"W* after Algorithm 1 ({iterations} iterations)", curves=after, ylabel=_SV)],
        f"{name}: fault -> residual r_1 of GTDF 1, before and after Algorithm 1", "thesis Fig. 4.6")


def gamma(path: Path, name: str, f_hz: np.ndarray, curves: list) -> Path:
    """Fig. 4.7: GTDF 1's residual for several gamma, Q fixed."""
    return magnitude_panels(path, f_hz, [dict(title="GTDF 1, Q fixed", curves=curves, ylabel=_SV)],
                            f"{name}: GTDF 1 residual for several gamma", "thesis Fig. 4.7")


def estimators(path: Path, name: str, f_hz: np.ndarray, model_estimates: list, model_noise: list,
               truth_estimates: dict) -> Path:
    """Fig. 4.8: the estimators on the design model, their noise sensitivity, and the estimators on
    each truth plant with the LQGi (``truth_estimates``: name -> curves)."""
    panels = [dict(title="estimators on the design model", curves=model_estimates, ylabel="gain (dB V/V)"),
              dict(title="sensor noise -> estimates (design model)", curves=model_noise, ylabel="gain (dB V/um)")]
    for key, cur in truth_estimates.items():
        panels.append(dict(title=f"estimators on {key} with LQGi (truth check)", curves=cur, ylabel="gain (dB V/V)"))
    return magnitude_panels(path, f_hz, panels, f"{name}: target-fault estimators and their noise sensitivity",
                            "thesis Fig. 4.8")
