"""Stage ``plant``: the bench spindle (or a user's plant file) and the experiments on it.

Writes ``plant.h5``.  What identification may read is under ``experiments/`` (PRBS records,
validation record, sine-sweep FRD) and the initial controller ``systems/initial``; the high-order
truth models (``systems/truth_*``) are for the labelled truth checks and the verify stage only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..artefact import System
from ..artefacts import PlantArtefact, frd_group
from ..bench import experiments as ex
from ..bench import summary
from ..bench.fileplant import load_state_space
from ..bench.initial import initial_controller
from ..bench.measured import read_record, read_sweep
from ..bench.spindle import FORCE_NAMES, INPUT_NAMES, INPUT_UNITS, OUTPUT_NAMES, OUTPUT_UNITS, Spindle, build_spindle
from ..errors import DataError
from ..figures import Drawing, in_background, wait_deferred
from ..figures import plant as figs
from ..recipe import BenchPlant, FEPlant, MeasuredPlant
from .context import StageContext


@dataclass
class _Inputs:
    """What the stage reads from files: a plant file's (A, B, C, D), or a rig's records."""

    file_plant: tuple | None = None
    records: dict | None = None  # name -> measured Record
    sweep: tuple | None = None  # (f_hz, P)


@dataclass
class _Plant:
    """The plant the experiments run on (``sim``: a Spindle or (A, B, C, D)) and its truth models."""

    sim: object
    truths: dict  # speed (Hz) -> (A, B, C, D), inputs [u, f] on the bench
    substeps: int
    noise_um: float
    clearance_um: float | None = None
    u_lim_v: float | None = None
    art: PlantArtefact = field(default_factory=PlantArtefact)  # the truth part of the artefact


def run(ctx: StageContext) -> Path:
    r, dt = ctx.recipe, ctx.recipe.dt_s
    K = initial_controller(r.experiment, dt)
    inp = _read_inputs(ctx)
    if inp.records is not None:
        return _run_measured(ctx, K, inp)
    pl = _bench_plant(ctx) if inp.file_plant is None else _file_plant(inp.file_plant, r.plant, dt)
    speeds = sorted(pl.truths)
    # safety gate: the initial controller must stabilise the plant before any experiment
    worst, rho = summary.initial_loop_radius(pl.truths, K, dt)
    art = pl.art
    art.gates.require(
        "initial_controller_stable", rho, "<", 1.0, "1/sample",
        f"closed-loop spectral radius of the initial controller with the plant, worst over the speeds ({worst:g} Hz)",
        f"the initial controller ({'experiment.controller' if r.experiment.controller else 'experiment.pid'}) "
        f"does not stabilise the plant: closed-loop spectral radius {rho:.5f} at {worst:g} Hz spin "
        "(must be < 1); retune it before any experiment")
    art.metrics.update(initial_controller_spectral_radius=rho, initial_controller_states=int(K.nstates))
    art.initial = _controller_system(K)

    spins = r.experiment.prbs_at_speed and isinstance(pl.sim, Spindle) and max(speeds) > 0
    at_speed = float(max(speeds)) if spins else None
    contact = _contact_on(r, pl)
    es = ex.run_experiments(pl.sim, K, dt, pl.substeps, r.experiment, pl.noise_um, at_speed, log=ctx.log,
                            contact=contact)
    _gate_records({k: v for k, v in es.records.items() if k != "contact"}, pl)
    _experiment_data(art, es, dt, r.experiment.sweep)
    recs = es.records
    art.metrics.update(prbs_samples=int(len(recs["prbs"].u)), validation_samples=int(len(recs["validation"].u)),
                      prbs_y_rms_um=summary.rms(recs["prbs"].y), sweep_n_freq=int(len(es.f_hz)), **es.amplitude)
    if contact:
        _gate_contact(recs["contact"], pl)
    # labelled truth check: how far the measured FRD is from the linear high-order model
    truth0 = pl.truths[speeds[0]]
    med, mx = summary.sweep_truth_error_db(es.f_hz, es.P, truth0, dt)
    art.metrics.update(truth_sweep_error_db_median=med, truth_sweep_error_db_max=mx)

    # the Bode grid is drawn on a worker process meanwhile (the figure costs as much as the rest)
    bode = in_background(figs.plant_bode, ctx.figures / "plant_bode.png", r.name, *summary.truth_bode(truth0, dt),
                         es.f_hz, es.P) if ctx.figures_on else Drawing()
    try:
        if ctx.figures_on and isinstance(pl.sim, Spindle) and max(speeds) > 0:
            grid = np.linspace(0.0, 1.2 * max(speeds), 49)
            figs.campbell(ctx.figures / "plant_campbell.png", r.name,
                          figs.campbell_modes(pl.sim.continuous, grid, 0.5 / dt), speeds,
                          "TRUTH: the bench rotor in its bearings, no control (open loop)")
    finally:
        bode.wait()
    wait_deferred()  # the Campbell diagram, drawn on a forked process (ambdesign.figures.deferred)
    return _write(ctx, art)


def _read_inputs(ctx: StageContext) -> _Inputs:
    spec, dt = ctx.recipe.plant, ctx.recipe.dt_s
    if isinstance(spec, (BenchPlant, FEPlant)):
        return _Inputs()
    if isinstance(spec, MeasuredPlant):
        recs = {}
        for name, p in (("prbs", spec.prbs_path), ("validation", spec.validation_path)):
            recs[name] = read_record(p, dt)
            if name == "validation" and recs[name].excitation is None:
                raise DataError(f"{p}: the validation record needs the excitation columns x1..x4 "
                                "(the closed-loop validation simulation is driven by them)")
        return _Inputs(records=recs, sweep=read_sweep(spec.sweep_path))
    A, B, C, D, fdt = load_state_space(spec.path, system=spec.system)
    if abs(fdt - dt) > 1e-12 * dt:
        raise DataError(f"{spec.path}: dt = {fdt} s but the recipe's dt_s = {dt} s")
    return _Inputs(file_plant=(A, B, C, D))


def _bench_plant(ctx: StageContext) -> _Plant:
    """The bench spindle, its truth models at every recipe speed and its figures."""
    spec, dt = ctx.recipe.plant, ctx.recipe.dt_s
    ctx.log("building the bench spindle (beam FE, AMBs, amplifiers, sensors)")
    sp = build_spindle(spec)
    speeds = sorted(set(spec.speeds_hz))
    pl = _Plant(sp, {v: sp.discrete(v, dt) for v in speeds}, spec.substeps, spec.sensors.noise_std_um,
                spec.touchdown.clearance_um, spec.amplifier.command_limit_v)
    art = pl.art
    for v, (A, B, C, D) in pl.truths.items():
        art.truth[v] = System.from_matrices(A, B[:, :4], C, D[:, :4], dt, INPUT_NAMES, OUTPUT_NAMES,
                                            INPUT_UNITS, OUTPUT_UNITS)
        art.truth_force[v] = System.from_matrices(A, B[:, 4:], C, D[:, 4:], dt, FORCE_NAMES, OUTPUT_NAMES,
                                                  ["N"] * 4, OUTPUT_UNITS)
    art.truth_speeds_hz = np.array(speeds, float)
    art.truth_bench = {k: np.asarray(getattr(sp, k), float) for k in ["ks", "ki", "km", "i0", "g0"]}
    art.truth_bench["free_modes_hz"] = sp.w / (2 * np.pi)
    art.metrics.update(summary.bench_metrics(sp, speeds, pl.truths[speeds[0]][0].shape[0], dt))
    return pl


def _file_plant(P: tuple, spec, dt: float) -> _Plant:
    """A user's plant file: its one model is the truth at 0 Hz; no touchdown or command limit."""
    pl = _Plant(P, {0.0: P}, 1, spec.noise_std_um)
    pl.art.truth[0.0] = System.from_matrices(*P, dt, INPUT_NAMES, OUTPUT_NAMES, INPUT_UNITS, OUTPUT_UNITS)
    pl.art.metrics.update(summary.file_metrics(P[0], dt))
    return pl


