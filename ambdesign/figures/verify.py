"""Figures of the verify stage: one function per scenario figure, from the scenario's series."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from . import _save, time_series


def levitation(path: Path, s: dict, clearance_um: float, title: str) -> Path:
    """Levitate / lift-off / step force: positions, radial gaps at the touchdown bearings (with
    the clearance) and commands."""
    panels = [dict(y=s["y"], labels=["y1", "y2", "y3", "y4"], ylabel="position (um)"),
              dict(y=s["gap"], labels=["front", "rear"], ylabel="radial at touchdown (um)", hlines=[clearance_um]),
              dict(y=s["u"], labels=["u1", "u2", "u3", "u4"], ylabel="command (V)")]
    return time_series(path, s["t"], panels, title)


def dobc(path: Path, s: dict, sc) -> Path:
    """Figs. 4.10/4.11: outputs with LQGi alone and with the DOBC, activations, disturbance and
    its gain-scheduled estimate s = alpha d_hat."""
    tones = ", ".join(f"{d.freq_hz:g} Hz on ch{d.channel}" for d in sc.disturbances)
    panels = [dict(y=s["y_lqgi"], labels=["y1", "y2", "y3", "y4"], ylabel="y, LQGi alone (um)"),
              dict(y=s["y_dobc"], labels=["y1", "y2", "y3", "y4"], ylabel="y, LQGi + DOBC (um)"),
              dict(y=s["alpha"], labels=["alpha1", "alpha2", "alpha3", "alpha4"], ylabel="activation"),
              dict(y=np.column_stack([s["dist"][:, 0], s["s"][:, 0]]), labels=["d1", "s1 = alpha1 d_hat1"], ylabel="channel 1 (V)")]
    return time_series(path, s["t"], panels, f"{sc.name}: {tones} (truth plant, noise)")


def detect(path: Path, s: dict, title: str) -> Path:
    """Figs. 3.1-3.4: each faulty channel with its estimates, then the activations."""
    panels = []
    if "fault" in s:
        for i in range(4):
            if not np.any(s["fault"][:, i]):
                continue
            y = [s["fault_lagged"][:, i], s["f_hat"][:, i]]
            labels = [f"f{i + 1} (t - d)", f"GTDF f_hat{i + 1}"]
            lim = 2.0 * np.abs(s["fault"][:, i]).max()
            if s["direct_mask"][i]:
                y.append(s["f_direct"][:, i])
                peak = np.abs(s["f_direct"][:, i]).max()
                labels.append(f"direct UIO f_hat{i + 1}" + (f" (off scale: peak {peak:.3g} V)" if peak > lim else ""))
            panels.append(dict(y=np.column_stack(y), labels=labels, ylabel=f"fault {i + 1} (V)", ylim=(-lim, lim)))
    panels.append(dict(y=s["residual_norm"], labels=["r1", "r2", "r3", "r4"], ylabel="||r_i|| / eps_i", hlines=[1.0]))
    panels.append(dict(y=s["alpha"], labels=["alpha1", "alpha2", "alpha3", "alpha4"], ylabel="activation"))
    return time_series(path, s["t"], panels, title)


def _decay_axes(ax, s: dict):
    ax.semilogy(s["decay_t"], s["decay_env"], label="measured envelope")
    ax.semilogy(s["decay_t"], s["decay_pred"], "k--", label="predicted dominant pole")
    ax.set_xlabel("time after switch-on (s)")
    ax.set_ylabel("synchronous |u| (V)")


def spin(fig_dir: Path, s: dict, sc) -> None:
    """Figs. 6.16-6.19: speed and synchronous control effort over time, PSD at constant speed,
    spectrograms of u1 (LQGi alone and IAFC), and the decay against the prediction
    (``verify_<name>.png``; a ramp with a decay run also ``verify_<name>_decay.png``)."""
    runs = [k[:-5] for k in s if k.endswith("_sync")]
    fig, axes = plt.subplots(2, 2, figsize=(13, 8))
    ax = axes[0, 0]
    for k in runs:
        ax.plot(s["t_win"], 20 * np.log10(np.maximum(s[f"{k}_sync"], 1e-12)), lw=0.8, label=k)
    ax2 = ax.twinx()
    ax2.plot(s["t"], s["speed"], "k:", lw=0.8)
    ax2.set_ylabel("speed (Hz)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("synchronous |u| (dB V)")
    ax.legend(fontsize=7)
    ax.grid(True, lw=0.3)
    ax.set_title("synchronous control effort (spectrogram ridge, Figs. 6.16, 6.19)", fontsize=9)
    ax = axes[0, 1]
    for k in runs:
        ax.semilogy(s["psd_f"], s[f"{k}_psd"], lw=0.7, label=k)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("PSD of u1 (V^2/Hz)")
    ax.set_title(f"PSD of u1 at constant speed {sc.speed_hz:g} Hz (Fig. 6.18)", fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    for ax, k in ((axes[1, 0], "lqgi"), (axes[1, 1], "iafc")):
        if f"{k}_spec" in s:
            ax.pcolormesh(s["spec_t"], s["spec_f"], 10 * np.log10(np.maximum(s[f"{k}_spec"], 1e-16)), shading="auto",
                          vmin=-120, vmax=-20)
            ax.set_xlabel("time (s)")
            ax.set_ylabel("frequency (Hz)")
            ax.set_title(f"spectrogram of u1, {k} (Fig. 6.19)", fontsize=9)
        elif k == "iafc" and "decay_env" in s:
            _decay_axes(ax, s)
            ax.set_title("IAFC decay at constant speed", fontsize=9)
            ax.legend(fontsize=7)
            ax.grid(True, which="both", lw=0.3)
        else:
            ax.axis("off")
    fig.suptitle(f"{sc.name}: unbalance through {sc.profile} to {sc.speed_hz:g} Hz (truth plant, noise {sc.noise_std_um:g} um)")
    fig.tight_layout()
    _save(fig, fig_dir / f"verify_{sc.name}.png")
    if "decay_env" in s and sc.profile == "ramp":
        fig, ax = plt.subplots(figsize=(6, 4))
        _decay_axes(ax, s)
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7)
        ax.set_title(f"{sc.name}: IAFC decay at {sc.speed_hz:g} Hz", fontsize=9)
        fig.tight_layout()
        _save(fig, fig_dir / f"verify_{sc.name}_decay.png")
