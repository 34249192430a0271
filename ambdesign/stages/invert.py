"""Stage ``invert`` (thesis ch. 5.5, 6.3, eqs. 5.36-5.38, Figs. 6.8/6.9): plant-inversion
filters F_R with a delay for the closed loops of ``stabilise.h5``, configuration 1 (G_ur1, the
AFC signal at the LQGi integrators) and configuration 2 (G_ur2, at the plant input), in H-infinity
and in H2, for every delay of the recipe.

Every H-infinity solution carries its certificate: the largest gamma the synthesis proved
infeasible, the Nevanlinna-Pick lower bound (independent of the synthesis), the exact norm
(AB13DD) and a dense-grid recheck.  The H2 solution is the exact optimum of its (regularised)
problem.  Zeros of G on the unit circle (configuration 2: the integral action makes
G_ur2(1) = 0) make E(1) = M(1) for every stable F, so with M = 1 ||E||_inf >= 1 and no optimal
H-infinity filter exists; the stage reports this floor instead of a filter.  With
``invert.reference: highpass`` configuration 2 matches a DC blocker M (M(1) = 0) instead, and
its filters are designed and written.

Design sees the identified model only (G_ur1/G_ur2 are built from it).  Written: the F_R of the
recipe's configuration and method for every delay (the AFC stage chooses among them).

The independent syntheses (every configuration and delay, H-infinity and H2; the two DOBC
estimators; the safety gate's radii per plant) run on the forked worker processes
(``AMB_WORKERS``, :func:`ambdesign.runtime.run_independent`) with the same results as one after
the other; their wall-clock seconds are timing metrics (``*_seconds``), outside the content
digest, so a re-run with the same results leaves afc and verify up to date.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import control as ct
import numpy as np

from ..artefact import System
from ..artefacts import (DetectArtefact, IdentifyArtefact, InvertArtefact, PlantArtefact, StabiliseArtefact,
                         metric_or_na, truth_label)
from ..figures import Drawing, in_background
from ..figures import invert as fig
from ..invert import dobc as db
from ..invert import weights as wt
from ..invert.design import TABLE_COLUMNS, InversionOptions, design_inversions, run_syntheses
from ..invert.frequency import config_errors
from ..gates import GateBook
from ..numerics import spectral_radius
from .context import StageContext


@dataclass
class Inputs:
    stab: StabiliseArtefact
    ident: IdentifyArtefact
    det: DetectArtefact
    plant: PlantArtefact


@dataclass
class DOBCResult:
    designs: dict  # "q0" | "bank" -> DOBC
    assessed: dict  # "q0" | "bank" -> DOBCAssessment
    worst: dict  # plant name -> worst frozen-alpha spectral radius of the chosen design
    n_alphas: int
    n_obs: int
    seconds: float
    rule: db.BroadbandRule | None = None  # the broadband weights' corners (None: tones)
    prediction: db.DisturbanceMap | None = None  # eq. 4.17 on the model, for a written DOBC
    choice: wt.WeightChoice | None = None  # invert.dobc.weights auto: the rule's outcome
    refused: str = ""  # why the DOBC was not designed (a failed synthesis, no weights passing the rule)
    speed_max_hz: float = 0.0  # the speed schedule: the written filter is valid from standstill up to here (Hz)
    identified_hz: tuple = (0.0,)  # the speeds with an identified model (standstill, the model at speed's)

    @property
    def unavailable_above_hz(self) -> float | None:
        """The speed above which the DOBC is declared unavailable (None: it is valid at every
        identified speed)."""
        return None if self.speed_max_hz >= max(self.identified_hz) else self.speed_max_hz

    @property
    def failed(self) -> dict:
        return {k: v for k, v in self.worst.items() if v >= 1}

    @property
    def withheld(self) -> bool:
        return bool(self.refused) or bool(self.failed)


def _read_inputs(ctx: StageContext) -> Inputs:
    f = ctx.input_files
    return Inputs(stab=StabiliseArtefact.read(f["stabilise"]), ident=IdentifyArtefact.read(f["identify"]),
                  det=DetectArtefact.read(f["detect"]), plant=PlantArtefact.read(f["plant"]))


def _inversion_plants(stab: StabiliseArtefact, objective: str) -> dict:
    """config -> (A, B, C, D, dt) of G_ur1, G_ur2 and, for objective y, G_yr1 (called 3 here)."""
    cases = [(1, stab.G_r1, slice(0, 4)), (2, stab.G_r2, slice(0, 4))] + \
        ([(3, stab.G_r1, slice(4, 8))] if objective == "y" else [])
    return {cfg: (S.A, S.B, S.C[o], S.D[o], S.dt) for cfg, S, o in cases}


def run(ctx: StageContext) -> Path:
    t_all = time.perf_counter()
    spec = ctx.recipe.invert
    inp = _read_inputs(ctx)
    # design: F_R for every configuration and delay, on the identified model (G_ur1/G_ur2 come from it)
    design = design_inversions(_inversion_plants(inp.stab, ctx.recipe.afc.objective), spec.delays,
                               InversionOptions.of(spec), log=ctx.log)
    cfg, meth = spec.configuration, spec.method
    chosen = {d: design.filters.get((cfg, meth, d)) for d in spec.delays}
    # safety gates: a stable F_R at some delay, and every F_R written stable
    gates = GateBook()
    gates.require("F_R_found", sum(F is not None for F in chosen.values()), ">=", 1, "delays",
                  f"delays with a stable F_R for configuration {cfg} ({meth})",
                  f"invert: no stable F_R for configuration {cfg} with {meth} at any delay {spec.delays} "
                  f"({design.rows[(cfg, spec.delays[0])].get('hinf_note', '')}); nothing written")
    for d, F in chosen.items():
        if F is not None:
            gates.require(f"F_R_d{d}_stable", spectral_radius(F.A), "<", 1.0, "1/sample",
                          f"spectral radius of the inversion filter F_R for d = {d}",
                          f"invert: F_R for d = {d} is unstable; nothing written")
    with _figures(ctx, design, inp.stab, spec.delays):  # drawn on a worker process while the DOBC is designed
        dobc = _dobc(ctx, inp)
    if dobc.choice is not None:
        gates.report("dobc_weights_found", int(dobc.choice.chosen is not None), ">=", 1, "settings",
                     f"invert.dobc.weights auto: a weight setting of the {len(dobc.choice.trials)} tried passes the "
                     "frozen-alpha gate on the model, the model at speed and the FRD-residual uncertainty set (a failure "
                     "withholds the DOBC)")
    if dobc.refused and (dobc.choice is None or dobc.choice.chosen is not None):
        gates.report("dobc_synthesis", 0, ">=", 1, "designs", "the DOBC estimator synthesis succeeded (a failure "
                     "withholds the DOBC)")
    _predicted_gate(ctx, gates, dobc)
    for plant, rho in dobc.worst.items():  # the DOBC's own gate: a failure withholds it, F_R is still written
        gates.report(f"dobc_frozen_alpha_{plant}", rho, "<", 1.0, "1/sample",
                     f"DOBC safety gate: worst spectral radius of LQGi + DOBC with {plant} over {dobc.n_alphas} frozen "
                     "alpha (a failure withholds the DOBC)")
    return _write(ctx, design, chosen, dobc, time.perf_counter() - t_all, gates)


def _predicted_gate(ctx: StageContext, gates: GateBook, dobc: DOBCResult) -> None:
    """A written ``tones`` DOBC whose own prediction (eq. 4.17 on the model, the worst channel at
    the design tones) is below ``invert.dobc.required_db`` (which no dobc scenario's
    ``reduction_min_db`` may exceed): a failed quality gate and a warning saying why, at design
    time (the DOBC is still written: it is stable on every check and reduces what it predicts)."""
    spec = ctx.recipe.invert.dobc
    req = spec.required_db
    if req is None or dobc.prediction is None or spec.weighting != "tones":
        return
    pred = float(min(dobc.prediction.at_tones_db.values()))
    g = gates.report("dobc_predicted_meets_verify", pred, ">=", req, "dB",
                     "the DOBC's predicted tone reduction (eq. 4.17 on the model, worst channel and tone) against the "
                     "reduction it is designed for (invert.dobc.required_db; the dobc scenarios ask at most that)")
    if g.passed:
        return
    why = ""
    ch = dobc.choice
    if ch is not None:
        stronger = [t for t in ch.trials if not t.passed and t.predicted_db > pred]
        why = (f"; {len(stronger)} settings predicting more were refused ("
               + _refusals(stronger) + ")" if stronger else "; no setting of the family predicts more")
        if ch.noise_limit_db:
            why += ("; with white residual noise (rho) the estimator's least-squares limit in E_0's weakest direction is "
                    + ", ".join(f"{f:g} Hz {v:.1f} dB" for f, v in ch.noise_limit_db.items()))
    ctx.log(f"WARNING invert.dobc: the DOBC predicts {pred:.2f} dB at the tones, below the {req:g} dB it is designed for "
            f"(invert.dobc.required_db, what the dobc scenarios may ask): it cannot meet them{why}")


def _refusals(trials) -> str:
    """:meth:`ambdesign.invert.weights.WeightChoice.refusal_summary` of ``trials`` (without its prefix)."""
    return wt.WeightChoice("", 0.0, "", float("nan"), list(trials)).refusal_summary().removeprefix("refused: ")


def _dobc(ctx: StageContext, inp: Inputs) -> DOBCResult:
    """The DOBC of ch. 4 (see :mod:`ambdesign.invert.dobc`): both estimators designed, the recipe's
    one written.  Safety gate: the LQGi + DOBC loop stable for every frozen alpha in {0, 1}^4 and on
    the alpha grid, with the identified model, the model identified at speed (when the plant stage
    recorded one) and (labelled truth check) the high-order plant at standstill and at the largest
    speed; otherwise the DOBC is not written (the inversion filters,
    independent of it, still are) and ``dobc_available`` = 0 says why.  A written DOBC comes with
    its predicted disturbance map (eq. 4.17 on the identified model).

    With ``invert.dobc.weights: auto`` the weights come from the rule of
    :mod:`ambdesign.invert.weights` (rig-visible data only: the model, the model at speed, the FRD
    residual); when no setting passes it, or the recipe's estimator cannot be synthesised
    (``ValueError``: no admissible gamma, an unstable H2 estimator), the DOBC is withheld with the
    reason, as for a failed safety gate (the stage exits 0 with the inversion filters written; the
    dobc scenarios of verify then fail, exit 1)."""
    spec = ctx.recipe.invert.dobc
    A, K = inp.ident.model.A, inp.stab.lqgi.to_control()
    alphas = db.frozen_alphas(spec.alpha_grid)
    plants = _dobc_plants(inp)
    speeds = _plant_speeds(inp, plants)
    synth, assess = _estimator_makers(inp, spec, plants, K)
    t0 = time.perf_counter()
    W, Wu, rule, pre, choice = _dobc_weights(ctx, inp, plants, K, partial(synth[spec.estimator],
                                                                          predict=wt.PREDICTED_GAMMA), alphas)
    identified = tuple(sorted({speeds[k] for k in ("model", "model_at_speed") if k in plants}))
    if W is None:
        return DOBCResult({}, {}, {}, len(alphas), A.shape[0], time.perf_counter() - t0, choice=choice,
                          refused=choice.refusal, identified_hz=identified)
    top = 0.0 if choice is not None and choice.standstill_only else max(identified)
    plants = _in_schedule(plants, speeds, top)  # the safety gate at the speeds the filter is declared valid at
    assess = _estimator_makers(inp, spec, plants, K)[1]
    designs, assessed, refused, worst = _synthesise(ctx, synth, W, Wu, pre, assess, (plants, K, alphas))
    _log_assessed(ctx, spec, designs, assessed)
    if refused:
        ctx.log(f"WARNING {refused}; the DOBC is not written (verify's dobc scenarios will refuse to run)")
        return DOBCResult(designs, assessed, {}, len(alphas), A.shape[0], time.perf_counter() - t0, rule, choice=choice,
                          refused=refused, speed_max_hz=top, identified_hz=identified)
    res = DOBCResult(designs, assessed, worst or _worst_radius(plants, K, designs[spec.estimator], alphas), len(alphas),
                     A.shape[0], 0.0, rule, choice=choice, speed_max_hz=top, identified_hz=identified)
    res.seconds = time.perf_counter() - t0
    if not _safe(ctx, res, spec):
        return res
    if res.unavailable_above_hz is not None:
        _warn_schedule(ctx, res, choice, max(identified))
    res.prediction = db.predicted_map(designs[spec.estimator], plants["model"], K, spec.tones_hz, spec.band_hz,
                                      frd=(inp.ident.frd["freq_hz"], inp.ident.frd["P_re"] + 1j * inp.ident.frd["P_im"]))
    _dobc_figures(ctx, res, spec)
    return res


def _log_assessed(ctx: StageContext, spec, designs: dict, assessed: dict) -> None:
    """One log line per synthesised estimator: its cost, tone error, nuisance and alpha = 1 radii."""
    for k, a in assessed.items():
        ctx.log(f"dobc {k}: {spec.norm} cost {designs[k].gamma:.3f}, |1 - G_ii| at {spec.tones_hz} Hz "
                f"{a.error_db_target_at_tones:.1f} dB (worst), nuisance {a.error_db_nuisance:.1f} dB in band; alpha = 1 loop rho "
                + ", ".join(f"{p} {v:.6f}" for p, v in a.rho_alpha1.items()))


def _warn_schedule(ctx: StageContext, res: DOBCResult, choice, top_identified_hz: float) -> None:
    """The log's WARNING when the speed schedule stops the DOBC at standstill, and why."""
    why = (f"the best setting passing the checks on the model identified at {top_identified_hz:g} Hz predicts "
           f"{choice.valid_at_speed_db:.2f} dB, below required_db" if np.isfinite(choice.valid_at_speed_db) else
           f"no weight setting passes the checks on the model identified at {top_identified_hz:g} Hz")
    ctx.log(f"WARNING invert.dobc: speed schedule {SCHEDULE_RULE}: the DOBC is written for standstill and declared "
            f"unavailable above {res.unavailable_above_hz:g} Hz: {why} ({choice.at_speed_refusal})")


