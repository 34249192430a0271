"""Figures the thesis shows for each stage (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def bode_grid(path: Path, curves: list[dict], title: str, f_max_hz: float | None = None) -> Path:
    """4x4 Bode magnitude grid (Fig. 2.3).  Each curve: dict(f=Hz array, H=(F, 4, 4) complex,
    label=str, style=dict for plot)."""
    fig, axes = plt.subplots(4, 4, figsize=(13, 10), sharex=True)
    for c in curves:
        mag = 20 * np.log10(np.maximum(np.abs(c["H"]), 1e-12))
        for i in range(4):
            for j in range(4):
                axes[i, j].semilogx(c["f"], mag[:, i, j], label=c["label"], **c.get("style", {}))
    for i in range(4):
        for j in range(4):
            ax = axes[i, j]
            ax.grid(True, which="both", lw=0.3)
            if i == 0:
                ax.set_title(f"from u{j + 1}", fontsize=9)
            if j == 0:
                ax.set_ylabel(f"to y{i + 1} (dB um/V)", fontsize=8)
            if i == 3:
                ax.set_xlabel("Hz", fontsize=8)
            ax.tick_params(labelsize=7)
            if f_max_hz:
                ax.set_xlim(right=f_max_hz)
    axes[0, 0].legend(fontsize=7, loc="lower left")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def time_series(path: Path, t: np.ndarray, panels: list[dict], title: str) -> Path:
    """Stacked time series; each panel: dict(y=(N, k) array, labels=[...], ylabel=str,
    hlines=[values], ylim=(lo, hi) or None)."""
    fig, axes = plt.subplots(len(panels), 1, figsize=(11, 2.4 * len(panels)), sharex=True, squeeze=False)
    for ax, p in zip(axes[:, 0], panels):
        y = np.atleast_2d(p["y"].T).T
        for k in range(y.shape[1]):
            ax.plot(t, y[:, k], lw=0.7, label=p.get("labels", [None] * y.shape[1])[k])
        for h in p.get("hlines", []):
            ax.axhline(h, color="k", ls="--", lw=0.6)
        ax.set_ylabel(p.get("ylabel", ""))
        if p.get("ylim") is not None:
            ax.set_ylim(*p["ylim"])
        ax.grid(True, lw=0.3)
        if p.get("labels"):
            ax.legend(fontsize=7, ncol=len(p["labels"]), loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def sv_plot(path: Path, f_hz: np.ndarray, curves: list[tuple[str, np.ndarray, np.ndarray]], title: str) -> Path:
    """Max singular value of S and T over frequency for each (label, S, T)."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharex=True)
    for label, S, T in curves:
        for ax, M in zip(axes, (S, T)):
            sv = np.linalg.svd(M, compute_uv=False)
            ax.semilogx(f_hz, 20 * np.log10(sv[:, 0]), lw=0.9, label=f"{label} (max)")
            ax.semilogx(f_hz, 20 * np.log10(sv[:, -1]), lw=0.5, ls=":", label=f"{label} (min)")
    for ax, name in zip(axes, ("output sensitivity S", "complementary sensitivity T")):
        ax.set_title(name)
        ax.set_xlabel("Hz")
        ax.set_ylabel("singular value (dB)")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7)
    axes[0].axhline(9.5, color="r", lw=0.6, ls="--")
    axes[0].axhline(8.0, color="orange", lw=0.6, ls="--")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def pole_map(path: Path, poles: dict[str, np.ndarray], title: str) -> Path:
    fig, ax = plt.subplots(figsize=(6, 6))
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(th), np.sin(th), "k-", lw=0.6)
    for (name, p), m in zip(poles.items(), "x+o.^"):
        ax.plot(np.real(p), np.imag(p), m, label=name, ms=5, mfc="none")
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path


def magnitude_panels(path: Path, f_hz: np.ndarray, panels: list[dict], title: str) -> Path:
    """Side-by-side magnitude plots (dB over log frequency); each panel: dict(title=str,
    curves=[(label, |G| array, style dict or None)], ylabel=str)."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.2), squeeze=False, sharex=True)
    for ax, p in zip(axes[0], panels):
        for lab, mag, style in p["curves"]:
            ax.semilogx(f_hz, 20 * np.log10(np.maximum(np.abs(mag), 1e-300)), lw=0.9, label=lab, **(style or {}))
        ax.set_title(p.get("title", ""), fontsize=9)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel(p.get("ylabel", "magnitude (dB)"))
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)
