"""The afc stage's parallel batches on two threads, from per-task CPU seconds (issue 19).  Prints JSON.

    python benchmarks/bench_afc_schedule.py RECIPE OUT_DIR
    python benchmarks/bench_afc_schedule.py --compare RECIPE OUT_DIR [REPEATS]

``OUT_DIR`` holds the chain's artefacts up to ``invert.h5`` (a copy: ``afc.h5`` is rewritten, figures
off).  The ambdesign found first on ``sys.path`` runs: for the code before this benchmark, a
``git archive REV | tar -x -C DIR`` checkout on ``PYTHONPATH``.

How it is measured, and why so: on a shared machine (load 6 to 11 on two cores in session s33) wall
times say nothing about a two-thread schedule, but each task's CPU seconds do.  Every call of
:func:`ambdesign.afc.analysis.run_parallel` (and the copy ``ambdesign.afc.design`` imported) runs its
tasks one after the other with each task's ``time.process_time`` recorded (a batch inside a task runs
unrecorded, as part of it); the rest of the stage's design (``stages.afc._design``) is serial.  The
two-thread wall of the design is then the serial part plus each batch's makespan under list
scheduling (each task to the thread that frees first) in the dispatch order: the list order (the code
after issue 19's ordered keys) or random orders (dask's random ``pure=False`` keys before them: 500
draws, mean and range).  The GIL is not modelled: about 10 % of a task is Python (measured: 0.2-0.3 ms
of 3.5 ms per N = 83 loop), so the figures are lower bounds by that much.

``--compare`` (issue 19, the gain searches that keep their rows' eigenvalues): the stage run serially
(``AMB_THREADS=1``, figures off) with the old searches (``analysis.SEARCH_PRUNED = False``, the
references :func:`ambdesign.afc.analysis._search_delay_reference` and ``choose_gain_reference``) and
the new ones (and the chirp analysis's frozen speed limit one polynomial at a time,
``chirp.frozen_speed_limit_reference``, against the stacked solve), alternated in one process
``REPEATS`` times (default 2), each run's stage CPU seconds
(``time.process_time``) and wall, the CPU seconds inside the delay searches and inside the comparison
laws' gain searches, the stage's dominant-pole solves (``_dominant_of`` calls), and
whether every metric of afc.h5 (timings aside) is equal between the two (bit for bit).
"""

from __future__ import annotations

import json
import os
import random
import sys
import time
from pathlib import Path

os.environ["AMB_THREADS"] = "1"


def makespan(durations: list[float], threads: int = 2) -> float:
    """List scheduling: each task, in order, to the thread that frees first; the last end."""
    free = [0.0] * threads
    for d in durations:
        i = free.index(min(free))
        free[i] += d
    return max(free)


def main(recipe: Path, out: Path) -> dict:
    from ambdesign.runtime import pin_blas_threads

    pin_blas_threads()
    import ambdesign
    import ambdesign.afc.analysis as an
    import ambdesign.afc.design as de
    import ambdesign.stages.afc as sa
    from ambdesign.contracts import STAGES
    from ambdesign.pipeline import run_stage
    from ambdesign.recipe import load_recipe

    batches, depth, seconds = [], [0], {}

    def recorded(tasks):
        if depth[0]:
            return [t() for t in tasks]
        depth[0] += 1
        out_, cpu = [], []
        try:
            for t in tasks:
                c = time.process_time()
                out_.append(t())
                cpu.append(time.process_time() - c)
        finally:
            depth[0] -= 1
        batches.append(cpu)
        return out_

    an.run_parallel = de.run_parallel = recorded
    design = sa._design

    def timed(*a, **k):
        c = time.process_time()
        try:
            return design(*a, **k)
        finally:
            seconds["design"] = time.process_time() - c

    sa._design = timed
    stage = next(s for s in STAGES if s.name == "afc")
    c0 = time.process_time()
    run_stage(stage, load_recipe(recipe), recipe, out, force=True, quiet=True, figures=False)
    stage_cpu = time.process_time() - c0
    serial = seconds["design"] - sum(map(sum, batches))
    rng = random.Random(0)
    draws = [sum(makespan(rng.sample(b, len(b))) for b in batches) for _ in range(500)]
    return {"code": str(Path(ambdesign.__file__).resolve().parents[1]), "stage_cpu_s": stage_cpu,
            "design_cpu_s": seconds["design"], "serial_cpu_s": serial,
            "batches_task_cpu_s": [[round(x, 4) for x in b] for b in batches],
            "design_wall_2_threads_list_order_s": serial + sum(makespan(b) for b in batches),
            "design_wall_2_threads_random_order_s": {"mean": serial + sum(draws) / len(draws),
                                                     "min": serial + min(draws), "max": serial + max(draws)},
            "load_average_1min": os.getloadavg()[0]}