def _estimator_makers(inp: Inputs, spec, plants: dict, K):
    """(estimator -> (W, W_u) -> DOBC design, design -> its assessment), closures over plain values
    (not ``inp``, not the recipe view: they are pickled to the worker processes); a design's
    ``predict`` is :func:`ambdesign.invert.dobc.hinf_estimator`'s."""
    m = inp.ident.model
    A, B, C, dt, L0 = m.A, m.B, m.C, m.dt, inp.stab.lqgi_gains["L0"]
    residuals = [R.to_control() for R in inp.det.residual.values()]
    rho, red, norm, tones, band = spec.rho, spec.reduce_tolerance, spec.norm, list(spec.tones_hz), tuple(spec.band_hz)
    synth = {"q0": lambda W, Wu, predict=False, noise="residual": db.design_q0(A, B, C, L0, dt, W, Wu, rho, red, norm,
                                                                                predict, noise),
             "bank": lambda W, Wu, predict=False: db.design_bank(A, B, C, dt, residuals, W, Wu, rho, red, norm, predict)}
    return synth, lambda dd: db.assess(dd, A, B, C, dt, tones, band, plants, K)


def _worst_radius(plants: dict, K, dobc, alphas) -> dict:
    """:func:`ambdesign.invert.dobc.worst_frozen_radius` plant by plant, as independent tasks on
    the worker processes, the largest plants first (the same numbers as all at once)."""
    tasks, costs = _radius_tasks(plants, K, dobc, alphas)
    return {k: v for d in run_syntheses(tasks, costs) for k, v in d.items()}


