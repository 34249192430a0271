"""Stage ``plant``: the bench spindle (or a user's plant file) and the experiments on it.

Writes ``plant.h5``.  What identification may read is under ``experiments/`` (PRBS records,
validation record, sine-sweep FRD) and the initial controller ``systems/initial``; the high-order
truth models (``systems/truth_*``) are for the labelled truth checks and the verify stage only.
"""

from __future__ import annotations

from pathlib import Path

import control as ct
import numpy as np

from ..artefact import System, write_artefact
from ..bench import experiments as ex
from ..bench.fe_import import reduction_error_percent
from ..bench.fileplant import load_state_space
from ..bench.measured import read_record, read_sweep
from ..bench.initial import initial_controller
from ..bench.spindle import FORCE_NAMES, INPUT_NAMES, INPUT_UNITS, OUTPUT_NAMES, OUTPUT_UNITS, Spindle, build_spindle
from ..errors import GateError
from ..figures import bode_grid
from ..recipe import BenchPlant, FEPlant, MeasuredPlant, Recipe, section_sha256
from .context import StageContext

SCHEMA = "ambdesign.plant"


def recipe_hash(r: Recipe) -> str:
    return section_sha256(r.plant, r.experiment, r.dt_s)


def speed_key(speed_hz: float) -> str:
    return f"truth_{speed_hz:g}hz".replace(".", "p")


def pole_summary(A: np.ndarray, dt: float, continuous: bool = False) -> dict:
    """Unstable poles and lightly damped modes (Hz) below the Nyquist frequency, from a
    discrete plant (poles mapped by s = ln z / dt; modes above Nyquist alias) or, with
    ``continuous``, from the continuous-time A of the physics."""
    if continuous:
        s = np.linalg.eigvals(A)
    else:
        z = np.linalg.eigvals(A)
        z = z[np.abs(z) > 1e-9]
        s = np.log(z.astype(complex)) / dt
    uns = s[s.real > 1e-9]
    f = np.abs(s) / (2 * np.pi)
    zeta = -s.real / np.maximum(np.abs(s), 1e-12)
    sel = (s.imag > 0) & (zeta < 0.1) & (f > 200) & (f < 0.5 / dt)
    order = np.argsort(f[sel])
    return {
        "unstable_pole_count": int(len(uns)),
        "unstable_poles_hz": sorted(np.round(np.abs(uns) / (2 * np.pi), 2).tolist()),
        "flexible_modes_hz": np.round(f[sel][order], 1).tolist(),
        "flexible_damping": np.round(zeta[sel][order], 5).tolist(),
    }


def _dedupe(freqs: list[float], tol_hz: float = 1.0) -> list[float]:
    out: list[float] = []
    for f in sorted(freqs):
        if not out or f - out[-1] > tol_hz:
            out.append(f)
    return out


