"""The afc stage's parallel batches on two threads, from per-task CPU seconds (issue 19).  Prints JSON.

    python benchmarks/bench_afc_schedule.py RECIPE OUT_DIR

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


if __name__ == "__main__":
    print(json.dumps(main(Path(sys.argv[1]), Path(sys.argv[2])), indent=1))