def compare(recipe: Path, out: Path, repeats: int = 2) -> dict:
    """Old and new delay search alternated in one process: see the module docstring."""
    from ambdesign.runtime import pin_blas_threads

    pin_blas_threads()
    import ambdesign.afc.analysis as an
    import ambdesign.afc.chirp as ch
    import ambdesign.afc.design as de
    from ambdesign.artefact import read_artefact
    from ambdesign.contracts import STAGES
    from ambdesign.pipeline import run_stage
    from ambdesign.recipe import load_recipe

    stage = next(s for s in STAGES if s.name == "afc")
    rec = load_recipe(recipe)
    counts, inner = {"n": 0}, {"s": 0.0, "g": 0.0}
    dominant, search, gain, limit = an._dominant_of, an._search_delay, de.choose_gain, ch.frozen_speed_limit

    def counted(*a, **k):
        counts["n"] += 1
        return dominant(*a, **k)

    def timed(*a, **k):
        c = time.process_time()
        try:
            return search(*a, **k)
        finally:
            inner["s"] += time.process_time() - c

    def timed_gain(*a, **k):
        c = time.process_time()
        try:
            return gain(*a, **k)
        finally:
            inner["g"] += time.process_time() - c

    an._dominant_of, an._search_delay, de.choose_gain = counted, timed, timed_gain
    runs, metrics = {"old": [], "new": []}, {}
    try:
        for _ in range(repeats):
            for mode in ("old", "new"):
                an.SEARCH_PRUNED = mode == "new"
                ch.frozen_speed_limit = limit if mode == "new" else ch.frozen_speed_limit_reference
                counts["n"], inner["s"], inner["g"] = 0, 0.0, 0.0
                c, w = time.process_time(), time.perf_counter()
                run_stage(stage, rec, recipe, out, force=True, quiet=True, figures=False)
                runs[mode].append({"stage_cpu_s": round(time.process_time() - c, 3),
                                   "stage_wall_s": round(time.perf_counter() - w, 3),
                                   "delay_search_cpu_s": round(inner["s"], 3),
                                   "gain_search_cpu_s": round(inner["g"], 3), "dominant_pole_solves": counts["n"],
                                   "load_average_1min": os.getloadavg()[0]})
                metrics[mode] = {k: v for k, v in read_artefact(out / "afc.h5").metrics.items()
                                 if not k.endswith("seconds")}
    finally:
        an._dominant_of, an._search_delay, de.choose_gain, an.SEARCH_PRUNED = dominant, search, gain, True
        ch.frozen_speed_limit = limit
    same = [k for k in metrics["old"] if k in metrics["new"] and repr(metrics["old"][k]) == repr(metrics["new"][k])]
    return {"recipe": str(recipe), "runs": runs,
            "stage_cpu_s_mean": {m: sum(r["stage_cpu_s"] for r in v) / len(v) for m, v in runs.items()},
            "delay_search_cpu_s_mean": {m: sum(r["delay_search_cpu_s"] for r in v) / len(v) for m, v in runs.items()},
            "gain_search_cpu_s_mean": {m: sum(r["gain_search_cpu_s"] for r in v) / len(v) for m, v in runs.items()},
            "afc_metrics": len(metrics["old"]), "afc_metrics_equal": len(same),
            "afc_metrics_differing": sorted(set(metrics["old"]) ^ set(metrics["new"]) | (set(metrics["old"]) - set(same)))}


if __name__ == "__main__":
    if sys.argv[1] == "--compare":
        print(json.dumps(compare(Path(sys.argv[2]), Path(sys.argv[3]), int(sys.argv[4]) if len(sys.argv) > 4 else 2),
                         indent=1))
    else:
        print(json.dumps(main(Path(sys.argv[1]), Path(sys.argv[2])), indent=1))