def _radius_tasks(plants: dict, K, dobc, alphas) -> tuple[list, list]:
    """:func:`_worst_radius`'s tasks (one per plant) and their relative costs (the plant's order cubed)."""
    return ([(db.worst_frozen_radius, ({k: P}, K, dobc, alphas)) for k, P in plants.items()],
            [float(P[0].shape[0]) ** 3 for P in plants.values()])


def _safe(ctx: StageContext, res: DOBCResult, spec) -> bool:
    """The safety gate's verdict, logged: an unsafe DOBC is not written (it is an add-on: the
    inversion filters still are)."""
    if res.failed:
        ctx.log(f"WARNING invert.dobc: the LQGi + DOBC ({spec.estimator}) loop is unstable for a frozen alpha with "
                f"{_why(res)}; the DOBC is not written (verify's dobc scenarios will refuse to run)")
        return False
    ctx.log(f"dobc {spec.estimator}: stable for all {res.n_alphas} frozen alphas on " + ", ".join(
        f"{k} (rho {v:.6f})" for k, v in res.worst.items()))
    return True


def _synthesise(ctx: StageContext, synth: dict, W, Wu, pre: dict, assess, gate: tuple) -> tuple[dict, dict, str, dict]:
    """Both estimators (q0 and the bank's) with the weights, each designed and assessed as an
    independent task on the worker processes (:func:`ambdesign.runtime.run_independent`; the same
    designs as one after the other); a failed synthesis (no admissible gamma, an unstable H2
    estimator) leaves that estimator out, and for the recipe's estimator gives the reason the
    DOBC is withheld.

    When the weight rule already designed the recipe's estimator (``pre``), its safety gate
    (:func:`_worst_radius` on ``gate`` = (plants, K, alphas)) runs in the same tasks, beside the
    other estimator's synthesis, and its radii are returned (else {}: the stage runs the gate
    after, on the design made here).  The same tasks, shared out by cost
    (:func:`ambdesign.invert.design.run_syntheses`), so the same numbers: on the bench the bank's
    synthesis and assessment, the longest task, no longer runs alone with the other core idle
    before the gate's."""
    spec = ctx.recipe.invert.dobc
    keys = ("q0", "bank")
    tasks = [(_estimator, ((lambda W, Wu, d=pre[k]: d) if k in pre else synth[k], W, Wu, assess)) for k in keys]
    radii, costs = _radius_tasks(gate[0], gate[1], pre[spec.estimator], gate[2]) if spec.estimator in pre else ([], [])
    # a synthesis costs more than its assessment and the gate's radii together (bench, cProfile: 5.5 against 1.6 + 2.7 s)
    top = 2.0 * sum(costs) + 1.0
    done = run_syntheses(tasks + radii, [0.5 * top if k in pre else top for k in keys] + costs)
    worst = {k: v for d in done[len(keys):] for k, v in d.items()}
    designs, assessed, refused = {}, {}, ""
    for k, (dd, a, err) in zip(keys, done[:len(keys)]):
        if dd is not None:
            designs[k], assessed[k] = dd, a
            continue
        if k == spec.estimator:
            refused = (f"invert.dobc: the {k} estimator synthesis failed ({err}); change invert.dobc's weights "
                       "(peak, fu_hz, wu) or norm, or the estimator")
        ctx.log(f"WARNING invert.dobc: {k} estimator synthesis failed ({err})")
    return designs, assessed, refused, worst


