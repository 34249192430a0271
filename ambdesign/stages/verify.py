"""Stage ``verify``: every scenario of the recipe in closed loop against the truth plant
(nonlinear bench spindle with noise).  Writes ``verify.h5`` and ``verify.json`` (each gate with
pass/fail and its measured value) even when a gate fails; the CLI then exits 1.

Cost (issue 19): the scenarios are independent and run as Dask process tasks, the dearest first
(:func:`run_scenarios`).  On the default recipe (baseline artefacts, a machine loaded 16 to 18
deep on two cores, so CPU seconds are the figures to compare): one after the other 35.0 s CPU in
one process; on two workers 38.0 s CPU in all, 16.0 s and 15.6 s of it in the two workers'
scenarios, about 4.5 s in the parent (imports, inputs, the write).  spin_500hz, the longest
scenario, is 10.5 s CPU of 35 (its runs 5.5 s, its figures 5.0 s): less than half, so its runs
are not split further."""

from __future__ import annotations

import functools
import json
import os
import time
from pathlib import Path

import numpy as np

from ..artefact import atomic_output, files_read, note_read
from ..artefacts import (AFCArtefact, DetectArtefact, IdentifyArtefact, InvertArtefact, PlantArtefact,
                         StabiliseArtefact, VerifyArtefact)
from ..bench.spindle import build_spindle
from ..errors import ArtefactError
from ..recipe import FilePlant
from ..runtime import can_fork, default_workers, worker_init
from ..verify import linear, registry
from ..verify.registry import DesignUnavailable, ScenarioContext
from .context import StageContext

def run(ctx: StageContext) -> Path:
    """Each scenario of the recipe: look up its kind, run it on the truth plant, draw its figure,
    log its gates (a scenario that cannot run is recorded as failed); then the report.  The
    scenarios run as Dask tasks on :func:`ambdesign.runtime.default_workers` processes
    (:func:`run_scenarios`); the results are the same for any number of workers."""
    c = _read_inputs(ctx)
    results = run_scenarios(ctx, list(ctx.recipe.verify.scenarios), c)
    return _write(ctx, results)


def _serial(ctx: StageContext, scenarios: list, c: ScenarioContext) -> list:
    """The scenarios one after the other in this process (one worker, or forking unsafe)."""
    results = []
    for sc in scenarios:
        ctx.log(f"scenario {sc.name} ({sc.kind})")
        res = registry.run_scenario(sc, c, ctx.figures if ctx.figures_on else None)
        _log_gates(ctx, res)
        results.append(res)
    return results


def _gathered(ctx: StageContext, out, n: int) -> tuple[list, dict]:
    """The workers' results in recipe order, and their CPU seconds by worker process; what each
    worker read (the input files' digests, the recipe fields) noted here as if read here."""
    by_index, cpu = {}, {}
    for i, res, files, reads, t_cpu, pid in out:
        for path, digest in files.items():
            note_read(path, digest)  # checked against the stage's key digests as in the worker
        if reads:
            getattr(ctx.recipe, "_reads").update(reads)  # a recording recipe view (tests/test_contracts.py)
        by_index[i] = res
        cpu[pid] = cpu.get(pid, 0.0) + t_cpu
    return [by_index[i] for i in range(n)], cpu


def run_scenarios(ctx: StageContext, scenarios: list, c: ScenarioContext | None, workers: int | None = None) -> list:
    """:func:`ambdesign.verify.registry.run_scenario` for each scenario, its figures drawn where
    it ran; the results and the log in recipe order.

    With two or more workers (``workers``, else ``AMB_WORKERS``, default 2) and where forking is
    safe (:func:`ambdesign.runtime.can_fork`), each scenario is one task on the Dask "processes"
    scheduler: forked workers (they inherit the truth spindle and the design loaders; each loads
    only the designs its own scenarios ask for), one BLAS thread each
    (:func:`ambdesign.runtime.worker_init`), dispatched longest first by
    :func:`ambdesign.verify.registry.cost` (the longest-processing-time rule: the long spin
    scenarios start at once, the short ones fill in behind them).  Each scenario draws its own
    random numbers from its recipe seed, so the results do not depend on where or in which order
    it ran (``AMB_WORKERS=1`` gives the same verify.h5).  Otherwise they run one after the other
    in this process, as before.

    The figures are drawn in the worker after the run: they cost as much CPU as the runs of the
    spin scenarios (measured on the default recipe, serially: 16.6 s of figures against 19.0 s
    of runs), so drawing them in this process would serialise half the work.  What a worker read
    (the input files' digests, the recipe fields) is noted here as if read here; an exception
    that is not a scenario failure (those become failed results inside the run) is raised here,
    with the worker's traceback as a note, and the CLI's net makes it exit 3."""
    if c is None:
        return []
    n = min(default_workers() if workers is None else workers, len(scenarios))
    if n <= 1 or not can_fork():
        return _serial(ctx, scenarios, c)
    import dask

    # longest first: the task dask dispatches first (dask.order ranks independent tasks by their key names) gets
    # the dearest scenario
    rank = sorted(range(len(scenarios)), key=lambda i: (-registry.cost(scenarios[i], c.dt), i))
    keys = _dispatch_keys(len(scenarios))
    ctx.log(f"{len(scenarios)} scenarios on {n} worker processes, longest first: "
            + ", ".join(scenarios[i].name for i in rank))
    tasks = [dask.delayed(_scenario_task, pure=False)(i, dask_key_name=k) for k, i in zip(keys, rank)]
    _JOB.update(ctx=ctx, scenarios=scenarios, c=c)
    try:
        with dask.config.set({"multiprocessing.context": "fork"}):  # chunksize 1: one scenario per dispatch
            out = dask.compute(*tasks, scheduler="processes", num_workers=n, chunksize=1, initializer=worker_init)
    except Exception as exc:  # noqa: BLE001 - a worker's exception, raised as itself
        raise _unwrapped(exc) from None
    finally:
        _JOB.clear()
    results, cpu = _gathered(ctx, out, len(scenarios))
    for sc, res in zip(scenarios, results):
        ctx.log(f"scenario {sc.name} ({sc.kind})")
        _log_gates(ctx, res)
    ctx.log(f"scenarios: {sum(cpu.values()):.1f} s CPU in the workers ("
            + ", ".join(f"{t:.1f}" for t in sorted(cpu.values(), reverse=True)) + " s each)")
    return results


