"""Stage ``verify``: every scenario of the recipe in closed loop against the truth plant
(nonlinear bench spindle with noise).  Writes ``verify.h5`` and ``verify.json`` (each gate with
pass/fail and its measured value) even when a gate fails; the CLI then exits 1."""

from __future__ import annotations

import functools
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from ..artefact import read_artefact, write_artefact
from ..bench.spindle import build_spindle
from ..errors import RecipeError
from ..recipe import BenchPlant, FEPlant, Recipe, section_sha256
from ..verify import registry
from ..verify.registry import DesignUnavailable, ScenarioContext
from .context import StageContext

SCHEMA = "ambdesign.verify"


def recipe_hash(r: Recipe) -> str:
    return section_sha256(r.verify, r.plant, r.dt_s, r.detect)


def run(ctx: StageContext) -> Path:
    """Each scenario of the recipe: look up its kind, run it on the truth plant, draw its figure,
    log its gates (a scenario that cannot run is recorded as failed); then the report."""
    c = _read_inputs(ctx)
    results = []
    for sc in ctx.recipe.verify.scenarios:
        ctx.log(f"scenario {sc.name} ({sc.kind})")
        res = registry.run_scenario(sc, c, ctx.figures)
        _log_gates(ctx, res)
        results.append(res)
    return _write(ctx, results)


def _read_inputs(ctx: StageContext) -> ScenarioContext | None:
    """The scenario context; every design is read from its artefact on first use (a scenario
    whose design is not there is recorded as failed, the others still run)."""
    r = ctx.recipe
    if not r.verify.scenarios:
        return None
    if not isinstance(r.plant, (BenchPlant, FEPlant)):
        raise RecipeError(
            f"{ctx.recipe_path}: verify.scenarios: the scenarios run on the nonlinear bench truth plant; "
            "with plant.source = file there is none to verify against (set verify.scenarios: [])")
    from ..verify.afc_scenarios import AFCDesign
    from ..verify.detect_scenarios import DetectBank

    f = ctx.input_files
    stab = functools.cache(lambda: read_artefact(f["stabilise"], "ambdesign.stabilise", required_systems=["lqgi", "liftoff"]))

    def dobc():
        inv = read_artefact(f["invert"], "ambdesign.invert")
        if "dobc_Q" not in inv.systems:
            why = np.asarray(inv.data.get("dobc_unavailable_reason", b"not designed")).astype(str)
            raise DesignUnavailable(f"{f['invert']}: no DOBC to verify: the invert stage's safety gate refused it ({why})")
        return tuple(inv.systems[k].to_control() for k in ("dobc_Q", "dobc_Ru", "dobc_Ry"))

    def identified():
        m = read_artefact(f["identify"], "ambdesign.identify", required_systems=["model"]).systems["model"]
        return (m.A, m.B, m.C, m.D)

    loaders = {
        "initial controller": lambda: read_artefact(f["plant"], "ambdesign.plant", required_systems=["initial"])
        .systems["initial"].to_control(),
        "lqgi": lambda: stab().systems["lqgi"].to_control(),
        "liftoff": lambda: stab().systems["liftoff"].to_control(),
        "handover_s": lambda: float(stab().metrics["handover_s"]),
        "detect bank": lambda: DetectBank(read_artefact(f["detect"], "ambdesign.detect", required=[
            "threshold", "u0", "window_samples", "residual_sizes"]), r.detect.decision),
        "afc design": lambda: AFCDesign(read_artefact(f["afc"], "ambdesign.afc", required_systems=[
            "lqgi_r1", "F_R", f"G_ur{r.afc.configuration}"])),
        "dobc": dobc,
        "identified model": identified,
    }
    sp = build_spindle(r.plant)
    return ScenarioContext(dt=r.dt_s, substeps=r.plant.substeps, noise_std_um=r.plant.sensors.noise_std_um,
                           command_limit_v=r.plant.amplifier.command_limit_v, clearance_um=sp.clearance_m * 1e6,
                           spindle=sp, alarm_level=r.detect.decision.alarm_level, loaders=loaders)


def _log_gates(ctx: StageContext, res):
    for gname, g in res.gates.items():
        ctx.log(f"  {'PASS' if g.passed else 'FAIL'} {gname}: {g.value:.4g} {g.op} {g.limit:.4g} {g.unit}"
                + (f" ({g.reason})" if g.reason else ""))


def _write(ctx: StageContext, results) -> Path:
    """verify.h5 (metrics, gate values, series, passed) and verify.json (the report)."""
    passed = all(x.passed for x in results)
    report = {
        "recipe": str(ctx.recipe_path),
        "passed": passed,
        "scenarios": {x.name: {"passed": x.passed, "gates": {k: g.as_dict() for k, g in x.gates.items()},
                               "metrics": x.metrics} for x in results},
    }
    metrics = {"passed": float(passed), "gates_total": float(sum(len(x.gates) for x in results)),
               "gates_failed": float(sum(not g.passed for x in results for g in x.gates.values()))}
    data = {}
    for x in results:
        for k, v in x.metrics.items():
            metrics[f"{x.name}.{k}"] = v
        for k, g in x.gates.items():
            metrics[f"{x.name}.gate.{k}"] = g.value if np.isfinite(g.value) else 1e300
            if g.reason:
                data[f"scenarios/{x.name}/{k}_reason"] = np.array(g.reason, dtype="S")
        for k, v in x.series.items():
            data[f"scenarios/{x.name}/{k}"] = v
    out = write_artefact(ctx.out_dir / "verify.h5", SCHEMA, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files,
                         metrics=metrics, data=data, attrs={"passed": passed})
    _write_json(ctx.out_dir / "verify.json", report)
    return out


def _write_json(path: Path, obj):
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        json.dump(obj, f, indent=2)
    os.replace(tmp, path)


def passed(path: Path) -> bool:
    art = read_artefact(path, SCHEMA)
    return bool(art.metrics.get("passed", 0.0))
