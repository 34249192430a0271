"""Figures of the detect stage (Figs. 4.5-4.8).  Each title says what is shown, the thesis figure
is its subtitle (:func:`ambdesign.figures.suptitle`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import _save, magnitude_panels, plt, suptitle, tight_layout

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


#: where a singular value that is zero (by dimension or to round-off) is drawn on the log axis
_SV_FLOOR = 1e-17


def detection_space(path: Path, name: str, curves: dict, thr: float) -> Path:
    """Fig. 4.5: per filter, sigma_min of [W_i* N_c] over the iterations of Algorithm 1 (left)
    and all singular values of [W N_c] with W from the direct computation (3.18) and from
    Algorithm 1 (right), relative to the largest; zeros (by dimension or round-off) at the floor.
    ``curves``: filter -> dict(history, direct, algorithm1) (:func:`ambdesign.detect.report.
    detection_space_curves`); ``thr``: Algorithm 1's threshold."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11.0, 4.6))
    for k, (i, c) in enumerate(sorted(curves.items())):
        col = f"C{k}"
        h = np.maximum(c["history"], _SV_FLOOR)
        a1.semilogy(np.arange(len(h)), h, "o-", color=col, label=f"GTDF {i} ({len(h) - 1} iterations)")
        for key, mk, ls in (("direct", "x", ":"), ("algorithm1", "o", "-")):
            sv = np.maximum(c[key], _SV_FLOOR)
            a2.semilogy(np.arange(1, len(sv) + 1), sv, marker=mk, ls=ls, color=col, ms=4, lw=0.8,
                        label=f"GTDF {i}: {'direct (3.18)' if key == 'direct' else 'Algorithm 1'}")
    for ax in (a1, a2):
        ax.axhline(thr, color="k", lw=0.8, ls="--", label=f"threshold {thr:g}")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7)
    a1.set(xlabel="iteration of Algorithm 1 (0: W* = Im E_bar)", ylabel="sigma_min [W* N_c] / sigma_max",
           title="smallest singular value over the iterations")
    last = max(len(c["history"]) for c in curves.values()) - 1
    a1.set_xlim(-0.5, max(last, 1) + 0.5)
    a1.set_xticks(range(max(last, 1) + 1))
    a2.set(xlabel="index", ylabel="sigma_k [W N_c] / sigma_max",
           title=f"singular values of [W N_c] (zeros drawn at {_SV_FLOOR:g})")
    a1.title.set_fontsize(9)
    a2.title.set_fontsize(9)
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, f"{name}: detection spaces, direct computation and Algorithm 1",
                                             "thesis Fig. 4.5")))
    return _save(fig, path)