def _experiment_data(art: PlantArtefact, es: ex.ExperimentSet, dt: float, sweep):
    """The records and the sweep into the artefact (what a rig gives), with the adaptive sweep's
    metrics (``sweep``: the recipe's SweepSpec)."""
    for name, rec in es.records.items():
        setattr(art, name, {"u": rec.u, "y": rec.y, "excitation": es.excitation[name]})
    if "prbs_at_speed" in es.records:
        # the encoder angle of the record (constant speed from angle 0 at its first sample)
        art.prbs_at_speed.update(speed_hz=np.array(es.speed_hz), angle_rad=es.angle_rad)
    art.sweep = {**frd_group(es.f_hz, es.P), "log_spaced": es.log_spaced}
    art.dt_s = np.array(dt)
    art.metrics.update(_refine_metrics(sweep, es))
    art.metrics.update(_extend_metrics(sweep, es, dt))


def _extend_metrics(sw, es: ex.ExperimentSet, dt: float) -> dict:
    """The sweep's top and its rule (``experiment.sweep.extend``): the points it kept above
    ``f_max_hz``, those dropped within their noise (:func:`ambdesign.bench.experiments.extension_above_noise`)
    and the highest frequency measured."""
    kept, dropped = es.extension
    rule = ("off: the log grid stops at f_max_hz" if sw.extend is None else
            "nyquist: the log grid's ratio on above f_max_hz up to 1/(2 dt_s) - 1/measure_s "
            f"({0.5 / dt - 1.0 / sw.measure_s:.0f} Hz), the points with a diagonal element within its noise dropped")
    return {"sweep_extend_rule": rule, "sweep_extension_points": int(kept), "sweep_extension_dropped": int(dropped),
            "sweep_top_hz": float(np.max(es.f_hz))}


