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


def campbell_modes(model_at_speed, speeds_hz: np.ndarray, f_max_hz: float, zeta_max: float = 0.3) -> dict:
    """The lightly damped modes of a continuous model ``model_at_speed(v) -> (A, ...)`` at each
    speed: {"speeds_hz": (S,), "freq_hz": list of (k,) arrays, "zeta": list of (k,) arrays}
    (eigenvalues with Im > 0, natural frequency below ``f_max_hz``, damping ratio below
    ``zeta_max``; real poles (amplifiers, sensors, the unstable rigid-body poles) have no
    frequency and are left out)."""
    fr, zs = [], []
    for v in speeds_hz:
        lam = np.linalg.eigvals(model_at_speed(float(v))[0])
        lam = lam[lam.imag > 1e-6]
        wn = np.abs(lam)
        zeta = -lam.real / wn
        keep = (wn / (2 * np.pi) < f_max_hz) & (np.abs(zeta) < zeta_max)
        order = np.argsort(lam.imag[keep])
        fr.append(lam.imag[keep][order] / (2 * np.pi))
        zs.append(zeta[keep][order])
    return {"speeds_hz": np.asarray(speeds_hz, float), "freq_hz": fr, "zeta": zs}


def campbell(path: Path, name: str, modes: dict, recipe_speeds_hz, label: str) -> Path:
    """Campbell diagram: damped natural frequencies of the plant's modes over the spin speed
    (forward and backward whirl split by the gyroscopic terms), the 1x synchronous line (where
    the unbalance excites a mode) and the recipe speeds.  ``label`` says which model (TRUTH)."""
    import matplotlib.pyplot as plt

    from . import _save, suptitle, tight_layout

    v = modes["speeds_hz"]
    n = max(len(f) for f in modes["freq_hz"])
    F = np.full((len(v), n), np.nan)
    for i, f in enumerate(modes["freq_hz"]):
        F[i, : len(f)] = f
    fig, ax = plt.subplots(figsize=(9, 6))
    for k in range(n):
        ax.plot(v, F[:, k], "-", color="C0", lw=0.9, marker=".", ms=3)
    ax.plot([], [], "-", color="C0", marker=".", ms=3, label="modes: damped natural frequency (Im s / 2 pi)")
    vmax = float(v.max())
    top = float(np.nanmax(F)) * 1.05 if np.isfinite(F).any() else vmax
    ax.plot([0, vmax], [0, vmax], "k--", lw=0.8, label="1x (synchronous: unbalance)")
    ax.plot([0, vmax], [0, 2 * vmax], "k:", lw=0.8, label="2x")
    for s in recipe_speeds_hz:
        ax.axvline(s, color="0.6", lw=0.6, ls="-.")
    ax.plot([], [], color="0.6", lw=0.6, ls="-.", label="recipe speeds (plant.speeds_hz)")
    ax.set_xlim(0, vmax)
    ax.set_ylim(0, top)
    ax.set_xlabel("spin speed (Hz)")
    ax.set_ylabel("mode frequency (Hz)")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8, loc="center right", framealpha=0.95)
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, f"{name}: Campbell diagram, {label}")))
    return _save(fig, path)