def run(ctx: StageContext) -> Path:
    r = ctx.recipe
    dt = r.dt_s
    spec = r.plant
    K = initial_controller(r.experiment, dt)
    systems: dict[str, System] = {}
    data: dict[str, np.ndarray] = {}
    metrics: dict = {}
    if isinstance(spec, MeasuredPlant):
        return _run_measured(ctx, K)
    if isinstance(spec, (BenchPlant, FEPlant)):
        ctx.log("building the bench spindle (beam FE, AMBs, amplifiers, sensors)")
        sp = build_spindle(spec)
        plant_for_sim = sp
        substeps = spec.substeps
        noise = spec.sensors.noise_std_um
        speeds = sorted(set(spec.speeds_hz))
        truths = {}
        for v in speeds:
            A, B, C, D = sp.discrete(v, dt)
            truths[v] = (A, B, C, D)
            systems[speed_key(v)] = System.from_matrices(A, B[:, :4], C, D[:, :4], dt, INPUT_NAMES, OUTPUT_NAMES, INPUT_UNITS, OUTPUT_UNITS)
            systems[speed_key(v).replace("truth_", "truth_force_")] = System.from_matrices(
                A, B[:, 4:], C, D[:, 4:], dt, FORCE_NAMES, OUTPUT_NAMES, ["N"] * 4, OUTPUT_UNITS)
        data["truth/speeds_hz"] = np.array(speeds, float)
        for k in ["ks", "ki", "km", "i0", "g0"]:
            data[f"truth/bench/{k}"] = np.asarray(getattr(sp, k), float)
        data["truth/bench/free_modes_hz"] = sp.w / (2 * np.pi)
        A0 = truths[speeds[0]][0]
        summ = pole_summary(sp.continuous(speeds[0])[0], dt, continuous=True)
        summ_max = pole_summary(sp.continuous(speeds[-1])[0], dt, continuous=True)
        metrics.update(
            n_states=int(A0.shape[0]),
            unstable_pole_count=summ["unstable_pole_count"],
            unstable_poles_hz=summ["unstable_poles_hz"],
            flexible_modes_hz=_dedupe(summ["flexible_modes_hz"]),
            flexible_modes_damping=[summ["flexible_damping"][summ["flexible_modes_hz"].index(m)]
                                    for m in _dedupe(summ["flexible_modes_hz"])],
            flexible_modes_hz_max_speed=_dedupe(summ_max["flexible_modes_hz"]),
            rotor_mass_kg=sp.mass_kg,
            modal_reduction_error_percent=reduction_error_percent(
                sp.fe, sp.n_modes, sp.sensor_nodes, sp.bearing_nodes, np.geomspace(10, 0.5 / dt, 300)),
            negative_stiffness_n_per_um=(sp.ks * 1e-6).tolist(),
            force_current_gain_n_per_a=sp.ki.tolist(),
            speeds_hz=speeds,
        )
        clearance = spec.touchdown.clearance_um
        u_lim = spec.amplifier.command_limit_v
    else:
        A, B, C, D, fdt = load_state_space(spec.path, system=spec.system)
        if abs(fdt - dt) > 1e-12 * dt:
            from ..errors import DataError

            raise DataError(f"{spec.path}: dt = {fdt} s but the recipe's dt_s = {dt} s")
        truths = {0.0: (A, B, C, D)}
        speeds = [0.0]
        systems["truth_0hz"] = System.from_matrices(A, B, C, D, dt, INPUT_NAMES, OUTPUT_NAMES, INPUT_UNITS, OUTPUT_UNITS)
        plant_for_sim = (A, B, C, D)
        substeps = 1
        noise = spec.noise_std_um
        summ = pole_summary(A, dt)
        metrics.update(n_states=int(A.shape[0]), unstable_pole_count=summ["unstable_pole_count"],
                       unstable_poles_hz=summ["unstable_poles_hz"], flexible_modes_hz=_dedupe(summ["flexible_modes_hz"]))
        clearance = None
        u_lim = None

    # the initial controller must stabilise the plant before any experiment
    radii = {}
    for v, (A, B, C, D) in truths.items():
        P = ct.ss(A, B[:, :4], C, D[:, :4], dt)
        radii[v] = float(np.max(np.abs(ct.feedback(P, K).poles())))
    worst = max(radii, key=radii.get)
    if radii[worst] >= 1.0:
        raise GateError(
            f"the initial controller ({'experiment.controller' if r.experiment.controller else 'experiment.pid'}) "
            f"does not stabilise the plant: closed-loop spectral radius {radii[worst]:.5f} at {worst:g} Hz spin "
            "(must be < 1); retune it before any experiment")
    metrics["initial_controller_spectral_radius"] = radii[worst]
    metrics["initial_controller_states"] = int(K.nstates)
    systems["initial"] = _controller_system(K)

    ctx.log("levitating with the initial controller")
    pe = r.experiment.prbs
    x0 = ex.levitated_state(plant_for_sim, K, dt, substeps, max(pe.settle_s, 0.05))
    ctx.log(f"closed-loop PRBS experiment ({pe.duration_s:g} s) and validation record ({pe.validation_duration_s:g} s)")
    recs = {}
    for name, dur, seed in [("prbs", pe.duration_s, pe.seed), ("validation", pe.validation_duration_s, pe.validation_seed)]:
        rec, exc = ex.prbs_record(plant_for_sim, K, dt, substeps, pe, dur, seed, noise, x0)
        recs[name] = rec
        data[f"experiments/{name}/u"] = rec.u
        data[f"experiments/{name}/y"] = rec.y
        data[f"experiments/{name}/excitation"] = exc
    if r.experiment.prbs_at_speed and isinstance(plant_for_sim, Spindle) and max(speeds) > 0:
        v = float(max(speeds))
        ctx.log(f"closed-loop PRBS experiment at {v:g} Hz spin ({pe.duration_s:g} s)")
        n = int(round(pe.duration_s / dt))
        x1 = ex.truth_loop(plant_for_sim, K, dt, substeps, int(round(0.5 / dt)), speed_hz=v, x0=x0).final
        exc = ex.prbs(n, pe, pe.seed + 7)
        rec = ex.truth_loop(plant_for_sim, K, dt, substeps, n, u_extra=exc, noise_std_um=noise, seed=pe.seed + 1007,
                            x0=x1, speed_hz=v)
        recs["prbs_at_speed"] = rec
        data["experiments/prbs_at_speed/u"] = rec.u
        data["experiments/prbs_at_speed/y"] = rec.y
        data["experiments/prbs_at_speed/excitation"] = exc
        data["experiments/prbs_at_speed/speed_hz"] = np.array(v)
        # the encoder angle of the record (constant speed from angle 0 at its first sample)
        data["experiments/prbs_at_speed/angle_rad"] = 2 * np.pi * v * dt * np.arange(n)
    ctx.log(f"stepped-sine sweep ({r.experiment.sweep.n_freq} frequencies x 4 channels)")
    f, P, U, Y = ex.sine_sweep(plant_for_sim, K, dt, substeps, r.experiment.sweep, noise, x0)
    data["experiments/sweep/freq_hz"] = f
    data["experiments/sweep/P_re"] = P.real
    data["experiments/sweep/P_im"] = P.imag
    data["experiments/dt_s"] = np.array(dt)

    for name, rec in recs.items():
        if clearance is not None and rec.gap.max() >= clearance:
            raise GateError(f"the {name} experiment touched down (radial {rec.gap.max():.1f} um >= {clearance:g} um): "
                            "lower experiment.prbs.amplitude_v")
        if u_lim is not None and np.abs(rec.u).max() > u_lim:
            raise GateError(f"the {name} experiment saturates the amplifier command (|u| = {np.abs(rec.u).max():.2f} V > "
                            f"{u_lim:g} V): lower experiment.prbs.amplitude_v")
    metrics.update(
        prbs_samples=int(len(recs["prbs"].u)),
        validation_samples=int(len(recs["validation"].u)),
        prbs_y_rms_um=np.sqrt(np.mean(recs["prbs"].y ** 2, axis=0)).tolist(),
        sweep_n_freq=int(len(f)),
    )
    # labelled truth check: how far the measured FRD is from the linear high-order model
    Ptrue = ct.ss(*[m for m in truths[speeds[0]]], dt)(np.exp(2j * np.pi * f * dt))[:4, :4].transpose(2, 0, 1)
    err = np.abs(20 * np.log10(np.abs(P) / np.abs(Ptrue)))
    band = f <= 1000
    metrics["truth_sweep_error_db_median"] = float(np.median(err[band]))
    metrics["truth_sweep_error_db_max"] = float(np.max(err[band]))

    out = ctx.out_dir / "plant.h5"
    fg = np.geomspace(5, 0.5 / dt, 600)
    Pt = ct.ss(*truths[speeds[0]], dt)(np.exp(2j * np.pi * fg * dt))[:4, :4].transpose(2, 0, 1)
    bode_grid(ctx.figures / "plant_bode.png",
              [dict(f=fg, H=Pt, label="high-order plant (truth, 0 Hz)", style=dict(lw=0.8)),
               dict(f=f, H=P, label="sine-sweep FRD", style=dict(ls="none", marker=".", ms=3))],
              f"{r.name}: open-loop plant, high-order model vs sine-sweep FRD (Fig. 2.3)")
    return write_artefact(out, SCHEMA, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files, metrics=metrics,
                          systems=systems, data=data)


