"""Stage ``afc`` (thesis ch. 5.5-5.7, 6.2-6.3): the inversion-based AFC of the unbalance.

Design sees the identified model only: G_ur1, or G_ur2 in configuration 2 (``stabilise.h5``),
and the F_R of every delay (``invert.h5``).  For the single tone (spin frequency) and the double
tone (spin and twice spin) it picks d and mu from the closed-loop dominant pole of det(I - G F_R K_IAFC) = 0 over the speed
range (Corollary 4 with the actual E; Theorem 4 / Remark 8 give the E = 0 references), subject to a
gain margin on the numerically found stability limit mu_bar.  Nothing is written unless the chosen
design is stable over the whole range.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import control as ct
import numpy as np

from ..afc.analysis import (AT_SPEED_MODELS, at_speed_loop_model, error_weight, law_gain_limit, loop_radius_at_speed,
                             normalised_mu, theorem3_margin_by_speed)
from ..afc.design import (chirp_analysis, comparison_law_tasks, convergence_curve_tasks, design_iafc, frd_closed_loop,
                          frd_pole_at_speed, pole_at_speed, range_check_tasks)
from ..afc.ideal import ideal_loci
from ..afc.sim import closed_loop, dc_block, dc_block_corner_hz, lqgi_with_r1
from ..afc.theory import mu_max_closed, mu_opt_closed, p_opt_closed
from ..artefact import System
from ..artefacts import AFCArtefact, IdentifyArtefact, InvertArtefact, StabiliseArtefact, metric_or_na, sweep_frd
from ..errors import ArtefactError, GateError
from ..gates import GateBook
from ..figures import afc as fig
from ..figures import Drawing, in_background
from ..recipe import BenchPlant, FEPlant, Recipe
from .context import StageContext

THESIS = {"d": 10, "mu_single": 0.04, "mu_double": 0.02}
#: the tone sets of Fig. 6.3 (harmonics of the spin speed): single tone, and two multi-tone sets
IDEAL_TONES = {"single tone": (1,), "double tone": (1, 2), "triple tone": (1, 2, 3)}


@dataclass
class Inputs:
    stab: StabiliseArtefact
    inv: InvertArtefact
    ident: IdentifyArtefact
    G: ct.StateSpace  # G_ur1 (G_yr1 for objective y), or G_ur2 in configuration 2
    rows: slice  # the outputs of G_r{cfg} that G keeps
    F_R: dict  # d -> System, the inversion filter of each delay
    fr_error: dict  # d -> ||E||_inf of that F_R (invert.h5's metric; NaN where it does not apply)


def _read_inputs(ctx: StageContext) -> Inputs:
    spec = ctx.recipe.afc
    cfg, obj = spec.configuration, spec.objective
    stab = StabiliseArtefact.read(ctx.input_files["stabilise"])
    inv = InvertArtefact.read(ctx.input_files["invert"])
    if inv.configuration != cfg:
        raise ArtefactError(f"afc: {ctx.input_files['invert']} holds the F_R of configuration {inv.configuration}, "
                            f"the recipe asks for afc.configuration {cfg}; re-run `amb invert`")
    ident = IdentifyArtefact.read(ctx.input_files["identify"])
    S = stab.G_r1 if cfg == 1 else stab.G_r2
    rows = slice(0, 4) if obj == "u" else slice(4, 8)
    filters = inv.filters(obj)
    if not filters:
        raise ArtefactError(f"afc: {ctx.input_files['invert']} holds no F_R for objective {obj!r}; re-run `amb invert`")
    return Inputs(stab, inv, ident, ct.ss(S.A, S.B, S.C[rows], S.D[rows], S.dt), rows, filters,
                  {d: float(inv.metrics.get(InvertArtefact.error_metric(d, obj), np.nan)) for d in filters})


def _speed_max(r: Recipe) -> float:
    if r.afc.speed_max_hz is not None:
        return r.afc.speed_max_hz
    return float(max(r.plant.speeds_hz)) if isinstance(r.plant, (BenchPlant, FEPlant)) else 500.0


def run(ctx: StageContext) -> Path:
    t0 = time.perf_counter()
    spec = ctx.recipe.afc
    inp = _read_inputs(ctx)
    dt, vmax = inp.G.dt, _speed_max(ctx.recipe)
    # Fig. 6.3 needs nothing of the design: drawn on a worker process meanwhile (forked now, before
    # the design's threads start)
    ideal = in_background(_ideal_inverse_figure, ctx.figures / "afc_ideal_inverse.png", float(spec.speed_min_hz), vmax,
                          dt, ctx.recipe.name) if ctx.figures_on else Drawing()
    try:
        return _design(ctx, t0, spec, inp, dt, vmax)
    finally:
        ideal.wait()


def _ideal_inverse_figure(path: Path, vmin: float, vmax: float, dt: float, name: str) -> Path:
    """Fig. 6.3: the E = 0 reference, Corollary 3 (:func:`ambdesign.afc.ideal.ideal_loci`)."""
    return fig.ideal_inverse(path, ideal_loci(vmin, vmax, dt, IDEAL_TONES), name)


def _after_choice(spec, inp: Inputs, GF: dict, F_L, dt: float, vmax: float, parts: dict, figures: bool):
    """The tasks that need only the chosen d and mu (``design_iafc``'s ``also``): the comparison laws,
    the chirp analysis, the range checks and, with ``figures``, the convergence figures' curves, in that
    order; ``parts`` receives how to read them back."""

    def also(single):
        d, mu, speeds = single.d, single.mu, single.speeds_hz
        law_tasks, parts["laws"] = comparison_law_tasks(inp.G, mu, speeds, dt, gain_margin=spec.gain_margin, F_L=F_L)
        chk_tasks, parts["checks"] = range_check_tasks(inp.G, inp.F_R[d].to_control(), GF[d], mu, d, speeds, dt)
        cur_tasks, parts["curves"] = convergence_curve_tasks(GF, single, dt) if figures else ([], None)
        parts["n"] = (len(law_tasks), len(law_tasks) + 1 + len(chk_tasks))
        chirp = lambda: chirp_analysis(GF[d], mu, d, speeds, vmax, spec.chirp_ramp_s, dt)  # noqa: E731
        return law_tasks + [chirp] + chk_tasks + cur_tasks

    return also


def _design(ctx: StageContext, t0: float, spec, inp: Inputs, dt: float, vmax: float) -> Path:
    """The design, its checks, the comparison laws, the figures but Fig. 6.3, and afc.h5.

    Everything after the single-tone choice (the double tone, the gain limits at each speed, the checks
    on the model, the comparison laws, the chirp analysis and the figures' curves) needs only the chosen d
    and mu: one parallel batch (:func:`ambdesign.afc.design.design_iafc`'s ``also``; issue 19), each task
    computing what it computed alone before, so afc.h5 is the same; the log keeps its order.  The figures
    are then built here and drawn on forked processes (:func:`ambdesign.figures.deferred`, at most two at
    a time) while the checks at speed and the write go on: no wait for one figure process doing them all."""
    GF = {d: inp.G * F.to_control() for d, F in inp.F_R.items()}
    m, g = inp.ident.model, inp.stab.lqgi_gains
    Kr1 = lqgi_with_r1(g["K0"], g["Ki"], g["L0"], m.A, m.B, m.C, dt)
    F_L = error_weight(spec.error_weight.gains, spec.error_weight.lowpass_hz, dt)  # Remark 4 (None: I_n)
    parts: dict = {}
    also = _after_choice(spec, inp, GF, F_L, dt, vmax, parts, ctx.figures_on)
    # design: d and mu from the dominant pole over the range, every pole of the loop with the model identified
    # at speed inside the unit circle there; safety gate: stable over the whole range
    try:
        des = design_iafc(GF, spec.speed_min_hz, vmax, spec.n_speeds, dt, gain_margin=spec.gain_margin,
                          advance_samples=spec.advance_samples, log=ctx.log, at_speed=_at_speed(ctx, inp, Kr1),
                          also=also)
    except ValueError as exc:
        raise GateError(f"afc: {exc}; nothing written") from exc
    k, c = parts["n"]
    laws, ch, chk = parts["laws"](des.also[:k]), des.also[k], parts["checks"](des.also[k + 1:c])
    ctx.log(des.log_line())
    d, mu, FR = des.d, des.single.mu, inp.F_R[des.d].to_control()
    for line in chk.log_lines(mu, des.speeds_hz):  # checks on the model: below the range, GAFC, Corollaries 4, 5
        ctx.log(line)
    ctx.log(f"afc: Corollary 4 (5.40) margin over {spec.speed_min_hz:g}-{2 * vmax:g} Hz: min {chk.corollary4.min():.4f} "
            f"({'holds' if chk.corollary4.min() > 0 else 'violated'}); Remark 6 ||E||_inf < 1: {_na(inp.fr_error[d], '.4f')}; "
            f"Corollary 5 (5.60): largest |phase| of the diagonal of G F_R z^d {chk.corollary5_deg:.1f} deg")
    ctx.log(f"afc: chosen d = {d} (d1 {des.d1}, d2 {d - des.d1}), mu {mu:.4g} single / {des.double.mu:.4g} double tone; "
            f"worst dominant pole {des.single.p_worst:.5f} / {des.double.p_worst:.5f}, at {vmax:g} Hz {chk.p_max_speed:.5f} "
            f"(thesis: d = 10, mu = 0.04 / 0.02)")
    for line in laws.log_lines():  # Theorem 3: GAFC, pseudo-gradient
        ctx.log(line)
    seconds = time.perf_counter() - t0
    if ctx.figures_on:  # Figs. 5.5, 6.4-6.7, 6.10-6.14, 5.6: built here, drawn on forked processes meanwhile (deferred)
        _convergence_figures(ctx, parts["curves"](des.also[c:]), des, laws)
        fig.chirp(ctx.figures / "afc_chirp.png", ch, des.speeds_hz, des.single.p_by_speed, mu, d, ctx.recipe.name)
    Gv, speed_loop = _speed_loop(ctx, inp, Kr1, des, FR)
    rig = {**_rig_check(ctx, inp, Kr1, des, FR, GF[d], F_L), **speed_loop}
    gates = _gates(spec, des, chk, inp.fr_error[d], vmax, rig)
    ctx.log(ch.log_line(vmax, spec.chirp_ramp_s))
    return _write(ctx, inp, des, chk, rig, ch, Kr1, vmax, seconds, gates, laws, Gv)


def _convergence_figures(ctx: StageContext, curves, des, laws):
    """Figs. 5.5, 6.4-6.7, 6.10 (dominant pole), 6.13, 6.14 (diagonal of G F_R z^d) and 6.10, 6.11
    (IAFC against GAFC), from the convergence curves (:func:`ambdesign.afc.design.convergence_curves`)."""
    fig.dominant_pole(ctx.figures / "afc_dominant_pole.png", curves, des, ctx.recipe.name)
    fig.inverse_diagonal(ctx.figures / "afc_inverse_diagonal.png", curves.f_hz, curves.diagonal, ctx.recipe.name)
    fig.iafc_against_gafc(ctx.figures / "afc_iafc_gafc.png", des, laws, ctx.recipe.name)


def _at_speed(ctx: StageContext, inp: Inputs, Kr1) -> tuple | None:
    """(d -> G_v F_R, v): the loop with the model identified at the speed v of the spinning record,
    for the design's guard (:func:`ambdesign.afc.design.design_iafc`); None without that record."""
    ms = inp.ident.model_at_speed
    if ms is None:
        return None
    Gv = closed_loop(ctx.recipe.afc.configuration, Kr1, (ms.A, ms.B, ms.C, ms.D), inp.rows)
    return {d: Gv * F.to_control() for d, F in inp.F_R.items()}, float(inp.ident.metrics["speed_model_hz"])


def _gates(spec, des, chk, e_norm: float, vmax: float, rig: dict | None = None) -> GateBook:
    """The design's gates as data: the safety gates design_iafc enforced (stable over the range,
    the gain margin on mu_bar, every pole of the loop at speed) and the theory's conditions reported
    beside them.  The comparison laws' Theorem 3 margins are metrics, not gates: the pseudo-gradient
    failing it is the thesis's point (ch. 6.2.1), not a fault of the design."""
    gates = GateBook()
    rng = f"{des.speeds_hz.min():g}-{vmax:g} Hz"
    gates.report("iafc_stable_over_range", des.single.p_worst, "<", 1.0, "1/sample",
                 f"worst dominant pole of det(I - G F_R K_IAFC) over {rng}, single tone, d = {des.d}")
    gates.report("iafc_double_tone_stable", des.double.p_worst, "<", 1.0, "1/sample",
                 f"the same with the double tone (1x and 2x spin) over {rng}")
    mu_bar = next(row[3] for row in des.single.table if row[0] == des.d)
    gates.report("iafc_gain_margin", des.single.mu, "<=", mu_bar / spec.gain_margin * (1 + 1e-12), "",
                 f"chosen mu against mu_bar / {spec.gain_margin:g} (mu_bar: the stability limit over {rng})")
    gates.report("corollary4_margin", float(chk.corollary4.min()), ">", 0.0, "",
                 "Corollary 4 (5.40): the convergence condition with the actual E over the range (theory, reported)")
    if np.isfinite(e_norm):  # not applicable without the norm of the chosen F_R in invert.h5
        gates.report("remark6_error_norm", e_norm, "<", 1.0, "",
                     "Remark 6: ||E||_inf of the chosen F_R below 1 (theory, reported)")
    if rig and "loop_radius_at_speed_model" in rig:
        gates.report("iafc_loop_stable_at_speed_model", rig["loop_radius_at_speed_model"], "<", 1.0, "1/sample",
                     f"every pole of the loop with the model identified at {rig['speed_model_hz']:g} Hz, chosen mu "
                     "(a design constraint, reported)")
    return gates


def _na(v: float, spec: str) -> str:
    """``v`` formatted, or "n/a" when it does not apply (NaN)."""
    return format(v, spec) if np.isfinite(v) else "n/a"


def _rig_check(ctx: StageContext, inp: Inputs, Kr1, des, FR, GF, F_L=None) -> dict:
    """Rig check: the convergence prediction at the speed of the spinning record, with the model
    identified there (the standstill design model has no gyroscopics); {} without that record."""
    if inp.ident.model_at_speed is None:
        return {}
    ms, v = inp.ident.model_at_speed, float(inp.ident.metrics["speed_model_hz"])
    Gv = closed_loop(ctx.recipe.afc.configuration, Kr1, (ms.A, ms.B, ms.C, ms.D), inp.rows)
    pv = pole_at_speed(Gv, FR, des.single.mu, des.d, v, inp.G.dt)
    ctx.log(f"afc: predicted dominant pole at {v:g} Hz with the model identified there: {pv:.5f} "
            f"(standstill model: {pole_at_speed(inp.G, FR, des.single.mu, des.d, v, inp.G.dt):.5f})")
    # Theorem 3 for the GAFC whose Gamma Phi = G_hat^H comes from the standstill model, on the loop at speed
    t3 = float(theorem3_margin_by_speed(Gv, "gafc", [v], inp.G.dt, G_hat=inp.G, F_L=F_L)[0])
    rho = loop_radius_at_speed(Gv * FR, des.single.mu, des.d, v, inp.G.dt)
    ctx.log(f"afc: Theorem 3 for the GAFC at {v:g} Hz with the model identified there: min Re lambda {t3:.3g}; "
            f"every pole of the IAFC loop there: largest {rho:.6f}")
    # the normalised GAFC's gain limit on the whole loop at speed (verify's normalised_gain takes mu_bar / gain_margin
    # where it is below the normalised gain mu / sigma_max(F_L G_k)^2): Gamma Phi from the standstill model, as it runs
    mu_n = normalised_mu(inp.G, des.single.mu, v, F_L)
    mb = law_gain_limit([Gv], "gafc", mu_n, v, inp.G.dt, G_hat=inp.G, F_L=F_L)
    ctx.log(f"afc: normalised GAFC at {v:g} Hz: gain mu / sigma_max^2 = {mu_n:.4g}; every pole of the loop with the model "
            f"identified there inside up to {mb:.4g} ({mb / mu_n:.3g} times it)")
    out = {"speed_model_hz": v, "p_predicted_at_speed_model": pv, "gafc_theorem3_margin_at_speed_model": t3,
           "loop_radius_at_speed_model": rho, "gafc_normalised_mu_at_speed_model": mu_n,
           "gafc_normalised_mu_bar_at_speed_model": metric_or_na(mb)}
    f, Gf = frd_loop(ctx, inp, Kr1)
    if f[0] <= v <= f[-1]:  # the loop's value at the tone from the standstill sweep, with the blocker that runs
        H = dc_block(dc_block_corner_hz(float(ctx.recipe.afc.speed_min_hz)), inp.G.dt)
        pf = frd_pole_at_speed(inp.G, FR, des.single.mu, des.d, v, inp.G.dt, f, Gf, H)
        ctx.log(f"afc: predicted dominant pole at {v:g} Hz with the loop's value there from the sweep FRD "
                f"(and the DC blocker): {pf:.5f}")
        out["p_predicted_frd_at_speed_model"] = pf
    return out


def _speed_loop(ctx: StageContext, inp: Inputs, Kr1, des, FR) -> tuple:
    """(G_ur at speed, metrics): the loop with the model identified at speed that is closest to the
    spinning record near the spin speed (:func:`ambdesign.afc.analysis.at_speed_loop_model`; identify.h5's
    check, :mod:`ambdesign.identify.speed`), which verify's decay prediction at that speed uses, and the
    dominant pole it predicts there with the chosen mu and d; (None, {}) without a model at speed."""
    ident = inp.ident
    if ident.model_at_speed is None:
        return None, {}
    m, v = ident.metrics, float(ident.metrics["speed_model_hz"])
    name, rule = at_speed_loop_model({k: m.get(f"speed_record_error_{k}", np.nan) for k in AT_SPEED_MODELS})
    ms = getattr(ident, name)
    if ms is None:  # an identify.h5 without that system
        name, rule, ms = AT_SPEED_MODELS[0], "no_speed_record_check", ident.model_at_speed
    Gv = closed_loop(ctx.recipe.afc.configuration, Kr1, (ms.A, ms.B, ms.C, ms.D), inp.rows)
    pv = pole_at_speed(Gv, FR, des.single.mu, des.d, v, inp.G.dt)
    rho = loop_radius_at_speed(Gv * FR, des.single.mu, des.d, v, inp.G.dt)  # the design's guard on this loop
    err = float(m.get(f"speed_record_error_{name}", np.nan))
    ctx.log(f"afc: the loop at {v:g} Hz for verify's decay prediction: {name} ({ms.A.shape[0]} states; rule {rule}, "
            f"relative error against the spinning record {_na(err, '.3f')}, the record's scatter "
            f"{_na(float(m.get('speed_record_noise', np.nan)), '.3f')}); predicted dominant pole {pv:.5f}, every pole "
            f"of the IAFC loop inside {rho:.6f}")
    # numbers only (afc.h5 holds no text metric): 1 = the full ARX realisation, 1 = chosen by the record check
    return Gv, {"at_speed_loop_full_realisation": int(name == "arx_realisation_at_speed"),
                "at_speed_loop_from_record_check": int(rule == "closest_to_speed_record"),
                "at_speed_loop_states": int(ms.A.shape[0]),
                "at_speed_loop_record_error": metric_or_na(err),
                "at_speed_record_noise": metric_or_na(float(m.get("speed_record_noise", np.nan))),
                "p_predicted_at_speed_loop": pv, "loop_radius_at_speed_loop": rho}


def frd_loop(ctx: StageContext, inp: Inputs, Kr1) -> tuple[np.ndarray, np.ndarray]:
    """(freq_hz (F,), (F, 4, 4)): the loop the AFC drives (G_ur{cfg}, or G_yr{cfg} for objective y)
    from identify.h5's sweep FRD and the LQGi by exact algebra (:func:`ambdesign.afc.design.frd_closed_loop`)."""
    f, P = sweep_frd(inp.ident.frd)
    spec = ctx.recipe.afc
    return f, frd_closed_loop(P, Kr1, spec.configuration, spec.objective, f_hz=f)


def _metrics(spec, inp: Inputs, des, chk, ch, vmax: float, laws) -> dict:
    """The design's metrics (on-disk names unchanged)."""
    d, c4 = des.d, chk.corollary4
    return {
        "delay": d, "d1": des.d1, "d2": d - des.d1, "mu": des.single.mu, "mu_double": des.double.mu,
        "mu_max_numeric": des.mu_bar,
        # real sines: m real tones with mu behave like m complex tones with mu (see afc.analysis)
        "mu_max_theory": mu_max_closed(d, 1), "mu_opt_theory": mu_opt_closed(d, 1), "p_opt_theory": p_opt_closed(d),
        "mu_max_theory_double": mu_max_closed(d, 2), "mu_opt_theory_double": mu_opt_closed(d, 2),
        "p_worst_predicted": des.single.p_worst, "p_worst_predicted_double": des.double.p_worst,
        "p_at_max_speed": chk.p_max_speed, "engage_speed_hz": chk.engage_hz, "p_below_range_max": float(chk.p_low.max()),
        "gafc_same_mu_p_max": float(chk.p_gafc.max()), "gafc_same_mu_stable": int(chk.p_gafc.max() < 1.0),
        "corollary4_margin_min": float(c4.min()), "corollary4_holds": int(c4.min() > 0),
        "corollary5_max_phase_deg": chk.corollary5_deg, "corollary5_holds": int(chk.corollary5_deg < 90.0),
        "speed_max_hz": vmax, "speed_min_hz": spec.speed_min_hz, "fr_hinf_error_chosen": metric_or_na(inp.fr_error[d]),
        "gain_margin": spec.gain_margin,
        "objective_y": int(spec.objective == "y"), "configuration": spec.configuration,
        "thesis_delay": THESIS["d"], "thesis_mu_single": THESIS["mu_single"], "thesis_mu_double": THESIS["mu_double"],
        # ch. 5.7, Theorem 5
        "chirp_eta": ch.eta, "chirp_period_samples": ch.period_samples,
        "chirp_theorem5_p_min": ch.p_min, "chirp_theorem5_p_max": ch.p_max,
        "chirp_printed_speed_limit_hz": ch.speed_limit_hz, "chirp_printed_speed_limit_model_hz": ch.speed_limit_model_hz,
        "chirp_printed_p_max_model": float(ch.p_model.max()),
        # where the simulated printed law's |e| first exceeds the disturbance (not applicable: never)
        "chirp_printed_divergence_hz": metric_or_na(ch.divergence_hz),
        "chirp_exact_residual_end": ch.exact_residual_end,
        # the corner of the DC blocker the IAFC adapts through (the start-up kick; rule: 1/20 of the lowest
        # design speed, ambdesign.afc.sim.dc_block_corner_hz); verify and the deployed code read it here
        "iafc_dc_block_hz": dc_block_corner_hz(float(spec.speed_min_hz)),
        **_comparison_metrics(spec, laws),
    }


def _comparison_metrics(spec, laws) -> dict:
    """The comparison laws' metrics (issue 18) and Remark 4's F_L as verify rebuilds it."""
    w, out = spec.error_weight, {}
    for key, c in (("gafc", laws.gafc), ("gafc_double", laws.gafc_double)):
        out[f"{key}_mu"] = metric_or_na(c.mu if c else np.nan)
        out[f"{key}_mu_bar"] = metric_or_na(c.table[0][3] if c else np.nan)
        out[f"{key}_p_worst"] = metric_or_na(c.p_worst if c else np.nan)
        out[f"{key}_p_best"] = metric_or_na(float(c.p_by_speed.min()) if c else np.nan)
    out.update({"gafc_theorem3_margin_min": float(laws.theorem3_gafc.min()),
                "pseudo_gradient_theorem3_margin_min": float(laws.theorem3_pseudo_gradient.min()),
                "pseudo_gradient_theorem3_holds": int(laws.theorem3_pseudo_gradient.min() > 0),
                "pseudo_gradient_same_mu_p_max": float(laws.p_pseudo_gradient.max()),
                "error_weight_identity": int(w.identity),
                "error_weight_lowpass_hz": metric_or_na(np.nan if w.lowpass_hz is None else w.lowpass_hz)})
    out.update({f"error_weight_gain_{i + 1}": float(x) for i, x in enumerate(w.gains)})
    return out


def _write(ctx: StageContext, inp: Inputs, des, chk, rig: dict, ch, Kr1, vmax: float, seconds: float,
           gates: GateBook, laws, Gv=None) -> Path:
    """afc.h5: the chosen F_R, the LQGi with its r1 input, G_ur{cfg}, the design over the range."""
    spec = ctx.recipe.afc
    cfg, obj, G, dt = spec.configuration, spec.objective, inp.G, inp.G.dt
    metrics = dict(_metrics(spec, inp, des, chk, ch, vmax, laws), design_seconds=seconds, **rig)
    table = np.array([[row[0], row[1], row[2], row[3]] for row in des.single.table], float)
    curves = {
        "speeds_hz": des.speeds_hz, "p_by_speed": des.single.p_by_speed, "p_by_speed_double": des.double.p_by_speed,
        "mu_bar_by_speed": np.where(np.isfinite(des.mu_bar_w), des.mu_bar_w, np.nan), "mu_opt_by_speed": des.mu_opt_w,
        "p_opt_by_speed": des.p_opt_w, "speeds_below_range_hz": chk.low_hz, "p_below_range": chk.p_low,
        "p_gafc_same_mu": chk.p_gafc, "table": np.where(np.isfinite(table), table, np.nan),
        "table_columns": np.array(["d", "mu", "p_worst", "mu_bar"], dtype="S"),
        "chirp_p_printed_frozen_model": ch.p_model, "chirp_p_printed_frozen_ideal": ch.p_ideal,
        # issue 18: the comparison laws over the range (Figs. 6.10/6.11 bottom), Theorem 3's margins
        "theorem3_gafc_by_speed": laws.theorem3_gafc, "theorem3_pseudo_gradient_by_speed": laws.theorem3_pseudo_gradient,
        "p_pseudo_gradient_same_mu": laws.p_pseudo_gradient,
    }
    for key, c in (("p_gafc_by_speed", laws.gafc), ("p_gafc_by_speed_double", laws.gafc_double)):
        if c is not None:
            curves[key] = c.p_by_speed
    # the loop from the sweep FRD (rig-visible): verify's decay gate predicts from its value at the tone
    f_frd, G_frd = frd_loop(ctx, inp, Kr1)
    curves.update({"frd_hz": f_frd, "G_frd_re": G_frd.real, "G_frd_im": G_frd.imag})
    art = AFCArtefact(
        metrics=metrics, gates=gates, curves=curves, configuration=cfg, objective=obj,
        law="IAFC (6.17, 6.18), regressors from the encoder angle", F_R=inp.F_R[des.d],
        lqgi_r1=System.from_matrices(Kr1.A, Kr1.B, Kr1.C, Kr1.D, dt, [f"e{i}" for i in range(1, 5)] +
                                     [f"r1_{i}" for i in range(1, 5)], [f"u{i}" for i in range(1, 5)]),
        G_ur={cfg: System.from_matrices(G.A, G.B, G.C, G.D, dt, [f"r{cfg}_{i}" for i in range(1, 5)],
                                        [f"{obj}{i}" for i in range(1, 5)])},  # G_yr1 for objective y, in G_ur[1]
        G_ur_at_speed=None if Gv is None else System.from_matrices(Gv.A, Gv.B, Gv.C, Gv.D, dt,
                                                                   [f"r{cfg}_{i}" for i in range(1, 5)],
                                                                   [f"{obj}{i}" for i in range(1, 5)]))
    return art.write(ctx.out_dir, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files)