def _refine_metrics(sw, es: ex.ExperimentSet) -> dict:
    """The adaptive sweep's rule and what it added (:func:`ambdesign.bench.experiments.refine_sweep`)."""
    if not sw.refine:
        return {"sweep_refine_rule": "off", "sweep_refined_points": 0, "sweep_refine_levels_run": 0}
    ref = es.refinement
    return {"sweep_refine_rule": f"bisect where a diagonal element moves > {sw.refine_db:g} dB or > {sw.refine_deg:g} deg "
                                 f"between neighbours (above {ex.REFINE_NOISE_RATIO:g} x its noise), "
                                 f"<= {sw.refine_levels} levels, <= {sw.refine_max_points} points",
            "sweep_refined_points": int(len(ref.f_hz)), "sweep_refine_levels_run": int(ref.levels_run),
            "sweep_refined_bands": ref.bands(es.f_hz[es.log_spaced])}


def _gate_records(recs: dict, pl: _Plant):
    """Safety gate: no experiment touches down or saturates the amplifier command."""
    gates = pl.art.gates
    for name, rec in recs.items():
        gap, u_max = summary.record_peaks(rec)
        if pl.clearance_um is not None:
            gates.require(f"{name}_no_touchdown", gap, "<", pl.clearance_um, "um",
                          f"largest radial excursion at the touchdown bearings during the {name} experiment",
                          f"the {name} experiment touched down (radial {gap:.1f} um >= {pl.clearance_um:g} um): "
                          "lower experiment.prbs.amplitude_v")
        if pl.u_lim_v is not None:
            gates.require(f"{name}_no_saturation", u_max, "<=", pl.u_lim_v, "V",
                          f"largest amplifier command during the {name} experiment",
                          f"the {name} experiment saturates the amplifier command (|u| = {u_max:.2f} V > "
                          f"{pl.u_lim_v:g} V): lower experiment.prbs.amplitude_v")


