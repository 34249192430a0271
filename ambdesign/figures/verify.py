"""Figures of the verify stage: one function per scenario figure, from the scenario's series."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from . import _save, overlay_style, suptitle, time_series, tight_layout


def levitation(path: Path, s: dict, clearance_um: float, title: str) -> Path:
    """Levitate / lift-off / step force: positions, radial gaps at the touchdown bearings (with
    the clearance) and commands."""
    panels = [dict(y=s["y"], labels=["y1", "y2", "y3", "y4"], ylabel="position (um)"),
              dict(y=s["gap"], labels=["front", "rear"], ylabel="radial at touchdown (um)", hlines=[clearance_um]),
              dict(y=s["u"], labels=["u1", "u2", "u3", "u4"], ylabel="command (V)")]
    return time_series(path, s["t"], panels, title)


def dobc(path: Path, s: dict, sc, plant_label: str = "truth plant") -> Path:
    """Figs. 4.10/4.11: outputs with LQGi alone and with the DOBC, activations, disturbance and
    its gain-scheduled estimate s = alpha d_hat."""
    tones = ", ".join((f"{d.freq_hz:g} Hz" if d.kind == "tone" else f"{d.band_hz[0]:g}-{d.band_hz[1]:g} Hz noise")
                      + f" on ch{d.channel}" for d in sc.disturbances)
    panels = [dict(y=s["y_lqgi"], labels=["y1", "y2", "y3", "y4"], ylabel="y, LQGi alone (um)"),
              dict(y=s["y_dobc"], labels=["y1", "y2", "y3", "y4"], ylabel="y, LQGi + DOBC (um)"),
              dict(y=s["alpha"], labels=["alpha1", "alpha2", "alpha3", "alpha4"], ylabel="activation"),
              dict(y=np.column_stack([s["dist"][:, 0], s["s"][:, 0]]), labels=["d1", "s1 = alpha1 d_hat1"], ylabel="channel 1 (V)")]
    return time_series(path, s["t"], panels, f"{sc.name}: {tones} ({plant_label}, noise)")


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


def _fit_window(env: np.ndarray) -> tuple[int, int] | None:
    """The samples the decay rate is fitted on: from 10 % to 0.1 % of the first envelope value
    (the rule of ``verify.afc_scenarios._decay``); None when the envelope never gets there."""
    k1 = int(np.argmax(env < 0.1 * env[0]))
    k2 = int(np.argmax(env < 1e-3 * env[0]))
    return None if k1 == 0 or k2 <= k1 + 2 else (k1, k2)


def _decay_axes(ax, s: dict):
    """Measured envelope, the fitted window shaded, and the predicted dominant pole's slope
    drawn over that window only (from the envelope at its start), never extrapolated."""
    t, env, pred = s["decay_t"], s["decay_env"], s["decay_pred"]
    ax.semilogy(t, env, lw=1.4, label="measured synchronous envelope", zorder=2)
    w = _fit_window(env)
    ratio = pred[1] / pred[0] if len(pred) > 1 and pred[0] > 0 else np.nan  # p^(samples per window)
    if w is not None and np.isfinite(ratio):
        k1, k2 = w
        k = np.arange(k1, k2 + 1)
        ax.axvspan(t[k1], t[min(k2, len(t) - 1)], color="0.85", zorder=0, label="fitted window (10 % to 0.1 %)")
        ax.semilogy(t[k], env[k1] * ratio ** (k - k1), "k--", lw=1.0, zorder=3,
                    label="predicted dominant pole (slope over the fitted window)")
    else:
        keep = pred >= env.min()
        ax.semilogy(t[keep], pred[keep], "k--", lw=1.0, zorder=3, label="predicted dominant pole (no fit window)")
    pos = env[env > 0]
    if pos.size:
        ax.set_ylim(pos.min() / 3, pos.max() * 3)
    ax.set_xlabel("time after switch-on (s)")
    ax.set_ylabel("synchronous |u| (V)")


#: how the runs of a spin scenario are named in the figures
RUN_LABELS = {"lqgi": "LQGi alone", "iafc": "LQGi + single-tone IAFC", "iafc_double": "LQGi + double-tone IAFC"}


def run_label(k: str) -> str:
    """The figure label of run ``k`` of a spin scenario."""
    return RUN_LABELS.get(k, f"LQGi + {k}")


def spin_traces(path: Path, s: dict, sc) -> Path:
    """Thesis Figs. 6.16/6.17: the rotor position y of each sensor (um) and the control command u
    of each channel (V) over the spin-up, hold and spin-down, LQGi alone (grey, drawn first) and
    LQGi + single-tone IAFC (blue, on top: grey shows where LQGi alone moves more), with the speed
    profile on top.  Each trace is the band between its smallest and largest sample per window
    (``t_env``, ``{run}_{y,u}_{lo,hi}`` of :func:`ambdesign.verify.afc_scenarios.trace_envelopes`):
    what a plot of every sample shows."""
    runs = [k[: -len("_y_lo")] for k in s if k.endswith("_y_lo")]
    fig = plt.figure(figsize=(13, 11))
    gs = fig.add_gridspec(5, 2, height_ratios=[0.55, 1, 1, 1, 1])
    ax_sp = fig.add_subplot(gs[0, :])
    ax_sp.plot(s["t"], s["speed"], "k-", lw=1.0)
    ax_sp.set_ylabel("speed (Hz)")
    ax_sp.set_title(f"speed profile: ramp to {sc.speed_hz:g} Hz, hold, ramp down", fontsize=9)
    ax_sp.grid(True, lw=0.3)
    colours = ["0.55"] + [f"C{j}" for j in (0, 3, 2, 1, 4)]
    t = s["t_env"]
    for col, (sig, unit, what) in enumerate((("y", "um", "rotor position"), ("u", "V", "control command"))):
        for i in range(4):
            ax = fig.add_subplot(gs[i + 1, col], sharex=ax_sp)
            for j, k in enumerate(runs):
                ax.fill_between(t, s[f"{k}_{sig}_lo"][:, i], s[f"{k}_{sig}_hi"][:, i], color=colours[j % len(colours)],
                                alpha=0.8 if j == 0 else 0.7, lw=0, label=run_label(k), zorder=2 + j)
            ax.set_ylabel(f"{sig}{i + 1} ({unit})")
            ax.grid(True, lw=0.3)
            if i == 0:
                ax.set_title(f"{what} {sig} per {'sensor' if sig == 'y' else 'channel'} ({unit})", fontsize=9)
                ax.legend(fontsize=7, loc="upper right")
            if i == 3:
                ax.set_xlabel("time (s)")
            else:
                ax.tick_params(labelbottom=False)
    title = (f"{sc.name}: position y and command u, {' against '.join(run_label(k) for k in runs)}, "
             f"truth plant, noise {sc.noise_std_um:g} um")
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, title, "thesis Figs. 6.16, 6.17")))
    return _save(fig, path)


def spin_spectrogram_u3(path: Path, s: dict, sc, runs) -> Path:
    """Thesis Fig. 6.22 (Fig. 6.19's layout): the short-time FFT of channel 3's control command u3
    over the spin-up, hold and spin-down, one panel per run of ``runs`` (top single-tone, bottom
    double-tone IAFC), on one colour scale; the 1x and 2x spin frequencies at the hold are marked
    at the right edge.  ``s``: ``spec_t``, ``spec_f`` and ``{run}_spec_u3`` (PSD, V^2/Hz)."""
    fig, axes = plt.subplots(len(runs), 1, figsize=(11, 3.3 * len(runs) + 0.8), sharex=True, squeeze=False)
    for ax, k in zip(axes[:, 0], runs):
        pcm = ax.pcolormesh(s["spec_t"], s["spec_f"], 10 * np.log10(np.maximum(s[f"{k}_spec_u3"], 1e-16)),
                            shading="auto", vmin=-120, vmax=-20)
        fig.colorbar(pcm, ax=ax, label="PSD of u3 (dB re 1 V^2/Hz)")
        for h in (1, 2):
            ax.annotate(f"{h}x spin ({h * sc.speed_hz:g} Hz)", (1.0, h * sc.speed_hz), xycoords=("axes fraction", "data"),
                        xytext=(-4, 3), textcoords="offset points", ha="right", fontsize=7, color="w")
        ax.set_ylabel("frequency (Hz)")
        ax.set_title(f"channel 3 control command u3, {run_label(k)}", fontsize=9)
    axes[-1, 0].set_xlabel("time (s)")
    title = f"{sc.name}: short-time FFT of u3 through the ramp to {sc.speed_hz:g} Hz, truth plant, noise {sc.noise_std_um:g} um"
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, title, "thesis Fig. 6.22")))
    return _save(fig, path)


def spin(fig_dir: Path, s: dict, sc) -> None:
    """Figs. 6.16-6.19: speed and synchronous control effort over time, PSD at constant speed,
    spectrograms of u1 (LQGi alone and IAFC), and the decay against the prediction
    (``verify_<name>.png``; a ramp with a decay run also ``verify_<name>_decay.png``)."""
    runs = [k[:-5] for k in s if k.endswith("_sync")]
    # the bottom row holds the spectrograms (or the IAFC decay); a constant-speed scenario without them
    # gets one row, not a blank lower half (verify_gafc_realisations.png until s42)
    bottom = "lqgi_spec" in s or "iafc_spec" in s or "decay_env" in s
    fig, axes = plt.subplots(2 if bottom else 1, 2, figsize=(13, 8 if bottom else 4.4), squeeze=False)
    ax = axes[0, 0]
    for j, k in enumerate(runs):
        ax.plot(s["t_win"], 20 * np.log10(np.maximum(s[f"{k}_sync"], 1e-12)), label=k, **overlay_style(j, len(runs)))
    ax2 = ax.twinx()
    ax2.plot(s["t"], s["speed"], "k:", lw=0.8)
    ax2.set_ylabel("speed (Hz)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("synchronous |u| (dB V)")
    ax.legend(fontsize=7)
    ax.grid(True, lw=0.3)
    ax.set_title("synchronous control effort (spectrogram ridge, Figs. 6.16, 6.19)", fontsize=9)
    ax = axes[0, 1]
    for j, k in enumerate(runs):
        ax.semilogy(s["psd_f"], s[f"{k}_psd"], label=k, **dict(overlay_style(j, len(runs)), lw=max(1.2 - 0.25 * j, 0.5)))
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("PSD of u1 (V^2/Hz)")
    ax.set_title(f"PSD of u1 at constant speed {sc.speed_hz:g} Hz (Fig. 6.18)", fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    for ax, k in ((axes[1, 0], "lqgi"), (axes[1, 1], "iafc")) if bottom else ():
        if f"{k}_spec" in s:
            pcm = ax.pcolormesh(s["spec_t"], s["spec_f"], 10 * np.log10(np.maximum(s[f"{k}_spec"], 1e-16)),
                                shading="auto", vmin=-120, vmax=-20)
            fig.colorbar(pcm, ax=ax, label="PSD of u1 (dB re 1 V^2/Hz)")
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
    top = suptitle(fig, f"{sc.name}: unbalance through {sc.profile} to {sc.speed_hz:g} Hz, truth plant, "
                   f"noise {sc.noise_std_um:g} um", "thesis Figs. 6.16-6.19")
    tight_layout(fig, rect=(0, 0, 1, top))
    _save(fig, fig_dir / f"verify_{sc.name}.png")
    if "decay_env" in s and sc.profile == "ramp":
        fig, ax = plt.subplots(figsize=(6, 4))
        _decay_axes(ax, s)
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7)
        ax.set_title(f"{sc.name}: IAFC decay at {sc.speed_hz:g} Hz, measured against the predicted pole", fontsize=9)
        tight_layout(fig)
        _save(fig, fig_dir / f"verify_{sc.name}_decay.png")


def housing_psd(fig_dir: Path, s: dict, sc) -> None:
    """Fig. 6.18 bottom: PSD of the accelerometer on the housing (x) at constant speed, LQGi alone
    against LQGi with each AFC, the 1x line marked with its reduction (``verify_<name>_housing.png``)."""
    runs = [k[: -len("_acc_psd")] for k in s if k.endswith("_acc_psd")]
    runs = sorted(runs, key=lambda k: k != "lqgi")
    fig, ax = plt.subplots(figsize=(7, 4))
    f = s["housing_psd_f"]
    j1 = int(np.argmin(np.abs(f - sc.speed_hz)))
    for j, k in enumerate(runs):
        label = "LQGi alone" if k == "lqgi" else f"LQGi + {k.upper() if k == 'iafc' else k}"
        if k != "lqgi":
            label += f" ({10 * np.log10(s['lqgi_acc_psd'][j1] / s[f'{k}_acc_psd'][j1]):.1f} dB at 1x)"
        ax.semilogy(f, s[f"{k}_acc_psd"], label=label, **dict(overlay_style(j, len(runs)), lw=max(1.2 - 0.25 * j, 0.5)))
    ax.axvline(sc.speed_hz, color="k", ls=":", lw=0.8)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("PSD of the housing accelerometer, x ((m/s^2)^2/Hz)")
    # two lines: on one, a long scenario name ran the title off the 7-inch canvas (legibility_faults)
    ax.set_title(f"{sc.name}: housing vibration at constant speed {sc.speed_hz:g} Hz,\ntruth plant (thesis "
                 "Fig. 6.18, bottom)", fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    tight_layout(fig)
    _save(fig, fig_dir / f"verify_{sc.name}_housing.png")