#: What the forked workers inherit (the stage context, the scenarios, the scenario context): set
#: by :func:`run_scenarios` just before the pool forks, cleared after.
_JOB: dict = {}


class WorkerError(Exception):
    """A worker's exception, pickled (``payload``) with its formatted traceback (``text``)."""

    def __init__(self, payload: bytes, text: str):
        super().__init__(payload, text)
        self.payload, self.text = payload, text


def _scenario_task(i: int) -> tuple:
    """Scenario ``i`` of :data:`_JOB` in a worker (set up by :func:`ambdesign.runtime.worker_init`):
    its result, the files it read with their digests, the recipe fields it read (a recording
    view), its CPU seconds and the worker's process id.  An exception is raised as :class:`WorkerError`, whatever its type
    (dask re-raises what it can unpickle, under a type of its own)."""
    import pickle
    import traceback

    job = _JOB
    t0 = time.process_time()
    try:
        ctx = job["ctx"]
        res = registry.run_scenario(job["scenarios"][i], job["c"], ctx.figures if ctx.figures_on else None)
    except Exception as exc:  # noqa: BLE001 - raised again in the parent
        text = "".join(traceback.format_exception(exc))
        try:
            payload = pickle.dumps(exc)
            pickle.loads(payload)
        except Exception:  # noqa: BLE001 - an exception that does not pickle: its text
            payload = pickle.dumps(RuntimeError(f"{type(exc).__name__}: {exc}"))
        raise WorkerError(payload, text) from None
    reads = getattr(job["ctx"].recipe, "_reads", None)
    return i, res, files_read(), set(reads) if reads else None, time.process_time() - t0, os.getpid()


def _unwrapped(exc: BaseException) -> BaseException:
    """The exception a worker raised (:class:`WorkerError`, as dask re-raises it), as itself, with
    the worker's traceback as a note; any other exception (dask's own) as it is."""
    import pickle

    w = exc if isinstance(exc, WorkerError) else getattr(exc, "exception", None)
    if not isinstance(w, WorkerError):
        return exc
    orig = pickle.loads(w.payload)
    orig.add_note(f"raised in a verify worker process:\n{w.text.rstrip()}")
    return orig


def _dispatch_keys(n: int) -> list[str]:
    """``n`` task keys in the order the Dask local scheduler dispatches independent tasks
    (:func:`dask.order.order`, which breaks ties between equal tasks by the key's name)."""
    import dask
    from dask.order import order

    names = [f"verify-scenario-{j:03d}" for j in range(n)]
    graph = {}
    for k in names:
        graph.update(dict(dask.delayed(_scenario_task, pure=False)(0, dask_key_name=k).dask))
    o = order(graph)
    return sorted(names, key=o.__getitem__)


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
            return InvertArtefact.read(f["invert"]).dobc_systems()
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


def _log_gates(ctx: StageContext, res):
    if res.not_applicable:
        ctx.log(f"  NOT APPLICABLE: {res.not_applicable}")
    for gname, g in res.gates.items():
        value = "n/a" if np.isnan(g.value) else f"{g.value:.4g}"  # a value that could not be measured
        ctx.log(f"  {'PASS' if g.passed else 'FAIL'} {gname}: {value} {g.op} {g.limit:.4g} {g.unit}"
                + (f" ({g.reason})" if g.reason else ""))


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
        art.metrics.update({f"{x.name}.{k}": v for k, v in x.metrics.items()})
        # a gate's value as a metric where it is a number (an infinite one stays in the gate record only)
        art.metrics.update({f"{x.name}.gate.{k}": g.value for k, g in x.gates.items() if np.isfinite(g.value)})
        art.gates.update({f"{x.name}.{k}": g for k, g in x.gates.items()})
        art.series[x.name] = dict(x.series)
        if x.not_applicable:
            art.metrics[f"{x.name}.not_applicable"] = 1.0
            art.series[x.name]["not_applicable_reason"] = np.array(x.not_applicable, dtype="S")
        art.series[x.name].update({f"{k}_reason": np.array(g.reason, dtype="S") for k, g in x.gates.items() if g.reason})
    out = art.write(ctx.out_dir, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files)
    _write_json(ctx.out_dir / "verify.json", report)
    return out


def _write_json(path: Path, obj):
    """verify.json, atomically and with the umask's mode, like the artefacts; strict JSON (a NaN
    as null, an infinite gate value such as a diverged run's as "inf")."""
    from ..export import jsonable

    with atomic_output(path) as tmp:
        Path(tmp).write_text(json.dumps(jsonable(obj), indent=2, allow_nan=False))


def passed(path: Path) -> bool:
    return bool(VerifyArtefact.read(path).metrics.get("passed", 0.0))
