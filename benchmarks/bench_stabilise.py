"""Wall and CPU time of the stabilise stage before and after issue 19, measured in the same run,
and whether both write the same design.  Prints one JSON object.

    python benchmarks/bench_stabilise.py [--recipe recipes/ambs.yaml] [--inputs artefacts]
                                         [--work DIR] [--variants before,after_serial,after]

Each variant runs the whole stage (read, search, gate, figures, write) in a fresh Python process
on a copy of ``--inputs`` (a folder holding that recipe's plant.h5 and identify.h5, e.g. the one
``make run`` writes):

- ``before``: the evaluation before issue 19 (``legacy=True``: scipy's Riccati solver, one LU
  solve per frequency, every figure of every candidate), the two searches one after the other;
- ``after_serial``: today's evaluation, ``AMB_WORKERS=1`` (one process: the CPU cost alone);
- ``after``: today's default (``AMB_WORKERS`` unset: the two searches as Dask tasks on two
  forked worker processes, one BLAS thread each).

CPU seconds are user + sys of the process and every process it waited for (its Dask workers),
from ``getrusage(RUSAGE_CHILDREN)``; on a shared machine they, not the wall seconds, are the
comparable figure.  ``search_*`` is the weight search alone, timed inside the process, and
``search_cpu_per_goal_s`` each goal's search (``time.process_time`` where it ran: the stage's
process or a Dask worker).  ``idle_2core_wall_estimate_s`` of ``after`` is the CPU time outside
the searches plus the longer search: the wall time the stage takes on two idle cores (when the
machine is loaded, the measured wall is not that).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = ("before", "after_serial", "after")


def _cpu(who) -> float:
    r = resource.getrusage(who)
    return r.ru_utime + r.ru_stime


def _child(variant: str, recipe: Path, out: Path) -> None:
    """Run the stage in this process with ``variant``'s search; print the search's own times."""
    from functools import partial

    from ambdesign import pipeline
    from ambdesign.recipe import load_recipe
    from ambdesign.runtime import pin_blas_threads
    from ambdesign.stabilise import search as S
    from ambdesign.stages import stabilise as stage

    pin_blas_threads()
    base = partial(S.search_goals, workers=1, legacy=True) if variant == "before" else S.search_goals
    timing, goal_cpu = {}, {}
    search = S.search

    def timed_search(*a, log=lambda s: None, **k):  # forked workers inherit this: each goal's CPU
        c = time.process_time()
        res = search(*a, log=log, **k)
        log(f"cpu {time.process_time() - c:.3f}")
        return res

    def timed(*a, log=lambda s: None, **k):
        def record(line):
            name, _, rest = line.partition(": ")
            if rest.startswith("cpu "):
                goal_cpu[name] = float(rest[4:])
            log(line)

        t, c = time.perf_counter(), _cpu(resource.RUSAGE_SELF) + _cpu(resource.RUSAGE_CHILDREN)
        res = base(*a, log=record, **k)
        timing.update(search_wall_s=time.perf_counter() - t,
                      search_cpu_s=_cpu(resource.RUSAGE_SELF) + _cpu(resource.RUSAGE_CHILDREN) - c)
        return res

    S.search, stage.search_goals = timed_search, timed
    pipeline.run_stage(pipeline.BY_NAME["stabilise"], load_recipe(recipe), recipe, out, force=True, quiet=True)
    print(json.dumps({**timing, "search_cpu_per_goal_s": goal_cpu}))


def _run(variant: str, recipe: Path, inputs: Path, work: Path) -> dict:
    out = work / variant
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    for f in inputs.glob("*.h5"):
        shutil.copy2(f, out / f.name)
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg",
               PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    env.pop("AMB_WORKERS", None)
    if variant == "after_serial":
        env["AMB_WORKERS"] = "1"
    c0, t0 = _cpu(resource.RUSAGE_CHILDREN), time.perf_counter()
    p = subprocess.run([sys.executable, __file__, "--child", variant, "--recipe", str(recipe), "--out", str(out)],
                       env=env, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _cpu(resource.RUSAGE_CHILDREN) - c0
    if p.returncode:
        raise SystemExit(f"{variant}: exit {p.returncode}\n{p.stderr}")
    inner = json.loads(p.stdout.strip().splitlines()[-1])
    goals = inner.pop("search_cpu_per_goal_s")
    res = {"wall_s": round(wall, 2), "cpu_s": round(cpu, 2), **{k: round(v, 2) for k, v in inner.items()},
           "search_cpu_per_goal_s": {k: round(v, 2) for k, v in goals.items()}}
    if variant == "after" and goals:
        # the wall time on two idle cores: everything but the searches, then the longer search
        res["idle_2core_wall_estimate_s"] = round(cpu - sum(goals.values()) + max(goals.values()), 2)
    return {**res, "artefact": str(out / "stabilise.h5")}


def _same_design(a: Path, b: Path) -> dict:
    """Largest relative difference (by the largest entry) of the controllers' matrices and the
    stage's metrics between two stabilise.h5."""
    import numpy as np

    from ambdesign.artefacts import StabiliseArtefact

    A, B = StabiliseArtefact.read(a, force=True), StabiliseArtefact.read(b, force=True)
    rel = lambda x, y: float(np.max(np.abs(np.asarray(x, float) - np.asarray(y, float))) /  # noqa: E731
                             max(np.max(np.abs(np.asarray(y, float))), 1e-300))
    mats = max(rel(getattr(getattr(A, s), m), getattr(getattr(B, s), m))
               for s in ("lqgi", "liftoff", "G_r1", "G_r2") for m in "ABCD")
    mets = max(rel(A.metrics[k], B.metrics[k]) for k in B.metrics
               if isinstance(B.metrics[k], (int, float, list)) and not k.endswith("seconds"))
    return {"controller_matrices_max_rel_diff": mats, "metrics_max_rel_diff": mets}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", type=Path, default=ROOT / "recipes" / "ambs.yaml")
    ap.add_argument("--inputs", type=Path, default=ROOT / "artefacts", help="folder with plant.h5 and identify.h5")
    ap.add_argument("--work", type=Path, default=None, help="where the variants write (default: a temporary folder)")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--child", choices=VARIANTS, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        _child(a.child, a.recipe, a.out)
        return 0
    work = a.work or Path(tempfile.mkdtemp(prefix="bench_stabilise_"))
    variants = [v for v in a.variants.split(",") if v]
    res = {v: _run(v, a.recipe.resolve(), a.inputs.resolve(), work) for v in variants}
    report = {"recipe": str(a.recipe), "cores": os.cpu_count(), "load_avg_1min": os.getloadavg()[0], "variants": res}
    if "before" in res:
        b = res["before"]
        for v in variants[1:]:
            r = res[v]
            r["speedup_cpu"] = round(b["cpu_s"] / r["cpu_s"], 2)
            r["speedup_wall"] = round(b["wall_s"] / r["wall_s"], 2)
            r["same_design_as_before"] = _same_design(Path(r["artefact"]), Path(b["artefact"]))
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