def _controller_system(K) -> System:
    return System.from_matrices(K.A, K.B, K.C, K.D, K.dt, [f"e{i}" for i in range(1, 5)], INPUT_NAMES,
                                OUTPUT_UNITS, INPUT_UNITS)


def _run_measured(ctx: StageContext, K) -> Path:
    """A real rig's records: checked, then stored in the same layout as the bench's; no truth."""
    spec = ctx.recipe.plant
    dt = ctx.recipe.dt_s
    data = {"experiments/dt_s": np.array(dt)}
    metrics: dict = {"source": "measured"}
    for name, p in (("prbs", spec.prbs_path), ("validation", spec.validation_path)):
        rec = read_record(p, dt)
        if name == "validation" and rec.excitation is None:
            from ..errors import DataError

            raise DataError(f"{p}: the validation record needs the excitation columns x1..x4 "
                            "(the closed-loop validation simulation is driven by them)")
        data[f"experiments/{name}/u"] = rec.u
        data[f"experiments/{name}/y"] = rec.y
        data[f"experiments/{name}/excitation"] = rec.excitation if rec.excitation is not None else np.zeros_like(rec.u)
        metrics[f"{name}_samples"] = int(len(rec.u))
    f, P = read_sweep(spec.sweep_path)
    data["experiments/sweep/freq_hz"] = f
    data["experiments/sweep/P_re"] = P.real
    data["experiments/sweep/P_im"] = P.imag
    metrics["sweep_n_freq"] = int(len(f))
    ctx.log(f"measured records read: {metrics['prbs_samples']} + {metrics['validation_samples']} samples, "
            f"{len(f)} sweep frequencies")
    inputs = dict(ctx.input_files, prbs_record=Path(spec.prbs_path), validation_record=Path(spec.validation_path),
                  sweep_record=Path(spec.sweep_path))
    return write_artefact(ctx.out_dir / "plant.h5", SCHEMA, recipe_sha256=ctx.recipe_hash, inputs=inputs,
                          metrics=metrics, systems={"initial": _controller_system(K)}, data=data)
