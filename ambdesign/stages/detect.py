"""Stage ``detect`` (thesis ch. 3, 4.3): the detection-filter bank on the identified model.

Design sees the identified model (``identify.h5``) and the LQGi (``stabilise.h5``).  The GTDF
weights are chosen per filter by ``detect.gtdf.weights_rule`` (model_decoupling, issue 14) on
rig-visible data only: V from the identification's ARX residual (the sensor noise), N and
Q / gamma by the smallest detectable fault (``detect.gtdf.weights_criterion``; the noise part of
the threshold predicted from V through each residual filter in the closed loop on the identified
model, the leak part on each source) on the identified model, the model identified at speed and
the sweep FRD, each closed with the LQGi (:func:`ambdesign.detect.gtdf.choose_weights`); the
metrics record the values chosen and every candidate's criterion.  Thresholds
come from a noise-only closed-loop record, as a rig would give it: on the bench that record is
run on the nonlinear truth plant at standstill (the plant a real rig is); with a file or
measured plant there is no rig to run, so it is run on the identified model with the recipe's
sensor noise and the metric ``thresholds_from_model`` says so.  Each threshold is then raised,
where it is lower, to the model-error part (``detect.decision.threshold_floor`` frd_leak,
:mod:`ambdesign.detect.robust`): the other channels' fault leak into the residual, measured on the
sweep FRD of ``identify.h5`` in closed loop with the LQGi, at ``isolation_fault_v``; the metrics
record both parts and which one set each eps_i.  The truth systems of ``plant.h5`` enter only the
labelled ``*_truth`` metrics and figures.

Each filter's target-fault estimator is the one ``detect.estimator.kind`` chooses (the
virtual-plant UIO of eqs. 3.27-3.34 where condition (3.30) holds, or the H2 fixed-lag estimator;
asking for the UIO where it does not exist is a user error), and each residual is weighted by
the R_i of eq. 4.21 (``detect.decision.residual_weight``).

Safety gate (nothing written otherwise): every A - L_i C stable, the convergence condition of
(3.25) strictly met, the bank's estimators stable.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..artefact import System
from ..artefacts import DetectArtefact, IdentifyArtefact, PlantArtefact, StabiliseArtefact, sweep_frd, truth_label
from ..bench.spindle import INPUT_NAMES, OUTPUT_NAMES, build_spindle
from ..detect import bank as bk
from ..detect import report as rp
from ..detect import gtdf, robust
from ..detect.decision import RecordTooShort, TransientNotSettled
from ..detect.estimator import EstimatorUnavailable
from ..detect.gtdf import GTDFDesignError
from ..errors import GateError, RecipeError
from ..gates import GateBook
from ..figures import detect as figs
from ..recipe import BenchPlant, FEPlant
from .context import StageContext

F_NAMES = [f"f_hat{i}" for i in range(1, 5)]


@dataclass
class _Inputs:
    model: tuple  # identified (A, B, C, D)
    dt: float
    K: object  # the LQGi (control.StateSpace)
    truths: dict  # labelled truth: name -> (A, B, C, D) at 0 Hz and the top speed (empty without truth)
    frd: tuple  # the sweep FRD identify.h5 carries: (freq_hz (F,), P (F, 4, 4)), rig-visible
    model_at_speed: tuple | None = None  # the model identified at speed (A, B, C, D), rig-visible
    arx: dict | None = None  # the identification's ARX (A, B, nk) and residual_std (um), rig-visible


def run(ctx: StageContext) -> Path:
    t0 = time.perf_counter()
    r, spec = ctx.recipe, ctx.recipe.detect
    inp = _read_inputs(ctx)
    g = spec.gtdf
    bank = _design(ctx, inp)
    gates = _gate(bank)
    _log_bank(ctx, bank)

    # ---- frequency metrics (design model, then the labelled truth checks) and the thresholds from
    # a healthy, noise-only closed-loop record: independent, so two tasks on the stage's workers -----
    dec = spec.decision
    bench = isinstance(r.plant, (BenchPlant, FEPlant))
    plant = build_spindle(r.plant) if bench else inp.model
    noise = r.plant.sensors.noise_std_um if bench else dec.model_noise_std_um
    rep, th = _report_and_thresholds(ctx, bank, inp, plant, r.plant.substeps if bench else 1, noise)
    th = _model_error_floor(ctx, bank, inp, th)
    metrics = {**rp.design_metrics(bank, rep, spec), **rp.truth_metrics(rep), **_design_rule_metrics(bank, g)}
    ctx.log(f"decoupling (residual, design model, {spec.band_hz[0]:g}-{spec.band_hz[1]:g} Hz) {metrics['decoupling_db_min']:.1f} dB; "
            f"truth {metrics.get('decoupling_db_min_truth', float('nan')):.1f} dB; estimates: model "
            f"{metrics['estimate_decoupling_db_min']:.1f} dB, truth {metrics.get('estimate_decoupling_db_min_truth', float('nan')):.1f} dB")
    ctx.log(f"estimator bandwidth {np.round(metrics['estimator_bandwidth_hz'], 1).tolist()} Hz, noise blocking "
            f"{metrics['noise_blocking_db_min']:.1f} dB re 1 um/V, orders {metrics['estimator_orders']}")

    metrics.update({
        "detection_threshold": [float(x) for x in th.eps],
        "healthy_residual_rms": [float(x) for x in th.healthy_rms],
        "operating_point_u_v": [float(x) for x in th.u0],
        "thresholds_from_model": int(not bench),
        "design_seconds": time.perf_counter() - t0,
        **th.metrics(),
    })
    _log_thresholds(ctx, th, metrics, bench)
    _rule_gates(ctx, th, gates)

    # ---- figures: Fig. 4.5 (detection spaces), 4.6 (Algorithm 1), 4.7 (gamma), 4.8 (noise) ----
    _figures(ctx, bank, rep)
    return _write(ctx, metrics, bank, rep, th, gates)


def _report_and_thresholds(ctx: StageContext, bank: bk.Bank, inp, plant, substeps: int, noise: float):
    """The frequency report and the thresholds; a healthy record too short for the false-alarm
    rule is a user error naming the key."""
    spec, r = ctx.recipe.detect, ctx.recipe
    try:
        return rp.report_and_thresholds(bank, inp.model, inp.K, inp.truths, spec.band_hz, plant, substeps, noise,
                                        spec.decision, r.plant.speeds_hz if hasattr(r.plant, "speeds_hz") else (0.0,),
                                        notch_ramp_hz_per_s(r))
    except RecordTooShort as exc:
        raise RecipeError(f"{ctx.recipe_path}: detect.decision.healthy_duration_s = {spec.decision.healthy_duration_s:g} s "
                          f"is too short for threshold_rule false_alarm_rate: {exc}; expected a longer healthy record "
                          "(or fewer threshold_min_blocks); nothing written") from exc
    except TransientNotSettled as exc:
        raise GateError(f"detect.decision.arm_s auto (start_transient rule): {exc} on the standstill healthy record; "
                        "set detect.decision.arm_s to a number or raise arm_transient_fraction; nothing written") from exc


def notch_ramp_hz_per_s(r) -> float:
    """alpha of the notch rule (Hz/s): ``detect.decision.notch_ramp_hz_per_s``, default the afc
    design ramp of ch. 5.7, the top of the design range (``afc.speed_max_hz``, default the largest
    ``plant.speeds_hz``) over ``afc.chirp_ramp_s``."""
    from .afc import _speed_max

    dec = r.detect.decision
    return float(dec.notch_ramp_hz_per_s) if dec.notch_ramp_hz_per_s is not None else _speed_max(r) / r.afc.chirp_ramp_s


def _model_error_floor(ctx: StageContext, bank: bk.Bank, inp, th: rp.Thresholds) -> rp.Thresholds:
    """The thresholds raised to the FRD-measured cross-leak of ``detect.decision.isolation_fault_v``
    (``threshold_floor`` frd_leak, :mod:`ambdesign.detect.robust`); a band without sweep
    frequencies is a user error naming the keys."""
    spec, r = ctx.recipe.detect, ctx.recipe
    dec = spec.decision
    if dec.threshold_floor == "none":
        return th
    a = _isolation_fault_v(ctx)
    try:
        floor = robust.model_error_floor(bank, inp.K, *inp.frd, spec.band_hz, a, dec.norm_window_samples)
    except ValueError as exc:
        raise RecipeError(f"{ctx.recipe_path}: detect.band_hz {list(spec.band_hz)} with detect.decision.threshold_floor "
                          f"frd_leak: {exc}; expected a band that holds sweep frequencies (experiment.sweep), or "
                          "threshold_floor none; nothing written") from exc
    th = rp.with_model_error_floor(th, floor, _floor_truth_checks(bank, inp, floor, spec.band_hz))
    ctx.log(f"model-error floor (FRD, {floor.band_hz[0]:g}-{floor.band_hz[1]:g} Hz, {floor.band_hz[2]} sweep frequencies): "
            f"cross-leak {np.round(floor.leak_per_v, 3).tolist()} per V (model {np.round(floor.leak_model_per_v, 4).tolist()}) "
            f"x {a:g} V = {np.round(floor.eps, 4).tolist()} against the healthy part {np.round(th.eps_healthy, 4).tolist()}; "
            f"smallest fault flagged: {_fmt(th.floor_metrics()['threshold_detectable_fault_v'])} V (residual peak at eps), "
            f"{_fmt(th.floor_metrics().get('threshold_detectable_tone_v', []))} V (a tone, windowed norm at eps at every sample)")
    return th


def _fmt(x) -> list:
    return [float(f"{v:.3g}") for v in x]


def _isolation_fault_v(ctx: StageContext) -> float:
    """The fault size to isolate: ``detect.decision.isolation_fault_v``, default the sweep amplitude."""
    dec, r = ctx.recipe.detect.decision, ctx.recipe
    return dec.isolation_fault_v if dec.isolation_fault_v is not None else r.experiment.sweep.amplitude_v


def _weight_data(ctx: StageContext, inp) -> bk.WeightData | None:
    """The rig data of ``detect.gtdf.weights_rule`` model_decoupling (None for ``fixed``): V from the
    identification's ARX residual (the recipe's v without an ARX), N_phys from the isolation fault,
    the decoupling sources (model, model at speed, sweep FRD with the LQGi)."""
    g, band = ctx.recipe.detect.gtdf, ctx.recipe.detect.band_hz
    if g.weights_rule != "model_decoupling":
        return None
    if inp.arx is not None:
        V, sigma = gtdf.sensor_noise_variance(inp.arx["A"], inp.arx["residual_std"])
        src = "arx_residual"
    else:
        V, sigma, src = g.v, np.full(inp.model[2].shape[0], g.v) ** 0.5, "recipe detect.gtdf.v (no ARX in identify.h5)"
    sources = robust.decoupling_sources(inp.K, inp.model, inp.model_at_speed, *inp.frd, band, inp.dt)
    noise = None
    if g.weights_criterion == "smallest_detectable_fault":
        dec = ctx.recipe.detect.decision
        m = inp.model[1].shape[1]
        # per residual the decision's false-alarm rate (Bonferroni over the m residuals, as the thresholds)
        # per window of norm_window_samples
        p_window = dec.false_alarms_per_hour / m * dec.norm_window_samples * inp.dt / 3600.0
        noise = robust.noise_loop(inp.K, inp.model, V, dec.norm_window_samples, p_window)
    return bk.WeightData(V, src, sigma, 2.0 / _isolation_fault_v(ctx) ** 2, sources, noise)


def _floor_truth_checks(bank: bk.Bank, inp, floor, band_hz) -> dict:
    """Labelled truth checks of the floor (:func:`~ambdesign.detect.robust.floor_truth_checks`;
    none without a truth plant)."""
    T = inp.truths.get(truth_label(0.0))
    return {} if T is None else robust.floor_truth_checks(bank, T, inp.K, inp.frd[0], floor, band_hz)


def _rule_gates(ctx: StageContext, th: rp.Thresholds, gates: GateBook):
    """Log the arming time and the notch bandwidth and how each was chosen; with the notch rule,
    the DC tracker's corner (``notch_dc_bandwidth_hz``, the recipe's number or the rule's) must be at least the ramp
    rule's lower bound (the ramp's lag on the DC part within the tracking fraction), else a failed gate."""
    a, n = th.arm, th.notch
    fc = n.dc_bandwidth_hz
    c = n.choice
    ctx.log(f"decision armed at {a.arm_s:.4g} s ({a.rule}" + (
        f": the bank's start-up transient within {a.fraction:g} of each threshold's false-alarm part from "
        f"{a.transient_s:.4g} s on, over {len(a.starts_s)} starts on the standstill record (peak "
        f"{[float(f'{x:.3g}') for x in a.peak]} of eps), plus the moving average's window)" if a.rule != "recipe" else ")"))
    ctx.log(f"notch bandwidth {n.bandwidth_hz:.3g} Hz ({n.rule}" + (
        f": ramp {c.ramp_hz_per_s:g} Hz/s within {c.fraction:g} of each threshold's false-alarm part, residual "
        f"{c.governing[0] + 1} governing, fixed point {[float(f'{b:.4g}') for b in n.trace]} Hz; DC tracker {fc:.3g} Hz "
        f"({n.dc_rule}), the ramp's lower bound {c.dc_bandwidth_hz:.3g} Hz)" if c is not None else
        f"; DC tracker {fc:.3g} Hz ({n.dc_rule}))"))
    if c is not None and fc > 0:
        gates.require("notch_dc_bandwidth_covers_ramp", fc, ">=", c.dc_bandwidth_hz, "Hz",
                      "the DC tracker's corner against the ramp rule's lower bound",
                      f"detect.decision.notch_dc_bandwidth_hz = {fc:g} Hz is below {c.dc_bandwidth_hz:.3g} Hz, the "
                      "corner at which its lag on the speed ramp stays within notch_tracking_fraction of the "
                      "thresholds; nothing written (auto, the default, chooses the narrowest corner that follows the ramp)")


def _log_thresholds(ctx: StageContext, th: rp.Thresholds, metrics: dict, bench: bool):
    dec = ctx.recipe.detect.decision
    how = (f"safety {dec.safety_factor:g} x max" if th.rule == "safety_factor" else
           f"Gumbel upper {dec.threshold_confidence:g} bound of block maxima at {dec.false_alarms_per_hour:g} false alarms/h")
    ctx.log(f"thresholds {np.round(th.eps, 4).tolist()} ({how} over {len(th.speeds_hz)} records of "
            f"{dec.healthy_duration_s:g} s at {th.speeds_hz} Hz, {'truth plant' if bench else 'identified model'}; each set "
            f"by {metrics['threshold_set_by']}, healthy part by the records at {th.governing_speed_hz} Hz; x{np.round(metrics['threshold_factor_over_max'], 2).tolist()} the "
            f"healthy max, predicted {[float(f'{x:.2g}') for x in th.rate_per_hour]} false alarms/h by the ML fit); "
            f"operating point u0 {np.round(th.u0, 3).tolist()} V")


def _design(ctx: StageContext, inp) -> bk.Bank:
    """The bank on the identified model; a design that cannot be made is a failed gate (or a
    recipe error where the recipe asks for an estimator that does not exist), nothing written."""
    spec = ctx.recipe.detect
    A, B, C, _ = inp.model
    g = spec.gtdf
    rig = _weight_data(ctx, inp)
    ctx.log(f"GTDF bank on the {A.shape[0]}-state identified model ({g.gain_form} gain, " + (
        f"weights rule model_decoupling: V {rig.V:.4g} um^2 from {rig.v_source}, N_phys {rig.N_phys:.4g}, sources "
        f"{[s.name for s in rig.sources]})" if rig else f"gamma {g.gamma:g}, Q {g.q:g}, V {g.v:g}, N {g.n:g}, q rule {g.q_rule})"))
    try:
        return bk.design_bank(A, B, C, inp.dt, spec, rig)
    except EstimatorUnavailable as exc:
        raise RecipeError(_no_virtual_uio(ctx, exc)) from exc
    except GTDFDesignError as exc:
        raise GateError(f"detect: {exc}; nothing written") from exc
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise GateError(f"detect: the bank cannot be designed with these weights: {exc}; nothing written") from exc


def _design_rule_metrics(bank: bk.Bank, g) -> dict:
    """How each GTDF was designed: the rule that chose Q and the Q it chose (``detect.gtdf.q_rule``),
    the Q = 0 limit it was held against, and the solver of the game Riccati equation (3.25) (each
    solution checked to a relative residual of 1e-6, :func:`~ambdesign.detect.gtdf.solve_game_riccati`)."""
    return {"gtdf_q_rule": g.q_rule, **gtdf.weight_metrics(bank.weight_choices, bank.weight_data, g),
            "gtdf_q": [float(f.q) for f in bank.filters],
            "gtdf_q_halvings": [int(f.q_halvings) for f in bank.filters],
            "gtdf_spectral_radius_q0": [float(f.rho_limit) for f in bank.filters],
            "gtdf_riccati_solver": ",".join(f.riccati.solver for f in bank.filters)}


def _gate(bank: bk.Bank, gates: GateBook | None = None) -> GateBook:
    """Safety gate: the convergence condition of (3.25) and A - L_i C stable for every filter, and
    every estimator stable; each check recorded."""
    gates = GateBook() if gates is None else gates
    for f, rho in zip(bank.filters, rp.filter_radii(bank)):
        i = f.index + 1
        gates.require(f"gtdf_{i}_convergence", f.convergence_margin, ">", 0.0, "",
                      f"filter {i}: lambda_min(gamma V^-1 - H Q H) of the convergence condition (3.25)",
                      f"detect.gtdf: filter {i}: convergence condition of (3.25) fails: lambda_min(gamma V^-1 - H Q H) "
                      f"= {f.convergence_margin:.3g} <= 0 (lower detect.gtdf.q below gamma / v); nothing written")
        gates.require(f"gtdf_{i}_stable", rho, "<", 1.0, "1/sample", f"filter {i}: spectral radius of A - L C",
                      f"detect.gtdf: filter {i}: A - L C is unstable (spectral radius {rho:.6f}, {f.gain_form} gain); "
                      "nothing written")
    gates.require("estimators_stable", rp.estimator_radius(bank), "<", 1.0, "1/sample",
                  "largest spectral radius of the reduced target-fault estimators",
                  "detect.estimator: an estimator is unstable after reduction; nothing written")
    return gates


def _no_virtual_uio(ctx: StageContext, exc: Exception) -> str:
    return (f"{ctx.recipe_path}: detect.estimator.kind = virtual_uio, but the virtual-plant UIO (eqs. 3.27-3.34) "
            f"does not exist on this model: {exc}. It needs condition (3.30) on every GTDF: the virtual plant "
            "(A - L_i C, E_i, H_i C) without undetectable modes, i.e. a minimum-phase target path f_i -> r_i (no "
            "invariant zero on or outside the unit circle), and its lag 1 + shift within detect.estimator."
            "delay_samples. Set detect.estimator.kind to auto (the virtual-plant UIO where it exists, the H2 "
            "fixed-lag estimator elsewhere) or h2_fixed_lag; nothing written")


def _log_bank(ctx: StageContext, bank: bk.Bank):
    for k, dv in bank.direct.items():
        ex = dv.existence
        ctx.log(f"direct UIO {k} (channels {[c + 1 for c in dv.channels]}): "
                f"{'exists' if ex.exists else 'does not exist: ' + ex.reason()}; ||C E|| / ||C A E|| {ex.ce_ratio:.3g}, "
                f"shift {ex.shift} (rule {ex.shift_rule})")
    for f in bank.filters:
        ctx.log(f"filter {f.index + 1}: Algorithm 1 {f.space.iterations} iterations, sigma_min [W* N_c] "
                f"{f.space.sigma_min_before:.2e} -> {f.space.sigma_min_after:.2e}; rank H {rp.projector_rank(f.H)}; "
                f"virtual-plant UIO (3.30): {f.existence.reason()}; q {f.q:.3g}"
                f"{f' ({f.q_halvings} halvings of the recipe q by the largest_stable rule)' if f.q_halvings else ''}; "
                f"Riccati (3.25) by {f.riccati.solver}{f' ({f.riccati.note})' if f.riccati.note else ''}")
    for i, ch in enumerate(bank.weight_choices or [], start=1):
        ctx.log(f"filter {i}: weights rule model_decoupling chose N {ch.N:.3g}, Q V / gamma {ch.rho:.3g} of "
                f"{len(ch.candidates)} candidates scored on {ch.sources}")
    for i, e in enumerate(bank.estimators, start=1):
        ctx.log(f"estimator {i}: {e.kind} ({e.reason})")
    ctx.log(f"estimate lag {bank.delay} samples ({ctx.recipe.detect.estimator.delay_rule} rule; H2-error gain of doubling "
            f"the lag: {', '.join(f'{d}: {g:.3g}' for d, g in bank.delay_trace or [])}), H2 errors "
            f"{[round(e.h2_error, 3) for e in bank.estimators]}")


def _figures(ctx: StageContext, bank: bk.Bank, rep: rp.FrequencyReport):
    if not ctx.figures_on:  # --figures off: neither the figures nor their curves
        return
    g, name, fg = ctx.recipe.detect.gtdf, ctx.recipe.name, rep.f_hz
    before, after = rp.algorithm1_curves(bank, g, fg)
    figs.algorithm1(ctx.figures / "detect_algorithm1.png", name, fg, before, after, bank.filters[0].space.iterations)
    figs.gamma(ctx.figures / "detect_gamma.png", name, fg, rp.gamma_curves(bank, g, fg))
    figs.estimators(ctx.figures / "detect_estimators.png", name, fg, rp.estimate_curves(rep.model),
                    rp.noise_curves(rep.model), {k: rp.estimate_curves(tm) for k, tm in rep.truths.items()})
    figs.detection_space(ctx.figures / "detect_detection_space.png", name,
                         rp.detection_space_curves(bank, g.algorithm1_threshold), g.algorithm1_threshold)


def _read_inputs(ctx: StageContext) -> _Inputs:
    ident = IdentifyArtefact.read(ctx.input_files["identify"])
    m = ident.model
    stab = StabiliseArtefact.read(ctx.input_files["stabilise"])
    plant = PlantArtefact.read(ctx.input_files["plant"])
    every = plant.truth_models()
    truths = {}
    if truth_label(0.0) in every:  # labelled truth at standstill and at the top speed
        truths = {truth_label(s): every[truth_label(s)] for s in sorted({0.0, plant.max_speed_hz})}
    ms = ident.model_at_speed
    arx = None if not ident.arx else {"A": ident.arx["A"], "residual_std": ident.metrics["arx_residual_std_um"]}
    return _Inputs((m.A, m.B, m.C, m.D), m.dt, stab.lqgi.to_control(), truths, sweep_frd(ident.frd),
                   None if ms is None else (ms.A, ms.B, ms.C, ms.D), arx)


def _write(ctx: StageContext, metrics: dict, bank: bk.Bank, rep: rp.FrequencyReport, th: rp.Thresholds,
           gates: GateBook) -> Path:
    dt, spec, dec = bank.dt, ctx.recipe.detect, ctx.recipe.detect.decision
    io = INPUT_NAMES + OUTPUT_NAMES
    art = DetectArtefact(
        metrics=metrics, gates=gates, threshold=th.eps, u0=th.u0, window_samples=np.array(dec.window_samples),
        norm_window_samples=np.array(dec.norm_window_samples), residual_sizes=np.array(th.sizes), freq_hz=rep.f_hz,
        separation_model_db=rep.separation_model_db, estimate_model_re=rep.model.estimate.real,
        estimate_model_im=rep.model.estimate.imag, bank_inputs="[u - u0 (V), y (um)]",
        estimate_delay_samples=bank.delay,
        notch_harmonics=np.asarray(dec.notch_harmonics, dtype=np.int64), notch_bandwidth_hz=float(th.notch.bandwidth_hz),
        notch_dc_bandwidth_hz=float(th.notch.dc_bandwidth_hz),  # the canceller amb deploy compiles
        arm_s=float(th.arm.arm_s))
    for i, e in enumerate(bank.estimators, start=1):
        R, Es, f = bank.residual_generator(i - 1), e.sys, bank.filters[i - 1]
        art.residual[i] = System.from_matrices(R.A, R.B, R.C, R.D, dt, io, [f"r{i}_{k}" for k in range(R.noutputs)])
        art.estimator[i] = System.from_matrices(Es.A, Es.B, Es.C, Es.D, dt, io, [F_NAMES[i - 1]])
        art.gtdf[i] = {"H": f.H, "L": f.L, "L_printed": f.L_printed, "W_star": f.space.W, "U": e.U,
                       "sigma_min_history": np.asarray(f.space.history),
                       **({"lambda": np.array(f.lam)} if f.uio is not None else {}),
                       **({"R": bank.weights[i - 1]} if bank.weights[i - 1] is not None else {})}
    for k, dv in bank.direct.items():
        if dv.uio is not None:
            Du = dv.estimator(dt)
            art.direct[k] = System.from_matrices(Du.A, Du.B, Du.C, Du.D, dt, io, [F_NAMES[c] for c in dv.channels])
        art.direct_info[k] = {"channels": np.array(dv.channels) + 1, "shift": np.array(dv.existence.shift)}
    return art.write(ctx.out_dir, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files)