def _contact_on(r, pl: _Plant) -> bool:
    """Whether the PRBS on the touchdown bearings is run (:func:`ambdesign.bench.experiments.contact_record`):
    ``experiment.contact.enabled`` on a bench or FE spindle with gravity (a vertical spindle's rotor does not
    rest on its radial touchdown bearings)."""
    g = float(getattr(r.plant, "gravity_m_per_s2", 0.0) or 0.0)
    return bool(r.experiment.contact.enabled and isinstance(pl.sim, Spindle) and g > 0.0)


def _gate_contact(rec, pl: _Plant) -> None:
    """Safety gate of the contact record: the rotor stayed on both touchdown bearings (radial gap
    beyond the clearance at every sample: a linear contact, not a rotor hopping off); its
    metrics: the smallest gap, and the rms of the x readings (how far the rotor rolled on the
    clearance circle, which the record does not excite)."""
    gap = float(rec.gap.min())
    pl.art.gates.require(
        "contact_stays_on_touchdown", gap, ">", pl.clearance_um, "um",
        "smallest radial displacement at the touchdown bearings during the PRBS with the rotor resting on them",
        f"the rotor left its touchdown bearings during the contact PRBS (radial {gap:.1f} um <= clearance "
        f"{pl.clearance_um:g} um): lower experiment.contact.amplitude_v or raise experiment.contact.press_v")
    x = rec.y[:, [0, 2]]
    pl.art.metrics.update(contact_samples=int(len(rec.u)), contact_gap_min_um=gap,
                          contact_x_rms_um=float(np.sqrt(np.mean((x - x.mean(axis=0)) ** 2))))


def _controller_system(K) -> System:
    return System.from_matrices(K.A, K.B, K.C, K.D, K.dt, [f"e{i}" for i in range(1, 5)], INPUT_NAMES,
                                OUTPUT_UNITS, INPUT_UNITS)


def _run_measured(ctx: StageContext, K, inp: _Inputs) -> Path:
    """A real rig's records: checked, then stored in the same layout as the bench's; no truth."""
    spec = ctx.recipe.plant
    art = PlantArtefact(initial=_controller_system(K), dt_s=np.array(ctx.recipe.dt_s))
    metrics = art.metrics
    metrics["source"] = "measured"
    for name, rec in inp.records.items():
        setattr(art, name, {"u": rec.u, "y": rec.y,
                            "excitation": rec.excitation if rec.excitation is not None else np.zeros_like(rec.u)})
        metrics[f"{name}_samples"] = int(len(rec.u))
    if spec.contact_path is not None:
        rec = read_record(spec.contact_path, ctx.recipe.dt_s, open_loop=True)
        art.contact = {"u": rec.u, "y": rec.y,
                       "excitation": rec.excitation if rec.excitation is not None else np.zeros_like(rec.u)}
        metrics["contact_samples"] = int(len(rec.u))
    f, P = inp.sweep
    art.sweep = frd_group(f, P)
    metrics["sweep_n_freq"] = int(len(f))
    metrics["sweep_refine_rule"] = "off: the measured sweep_path as recorded (a record cannot be refined)"
    metrics.update(sweep_extend_rule="off: the measured sweep_path as recorded", sweep_extension_points=0,
                   sweep_extension_dropped=0, sweep_top_hz=float(np.max(f)))
    ctx.log(f"measured records read: {metrics['prbs_samples']} + {metrics['validation_samples']} samples, "
            f"{len(f)} sweep frequencies")
    inputs = dict(ctx.input_files, prbs_record=Path(spec.prbs_path), validation_record=Path(spec.validation_path),
                  sweep_record=Path(spec.sweep_path))
    if spec.contact_path is not None:
        inputs["contact_record"] = Path(spec.contact_path)
    return _write(ctx, art, inputs)


def _write(ctx: StageContext, art: PlantArtefact, inputs: dict | None = None) -> Path:
    return art.write(ctx.out_dir, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files if inputs is None else inputs)