def _estimator(synth, W, Wu, assess) -> tuple:
    """One estimator as a task: (design, its assessment, "") or (None, None, why its synthesis failed)."""
    try:
        dd = synth(W, Wu)
    except ValueError as exc:
        return None, None, str(exc)
    return dd, assess(dd), ""


def _dobc_weights(ctx: StageContext, inp: Inputs, plants: dict, K, synth, alphas):
    """The estimator weights (W, W_u, broadband rule, pre-designed estimators, the auto rule's
    choice): the recipe's, or with ``weights: auto`` (issue 14) the strongest setting passing the
    frozen-alpha gate on rig-visible data (:func:`ambdesign.invert.weights.choose`); W is None
    when no setting passes (``choice.refusal`` says why and what to change)."""
    spec = ctx.recipe.invert.dobc
    A, dt = inp.ident.model.A, inp.ident.model.dt
    if spec.weights != "auto":
        return (*db.dobc_weights(spec, A, dt), {}, None)
    rig = {k: plants[k] for k in ("model", "model_at_speed") if k in plants}
    frd = (inp.ident.frd["freq_hz"], inp.ident.frd["P_re"] + 1j * inp.ident.frd["P_im"])
    choice = wt.choose(spec, rig, K, frd, dt, synth, alphas, log=ctx.log, required_db=spec.required_db,
                       L0=inp.stab.lqgi_gains["L0"])
    if choice.chosen is None:
        choice.refusal = (f"invert.dobc.weights auto: none of the {len(choice.trials)} weight settings passes the frozen-alpha "
                          "gate on the model, the model at speed and the FRD-residual uncertainty set (first refusal: "
                          f"{choice.trials[0].candidate.label()}: {choice.trials[0].reason}; last: "
                          f"{choice.trials[-1].candidate.label()}: {choice.trials[-1].reason}; {choice.refusal_summary()}); "
                          "add weaker settings to invert.dobc.auto_peaks / auto_fu_fractions, or improve the LQGi's robustness "
                          "(stabilise); where the model at speed's relative error at a tone is 1 or more, the DOBC inverts at "
                          "that tone a model the spinning plant is not close to (issue 14, zoo-s0-000)")
        ctx.log(f"WARNING {choice.refusal}; the DOBC is not written")
        return None, None, None, {}, choice
    W, Wu, rule = choice.weights
    ctx.log(f"dobc weights by rule ({choice.rule}): {choice.chosen.label()}, predicted {choice.chosen_trial.predicted_db:.1f} dB "
            f"({len(choice.trials)} checked)")
    return W, Wu, rule, {spec.estimator: choice.design}, choice


