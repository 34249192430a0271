"""Stage ``afc`` (thesis ch. 5.5-5.7, 6.2-6.3): the inversion-based AFC of the unbalance.

Design sees the identified model only: G_ur1, or G_ur2 in configuration 2 (``stabilise.h5``),
and the F_R of every delay (``invert.h5``).  For the single tone (spin frequency) and the double
tone (spin and twice spin) it picks d and mu from the closed-loop dominant pole of det(I - G F_R K_IAFC) = 0 over the speed
range (Corollary 4 with the actual E; Theorem 4 / Remark 8 give the E = 0 references), subject to a
gain margin on the numerically found stability limit mu_bar.  Nothing is written unless the chosen
design is stable over the whole range.
"""

from __future__ import annotations

from pathlib import Path

import control as ct
import numpy as np

from ..afc.analysis import (choose_delay_and_gain, corollary4_margin, corollary5_phase_deg, dominant_afc_pole,
                             dominant_poles_by_speed, gafc_lti, gain_limits_by_speed, iafc_lti)
from ..afc.sim import closed_loop, lqgi_with_r1
from ..afc.theory import mu_max_closed, mu_opt_closed, p_opt_closed
from ..artefact import System, read_artefact, write_artefact
from ..errors import GateError
from ..figures import _save, magnitude_panels
from ..lti import freqresp
from ..recipe import BenchPlant, FEPlant, Recipe, section_sha256
from .context import StageContext

SCHEMA = "ambdesign.afc"
THESIS = {"d": 10, "mu_single": 0.04, "mu_double": 0.02}


def recipe_hash(r: Recipe) -> str:
    return section_sha256(r.afc, r.plant.speeds_hz if isinstance(r.plant, (BenchPlant, FEPlant)) else 0.0)


