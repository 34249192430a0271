"""Figures of the ``afc`` stage: IAFC convergence with the actual inversion error (Figs. 5.5, 6.4-6.7,
6.10), the diagonal of G F_R z^d (Figs. 6.13, 6.14), the chirp analysis of ch. 5.7 and the ideal
inverse's dominant pole (Fig. 6.3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..afc.theory import mu_max_closed, mu_opt_closed
from . import _save, magnitude_panels, plt, suptitle, tight_layout


def dominant_pole(path: Path, curves, des, name: str) -> Path:
    """Three panels: the dominant pole over the range per delay (and the double tone), its locus
    against the gain at three speeds, and mu_bar(w), mu_o(w), p_o(w); ``curves`` an
    :class:`ambdesign.afc.design.ConvergenceCurves`, ``des`` the :class:`IAFCDesign`."""
    speeds, d, mu = des.speeds_hz, des.d, des.single.mu
    fig, axes = plt.subplots(1, 3, figsize=(17, 4.2))
    ax = axes[0]
    for dd, mu_d, p in curves.by_delay:
        ax.plot(speeds, p, marker="o", ms=3, label=f"d = {dd}, mu = {mu_d:.3g}" + (" (chosen)" if dd == d else ""))
    ax.plot(speeds, des.double.p_by_speed, "k--", label=f"double tone, d = {d}, mu = {des.double.mu:.3g}")
    ax.set_xlabel("spin speed (Hz)")
    ax.set_ylabel("dominant AFC pole |p|")
    ax.set_title("dominant closed-loop pole over the speed range (Figs. 6.5, 6.10)", fontsize=9)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7)
    ax = axes[1]
    for s, p in curves.locus.items():
        ax.semilogx(curves.mus, p, label=f"{s:.0f} Hz")
    ax.semilogx(curves.mus, curves.locus_ideal, "k:", label="E = 0 (Theorem 4)")
    ax.axhline(1.0, color="r", lw=0.6)
    ax.axvline(mu, color="k", lw=0.6, ls="--")
    ax.set_xlabel("mu")
    ax.set_ylabel("dominant AFC pole |p|")
    ax.set_title(f"root locus magnitude against the gain, d = {d} (Figs. 5.5, 6.4)", fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    ax = axes[2]
    ax.semilogy(speeds, des.mu_bar_w, "r.-", label="mu_bar(w), actual E")
    ax.semilogy(speeds, des.mu_opt_w, "b.-", label="mu_o(w), actual E")
    ax.axhline(mu_max_closed(d, 1), color="r", ls=":", label="(5.44) complex tone, E = 0")
    ax.axhline(mu_opt_closed(d, 1), color="b", ls=":", label="(5.45) complex tone, E = 0")
    ax.axhline(mu, color="k", ls="--", lw=0.8, label=f"chosen mu = {mu:.3g}")
    ax2 = ax.twinx()
    ax2.plot(speeds, des.p_opt_w, "g-", lw=0.8)
    ax2.set_ylabel("p_o(w) (green)")
    ax.set_xlabel("spin speed (Hz)")
    ax.set_ylabel("gain")
    ax.set_title(f"gain limits over the range, d = {d} (Figs. 6.6, 6.7)", fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, f"{name}: IAFC convergence with the actual inversion error",
                                             "thesis Figs. 5.5, 6.4-6.7, 6.10")))
    return _save(fig, path)


def inverse_diagonal(path: Path, f_hz: np.ndarray, diagonal: dict, name: str) -> Path:
    """|diagonal of G F_R z^d| over frequency for the three largest delays; ``diagonal``:
    d -> (F, 4) complex."""
    panels = [dict(title=f"d = {dd}: diagonal of G F_R z^d", curves=[(f"ch{i + 1}", H[:, i], None) for i in range(4)],
                   ylabel="dB") for dd, H in sorted(diagonal.items())]
    return magnitude_panels(path, f_hz, panels[-3:], f"{name}: G_ur1 F_R z^d, ideally 1 (Figs. 6.13, 6.14)")


def iafc_against_gafc(path: Path, des, laws, name: str) -> Path:
    """Figs. 6.10 (single tone) and 6.11 (double tone): the dominant closed-loop pole magnitude
    over the speed range, top the IAFC with the actual inversion error, bottom the GAFC at its own
    gain; ``des`` an :class:`ambdesign.afc.design.IAFCDesign`, ``laws`` a
    :class:`ambdesign.afc.design.ComparisonLaws`."""
    speeds = des.speeds_hz
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex=True)
    for j, (what, iafc, gafc) in enumerate((("single tone (Fig. 6.10)", des.single, laws.gafc),
                                            ("double tone (Fig. 6.11)", des.double, laws.gafc_double))):
        ax = axes[0, j]
        ax.plot(speeds, iafc.p_by_speed, "o-", ms=3, label=f"IAFC, d = {des.d}, mu = {iafc.mu:.3g}")
        ax.set_title(f"{what}, top: IAFC with the actual inversion error", fontsize=9)
        ax = axes[1, j]
        if gafc is not None:
            ax.plot(speeds, gafc.p_by_speed, "s-", ms=3, color="C1", label=f"GAFC, mu = {gafc.mu:.3g}")
        else:
            ax.text(0.5, 0.5, "no GAFC gain stable with the margin", transform=ax.transAxes, ha="center")
        ax.set_title(f"{what}, bottom: GAFC (Gamma Phi = G^H, its own gain)", fontsize=9)
        ax.set_xlabel("spin speed (Hz)")
        for ax in axes[:, j]:
            ax.axhline(1.0, color="r", lw=0.6)
            ax.set_ylabel("dominant closed-loop pole |p|")
            ax.grid(True, lw=0.3)
            ax.ticklabel_format(axis="y", useOffset=False)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, f"{name}: IAFC against GAFC, dominant closed-loop pole (Theorem 3's loop)",
                                             "thesis Figs. 6.10, 6.11")))
    return _save(fig, path)


def chirp(path: Path, ch, speeds_hz, p_design, mu: float, d: int, name: str) -> Path:
    """Theorem 5 against the simulated chirp IAFC; ``ch`` an :class:`ambdesign.afc.design.ChirpAnalysis`,
    ``p_design`` the encoder-phase design's dominant pole over ``speeds_hz``."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    ax = axes[0]
    sp = speeds_hz
    ax.plot(sp, ch.p_model, "o-", ms=3, label="printed law (5.61), frozen, actual E")
    ax.plot(sp, ch.p_ideal, "--", label="printed law, frozen, E = 0")
    ax.plot(sp, p_design, "g.-", ms=3, label="encoder-phase law (this design), actual E")
    f, r = zip(*sorted(ch.rates.items()))
    ax.plot(f, r, "kx", ms=8, label="printed law, simulated free response (E = 0)")
    ax.axhspan(ch.p_min, ch.p_max, color="r", alpha=0.4, label="Theorem 5 LTI approximation (5.65): all poles")
    ax.axhline(1.0, color="r", lw=0.6)
    ax.annotate(f"Theorem 5: |p| - 1 within +-{ch.p_max - 1:.1e}", (sp[0], 1.0), xytext=(0, 4),
                textcoords="offset points", fontsize=7, color="r")
    ax.set_xlabel("instantaneous spin frequency (Hz)")
    ax.set_ylabel("per-sample convergence |p|")
    ax.set_title(f"chirp IAFC, d = {d}, mu = {mu:.3g} (ch. 5.7)", fontsize=9)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7)
    ax = axes[1]
    step = max(1, ch.speed_hz.size // 4000)
    for e, lab in ((ch.e_printed, "printed regressor e^{-j eta t(t-d)} (5.61)"), (ch.e_exact, "exact delayed phase (encoder)")):
        ax.semilogy(ch.speed_hz[::step], np.maximum(np.abs(e[::step]), 1e-12), lw=0.7, label=lab)
    ax.set_ylim(1e-6, 1e3)
    ax.set_xlabel("instantaneous spin frequency (Hz)")
    ax.set_ylabel("|e| / |disturbance|")
    ax.set_title("the adaptive law simulated on the ramp, G F_R = z^-d", fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, f"{name}: Theorem 5 against the simulated chirp IAFC",
                                             "thesis ch. 5.7, Theorem 5")))
    return _save(fig, path)