#: The DOBC's speed schedule rule (invert.h5 ``dobc_schedule_rule``; :func:`_in_schedule`,
#: :func:`ambdesign.invert.weights._standstill_fallback`).
SCHEDULE_RULE = "identified_speeds"


def _dobc_plants(inp: Inputs) -> dict:
    """The plants of the DOBC's safety gate: name -> (A, B, C, D)."""
    m = inp.ident.model
    plants = {"model": (m.A, m.B, m.C, np.zeros((4, 4)))}
    if inp.ident.model_at_speed is not None:  # rig check: what the rig gives at speed, the model identified spinning
        ms = inp.ident.model_at_speed
        plants["model_at_speed"] = (ms.A, ms.B, ms.C, ms.D)
    every = inp.plant.truth_models()
    if truth_label(0.0) in every:  # truth check: the high-order plant at standstill and top speed
        for sk in sorted({truth_label(0.0), truth_label(inp.plant.max_speed_hz)}):
            plants[sk] = every[sk]
    return plants


def _plant_speeds(inp: Inputs, plants: dict) -> dict:
    """name -> speed (Hz) of each plant of :func:`_dobc_plants`: the model at standstill, the
    model at speed at the spinning PRBS record's speed, each truth plant at its own."""
    rec = inp.plant.prbs_at_speed
    at_speed = float(rec["speed_hz"]) if rec else inp.plant.max_speed_hz  # an absent optional group reads as {}
    truth = {truth_label(v): float(v) for v in (inp.plant.truth or {})}
    return {k: 0.0 if k == "model" else at_speed if k == "model_at_speed" else truth[k] for k in plants}


