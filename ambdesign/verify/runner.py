"""verify's scenarios on worker processes (issue 19): each scenario one Dask task on forked
workers, dispatched dearest first, the results and the log in recipe order; or one after the
other in this process (one worker, or forking unsafe).  The stage (``ambdesign.stages.verify``)
reads the inputs, calls :func:`run_scenarios` and writes.

Cost (issue 19), figures on: on the default recipe (baseline artefacts, a machine loaded 16 to 18 deep on two
cores, so CPU seconds are the figures to compare): one after the other 35.0 s CPU in one process;
on two workers 38.0 s CPU in all, 16.0 s and 15.6 s of it in the two workers' scenarios, about
4.5 s in the parent (imports, inputs, the write).  spin_500hz, the longest scenario, is 10.5 s CPU
of 35 (its runs 5.5 s, its figures 5.0 s): less than half, so its runs are not split further.

Figures off, 2026-12-23 (serial, each scenario's CPU, old and new code alternated): 15.1 s CPU
before the simulator's caches (:func:`ambdesign.sim.engine.packed`, the block-diagonal
realisations, :func:`ambdesign.bench.experiments.levitated_state`), 14.1 s after; spin_500hz
4.1 s of it, healthy 3.1 s, spin_250hz_tones 1.7 s, dobc 1.2 s each.  The dispatch by
:func:`~ambdesign.verify.registry.cost` (which ranks the DOBC scenarios far too cheap: 3e4
against 4e5 for healthy, at 40 % of its CPU) still balances the two workers to 0.1 s
(8.2 and 8.1 s), so the runs of spin_500hz are still not split.

2026-12-24 (vp19, figures on as ``amb run`` draws them, old 86eecb7 and new alternated, load 17-23 on
two cores): ``amb verify`` 46.2 and 44.5 s CPU (user + sys, workers and figure processes included)
before, 40.0 and 41.6 after; the workers' scenarios 28.2 / 24.6 s before, 21.0 / 22.6 after.  The
cut is the AFC switch-on transients' powers (:func:`ambdesign.verify.afc_scenarios.modal_sum`,
1.53 -> 0.03 CPU-s in one process); the scheduler passed as its function saves dask.distributed's
import (0.2 CPU-s): those 1.7 CPU-s are the measured part of the ~4.5 CPU-s difference, the rest
is noise between alternated runs on a machine at load 17-23.  Serial, figures off, each scenario's
CPU (cProfile off, loaded): healthy_500hz 6.1 s (600 000 samples spinning: the truth with the
LQGi 3.1-3.9 s, 1.5-1.9e5 samples/s, the 80-state residual bank on the record 1.6-2.3 s), spin_500hz 4.6, healthy 2.7, spin_250hz_tones 2.3,
gafc_realisations 1.9, dobc 1.4 each; the two workers stay balanced (9.5 and 9.1 s).  The parent's
serial part is about 9 s CPU: imports about 3, the input check 1.9, the inputs 1.0, the write of the
16 MB verify.h5 2.1 and the CLI's reading it back 2.0 (measured under cProfile)."""

from __future__ import annotations

import os
import time

import numpy as np

from ..artefact import files_read, note_read
from ..runtime import can_fork, default_workers, deferred_figures, ensure_blas_pinned, frozen_heap, worker_init
from . import registry
from .registry import ScenarioContext


def _serial(ctx, scenarios: list, c: ScenarioContext) -> list:
    """The scenarios one after the other in this process (one worker, or forking unsafe), BLAS on
    one thread as on the workers (:func:`ambdesign.runtime.ensure_blas_pinned`)."""
    ensure_blas_pinned()
    results = []
    for sc in scenarios:
        ctx.log(f"scenario {sc.name} ({sc.kind})")
        res = registry.run_scenario(sc, c, ctx.figures if ctx.figures_on else None)
        log_gates(ctx, res)
        results.append(res)
    return results


def _gathered(ctx, out, n: int) -> tuple[list, dict]:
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


def run_scenarios(ctx, scenarios: list, c: ScenarioContext | None, workers: int | None = None) -> list:
    """:func:`ambdesign.verify.registry.run_scenario` for each scenario, its figures drawn where
    it ran; the results and the log in recipe order.

    ``ctx`` is the stage's :class:`~ambdesign.stages.context.StageContext` (its ``log``, its
    figure folder and ``figures_on``, its recipe, which may be a recording view).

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

    The figures are drawn by the worker after the run, on processes forked from it two at a time
    (:func:`ambdesign.runtime.deferred_figures`): they cost as much CPU as the runs of the spin scenarios
    (measured on the default recipe, serially: 16.6 s of figures against 19.0 s of runs), so
    drawing them in this process would serialise half the work, and one after the other on the
    worker they kept the last spin scenario's worker busy while the other idled.  What a worker read
    (the input files' digests, the recipe fields) is noted here as if read here; an exception
    that is not a scenario failure (those become failed results inside the run) is raised here,
    with the worker's traceback as a note, and the CLI's net makes it exit 3."""
    if c is None:
        return []
    n = min(default_workers() if workers is None else workers, len(scenarios))
    if n <= 1 or not can_fork():
        return _serial(ctx, scenarios, c)
    import dask
    import dask.multiprocessing

    # longest first: the task dask dispatches first (dask.order ranks independent tasks by their key names) gets
    # the dearest scenario
    rank = sorted(range(len(scenarios)), key=lambda i: (-registry.cost(scenarios[i], c.dt), i))
    keys = _dispatch_keys(len(scenarios))
    ctx.log(f"{len(scenarios)} scenarios on {n} worker processes, longest first: "
            + ", ".join(scenarios[i].name for i in rank))
    tasks = [dask.delayed(_scenario_task, pure=False)(i, dask_key_name=k) for k, i in zip(keys, rank)]
    _JOB.update(ctx=ctx, scenarios=scenarios, c=c)
    try:
        # chunksize 1: one scenario per dispatch; the workers fork with the heap frozen (runtime.frozen_heap).
        # The scheduler is given as the function ("processes" names the same one): by its name dask first imports
        # dask.distributed to look for a client (issue 19: 0.2 CPU-s, 0.5 s wall
        # on a loaded machine, in this process before the workers start; cProfile had inflated it to 1.2 s)
        with dask.config.set({"multiprocessing.context": "fork"}), frozen_heap():
            out = dask.compute(*tasks, scheduler=dask.multiprocessing.get, num_workers=n, chunksize=1,
                               initializer=worker_init)
    except Exception as exc:  # noqa: BLE001 - a worker's exception, raised as itself
        raise _unwrapped(exc) from None
    finally:
        _JOB.clear()
    results, cpu = _gathered(ctx, out, len(scenarios))
    for sc, res in zip(scenarios, results):
        ctx.log(f"scenario {sc.name} ({sc.kind})")
        log_gates(ctx, res)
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
        with deferred_figures(ctx.figures_on):  # a scenario's figures on processes forked from the worker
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


def log_gates(ctx, res):
    """One line per gate of ``res`` on ``ctx.log`` (and the reason a scenario does not apply)."""
    if res.not_applicable:
        ctx.log(f"  NOT APPLICABLE: {res.not_applicable}")
    for gname, g in res.gates.items():
        value = "n/a" if np.isnan(g.value) else f"{g.value:.4g}"  # a value that could not be measured
        ctx.log(f"  {'PASS' if g.passed else 'FAIL'} {gname}: {value} {g.op} {g.limit:.4g} {g.unit}"
                + (f" ({g.reason})" if g.reason else ""))
