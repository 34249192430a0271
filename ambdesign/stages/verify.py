"""Stage ``verify``: every scenario of the recipe in closed loop against the truth plant
(nonlinear bench spindle with noise).  Writes ``verify.h5`` and ``verify.json`` (each gate with
pass/fail and its measured value) even when a gate fails; the CLI then exits 1.

The scenarios run on worker processes by :func:`ambdesign.verify.runner.run_scenarios` (its
module documents the orchestration and its cost); this file holds the stage's contract: read the
inputs, run the scenarios, write."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

from ..artefact import atomic_output
from ..artefacts import (AFCArtefact, DetectArtefact, IdentifyArtefact, InvertArtefact, PlantArtefact,
                         StabiliseArtefact, VerifyArtefact)
from ..bench.spindle import build_spindle
from ..errors import ArtefactError
from ..recipe import FilePlant
from ..verify import linear, runner
from ..verify.registry import DesignUnavailable, ScenarioContext
from .context import StageContext


def run(ctx: StageContext) -> Path:
    """Each scenario of the recipe: look up its kind, run it on the truth plant, draw its figure,
    log its gates (a scenario that cannot run is recorded as failed); then the report.  The
    scenarios run as Dask tasks on :func:`ambdesign.runtime.default_workers` processes
    (:func:`ambdesign.verify.runner.run_scenarios`); the results are the same for any number of
    workers."""
    c = _read_inputs(ctx)
    results = runner.run_scenarios(ctx, list(ctx.recipe.verify.scenarios), c)
    return _write(ctx, results)


def _read_inputs(ctx: StageContext) -> ScenarioContext | None:
    """The scenario context; every design is read from its artefact on first use (a scenario
    whose design is not there is recorded as failed, the others still run)."""
    r = ctx.recipe
    if not r.verify.scenarios:
        return None
    # the recipe refuses scenarios on measured records (Recipe._scenarios_need_a_plant_model)
    from ..verify.afc_scenarios import AFCDesign
    from ..verify.detect_scenarios import DetectBank

    f = ctx.input_files
    stab = functools.cache(lambda: StabiliseArtefact.read(f["stabilise"]))

    def dobc():
        try:
            from ..verify.dobc_scenarios import DOBCSchedule

            return DOBCSchedule.of(InvertArtefact.read(f["invert"]))  # the filter for a scenario's speed
        except ArtefactError as exc:
            raise DesignUnavailable(str(exc)) from None

    def identified():
        m = IdentifyArtefact.read(f["identify"]).model
        return (m.A, m.B, m.C, m.D)

    loaders = {
        "initial controller": lambda: PlantArtefact.read(f["plant"]).initial.to_control(),
        "lqgi": lambda: stab().lqgi.to_control(),
        "liftoff": lambda: stab().liftoff.to_control(),
        "handover_s": lambda: float(stab().metrics["handover_s"]),
        "handover prediction": lambda: stab().metrics.get("handover_transient_predicted_um"),
        "detect bank": lambda: DetectBank(DetectArtefact.read(f["detect"]), r.detect.decision),
        "afc design": lambda: AFCDesign(AFCArtefact.read(f["afc"])),
        "dobc": dobc,
        "identified model": identified,
    }
    if isinstance(r.plant, FilePlant):  # the file's model as plant.h5 holds it (ambdesign.verify.linear)
        P = PlantArtefact.read(f["plant"]).truth[0.0]
        return ScenarioContext(dt=r.dt_s, substeps=1, noise_std_um=r.plant.noise_std_um, command_limit_v=None,
                               clearance_um=None, spindle=None, alarm_level=r.detect.decision.alarm_level,
                               loaders=loaders, linear_plant=(P.A, P.B, P.C, P.D), plant_label=linear.label(r.plant.path))
    sp = build_spindle(r.plant)
    return ScenarioContext(dt=r.dt_s, substeps=r.plant.substeps, noise_std_um=r.plant.sensors.noise_std_um,
                           command_limit_v=r.plant.amplifier.command_limit_v, clearance_um=sp.clearance_m * 1e6,
                           spindle=sp, alarm_level=r.detect.decision.alarm_level, loaders=loaders)


def _write(ctx: StageContext, results) -> Path:
    """verify.h5 (metrics, gate values, series, passed) and verify.json (the report)."""
    passed = all(x.passed for x in results)
    report = {
        "recipe": str(ctx.recipe_path),
        "passed": passed,
        "plant": linear.label(ctx.recipe.plant.path) if isinstance(ctx.recipe.plant, FilePlant) else linear.TRUTH_LABEL,
        "scenarios": {x.name: {"passed": None if x.not_applicable else x.passed, "gates": {k: g.as_dict() for k, g in x.gates.items()},
                               "metrics": x.metrics, **linear.applicability(x)} for x in results},
        "not_applicable": {x.name: x.not_applicable for x in results if x.not_applicable},
    }
    art = VerifyArtefact(passed=passed, metrics={
        "passed": float(passed), "gates_total": float(sum(len(x.gates) for x in results)),
        "gates_failed": float(sum(not g.passed for x in results for g in x.gates.values()))})
    for x in results:
        # a metric where it is a finite number (or None); a diverged run's overflowed figures (NaN, Inf) stay in
        # verify.json only, the count recorded, and its gates fail on them (n/a): a failed verify (exit 1), not a
        # refused write (zoo-s0-023's levitate, s44: the lift's position record overflowed)
        bad = [k for k, v in x.metrics.items() if _nonfinite(v)]
        art.metrics.update({f"{x.name}.{k}": v for k, v in x.metrics.items() if k not in bad})
        if bad:
            art.metrics[f"{x.name}.nonfinite_metrics"] = float(len(bad))
        # a gate's value as a metric where it is a number (an infinite one stays in the gate record only)
        art.metrics.update({f"{x.name}.gate.{k}": g.value for k, g in x.gates.items() if np.isfinite(g.value)})
        art.gates.update({f"{x.name}.{k}": g for k, g in x.gates.items()})
        art.series[x.name], cut, dropped = _finite_series(x.series)
        if cut is not None:  # the time the run overflowed
            art.metrics[f"{x.name}.series_cut_at_s"] = cut
        if dropped:  # series off the time axis (spectra) with an overflowed entry: left out, named
            art.series[x.name]["nonfinite_series_dropped"] = np.array(", ".join(dropped), dtype="S")
        if x.not_applicable:
            art.metrics[f"{x.name}.not_applicable"] = 1.0
            art.series[x.name]["not_applicable_reason"] = np.array(x.not_applicable, dtype="S")
        art.series[x.name].update({f"{k}_reason": np.array(g.reason, dtype="S") for k, g in x.gates.items() if g.reason})
    out = art.write(ctx.out_dir, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files)
    _write_json(ctx.out_dir / "verify.json", report)
    return out


def _nonfinite(v) -> bool:
    """Whether a metric's value is a number, or a list of numbers, with a NaN or Inf in it.  None is not: it
    is the not-applicable entry (verify.h5 keeps it as absent, in its ``not_applicable`` list); text is not
    either."""
    if v is None or isinstance(v, (str, bytes)):
        return False
    if isinstance(v, (list, tuple, np.ndarray)):
        return any(_nonfinite(x) for x in np.asarray(v, dtype=object).ravel())
    try:
        return not np.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def _finite_series(series: dict) -> tuple[dict, float | None, list[str]]:
    """A scenario's series as verify.h5 can hold them after a diverged run (NaN or Inf in its records).

    The series on the time axis (the first dimension the length of ``t``) are cut at the first sample at
    which any of them overflowed, so that verify.h5 holds the run as far as it is a number; the other
    numeric series (spectra, windows) with a non-finite entry are left out and named.  Returns (series, the
    time of the cut (s; None when nothing was cut or without ``t``), the names left out).  Empty series and
    series without an overflow are kept as they are."""
    num = {k: np.asarray(v) for k, v in series.items() if np.issubdtype(np.asarray(v).dtype, np.number)}
    bad = {k for k, v in num.items() if v.size and not np.all(np.isfinite(v))}
    if not bad:
        return dict(series), None, []
    t = num.get("t")
    n_t = len(t) if t is not None and t.ndim == 1 else None
    on_t = {k for k, v in num.items() if n_t is not None and v.ndim and len(v) == n_t}
    rows = [np.nonzero(~np.isfinite(num[k].reshape(n_t, -1)).all(axis=1))[0][0] for k in bad & on_t]
    k0 = min(rows) if rows else None
    dropped = sorted(bad - on_t)
    out = {k: (v[:k0] if k in on_t and k0 is not None else v) for k, v in series.items() if k not in dropped}
    return out, (None if k0 is None else float(t[k0])), dropped


def _write_json(path: Path, obj):
    """verify.json, atomically and with the umask's mode, like the artefacts; strict JSON (a NaN
    as null, an infinite gate value such as a diverged run's as "inf")."""
    from ..export import jsonable

    with atomic_output(path) as tmp:
        Path(tmp).write_text(json.dumps(jsonable(obj), indent=2, allow_nan=False))


def passed(path: Path) -> bool:
    return bool(VerifyArtefact.read(path).metrics.get("passed", 0.0))
