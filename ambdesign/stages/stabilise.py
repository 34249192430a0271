"""Stage ``stabilise`` (thesis ch. 2.1, eqs. 6.3/6.4): the LQGi and the gentler lift-off LQGi.

Design sees the identified model and the measured FRD (both from ``identify.h5``).  The safety
gate then checks, before anything is written, the closed loop with the identified model and, as a
labelled truth check, with the high-order plant at every recipe speed (from ``plant.h5``).
The two weight searches are independent and run as two Dask tasks on forked worker processes
(``AMB_WORKERS``, default 2; 1, or a process that is itself a worker, searches in-process): the
same designs either way (:func:`ambdesign.stabilise.search.search_goals`).  Where the lift-off
LQGi would chatter on the touchdown bearings, the contact-constrained search starts from the
lift-off search's own random draws and runs its polishes on the same workers
(:func:`ambdesign.stabilise.search.search_contact`: the same design as serially, bit for bit).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..artefact import System
from ..artefacts import IdentifyArtefact, PlantArtefact, StabiliseArtefact, sweep_frd, truth_label
from ..bench.spindle import INPUT_NAMES, INPUT_UNITS, OUTPUT_NAMES, OUTPUT_UNITS
from ..errors import GateError
from ..gates import GateBook, iso_zone
from ..figures import Drawing, in_background
from ..figures import stabilise as figs
from ..numerics import closed_loop_radius
from ..stabilise import gate as gt
from ..stabilise import handover as ho
from ..stabilise import touchdown as td
from ..stabilise.drift import choose as choose_drift
from ..stabilise.search import (PARAMS, SV_TOL_DB, ZONE_A_STEPS, DesignSet, contact_to_gate, search_contact, search_goals,
                                tune_to_gate, weights)
from .context import StageContext

E_NAMES = [f"e{i}" for i in range(1, 5)]
#: the codes of stabilise.h5's ``lqgi_gains_rule`` / ``liftoff_gains_rule``: how the design's gains were found
GAINS_RULES = ("weights", "gain_tuning", "initial_fit", "initial_fit_tuning")


@dataclass
class _Inputs:
    model: tuple  # identified (A, B, C, D)
    dt: float
    f_frd: np.ndarray
    P_frd: np.ndarray  # (F, 4, 4)
    truths: dict  # labelled truth: name -> (A, B, C, D) at every recipe speed (empty for measured data)
    max_speed_hz: float
    model_at_speed: tuple | None  # identified from the PRBS record at speed (a rig record), or None
    speed_model_hz: float
    initial: object | None = None  # the recipe's levitating controller (control.StateSpace, e -> u), or None
    u_standstill: np.ndarray | None = None  # mean command (V) of the standstill PRBS record (levitated, centred)
    contact: dict | None = None  # the PRBS record on the touchdown bearings (u, y), when plant.h5 has one


def run(ctx: StageContext) -> Path:
    spec = ctx.recipe.stabilise
    inp = _read_inputs(ctx)
    drift = choose_drift(spec.mode_shift_fraction, inp.model, inp.model_at_speed, inp.dt, inp.speed_model_hz,
                         inp.max_speed_hz, frd=(inp.f_frd, inp.P_frd))
    ctx.log(f"mode shift {100 * drift.fraction:.1f} % (rule {drift.rule})" + drift.describe()
            + (f"; the model identified at {inp.speed_model_hz:g} Hz is a design model"
               if drift.takes_model_at_speed and inp.model_at_speed is not None else ""))
    # per mode and whirl direction under rule model_at_speed (drift.shifted_models), else one fraction for all modes;
    # the model at speed under rules model_at_speed and no_flexible_mode (drift.design_models)
    ds = DesignSet(inp.model, inp.dt, inp.f_frd, inp.P_frd, 0.0 if drift.per_mode else drift.fraction,
                   spec.nyquist_phase_max_deg, extra=tuple(drift.design_models(inp.model, inp.model_at_speed, inp.dt)))
    init = _initial(inp)
    # both searches get the initial controller (stable with the model); the lift-off's fits it only above the gate;
    # the LQGi's is held to the MIMO rule too (its worst-direction FRD peak: search's mimo)
    k_init = None if "frd_db" not in init else tuple(np.asarray(M, float) for M in
                                                   (inp.initial.A, inp.initial.B, inp.initial.C, inp.initial.D))
    goals = {name: (g.search.model_copy(update={"gain_tuning_steps": g.search.tuning_steps(name)}), g.bandwidth_min_hz,
                    spec.sensitivity_target_db, k_init, spec.initial_conflict, fit_above, name == "lqgi")
             for name, g, fit_above in (("lqgi", spec.lqgi, None), ("liftoff", spec.liftoff, spec.sensitivity_gate_db))}
    ctx.log("searching LQGi weights: " + ", ".join(f"{k} (bandwidth >= {g[1]:g} Hz)" for k, g in goals.items()))
    chosen, tables, drawn = {}, {}, {}
    for name, (best, cands) in search_goals(ds, goals, log=ctx.log).items():
        if not best.feasible:
            raise GateError(f"stabilise.{name}: no feasible LQGi among the candidates of {best.rounds} search "
                            f"round(s) (best: {best.why}){init.get('refusal', '')}; widen stabilise.{name}.search "
                            f"bounds or check the identified model")
        chosen[name], tables[name], drawn[name] = best, gt.candidate_table(cands), cands
        ctx.log(f"{name}: score {best.score:.2f} dB after {best.rounds} search round(s)"
                + {"gain_tuning": " and the gain tuning", "initial_fit": " and the fit to the initial controller's loop",
                   "initial_fit_tuning": ", the fit to the initial controller's loop and the gain tuning"}.get(best.rule, "")
                + f", FRD per-axis peak "
                f"{best.frd['peak_axis_db']:.2f} dB, bandwidth {best.model[0]['bandwidth_hz']:.1f} Hz")
    _initial_rule(ctx, spec, chosen["lqgi"], init)
    lift = _liftoff(ctx, inp, chosen, ds, drawn["liftoff"])
    # ---- safety gate: identified model and the high-order plant at every speed (truth check) --
    gates = GateBook()
    design = {name: max([c.frd["peak_axis_db"]] + [m["peak_axis_db"] for m in c.model]) for name, c in chosen.items()}
    truth = gt.check_designs({name: c.lqgi.controller for name, c in chosen.items()}, inp.truths, inp.dt, ds.f_dense)
    gate = {name: _gate(ctx, name, c, inp, truth[name], gates, _history(c, design[name], init, name))
            for name, c in chosen.items()}
    _quality_gates(gates, spec, chosen["lqgi"], gate["lqgi"], init)

    # ---- figures: singular values of S and T (model and truth), closed-loop poles, on a worker process
    with _figures(ctx, chosen, inp, ds, spec):  # while the hand-over is chosen
        hand = _handover(ctx, spec, chosen, inp)
    metrics = {**_metrics(spec, chosen["lqgi"], gate, bool(inp.truths)), **drift.metrics(),
               "design_models": len(ds.models), **_search_metrics(chosen, design, init), **hand.metrics(),
               **lift.metrics()}
    return _write(ctx, chosen, tables, metrics, inp.dt, gates)


def _liftoff(ctx: StageContext, inp: _Inputs, chosen: dict, ds: DesignSet, drawn: list | None = None):
    """The lift-off on the touchdown bearings: the lift-off LQGi must not chatter there (the rig-visible contact
    loop figure, kappa or nu by stabilise.liftoff_contact_criterion, :func:`~ambdesign.stabilise.touchdown.choose_liftoff`);
    where it would, it is searched again with that figure as a constraint (:func:`~ambdesign.stabilise.search.search_contact`
    on the weight search's draws ``drawn``, polishes on the workers) and lifts when that design is below 1 and within
    the gate (rule 3); else, where the LQGi's is smaller, the LQGi lifts (rule 1; ``chosen["liftoff"]`` replaced).

    Zone A on the rig's data (issue 14): the design that is to lift -- the lift-off LQGi under
    rule 0 or -1 (no touchdown data: no contact condition), the contact-constrained search's design,
    the lift-off LQGi kept under rule 2 -- has its gains tuned when its design score (sweep FRD and
    every design model) is above stabilise.sensitivity_gate_db (:func:`ambdesign.stabilise.search.tune_to_gate`;
    the contact loop gain kept below 1 where it was), so that the truth gate checks a design the rig's
    data already put in zone A.  ``stabilise.liftoff.search.gain_tuning_steps`` sets its steps (unset:
    :data:`ambdesign.stabilise.search.ZONE_A_STEPS`; 0: off)."""
    spec = ctx.recipe.stabilise
    gate_db, bw = spec.sensitivity_gate_db, spec.liftoff.bandwidth_min_hz
    steps = ZONE_A_STEPS if (n := spec.liftoff.search.gain_tuning_steps) is None else n

    def to_gate(c, admissible=None):
        return tune_to_gate(c, ds, bw, gate_db, steps, log=lambda s: ctx.log(f"liftoff: {s}"), admissible=admissible)

    models = td.contact_models(ctx.recipe.plant, inp.u_standstill, inp.contact, inp.dt, spec.liftoff_contact_model,
                               spec.liftoff_contact_criterion)
    lift = td.choose_liftoff(ctx.recipe.plant, inp.u_standstill, chosen["liftoff"].lqgi.controller,
                             chosen["lqgi"].lqgi.controller, inp.dt, inp.initial, models)
    if lift.rule == 0:  # it lifts cleanly: tuned to the gate only with its contact loop gain kept below 1
        kappa_of = lift.kappa_of
        tuned = to_gate(chosen["liftoff"], admissible=lambda L: kappa_of(L.controller)[0] < 1.0)
        if tuned is not chosen["liftoff"]:
            chosen["liftoff"], lift = tuned, lift.with_liftoff(tuned.lqgi.controller)
    elif lift.rule == -1:  # no touchdown data (file plants): no contact loop gain to keep, tuned to the gate alone
        chosen["liftoff"] = to_gate(chosen["liftoff"])
    if lift.rule in (1, 2):
        ctx.log(f"the lift-off LQGi's contact loop gain is {lift.kappa_liftoff:.3f} (at or above 1): searching it "
                "again with the contact loop gain as a constraint")
        cs = search_contact(ds, spec.liftoff.search, bw, lift.contact_gain, log=lambda s: ctx.log(f"liftoff: {s}"),
                            drawn=drawn)
        cs = contact_to_gate(cs, ds, bw, gate_db, steps, lift.kappa_of, log=lambda s: ctx.log(f"liftoff: {s}"))
        lift = lift.with_search(cs, gate_db)
    if lift.rule == 2:  # nothing below 1 within the gate: the lift-off LQGi kept, tuned to the gate on the rig's data
        tuned = to_gate(chosen["liftoff"])
        if tuned is not chosen["liftoff"]:
            chosen["liftoff"], lift = tuned, lift.with_liftoff(tuned.lqgi.controller)
    if lift.rule == 3:
        chosen["liftoff"] = lift.search.best
    elif lift.use_lqgi:
        chosen["liftoff"] = chosen["lqgi"]
    lift = lift.with_count(chosen["liftoff"])  # the Nyquist criterion's exact count (else unchanged)
    ctx.log(lift.message())
    return lift if lift.other is None else lift.with_other(chosen["liftoff"].lqgi.controller)


def _quality_gates(gates: GateBook, spec, lqgi, gate, init: dict) -> None:
    """The LQGi's quality gates (reported, never blocking): not worse on the measured FRD than the
    initial controller, per axis and in the worst direction (the MIMO rule of
    :func:`ambdesign.stabilise.search.search`), and the sensitivity target."""
    if "frd_db" in init:
        gates.report("lqgi_frd_not_worse_than_initial", lqgi.frd["peak_axis_db"], "<=", init["frd_db"], "dB",
                     "LQGi per-axis sensitivity peak on the measured FRD against that of the initial (levitating) controller "
                     "on the same FRD (quality, not safety: the safety gates above bound the LQGi itself)"
                     + _initial_miss(lqgi, init, spec))
    if lqgi.frd_sv_cap_db is not None:
        gates.report("lqgi_frd_sv_within_limit", lqgi.frd_sv_db, "<=", lqgi.frd_sv_cap_db + SV_TOL_DB, "dB",
                     f"LQGi largest singular value of S on the measured FRD (peak at {lqgi.frd_sv_hz:.0f} Hz) against the "
                     f"limit of the MIMO rule (rule {lqgi.frd_sv_rule}): the larger of the initial controller peak "
                     f"({lqgi.initial_frd_sv_db:.2f} dB) and stabilise.sensitivity_target_db (quality, not safety)")
    gates.report("lqgi_sensitivity_target", gate.peak_db, "<=", spec.sensitivity_target_db, "dB",
                 f"LQGi per-axis sensitivity peak ({gate.case}) within the design target (quality, not safety)")


def _figures(ctx: StageContext, chosen: dict, inp: _Inputs, ds, spec) -> Drawing:
    """Singular values of S and T (model and truth) and the closed-loop poles of the LQGi, curves
    and all, on a worker process (:func:`ambdesign.figures.in_background`); nothing with
    ``--figures off`` (the curves are computed for the figures only)."""
    return in_background(_draw_figures, ctx, chosen, inp, ds, spec) if ctx.figures_on else Drawing()


def _draw_figures(ctx: StageContext, chosen: dict, inp: _Inputs, ds, spec):
    c = chosen["lqgi"]
    K = c.lqgi.controller
    shown = {truth_label(0.0), truth_label(inp.max_speed_hz)}
    plants = {"model": inp.model, **{k: T for k, T in inp.truths.items() if k in shown}}
    points, limit = None, None
    if c.frd_sv_cap_db is not None:  # the MIMO rule: sigma_1(S) on the sweep FRD, the LQGi's and the initial's
        points = [(f"sweep FRD + {lab}: max singular value of S", inp.f_frd, gt.frd_sv_curve(Kc, inp.f_frd, inp.P_frd, inp.dt))
                  for lab, Kc in (("LQGi", K), ("initial controller", inp.initial))]
        limit = (f"MIMO rule: FRD max singular value of S <= {c.frd_sv_cap_db:.2f} dB (rule {c.frd_sv_rule})",
                 c.frd_sv_cap_db)
    figs.sensitivity(ctx.figures / "stabilise_sensitivity.png", ctx.recipe.name, ds.f_dense,
                     gt.sensitivity_curves(plants, K, ds.f_dense, inp.dt), spec.sensitivity_gate_db,
                     spec.sensitivity_target_db, points=points, sv_limit=limit)
    figs.poles(ctx.figures / "stabilise_poles.png",
               gt.closed_loop_poles({f"{k} + LQGi": P for k, P in plants.items()}, K, inp.dt), inp.dt,
               ctx.recipe.name)


def _handover(ctx: StageContext, spec, chosen: dict, inp: _Inputs) -> ho.HandoverChoice:
    """The hand-over duration (:func:`ambdesign.stabilise.handover.choose`): the transient of the
    blend predicted on the identified model from the standstill command u_g, the mean command of
    the standstill PRBS record (the levitated rotor's operating point; the PRBS has zero mean)."""
    try:
        c = ho.choose(inp.model, chosen["liftoff"].lqgi.controller, chosen["lqgi"].lqgi.controller, inp.u_standstill,
                      inp.dt, spec.handover_s, spec.handover_rule, spec.handover_ladder,
                      spec.handover_transient_target_um)
    except (ValueError, np.linalg.LinAlgError) as exc:  # e.g. a singular lift-off integral gain: no prediction
        ctx.log(f"WARNING stabilise.handover: no prediction of the hand-over transient ({exc}); "
                f"stabilise.handover_s {spec.handover_s:g} s is used")
        return ho.HandoverChoice(float(spec.handover_s), float("nan"), spec.handover_transient_target_um, "recipe",
                                 (float(spec.handover_s),), (float("nan"),), np.full(4, np.nan))
    ctx.log(f"hand-over {c.handover_s:g} s (rule {c.rule}): predicted transient {c.predicted_um:.2f} um "
            f"(target {c.target_um:g} um; ladder " + ", ".join(f"{T:g} s {v:.2f} um" for T, v in
                                                              zip(c.ladder_s, c.predicted_ladder_um)) + ")")
    if c.predicted_um > c.target_um:
        ctx.log(f"WARNING stabilise.handover: no hand-over duration up to {c.handover_s:g} s keeps the predicted "
                f"transient ({c.predicted_um:.2f} um) within {c.target_um:g} um; the longest is used")
    return c


def _initial(inp: _Inputs) -> dict:
    """The initial controller's per-axis peak on the measured FRD (rig-visible), when the plant
    artefact has one and it is stable on the identified model; the refusal text names it."""
    if inp.initial is None:
        return {}
    if closed_loop_radius(inp.model, inp.initial) >= 1.0:
        return {"refusal": "; the initial controller is unstable with the identified model"}
    fig = gt.frd_axis_peak(inp.initial, inp.f_frd, inp.P_frd, inp.dt)
    return {"frd_db": fig["peak_axis_db"], "refusal": f"; the initial controller reaches {fig['peak_axis_db']:.2f} dB "
            f"on the FRD (zone {iso_zone(fig['peak_axis_db'])})"}


def _initial_rule(ctx: StageContext, spec, c, init: dict) -> None:
    """Log which start of the LQGi won and why (:func:`ambdesign.stabilise.search.search`) and
    which requirement gave way; under ``stabilise.initial_conflict`` 'refuse', refuse an LQGi worse
    on the FRD than an initial controller that misses the bandwidth goal, saying what to change."""
    if "frd_db" not in init:
        return
    ctx.log(f"lqgi: start rule: {c.start_why}")
    bw_min, bw_init = spec.lqgi.bandwidth_min_hz, c.initial_bandwidth_hz
    if c.relaxed == "bandwidth":
        ctx.log(f"WARNING stabilise.lqgi: bandwidth goal {bw_min:g} Hz relaxed to {c.bandwidth_goal_hz:.2f} Hz, the "
                f"initial controller's (stabilise.initial_conflict 'relax_bandwidth'): the weight search's best at "
                f"{bw_min:g} Hz is {c.weight_search_frd_db:.3f} dB on the FRD against the initial controller's "
                f"{init['frd_db']:.3f} dB; 'keep_bandwidth' keeps the goal")
    elif c.relaxed == "mimo":
        ctx.log(f"WARNING stabilise.lqgi: the MIMO rule is missed: the largest singular value of S on the FRD peaks at "
                f"{c.frd_sv_db:.2f} dB ({c.frd_sv_hz:.0f} Hz), above its limit {c.frd_sv_cap_db:.2f} dB (rule "
                f"{c.frd_sv_rule}; the initial controller's {c.initial_frd_sv_db:.2f} dB): neither the fit to the "
                "initial loop nor the gain tuning held it there")
    elif c.relaxed == "initial" and bw_init < bw_min and spec.initial_conflict == "refuse":
        raise GateError(f"stabilise.lqgi: the initial controller's bandwidth {bw_init:.2f} Hz is below "
                        f"stabilise.lqgi.bandwidth_min_hz {bw_min:g} Hz, and the LQGi scored at {bw_min:g} Hz is worse "
                        f"on the FRD ({c.frd['peak_axis_db']:.3f} dB against {init['frd_db']:.3f} dB); nothing written. "
                        f"Set stabilise.initial_conflict to 'relax_bandwidth' (the LQGi follows the initial loop at its "
                        f"bandwidth) or 'keep_bandwidth' (the goal kept, the LQGi worse on the FRD), or lower "
                        f"stabilise.lqgi.bandwidth_min_hz to {bw_init:.2f}")


def _initial_miss(c, init: dict, spec) -> str:
    """The never-worse gate's reason when it is missed: by how much, and why."""
    miss = c.frd["peak_axis_db"] - init["frd_db"]
    if miss <= 0:
        return ""
    why = (f"stabilise.initial_conflict 'keep_bandwidth': the bandwidth goal {spec.lqgi.bandwidth_min_hz:g} Hz kept "
           f"above the initial controller's {c.initial_bandwidth_hz:.2f} Hz"
           if c.initial_bandwidth_hz < spec.lqgi.bandwidth_min_hz and spec.initial_conflict != "relax_bandwidth"
           else "the LQGi structure does not reproduce the initial controller's loop closely enough (fit relative "
           f"residual {c.fit.rel_residual:.4f})" if c.fit is not None else "no fit to the initial loop ran")
    return f"; MISSED by {miss:.4f} dB: {why}"


def _search_metrics(chosen: dict, design: dict, init: dict) -> dict:
    """The search rule's values: rounds run and design score (worst per-axis peak over the FRD and
    the design models) of each goal, and the initial controller's FRD peak beside the LQGi's."""
    out = {f"{name}_search_rounds": c.rounds for name, c in chosen.items()}
    out.update({f"{name}_design_score_db": v for name, v in design.items()})
    out["lqgi_design_zone"] = "ABCD".index(iso_zone(design["lqgi"]))  # 0 A, 1 B, 2 C, 3 D
    for name, c in chosen.items():  # which rule made the gains, and the tuning's record when it ran
        t = c.tuning
        # 0 the weight search alone, 1 the gain tuning from it, 2 the fit to the initial controller's
        # loop, 3 the gain tuning from that fit (ambdesign.stabilise.search.search)
        out[f"{name}_gains_rule"] = GAINS_RULES.index(c.rule)
        f = getattr(c, "fit", None)
        if f is not None:  # only where the initial controller's loop was fitted (the bench's metrics unchanged)
            out[f"{name}_initial_fit_rel_residual"], out[f"{name}_initial_fit_evals"] = f.rel_residual, f.nfev
        out[f"{name}_weight_search_score_db"] = c.score if t is None else t.weight_search_score
        out[f"{name}_gain_tuning_score_db"] = None if t is None else t.score
        out[f"{name}_gain_tuning_steps"] = None if t is None else t.steps
        out[f"{name}_gain_tuning_accepted_steps"] = None if t is None else t.accepted
        out[f"{name}_gain_tuning_score_evals"] = None if t is None else t.evals
        out[f"{name}_gain_tuning_sqp_evals"] = None if t is None else t.sqp_evals
    out["initial_controller_frd_peak_db"] = init.get("frd_db")
    c = chosen["lqgi"]
    if c.fit is not None:  # the never-worse rule's record, when the initial controller's loop was fitted
        out["lqgi_start_rule"] = int(c.rule in ("initial_fit", "initial_fit_tuning"))  # 0 weight search, 1 fit
        out["lqgi_start_why"] = c.start_why
        out["lqgi_weight_search_frd_peak_db"] = c.weight_search_frd_db
        out["lqgi_initial_fit_frd_peak_db"] = c.fit.frd_peak_db
        out["lqgi_initial_fit_frd_peak_before_cap_db"] = c.fit.frd_peak_before_cap_db
        out["lqgi_initial_fit_cap_evals"] = c.fit.cap_nfev
        if c.fit.frd_sv_db is not None:  # the MIMO rule's sigma_1 peak of the fit, before and after its cap pass
            out["lqgi_initial_fit_frd_sv_db"] = c.fit.frd_sv_db
            out["lqgi_initial_fit_frd_sv_before_cap_db"] = c.fit.frd_sv_before_cap_db
        out["initial_controller_bandwidth_hz"] = c.initial_bandwidth_hz
        out["lqgi_bandwidth_goal_hz"] = c.bandwidth_goal_hz
        # 0 none, 1 bandwidth goal, 2 FRD rule, 3 the MIMO rule
        out["lqgi_relaxed"] = ["", "bandwidth", "initial", "mimo"].index(c.relaxed)
    out["lqgi_frd_not_worse_than_initial"] = (None if "frd_db" not in init
                                              else int(chosen["lqgi"].frd["peak_axis_db"] <= init["frd_db"]))
    if c.frd_sv_cap_db is not None:  # the MIMO rule (search's mimo): which limit, the initial's and the design's peaks
        out["lqgi_frd_sv_rule"] = c.frd_sv_rule
        out["lqgi_frd_sv_limit_db"] = c.frd_sv_cap_db
        out["initial_controller_frd_sv_peak_db"] = c.initial_frd_sv_db
        out["lqgi_frd_sv_peak_db"], out["lqgi_frd_sv_peak_hz"] = c.frd_sv_db, c.frd_sv_hz
        out["lqgi_frd_sv_not_above_limit"] = int(c.frd_sv_db <= c.frd_sv_cap_db + SV_TOL_DB)
    return out


def _history(c, design_db: float, init: dict, name: str) -> str:
    """How the design was found, for a refusal: its design score (dB, worst per-axis peak on the
    FRD and the design models), the search rounds, the gain tuning's scores when it ran, and its
    FRD peak against the initial controller's when that one is not beaten."""
    out = f"design score {design_db:.2f} dB on the FRD and the design models, {c.rounds} search round(s)"
    if getattr(c, "fit", None) is not None:
        out += (f", the LQGi fitted to the initial controller's loop (relative residual {c.fit.rel_residual:.3f})"
                + ("" if c.rule in ("initial_fit", "initial_fit_tuning") else f" not used: {c.start_why}"))
    if c.tuning is not None:
        out += (f", gain tuning {c.tuning.score_start:.2f} -> {c.tuning.score:.2f} dB in {c.tuning.steps} step(s) "
                f"(scores on grids refined at the loop's resonances)" if c.tuning.accepted
                else f", the gain tuning did not improve on {c.tuning.score_start:.2f} dB")
    if name == "lqgi" and "frd_db" in init and c.frd["peak_axis_db"] > init["frd_db"]:
        out += (f"; the {name} cannot beat the initial controller on the FRD ({c.frd['peak_axis_db']:.2f} dB "
                f"against {init['frd_db']:.2f} dB)")
    return out


def _gate(ctx: StageContext, name: str, c, inp: _Inputs, checks: list, gates: GateBook | None = None,
          history: str = "") -> gt.WorstCase:
    """Safety gate of one design: stable with the identified model, then with every truth plant
    (``checks``: :func:`ambdesign.stabilise.gate.check_designs` of the design, on the dense grid)
    and its per-axis sensitivity peak within the gate (on the model/FRD when there is no truth);
    each check recorded in ``gates``; a refusal names the ISO 14839-3 zone reached and how the
    design was found (``history``, :func:`_history`)."""
    gates = GateBook() if gates is None else gates
    limit = ctx.recipe.stabilise.sensitivity_gate_db
    K = c.lqgi.controller
    rho_model = closed_loop_radius(inp.model, K)
    gates.require(f"{name}_stable_model", rho_model, "<", 1.0, "1/sample",
                  f"closed-loop spectral radius of the {name} with the identified model",
                  f"stabilise.{name}: closed loop with the identified model is unstable (rho {rho_model:.5f})")
    for ck in checks:
        gates.require(f"{name}_stable_{ck.case}", ck.rho, "<", 1.0, "1/sample",
                      f"TRUTH check: closed-loop spectral radius of the {name} with the high-order plant {ck.case}",
                      f"stabilise.{name}: unstable with the high-order plant {ck.case} "
                      f"(spectral radius {ck.rho:.5f}{'; ' + history if history else ''}); nothing written")
        gates.require(f"{name}_sensitivity_{ck.case}", ck.fig["peak_axis_db"], "<=", limit, "dB",
                      f"TRUTH check: per-axis output-sensitivity peak of the {name} with {ck.case} at "
                      f"{ck.fig['peak_axis_hz']:.0f} Hz (ISO 14839-3 zone {iso_zone(ck.fig['peak_axis_db'])})",
                      f"stabilise.{name}: per-axis sensitivity peak {ck.fig['peak_axis_db']:.2f} dB at "
                      f"{ck.fig['peak_axis_hz']:.0f} Hz with the high-order plant {ck.case} exceeds the gate "
                      f"{limit:g} dB: ISO 14839-3 zone {iso_zone(ck.fig['peak_axis_db'])} reached{' (' + history + ')' if history else ''}; "
                      f"nothing written")
    if checks:
        w = gt.worst_case(rho_model, checks)
    else:  # measured data only: the design-side figures are all there is
        w = gt.design_worst_case(rho_model, c.model[0], c.frd)
        gates.require(f"{name}_sensitivity_model_frd", w.peak_db, "<=", limit, "dB",
                      f"per-axis output-sensitivity peak of the {name} on the identified model and the FRD "
                      f"(ISO 14839-3 zone {iso_zone(w.peak_db)})",
                      f"stabilise.{name}: per-axis sensitivity peak {w.peak_db:.2f} dB on the model/FRD "
                      f"exceeds the gate {limit:g} dB: ISO 14839-3 zone {iso_zone(w.peak_db)} reached{' (' + history + ')' if history else ''}; nothing written")
    ctx.log(f"{name}: {'truth' if checks else 'model/FRD'} check passed: rho {w.rho:.5f}, per-axis peak "
            f"{w.peak_db:.2f} dB ({w.case}, {w.peak_hz:.0f} Hz)")
    return w


def _metrics(spec, L, gate: dict, truth_checked: bool) -> dict:
    g, lift, model_fig = gate["lqgi"], gate["liftoff"], L.model[0]
    return {
        "spectral_radius_model": g.rho_model,
        "spectral_radius_truth": g.rho,
        "sensitivity_peak_db": g.peak_db,
        "sensitivity_peak_hz": g.peak_hz,
        "sensitivity_peak_sv_db": g.peak_sv_db,
        "sensitivity_bandwidth_hz": g.bandwidth_hz_min,
        "disk_margin_db_min": g.disk_margin_db_min,
        "disk_phase_margin_deg_min": g.disk_phase_margin_deg_min,
        "input_sensitivity_peak_db": g.input_peak_db_max,
        "input_sensitivity_peak_sv_db": g.input_peak_sv_db_max,
        "sensitivity_target_db": spec.sensitivity_target_db,
        "sensitivity_target_met": int(g.peak_db <= spec.sensitivity_target_db),
        "design_sensitivity_peak_frd_db": L.frd["peak_axis_db"],
        "design_sensitivity_peak_model_db": model_fig["peak_axis_db"],
        "design_sensitivity_peak_sv_model_db": model_fig["peak_sv_db"],
        "design_bandwidth_hz": model_fig["bandwidth_hz"],
        "design_disk_margin_db": model_fig["disk_gain_margin_db"],
        "design_disk_phase_margin_deg": model_fig["disk_phase_margin_deg"],
        "design_nyquist_consistency_deg": L.nyquist_deg,
        "liftoff_sensitivity_peak_db": lift.peak_db,
        "liftoff_spectral_radius_truth": lift.rho,
        "liftoff_bandwidth_hz": lift.bandwidth_hz_min,
        "liftoff_disk_margin_db_min": lift.disk_margin_db_min,
        "truth_checked": int(truth_checked),
    }


def _read_inputs(ctx: StageContext) -> _Inputs:
    ident = IdentifyArtefact.read(ctx.input_files["identify"])
    m = ident.model
    plant = PlantArtefact.read(ctx.input_files["plant"])
    ms = ident.model_at_speed
    return _Inputs((m.A, m.B, m.C, m.D), m.dt, *sweep_frd(ident.frd), plant.truth_models(), plant.max_speed_hz,
                   None if ms is None else (ms.A, ms.B, ms.C, ms.D),
                   float(ident.metrics.get("speed_model_hz", float("nan"))) if ms is not None else float("nan"),
                   None if plant.initial is None else plant.initial.to_control(),
                   np.asarray(plant.prbs["u"], float).mean(axis=0), plant.contact or None)


def _write(ctx: StageContext, chosen: dict, tables: dict, metrics: dict, dt: float, gates: GateBook) -> Path:
    art = StabiliseArtefact(metrics=metrics, gates=gates, controller_convention="input e = r - y (um), output u (V)",
                            candidate_columns=PARAMS + ["score", "feasible"])
    for name, c in chosen.items():
        K = c.lqgi.controller
        setattr(art, name, System.from_matrices(K.A, K.B, K.C, K.D, dt, E_NAMES, INPUT_NAMES, OUTPUT_UNITS, INPUT_UNITS))
        setattr(art, f"{name}_gains", {"K0": c.lqgi.K0, "Ki": c.lqgi.Ki, "L0": c.lqgi.L0, "log10_weights": c.lg,
                                        "candidates": tables[name]})
    L = chosen["lqgi"]
    art.weights_json = json.dumps(weights(L.lg))  # real JSON (np.float64 is a float)
    for cfg, sys_, unit in ((1, L.lqgi.maps_r1(), "um"), (2, L.lqgi.maps_r2(), "V")):
        setattr(art, f"G_r{cfg}", System.from_matrices(sys_.A, sys_.B, sys_.C, sys_.D, dt, [f"r{cfg}_{i}" for i in range(1, 5)],
                                                   INPUT_NAMES + OUTPUT_NAMES, [unit] * 4, INPUT_UNITS + OUTPUT_UNITS))
    return art.write(ctx.out_dir, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files)
