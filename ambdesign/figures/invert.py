"""Figures of the ``invert`` stage: the model-matching error against the delay and over frequency
(Figs. 6.8, 6.9), split into diagonal and off-diagonal (Fig. 6.12) and the DOBC's estimation error and state count (Fig. 4.9).  Each title says what
is shown, the thesis figure is its subtitle (:func:`ambdesign.figures.suptitle`)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from . import _save, magnitude_panels, plt, suptitle, tight_layout


def error_vs_delay(path: Path, rows: dict, delays, name: str) -> Path:
    """||E||_inf of the H-infinity and H2 filters and the certified bound against d, configurations
    1 and 2; ``rows``: (config, d) -> table row (``hinf_norm``, ``h2_hinf``, ``pick_bound``)."""
    ds = np.array(delays, float)
    curves = []
    for cfg in (1, 2):
        for meth, key, style in (("hinf", "hinf_norm", None), ("h2", "h2_hinf", dict(ls="--"))):
            v = np.array([rows[(cfg, d)].get(key, np.inf) for d in delays])
            v = np.where(np.isfinite(v), v, np.nan)  # no solution: not applicable, no marker
            curves.append((f"config {cfg}, {meth}: ||E||_inf", v, style))
        curves.append((f"config {cfg}: certified lower bound", np.array([rows[(cfg, d)]["pick_bound"] for d in delays]),
                       dict(ls=":", marker="o")))
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for lab, v, st in curves:
        ax.plot(ds, 20 * np.log10(v), marker=(st or {}).get("marker", "s"), ls=(st or {}).get("ls", "-"), label=lab)
    ax.set_xlabel("delay d (samples)")
    ax.set_ylabel("||E||_inf (dB)")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7)
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, f"{name}: model-matching error ||z^-d I - G F_R||_inf versus "
                                             "the delay d", "thesis Figs. 6.8, 6.9")))
    return _save(fig, path)


def error_frequency(path: Path, f_hz: np.ndarray, sv_by_method: dict, name: str) -> Path:
    """sigma_max of E over frequency for each delay, configuration 1; ``sv_by_method``:
    method -> [(d, (F,) array)]."""
    panels = [dict(title=f"configuration 1, {meth}: max singular value of E",
                   curves=[(f"d = {d}", sv, None) for d, sv in cs], ylabel="dB") for meth, cs in sv_by_method.items()]
    return magnitude_panels(path, f_hz, panels, f"{name}: model-matching error E = z^-d I - G_ur1 F_R over frequency",
                            "thesis Fig. 6.9")


#: what each method's filter minimises (eqs. 5.36, 5.37)
_METHOD = {"hinf": "H-infinity", "h2": "H2"}


def _missing(rows: dict, cfg: int, meth: str, delays) -> list[str]:
    """The delays of configuration ``cfg`` with no stable ``meth`` filter, grouped by the reason."""
    why = {}
    for d in delays:
        r = rows.get((cfg, d), {})
        w = r.get(f"{meth}_note") or ("the H2 optimum F_R is unstable"
                                      if meth == "h2" and r.get("h2_filter_stable") == 0 else "no filter")
        why.setdefault(w, []).append(str(d))
    return [textwrap.fill(f"d = {', '.join(ds)}: {w}", 62) for w, ds in why.items()]


def error_frequency_config2(path: Path, errs, rows: dict, delays, name: str) -> Path:
    """Thesis Fig. 6.8: sigma_max of the model-matching error E = R I - G_ur2 F_R (eq. 5.38) over
    frequency in configuration 2 (the AFC at the plant input), one panel per method, one curve per
    delay with a stable filter; the delays without one are listed with the reason (G_ur2(1) = 0:
    with M = 1 no H-infinity optimum exists).  ``errs`` a :class:`ambdesign.invert.frequency.ConfigErrors`
    of configuration 2, ``rows`` the design's table rows, (config, d) -> dict."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), sharex=True, sharey=True)
    f = errs.f_hz
    for ax, meth in zip(axes, ("hinf", "h2")):
        cs = errs.splits[meth]
        for k, (d, s) in enumerate(cs):
            ax.semilogx(f, 20 * np.log10(s.full), label=f"d = {d}", lw=max(1.4 - 0.2 * k, 0.7))
        ax.axhline(0.0, color="r", lw=0.8, ls="--", label="0 dB: ||E|| = 1 (Remark 6)")
        have = {d for d, _ in cs}
        miss = _missing(rows, 2, meth, [d for d in delays if d not in have])
        if miss:
            ax.text(0.03, 0.03, "no stable filter for\n" + "\n".join(miss), transform=ax.transAxes, fontsize=7,
                    va="bottom", color="0.2", bbox=dict(fc="white", ec="0.7", lw=0.5))
        ax.set_xlim(f[0], f[-1])
        ax.set_xscale("log")
        if not any(errs.splits.values()):
            ax.set_ylim(-30, 10)  # nothing to draw: the 0 dB line and the reasons only
        ref, note = errs.references[meth]
        ax.set_title(f"configuration 2, {_METHOD[meth]}: E = {ref} I - G_ur2 F_R" + (f" ({note})" if note else ""), fontsize=9)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("max singular value of E (dB)")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7, loc="upper right")
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, f"{name}: model-matching error over frequency, configuration 2 "
                                             "(AFC at the plant input), identified model", "thesis Fig. 6.8")))
    return _save(fig, path)