def run(ctx: StageContext) -> Path:
    import time

    t0 = time.perf_counter()
    r = ctx.recipe
    spec = r.afc
    cfg = spec.configuration
    stab = read_artefact(ctx.input_files["stabilise"], "ambdesign.stabilise", required_systems=[f"G_r{cfg}"],
                         required=["lqgi/K0", "lqgi/Ki", "lqgi/L0"])
    inv = read_artefact(ctx.input_files["invert"], "ambdesign.invert", required=["delays"])
    if int(inv.attrs.get("configuration", 1)) != cfg:
        raise GateError(f"afc: {ctx.input_files['invert']} holds the F_R of configuration {inv.attrs.get('configuration')}, "
                        f"the recipe asks for afc.configuration {cfg}; re-run `amb invert`")
    ident = read_artefact(ctx.input_files["identify"], "ambdesign.identify", required_systems=["model"])
    S = stab.systems[f"G_r{cfg}"]
    dt = S.dt
    obj = spec.objective
    rows = slice(0, 4) if obj == "u" else slice(4, 8)
    G = ct.ss(S.A, S.B, S.C[rows], S.D[rows], dt)
    key = "delays" if obj == "u" else "delays_y"
    delays = [int(d) for d in np.atleast_1d(inv.data.get(key, [-1])) if d > 0]
    if not delays:
        raise GateError(f"afc: {ctx.input_files['invert']} holds no F_R for objective {obj!r}; re-run `amb invert`")
    fr_name = "F_R_d{}" if obj == "u" else "F_R_y_d{}"
    GF = {d: G * inv.systems[fr_name.format(d)].to_control() for d in delays}
    vmax = spec.speed_max_hz
    if vmax is None:
        vmax = float(max(r.plant.speeds_hz)) if isinstance(r.plant, (BenchPlant, FEPlant)) else 500.0
    speeds = np.linspace(spec.speed_min_hz, vmax, spec.n_speeds)
    try:
        single = choose_delay_and_gain(GF, speeds, [1], dt, gain_margin=spec.gain_margin, log=ctx.log)
        d = single.d
        double = choose_delay_and_gain({d: GF[d]}, speeds, [1, 2], dt, gain_margin=spec.gain_margin, log=ctx.log)
    except ValueError as exc:
        raise GateError(f"afc: {exc}; nothing written") from exc
    d1 = min(spec.advance_samples, d)
    # mu_bar(w), mu_o(w), p_o(w) over the range with the actual E (Figs. 6.6, 6.7)
    mb_w, mo_w, po_w = gain_limits_by_speed(GF[d], speeds, [1], d, dt, single.mu)
    ctx.log(f"afc: over the range, d = {d}: mu_bar(w) {np.nanmin(mb_w):.4g}-{np.nanmax(mb_w):.4g} (theory {mu_max_closed(d, 1):.4g}), "
            f"mu_o(w) {mo_w.min():.4g}-{mo_w.max():.4g} (theory {mu_opt_closed(d, 1):.4g}), "
            f"p_o(w) {po_w.min():.5f}-{po_w.max():.5f} (theory {p_opt_closed(d):.5f})")
    # below the design range: where the AFC may engage.  Configuration 2 cannot work near DC
    # (G_ur2(1) = 0, so G F_R z^d -> M -> 0 with M's phase -> 90 deg); the AFC then adapts and acts
    # only above the highest unstable low speed, and never below the range it was checked on
    low = np.geomspace(0.5, spec.speed_min_hz, 12)[:-1]
    p_low = dominant_poles_by_speed(GF[d], single.mu, low, d, dt)
    bad = np.nonzero(p_low >= 1.0)[0]
    engage = 0.0 if bad.size == 0 else float(spec.speed_min_hz)
    ctx.log(f"afc: below the range, {low[0]:g}-{low[-1]:.3g} Hz: largest dominant pole {p_low.max():.5f}"
            + ("" if bad.size == 0 else f", unstable up to {low[bad[-1]]:.3g} Hz: the AFC engages only above "
               f"{engage:g} Hz (measured speed)"))
    # GAFC (6.13-6.15) at the IAFC's gain, as the thesis compares them (Figs. 6.15-6.19): its loop
    # with the model over the range (the closed loop's largest pole, GAFC having no F_R)
    p_gafc = np.array([float(np.max(np.abs(np.linalg.eigvals(ct.feedback(G, gafc_lti(single.mu, [2 * np.pi * s * dt],
                                                                                         [freqresp(G, [s], dt)[0]], dt),
                                                                        sign=1).A)))) for s in speeds])
    ctx.log(f"afc: GAFC at the same mu {single.mu:.4g}: largest closed-loop pole {p_gafc.max():.7f} over the range"
            + ("" if p_gafc.max() < 1 else f" (unstable at {', '.join(f'{s:.0f}' for s in speeds[p_gafc >= 1])} Hz)"))
    p_max_speed = float(dominant_poles_by_speed(GF[d], single.mu, [vmax], d, dt)[0])
    mu_bar = {row[0]: row[3] for row in single.table}
    fc = np.linspace(spec.speed_min_hz, 2 * vmax, 200)
    FRc = inv.systems[fr_name.format(d)].to_control()
    c4 = corollary4_margin(G, FRc, d, fc, dt)
    c5 = np.abs(corollary5_phase_deg(G, FRc, d, fc, dt)).max()
    ctx.log(f"afc: Corollary 4 (5.40) margin over {spec.speed_min_hz:g}-{2 * vmax:g} Hz: min {c4.min():.4f} "
            f"({'holds' if c4.min() > 0 else 'violated'}); Remark 6 ||E||_inf < 1: "
            f"{inv.metrics.get(('fr_hinf_error_d{}' if obj == 'u' else 'fr_y_hinf_error_d{}').format(d), -1.0):.4f}; Corollary 5 (5.60): largest |phase| of the "
            f"diagonal of G F_R z^d {c5:.1f} deg")
    metrics = {
        "delay": d, "d1": d1, "d2": d - d1,
        "mu": single.mu, "mu_double": double.mu,
        "mu_max_numeric": float(mu_bar[d]),
        # real sines: m real tones with mu behave like m complex tones with mu (see afc.analysis)
        "mu_max_theory": mu_max_closed(d, 1), "mu_opt_theory": mu_opt_closed(d, 1), "p_opt_theory": p_opt_closed(d),
        "mu_max_theory_double": mu_max_closed(d, 2), "mu_opt_theory_double": mu_opt_closed(d, 2),
        "p_worst_predicted": single.p_worst, "p_worst_predicted_double": double.p_worst,
        "p_at_max_speed": p_max_speed, "engage_speed_hz": engage, "p_below_range_max": float(p_low.max()),
        "gafc_same_mu_p_max": float(p_gafc.max()), "gafc_same_mu_stable": int(p_gafc.max() < 1.0),
        "corollary4_margin_min": float(c4.min()), "corollary4_holds": int(c4.min() > 0),
        "corollary5_max_phase_deg": float(c5), "corollary5_holds": int(c5 < 90.0), "speed_max_hz": vmax, "speed_min_hz": spec.speed_min_hz,
        "fr_hinf_error_chosen": float(inv.metrics.get(("fr_hinf_error_d{}" if obj == "u" else "fr_y_hinf_error_d{}").format(d),
                                                      -1.0)),
        "objective_y": int(obj == "y"), "configuration": cfg,
        "thesis_delay": THESIS["d"], "thesis_mu_single": THESIS["mu_single"], "thesis_mu_double": THESIS["mu_double"],
        "design_seconds": time.perf_counter() - t0,
    }
    ctx.log(f"afc: chosen d = {d} (d1 {d1}, d2 {d - d1}), mu {single.mu:.4g} single / {double.mu:.4g} double tone; "
            f"worst dominant pole {single.p_worst:.5f} / {double.p_worst:.5f}, at {vmax:g} Hz {p_max_speed:.5f} "
            f"(thesis: d = 10, mu = 0.04 / 0.02)")
    m = ident.systems["model"]
    Kr1 = lqgi_with_r1(stab.data["lqgi/K0"], stab.data["lqgi/Ki"], stab.data["lqgi/L0"], m.A, m.B, m.C, dt)
    if "model_at_speed" in ident.systems:
        # the convergence prediction at the speed of the spinning record, with the model identified
        # there (the standstill design model has no gyroscopics)
        ms = ident.systems["model_at_speed"]
        v = float(ident.metrics["speed_model_hz"])
        Gv = closed_loop(cfg, Kr1, (ms.A, ms.B, ms.C, ms.D), rows)
        pv = float(dominant_poles_by_speed(Gv * inv.systems[fr_name.format(d)].to_control(), single.mu, [v], d, dt)[0])
        metrics.update(speed_model_hz=v, p_predicted_at_speed_model=pv)
        ctx.log(f"afc: predicted dominant pole at {v:g} Hz with the model identified there: {pv:.5f} "
                f"(standstill model: {dominant_poles_by_speed(GF[d], single.mu, [v], d, dt)[0]:.5f})")
    chirp_metrics, chirp_data = _chirp(GF[d], single.mu, d, speeds, vmax, spec.chirp_ramp_s, dt, ctx)
    metrics.update(chirp_metrics)
    FR = inv.systems[fr_name.format(d)]
    systems = {
        "F_R": FR,
        "lqgi_r1": System.from_matrices(Kr1.A, Kr1.B, Kr1.C, Kr1.D, dt, [f"e{i}" for i in range(1, 5)] +
                                        [f"r1_{i}" for i in range(1, 5)], [f"u{i}" for i in range(1, 5)]),
        # G_ur1 (G_yr1 for objective y), or G_ur2 in configuration 2
        f"G_ur{cfg}": System.from_matrices(G.A, G.B, G.C, G.D, dt, [f"r{cfg}_{i}" for i in range(1, 5)],
                                           [f"{obj}{i}" for i in range(1, 5)]),
    }
    data = {
        "speeds_hz": speeds, "p_by_speed": single.p_by_speed, "p_by_speed_double": double.p_by_speed,
        "mu_bar_by_speed": np.where(np.isfinite(mb_w), mb_w, -1.0), "mu_opt_by_speed": mo_w, "p_opt_by_speed": po_w,
        "speeds_below_range_hz": low, "p_below_range": p_low, "p_gafc_same_mu": p_gafc,
        "table": np.array([[row[0], row[1], row[2], row[3]] for row in single.table], float),
        "table_columns": np.array(["d", "mu", "p_worst", "mu_bar"], dtype="S"),
    }
    data["table"] = np.where(np.isfinite(data["table"]), data["table"], -1.0)
    data.update({k: v for k, v in chirp_data.items() if not k.startswith("_")})
    _figures(ctx, GF, single, double, speeds, dt, d, (mb_w, mo_w, po_w))
    _chirp_figure(ctx, chirp_data, chirp_metrics, single.mu, d, single.p_by_speed)
    return write_artefact(ctx.out_dir / "afc.h5", SCHEMA, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files,
                          metrics=metrics, systems=systems, data=data,
                          attrs={"configuration": cfg, "objective": obj,
                                 "law": "IAFC (6.17, 6.18), regressors from the encoder angle"})