def _in_schedule(plants: dict, speeds: dict, top_hz: float) -> dict:
    """The speed schedule (rule :data:`SCHEDULE_RULE`, issue 14): the written filter is declared
    valid from standstill up to ``top_hz``, the highest identified speed at which it passed every
    rig check of :func:`ambdesign.invert.weights.choose` (standstill only where
    :func:`ambdesign.invert.weights._standstill_fallback` chose it), so its safety gate runs on the
    plants at those speeds: the model, the model at speed where ``top_hz`` reaches its speed, and
    (labelled truth checks) the high-order plant at the speeds up to ``top_hz``.  With every
    identified speed passing (the bench) these are all the plants, as before the schedule."""
    return {k: P for k, P in plants.items() if speeds[k] <= top_hz}


def _dobc_figures(ctx: StageContext, res: DOBCResult, spec):
    if not ctx.figures_on:  # --figures off
        return
    # the chosen estimator exists here; the other one's synthesis may have failed (logged), and is drawn as such
    fig.dobc_estimation_error(ctx.figures / "invert_dobc_estimation_error.png", res.assessed[spec.estimator].f_hz,
                              {k: (a.target, a.nuisance) for k, a in res.assessed.items()}, spec.tones_hz, ctx.recipe.name)
    q0, bank = (res.designs[k].orders if k in res.designs else None for k in ("q0", "bank"))
    fig.dobc_orders(ctx.figures / "invert_dobc_orders.png", q0, bank, res.n_obs, ctx.recipe.name)
    p = res.prediction
    fig.dobc_disturbance_map(ctx.figures / "invert_dobc_disturbance_map.png", p.f_hz, p.sv0, p.sv, p.reduction_db,
                             spec.tones_hz, spec.band_hz, f"{spec.estimator}, {spec.weighting}, {spec.norm}", ctx.recipe.name)


def _why(res: DOBCResult) -> str:
    return res.refused or ", ".join(f"{k} (spectral radius {v:.6f})" for k, v in res.failed.items())


def _figures(ctx: StageContext, design, stab: StabiliseArtefact, delays) -> Drawing:
    """Figs. 6.8, 6.9, 6.12 with the error curves E(f) they show, on a worker process
    (:func:`ambdesign.figures.in_background`); neither with ``--figures off``."""
    return in_background(_draw_figures, ctx, design, stab, delays) if ctx.figures_on else Drawing()


def _draw_figures(ctx: StageContext, design, stab: StabiliseArtefact, delays):
    name, spec, opt = ctx.recipe.name, ctx.recipe.invert, InversionOptions.of(ctx.recipe.invert)
    fig.error_vs_delay(ctx.figures / "invert_error_vs_delay.png", design.rows, delays, name)
    # E over frequency for each delay from the identified G_ur1 / G_ur2 and the filters, H-inf vs H2
    err = {c: config_errors(ct.ss(S.A, S.B, S.C[:4], S.D[:4], S.dt), design.filters, delays, c, opt)
           for c, S in ((1, stab.G_r1), (2, stab.G_r2))}
    fig.error_frequency(ctx.figures / "invert_error_frequency.png", err[1].f_hz, err[1].sv(), name)
    fig.error_frequency_config2(ctx.figures / "invert_error_frequency_config2.png", err[2], design.rows, delays, name)
    fig.error_split(ctx.figures / "invert_error_split.png", err[spec.configuration], spec.method, spec.configuration, name)