def ideal_inverse(path: Path, loci, name: str) -> Path:
    """Thesis Fig. 6.3: the dominant closed-loop pole of the real-sine IAFC (6.19) against the gain
    with ideal inversion, G F_R = 1 (E = 0, d = 0), one panel per tone set (single tone, then the
    multi-tone sets), one curve per fundamental; Corollary 3 (5.35)'s first-order line
    |z| = 1 - mu / 2 beside them.  Top row |z| (the thesis's axes), bottom row 1 - |z| on log
    axes, where the rate -1/2 is the line mu / 2; ``loci`` an :class:`ambdesign.afc.ideal.IdealLoci`."""
    names = list(loci.poles)
    fig, axes = plt.subplots(2, len(names), figsize=(5.2 * len(names), 8), squeeze=False)
    mus = loci.mus
    for j, pname in enumerate(names):
        hs = loci.harmonics[pname]
        tones = " + ".join("f" if h == 1 else f"{h}f" for h in hs)
        top, bot = axes[0, j], axes[1, j]
        for k, s in enumerate(loci.speeds_hz):
            p = loci.poles[pname][k]
            lab = f"f = {s:.3g} Hz (w = {2 * np.pi * s * loci.dt:.3g} rad/sample)"
            top.plot(mus, p, lw=1.2, label=lab)
            bot.loglog(mus, np.where(p < 1, 1 - p, np.nan), lw=1.2, label=lab)  # unstable (|z| >= 1): not drawn
        top.plot(mus, loci.corollary3, "k--", lw=1.0, label="Corollary 3 (5.35): 1 - mu/2")
        bot.loglog(mus, mus / 2, "k--", lw=1.0, label="Corollary 3 (5.35): mu/2")
        if len(hs) == 1:
            top.plot(mus, np.sqrt(1 - mus), ":", color="0.4", lw=1.0, label="sqrt(1 - mu): complex pair, exact")
        top.axhline(1.0, color="r", lw=0.6)
        top.set_xlim(0, mus[-1])
        top.set_ylim(0, 1.1)
        top.set_title(f"({'abc'[j]}) {pname}: tones {tones}", fontsize=9)
        top.set_xlabel("adaptation gain mu")
        top.set_ylabel("dominant closed-loop pole |z|")
        bot.set_ylim(1e-5, 2)
        bot.minorticks_off()  # decade ticks only: the minor ticks of six log axes cost a second to lay out
        bot.set_xlabel("adaptation gain mu")
        bot.set_ylabel("1 - |z| (convergence per sample)")
        bot.set_title(f"({'abc'[j]}) {pname}, log axes: the rate -1/2 at small mu", fontsize=9)
        for ax in (top, bot):
            ax.grid(True, lw=0.3)
        top.legend(fontsize=6.5, loc="lower left")
        bot.text(0.03, 0.04, "colours as above; dashed: Corollary 3, mu/2", transform=bot.transAxes, fontsize=7, color="0.3")
    title = f"{name}: dominant IAFC pole against the gain with ideal inversion G F_R = 1 (E = 0, d = {loci.d}), real sines"
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, title, "thesis Fig. 6.3, Corollary 3 (eq. 5.35)")))
    return _save(fig, path)