def _figures(ctx, GF, single, double, speeds, dt, d, limits):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(17, 4.2))
    ax = axes[0]
    for dd, G in sorted(GF.items()):
        row = next(x for x in single.table if x[0] == dd)
        if not np.isfinite(row[1]):
            continue
        p = dominant_poles_by_speed(G, row[1], speeds, dd, dt)
        ax.plot(speeds, p, marker="o", ms=3, label=f"d = {dd}, mu = {row[1]:.3g}" + (" (chosen)" if dd == d else ""))
    ax.plot(speeds, double.p_by_speed, "k--", label=f"double tone, d = {d}, mu = {double.mu:.3g}")
    ax.set_xlabel("spin speed (Hz)")
    ax.set_ylabel("dominant AFC pole |p|")
    ax.set_title("dominant closed-loop pole over the speed range (Figs. 6.5, 6.10)", fontsize=9)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7)
    ax = axes[1]
    mus = np.geomspace(single.mu / 10, single.mu * 8, 30)
    for s in (speeds[0], speeds[len(speeds) // 2], speeds[-1]):
        p = [dominant_afc_pole(GF[d], iafc_lti(mu, [2 * np.pi * s * dt], d, 4, dt)) for mu in mus]
        ax.semilogx(mus, p, label=f"{s:.0f} Hz")
    p0 = [dominant_pole_ideal(mu, d) for mu in mus]
    ax.semilogx(mus, p0, "k:", label="E = 0 (Theorem 4)")
    ax.axhline(1.0, color="r", lw=0.6)
    ax.axvline(single.mu, color="k", lw=0.6, ls="--")
    ax.set_xlabel("mu")
    ax.set_ylabel("dominant AFC pole |p|")
    ax.set_title(f"root locus magnitude against the gain, d = {d} (Figs. 5.5, 6.4)", fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    ax = axes[2]
    mb_w, mo_w, po_w = limits
    ax.semilogy(speeds, mb_w, "r.-", label="mu_bar(w), actual E")
    ax.semilogy(speeds, mo_w, "b.-", label="mu_o(w), actual E")
    ax.axhline(mu_max_closed(d, 1), color="r", ls=":", label="(5.44) complex tone, E = 0")
    ax.axhline(mu_opt_closed(d, 1), color="b", ls=":", label="(5.45) complex tone, E = 0")
    ax.axhline(single.mu, color="k", ls="--", lw=0.8, label=f"chosen mu = {single.mu:.3g}")
    ax2 = ax.twinx()
    ax2.plot(speeds, po_w, "g-", lw=0.8)
    ax2.set_ylabel("p_o(w) (green)")
    ax.set_xlabel("spin speed (Hz)")
    ax.set_ylabel("gain")
    ax.set_title(f"gain limits over the range, d = {d} (Figs. 6.6, 6.7)", fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    fig.suptitle(f"{ctx.recipe.name}: IAFC convergence with the actual inversion error")
    fig.tight_layout()
    _save(fig, ctx.figures / "afc_dominant_pole.png")
    f = np.geomspace(1.0, 0.5 / dt * 0.99, 400)
    panels = []
    for dd in sorted(GF):
        H = freqresp(GF[dd], f, dt) * np.exp(2j * np.pi * f * dd * dt)[:, None, None]
        panels.append(dict(title=f"d = {dd}: diagonal of G F_R z^d", curves=[(f"ch{i + 1}", H[:, i, i], None) for i in range(4)],
                           ylabel="dB"))
    magnitude_panels(ctx.figures / "afc_inverse_diagonal.png", f, panels[-3:],
                     f"{ctx.recipe.name}: G_ur1 F_R z^d, ideally 1 (Figs. 6.13, 6.14)")


def _chirp(GF, mu: float, d: int, speeds, vmax: float, ramp_s: float, dt: float, ctx):
    """Ch. 5.7 for the chosen d and mu on the ramp 0 -> vmax in ramp_s: Theorem 5's LTI
    approximation (5.65) predicts loop poles within (1 -/+ mu)^(1/T) of the circle, T = pi / eta;
    the printed regressor (5.61) leads the phase by w d / 2 only, so its frozen-time pole (with the
    actual E: the IAFC of (6.19) with advance d / 2) is compared with the law this stage designs
    (advance d from the encoder angle), and the printed law is simulated on the ramp (E = 0)."""
    from ..afc import chirp

    n = int(round(ramp_s / dt))
    w_max = 2 * np.pi * vmax * dt
    eta = w_max / (2 * n)  # w(t) = 2 eta t reaches w_max at the end of the ramp
    lo, hi = chirp.theorem5_rate_bounds(mu, eta, d)
    w = 2 * np.pi * speeds * dt
    p_model = dominant_poles_by_speed(GF, mu, speeds, d / 2, dt)
    p_ideal = np.array([chirp.frozen_pole(mu, d, th) for th in chirp.printed_phase_error(w, d)])
    limit = chirp.frozen_speed_limit(mu, d, dt, vmax)
    bad = np.nonzero(p_model >= 1.0)[0]
    limit_model = float(vmax if bad.size == 0 else speeds[max(bad[0] - 1, 0)])
    e_printed, _ = chirp.simulate(mu, d, eta, n, law="printed")
    e_exact, _ = chirp.simulate(mu, d, eta, n, law="exact")
    k = np.arange(n)
    rates = {f: chirp.homogeneous_rate(mu, d, eta, int(f / vmax * n), 600) for f in (0.1 * vmax, 0.4 * vmax, 0.7 * vmax)}
    ctx.log(f"afc: chirp 0-{vmax:g} Hz in {ramp_s:g} s (eta {eta:.3g} rad/sample^2, T = pi/eta = {np.pi / eta:.3g} samples): "
            f"Theorem 5 (5.65) predicts loop poles in [{lo:.9f}, {hi:.9f}]; the printed law (5.61) measured "
            + ", ".join(f"{r:.4f} at {f:g} Hz" for f, r in rates.items())
            + f"; frozen-stable up to {limit:.0f} Hz (E = 0), {limit_model:.0f} Hz (actual E); the encoder-phase law "
            f"this stage designs has no such limit")
    metrics = {"chirp_eta": eta, "chirp_period_samples": np.pi / eta * (1 if d % 2 == 0 else 2),  # Theorem 5 (a)
               "chirp_theorem5_p_min": lo, "chirp_theorem5_p_max": hi,
               "chirp_printed_speed_limit_hz": limit, "chirp_printed_speed_limit_model_hz": limit_model,
               "chirp_printed_p_max_model": float(p_model.max()),
               # where the simulated printed law's |e| first exceeds the disturbance (-1: never)
               "chirp_printed_divergence_hz": float(k[d + 1:][np.abs(e_printed[d + 1:]) > 1.0][0] / n * vmax)
               if np.any(np.abs(e_printed[d + 1:]) > 1.0) else -1.0,
               "chirp_exact_residual_end": float(np.abs(e_exact[-200:]).max())}
    data = {"chirp_p_printed_frozen_model": p_model, "chirp_p_printed_frozen_ideal": p_ideal,
            "_speed": k / n * vmax, "_e_printed": e_printed, "_e_exact": e_exact, "_rates": rates, "_speeds": speeds}
    return metrics, data


def _chirp_figure(ctx, data, m, mu, d, p_design):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    ax = axes[0]
    sp = data["_speeds"]
    ax.plot(sp, data["chirp_p_printed_frozen_model"], "o-", ms=3, label="printed law (5.61), frozen, actual E")
    ax.plot(sp, data["chirp_p_printed_frozen_ideal"], "--", label="printed law, frozen, E = 0")
    ax.plot(sp, p_design, "g.-", ms=3, label="encoder-phase law (this design), actual E")
    f, r = zip(*sorted(data["_rates"].items()))
    ax.plot(f, r, "kx", ms=8, label="printed law, simulated free response (E = 0)")
    ax.axhspan(m["chirp_theorem5_p_min"], m["chirp_theorem5_p_max"], color="r", alpha=0.4,
               label="Theorem 5 LTI approximation (5.65): all poles")
    ax.axhline(1.0, color="r", lw=0.6)
    ax.annotate(f"Theorem 5: |p| - 1 within +-{m['chirp_theorem5_p_max'] - 1:.1e}", (sp[0], 1.0), xytext=(0, 4),
                textcoords="offset points", fontsize=7, color="r")
    ax.set_xlabel("instantaneous spin frequency (Hz)")
    ax.set_ylabel("per-sample convergence |p|")
    ax.set_title(f"chirp IAFC, d = {d}, mu = {mu:.3g} (ch. 5.7)", fontsize=9)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7)
    ax = axes[1]
    step = max(1, data["_speed"].size // 4000)
    for key, lab in (("_e_printed", "printed regressor e^{-j eta t(t-d)} (5.61)"), ("_e_exact", "exact delayed phase (encoder)")):
        ax.semilogy(data["_speed"][::step], np.maximum(np.abs(data[key][::step]), 1e-12), lw=0.7, label=lab)
    ax.set_ylim(1e-6, 1e3)
    ax.set_xlabel("instantaneous spin frequency (Hz)")
    ax.set_ylabel("|e| / |disturbance|")
    ax.set_title("the adaptive law simulated on the ramp, G F_R = z^-d", fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    fig.suptitle(f"{ctx.recipe.name}: Theorem 5 against the simulated chirp IAFC")
    fig.tight_layout()
    _save(fig, ctx.figures / "afc_chirp.png")


def dominant_pole_ideal(mu: float, d: int) -> float:
    from ..afc.theory import dominant_pole

    return dominant_pole(mu, d, 1)