def _metrics(spec, design) -> dict:
    """The inversion's metrics (on-disk names unchanged); None (not applicable: absent from
    invert.h5, listed in its ``not_applicable``) where the synthesis has no solution."""
    fin = metric_or_na
    cfg, meth, rows = spec.configuration, spec.method, design.rows
    metrics = {"configuration": cfg, "method_hinf": int(meth == "hinf")}
    for d in spec.delays:
        rr = rows[(cfg, d)]
        nm = rr["hinf_norm"] if meth == "hinf" else rr.get("h2_hinf", np.inf)
        metrics[InvertArtefact.error_metric(d, "u")] = fin(nm)
        metrics[f"fr_hinf_error_db_d{d}"] = fin(20 * np.log10(nm)) if np.isfinite(nm) else None
        metrics[f"fr_bound_d{d}"] = fin(rr["pick_bound"])
        metrics[f"fr_floor_d{d}"] = fin(rr["single_zero_floor"])
        if "hinf_filter_gain" in rr:
            metrics[f"fr_filter_hinf_gain_d{d}"] = float(rr["hinf_filter_gain"])
    if 10 in spec.delays:
        metrics["fr_hinf_error_db"] = metrics["fr_hinf_error_db_d10"]
        metrics["fr_gap_percent_d10"] = fin(rows[(1, 10)].get("hinf_gap_percent"))
    metrics["config2_unit_circle_zero"] = int(design.circle_zero[2])
    if cfg == 2 and spec.reference == "highpass":
        metrics["fr_highpass_corner_hz"] = spec.highpass_corner_hz
    for d in spec.delays:  # imbalance compensation (r1 -> y), when the afc objective asks for it
        if (3, d) in rows:
            metrics[InvertArtefact.error_metric(d, "y")] = fin(rows[(3, d)]["hinf_norm"])
            metrics[f"fr_y_bound_d{d}"] = fin(rows[(3, d)]["pick_bound"])
    return metrics


def _dobc_payload(spec, res: DOBCResult) -> tuple[dict, dict, dict]:
    """(metrics, systems, data) of the DOBC; without systems when its safety gate failed."""
    metrics = {}
    for name, a in res.assessed.items():
        dd = res.designs[name]
        # H2: the optimum's cost, no bisection bracket
        metrics.update({f"dobc_{name}_gamma": dd.gamma, f"dobc_{name}_gamma_infeasible": dd.gamma_infeasible}
                       if spec.norm == "hinf" else {f"dobc_{name}_h2_cost": dd.gamma})
        metrics.update({f"dobc_{name}_estimation_error_db_target": a.error_db_target,
                        f"dobc_{name}_estimation_error_db_target_at_tones": a.error_db_target_at_tones,
                        f"dobc_{name}_estimation_error_db_nuisance": a.error_db_nuisance})
        metrics.update({f"dobc_{name}_rho_alpha1_{k}": v for k, v in a.rho_alpha1.items()})
    metrics.update(dobc_weighting_broadband=int(spec.weighting == "broadband"), dobc_norm_h2=int(spec.norm == "h2"),
                   dobc_schedule_rule=SCHEDULE_RULE, dobc_identified_speed_max_hz=max(res.identified_hz))
    if not res.withheld:  # the written filter's valid speeds, and where the DOBC is declared unavailable
        metrics.update(dobc_speed_min_hz=0.0, dobc_speed_max_hz=res.speed_max_hz,
                       dobc_available_at_every_identified_speed=int(res.unavailable_above_hz is None))
    if res.choice is not None:  # weights auto: the rule, its choice, and why each stronger setting was refused
        metrics.update(res.choice.metrics())
    tones = np.asarray(spec.tones_hz, float)
    worst = {f"dobc_rho_worst_{k}": v for k, v in res.worst.items()}
    if res.withheld:
        metrics.update({"dobc_available": 0, "dobc_frozen_alpha_cases": res.n_alphas}, **worst)
        if "q0" in res.designs:
            metrics["q0_order"] = res.designs["q0"].orders[0]
        return metrics, {}, {"dobc_tones_hz": tones, "dobc_unavailable_reason": _why(res)}
    q0, chosen = res.designs["q0"], res.designs[spec.estimator]
    metrics.update({
        "dobc_available": 1, "dobc_estimator_q0": int(spec.estimator == "q0"),
        "q0_order": q0.orders[0], "q0_order_reduced": q0.orders[1],
        "dobc_total_states": int(chosen.Q.nstates + chosen.Ru.nstates),
        "estimation_error_db_target": metrics[f"dobc_{spec.estimator}_estimation_error_db_target"],
        "estimation_error_db_nuisance": metrics[f"dobc_{spec.estimator}_estimation_error_db_nuisance"],
        "dobc_design_seconds": res.seconds, "dobc_frozen_alpha_cases": res.n_alphas}, **worst)
    if "bank" in res.designs:
        metrics["dobc_filter_orders"] = res.designs["bank"].orders
    metrics.update(_prediction_metrics(spec, res))
    dt, r = chosen.Q.dt, [f"r{i}" for i in range(chosen.Ru.noutputs)]
    systems = {"dobc_Q": System.from_matrices(chosen.Q.A, chosen.Q.B, chosen.Q.C, chosen.Q.D, dt, r,
                                              [f"d_hat{i}" for i in range(1, 5)]),
               "dobc_Ru": System.from_matrices(chosen.Ru.A, chosen.Ru.B, chosen.Ru.C, chosen.Ru.D, dt,
                                               [f"u{i}" for i in range(1, 5)], r),
               "dobc_Ry": System.from_matrices(chosen.Ry.A, chosen.Ry.B, chosen.Ry.C, chosen.Ry.D, dt,
                                               [f"y{i}" for i in range(1, 5)], r)}
    return metrics, systems, {"dobc_tones_hz": tones}  # field names of InvertArtefact