def error_split(path: Path, errs, method: str, cfg: int, name: str) -> Path:
    """Thesis Fig. 6.12 (Corollary 5): sigma_max of E = R I - G F_R (eq. 5.38) over frequency, and
    split into its diagonal (max_i |E_ii|, what the channel-by-channel analysis of Corollary 5 sees)
    and its off-diagonal part (sigma_max(E - diag E), the coupling), one curve per delay, for the
    recipe's configuration and method; ``errs`` a :class:`ambdesign.invert.frequency.ConfigErrors`."""
    rows = errs.splits[method]
    panels = [dict(title=f"{what}", curves=[(f"d = {d}", getattr(s, part), None) for d, s in rows], ylabel=ylab)
              for what, part, ylab in (("whole E: sigma_max(E)", "full", "max singular value of E (dB)"),
                                       ("diagonal: max_i |E_ii|", "diagonal", "max singular value of diag E (dB)"),
                                       ("off-diagonal: sigma_max(E - diag E)", "off_diagonal",
                                        "max singular value of E - diag E (dB)"))]
    return magnitude_panels(path, errs.f_hz, panels,
                            f"{name}: model-matching error E = {errs.references[method][0]} I - G_ur{cfg} F_R split into "
                            f"diagonal and off-diagonal, configuration {cfg}, {_METHOD[method]}, identified model",
                            "thesis Fig. 6.12, Corollary 5")


def dobc_estimation_error(path: Path, f_hz: np.ndarray, maps: dict, tones_hz, name: str) -> Path:
    """|1 - G_dd_ii| and the nuisance |G_dd_ij| of each design; ``maps``: design name ->
    (target (F, 4), nuisance (F, 4))."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for dname, (tgt, nui) in maps.items():
        for i in range(4):
            ax.semilogx(f_hz, 20 * np.log10(tgt[:, i]), lw=0.8, label=f"{dname}: target, ch{i + 1}" if i == 0 else None,
                        color="C0" if dname == "q0" else "C1")
            ax.semilogx(f_hz, 20 * np.log10(np.maximum(nui[:, i], 1e-12)), lw=0.6, ls="--",
                        label=f"{dname}: nuisance" if i == 0 else None, color="C0" if dname == "q0" else "C1")
    for ft in tones_hz:
        ax.axvline(ft, color="k", lw=0.4, ls=":")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("estimation error (dB)")
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, f"{name}: DOBC estimation error |1 - G_dd_ii| and nuisance "
                                             "|G_dd_ij|, design model", "thesis Fig. 4.9")))
    return _save(fig, path)


def dobc_orders(path: Path, q0_orders, bank_orders, n_obs: int, name: str = "") -> Path:
    """Q_0 against the decoupled bank: states of the real-time DOBC (observers + filters); an
    estimator whose synthesis failed (orders None) is drawn as no bar and said so in the title."""
    fig, ax = plt.subplots(figsize=(7, 4.4))
    bars = []
    if q0_orders is not None:
        bars += [("Q_0 (eq. 4.9)\nunreduced", q0_orders[0] + n_obs, "C0"), ("Q_0\nreduced", q0_orders[1] + n_obs, "C0")]
    if bank_orders is not None:
        bars += [("bank F_i\n(4.13, reduced)", sum(bank_orders) + 4 * n_obs, "C1")]
    ax.bar([b[0] for b in bars], [b[1] for b in bars], color=[b[2] for b in bars])
    ax.set_ylabel("DOBC states (filters + observers)")
    q0 = "synthesis failed" if q0_orders is None else f"{q0_orders[0]} -> {q0_orders[1]} states + one {n_obs}-state observer"
    bank = "synthesis failed" if bank_orders is None else f"{bank_orders} + four observers"
    ax.set_title(f"Q_0: {q0}; bank: {bank}", fontsize=8)
    title = "states of the real-time DOBC, Q_0 against the bank"
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, f"{name}: {title}" if name else title, "thesis eqs. 4.9, 4.13")))
    return _save(fig, path)


def dobc_disturbance_map(path: Path, f_hz: np.ndarray, sv0: np.ndarray, sv: np.ndarray, reduction_db: np.ndarray,
                         tones_hz, band_hz, design: str, name: str) -> Path:
    """The predicted disturbance map of eq. 4.17 on the identified model: sigma_max of G_0yd (LQGi
    alone) and of G_yd (LQGi + DOBC, alpha = 1) over frequency, and the worst-channel predicted
    reduction; the design tones and the DOBC band marked."""
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax.semilogx(f_hz, 20 * np.log10(sv0), label="LQGi alone: sigma_max G_0yd")
    ax.semilogx(f_hz, 20 * np.log10(sv), label="LQGi + DOBC (alpha = 1): sigma_max G_yd")
    ax.set_ylabel("|y| / |d| (dB, um/V)")
    ax2.semilogx(f_hz, reduction_db, color="C2", label="predicted reduction, worst single-channel disturbance")
    ax2.axhline(0.0, color="k", lw=0.5)
    ax2.set_ylabel("reduction (dB)")
    ax2.set_xlabel("frequency (Hz)")
    for a in (ax, ax2):
        a.axvspan(band_hz[0], band_hz[1], color="0.9", zorder=0, label="DOBC band" if a is ax else None)
        for ft in tones_hz:
            a.axvline(ft, color="k", lw=0.4, ls=":", label="design tones" if (a is ax and ft == tones_hz[0]) else None)
        a.grid(True, which="both", lw=0.3)
        a.legend(fontsize=7)
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, f"{name}: predicted G_yd, model-based ({design})",
                                             "thesis eqs. 4.15-4.17: identified model, not measured")))
    return _save(fig, path)
