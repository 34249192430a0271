"""Stage ``verify``: every scenario of the recipe in closed loop against the truth plant
(nonlinear bench spindle with noise).  Writes ``verify.h5`` and ``verify.json`` (each gate with
pass/fail and its measured value) even when a gate fails; the CLI then exits 1."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from ..artefact import read_artefact, write_artefact
from ..bench.spindle import build_spindle
from ..errors import RecipeError
from ..figures import time_series
from ..recipe import BenchPlant, FEPlant, Recipe, section_sha256
from ..verify import detect_scenarios as dscn
from ..verify import scenarios as scn
from .context import StageContext

SCHEMA = "ambdesign.verify"


def recipe_hash(r: Recipe) -> str:
    return section_sha256(r.verify, r.plant, r.dt_s, r.detect)


def run(ctx: StageContext) -> Path:
    r = ctx.recipe
    if not isinstance(r.plant, (BenchPlant, FEPlant)) and r.verify.scenarios:
        raise RecipeError(
            f"{ctx.recipe_path}: verify.scenarios: the scenarios run on the nonlinear bench truth plant; "
            "with plant.source = file there is none to verify against (set verify.scenarios: [])")
    plant = read_artefact(ctx.input_files["plant"], "ambdesign.plant", required_systems=["initial"])
    stab = read_artefact(ctx.input_files["stabilise"], "ambdesign.stabilise", required_systems=["lqgi", "liftoff"])
    sp = build_spindle(r.plant) if r.verify.scenarios else None
    bank = None
    if any(sc.kind in ("fault", "healthy") for sc in r.verify.scenarios):
        det = read_artefact(ctx.input_files["detect"], "ambdesign.detect",
                            required=["threshold", "u0", "window_samples", "residual_sizes"])
        bank = dscn.DetectBank(det, r.detect.decision)
    ident_model = None
    results = []
    for sc in r.verify.scenarios:
        ctx.log(f"scenario {sc.name} ({sc.kind})")
        common = (r.dt_s, r.plant.substeps, r.plant.sensors.noise_std_um, r.plant.amplifier.command_limit_v)
        if sc.kind == "levitate":
            res = scn.levitate(sc, sp, plant.systems["initial"].to_control(), *common)
            title = "lift from the touchdown bearings with the initial controller and hold"
        elif sc.kind == "liftoff_lqgi":
            res = scn.liftoff_lqgi(sc, sp, stab.systems["liftoff"].to_control(), stab.systems["lqgi"].to_control(),
                                   float(stab.metrics["handover_s"]), *common)
            title = "lift with the lift-off LQGi, hand over to the LQGi, hold"
        elif sc.kind == "step_force":
            res = scn.step_force(sc, sp, stab.systems["lqgi"].to_control(), *common)
            title = f"step force {sc.force_n:g} N on actuator axis {sc.axis} with the LQGi"
        elif sc.kind in ("fault", "healthy"):
            K = stab.systems["lqgi"].to_control()
            if sc.kind == "fault":
                if sc.plant == "model":
                    if ident_model is None:
                        ident_model = _identified_model(ctx)
                    res = dscn.fault(sc, bank, ident_model, K, r.dt_s, 1, 0.0, None)
                else:
                    res = dscn.fault(sc, bank, sp, K, r.dt_s, r.plant.substeps, r.plant.sensors.noise_std_um,
                                     sp.clearance_m * 1e6)
                title = (f"faults on channels {sorted({f.channel for f in sc.faults})}, "
                         f"{'identified model, no noise' if sc.plant == 'model' else 'truth plant, noise'}")
            else:
                res = dscn.healthy(sc, bank, sp, K, r.dt_s, r.plant.substeps, r.plant.sensors.noise_std_um)
                title = "healthy: noise only, LQGi at standstill (truth plant)"
            _detect_figure(ctx.figures / f"verify_{sc.name}.png", res, f"{sc.name}: {title}")
            results.append(res)
            for gname, g in res.gates.items():
                ctx.log(f"  {'PASS' if g.passed else 'FAIL'} {gname}: {g.value:.4g} {g.op} {g.limit:.4g} {g.unit}")
            continue
        panels = [dict(y=res.series["y"], labels=["y1", "y2", "y3", "y4"], ylabel="position (um)"),
                  dict(y=res.series["gap"], labels=["front", "rear"], ylabel="radial at touchdown (um)",
                       hlines=[sp.clearance_m * 1e6]),
                  dict(y=res.series["u"], labels=["u1", "u2", "u3", "u4"], ylabel="command (V)")]
        time_series(ctx.figures / f"verify_{sc.name}.png", res.series["t"], panels,
                    f"{sc.name}: {title} (truth plant, noise)")
        results.append(res)
        for gname, g in res.gates.items():
            ctx.log(f"  {'PASS' if g.passed else 'FAIL'} {gname}: {g.value:.4g} {g.op} {g.limit:.4g} {g.unit}")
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
        for k, v in x.series.items():
            data[f"scenarios/{x.name}/{k}"] = v
    out = write_artefact(ctx.out_dir / "verify.h5", SCHEMA, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files,
                         metrics=metrics, data=data, attrs={"passed": passed})
    _write_json(ctx.out_dir / "verify.json", report)
    return out


def _identified_model(ctx: StageContext):
    """The design model, for the scenarios that run on it (fault_case1_ideal)."""
    m = read_artefact(ctx.input_files["identify"], "ambdesign.identify", required_systems=["model"]).systems["model"]
    return (m.A, m.B, m.C, m.D)


def _detect_figure(path: Path, res, title: str):
    """Figs. 3.1-3.4: each faulty channel with its estimates, then the activations."""
    s = res.series
    panels = []
    if "fault" in s:
        for i in range(4):
            if not np.any(s["fault"][:, i]):
                continue
            y = [s["fault_lagged"][:, i], s["f_hat"][:, i]]
            labels = [f"f{i + 1} (t - d)", f"GTDF f_hat{i + 1}"]
            lim = 2.0 * np.abs(s["fault"][:, i]).max()
            if s["direct_mask"][i]:
                y.append(s["f_direct"][:, i])
                peak = np.abs(s["f_direct"][:, i]).max()
                labels.append(f"direct UIO f_hat{i + 1}" + (f" (off scale: peak {peak:.3g} V)" if peak > lim else ""))
            panels.append(dict(y=np.column_stack(y), labels=labels, ylabel=f"fault {i + 1} (V)", ylim=(-lim, lim)))
    panels.append(dict(y=s["residual_norm"], labels=["r1", "r2", "r3", "r4"], ylabel="||r_i|| / eps_i", hlines=[1.0]))
    panels.append(dict(y=s["alpha"], labels=["alpha1", "alpha2", "alpha3", "alpha4"], ylabel="activation"))
    time_series(path, s["t"], panels, title)


def _write_json(path: Path, obj):
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        json.dump(obj, f, indent=2)
    os.replace(tmp, path)


def passed(path: Path) -> bool:
    art = read_artefact(path, SCHEMA)
    return bool(art.metrics.get("passed", 0.0))