def _prediction_metrics(spec, res: DOBCResult) -> dict:
    """The weighting, the norm, the broadband corners and the predicted map of 4.17 (issue 18)."""
    p = res.prediction
    out = {"dobc_predicted_reduction_db_band_min": p.band_min_db, "dobc_predicted_reduction_db_band_mean": p.band_mean_db,
           "dobc_predicted_amplification_db_max": p.amplification_db, "dobc_model_error_band": metric_or_na(p.model_error_band)}
    out.update({f"dobc_predicted_reduction_db_{f:g}hz": v for f, v in p.at_tones_db.items()})
    if res.rule is not None:
        out.update(dobc_lowpass_corner_hz=res.rule.lowpass_corner_hz, dobc_highpass_start_hz=res.rule.highpass_start_hz,
                   dobc_highpass_top_hz=res.rule.highpass_top_hz)
    return out


def _write(ctx: StageContext, design, chosen: dict, dobc: DOBCResult, seconds: float, gates: GateBook) -> Path:
    """invert.h5: the chosen F_R per delay (and F_R_y for objective y), the table, the DOBC."""
    spec = ctx.recipe.invert
    cfg, meth = spec.configuration, spec.method
    afc_in = [f"afc{i}" for i in range(1, 5)]
    metrics = _metrics(spec, design)
    dm, dsys, dfields = _dobc_payload(spec.dobc, dobc)
    metrics.update(dm, design_seconds=seconds, **design.timings())
    art = InvertArtefact(
        metrics=metrics, gates=gates, configuration=cfg, method=meth,
        problem=f"F_R = argmin ||M z^-d I - G F|| (eq. 5.37), M = {spec.reference}",
        F_R_y={d: System.from_matrices(F.A, F.B, F.C, F.D, F.dt, afc_in, [f"r1_{i}" for i in range(1, 5)])
               for d in spec.delays if (F := design.filters.get((3, meth, d))) is not None},
        F_R={d: System.from_matrices(F.A, F.B, F.C, F.D, F.dt, afc_in, [f"r{cfg}_{i}" for i in range(1, 5)])
             for d, F in chosen.items() if F is not None},
        table=design.table(), table_columns=list(TABLE_COLUMNS), notes=design.notes(),
        delays=np.array([d for d in spec.delays if chosen[d] is not None]),
        delays_y=np.array(dy) if (dy := [d for d in spec.delays if (3, meth, d) in design.filters]) else None,
        **dsys, **dfields)
    return art.write(ctx.out_dir, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files)
