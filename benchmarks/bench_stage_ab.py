"""One stage, the code of a base revision against this tree's, alternated in fresh processes on the
same artefacts (issue 19).  Prints JSON.

    python benchmarks/bench_stage_ab.py STAGE RECIPE DIR [--base REV] [--rounds N] [--figures on|off] [--schedule]

``DIR`` holds the chain's artefacts up to the stage's inputs (a copy: the stage's own artefact is
rewritten).  The base revision is checked out with ``git archive REV`` into a temporary folder and
put first on ``PYTHONPATH`` for its runs; this tree's runs import this tree.  Each round runs the
base, then the new code (``--rounds`` rounds), each a fresh process with BLAS on one thread running
:func:`ambdesign.pipeline.run_stage` forced, timed by ``time.perf_counter`` (wall) and
``time.process_time`` plus the CPU of its reaped children (``RUSAGE_CHILDREN``: the stage's forked
Dask workers and figure processes).  On a shared machine compare the CPU seconds (the wall is the
load's), medians over the rounds.  After each run the stage's artefact is compared with the first
base run's, every dataset and attribute bit for bit but the timings (``*_seconds``) and the paths
of the files read and the time of writing (``created_utc``): ``identical`` says whether all agree.

``--schedule`` adds, for each code once, the stage's wall on two idle workers estimated from CPU
seconds (a loaded machine's walls say nothing about it): the stage in one process
(``AMB_WORKERS=1``, figures off) with every :func:`ambdesign.runtime.run_independent` task's CPU
seconds recorded, the rest taken as serial; the estimate is the serial part plus each batch's
list-scheduling makespan on two workers, longest first (the forks and pickles are not modelled:
the alternated runs measure them).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PINNED = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}

CHILD = r"""
import json, resource, sys, time
from pathlib import Path
t = time.perf_counter()
from ambdesign.runtime import pin_blas_threads
pin_blas_threads()
from ambdesign.contracts import STAGES
from ambdesign.pipeline import run_stage
from ambdesign.recipe import load_recipe
import ambdesign
stage, recipe, out, figures = sys.argv[1:5]
st = next(s for s in STAGES if s.name == stage)
r = load_recipe(Path(recipe))
def cpu():
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime
c0, w0 = cpu(), time.perf_counter()
run_stage(st, r, Path(recipe), Path(out), force=True, quiet=True, figures=figures == "on")
print(json.dumps({"cpu_s": cpu() - c0, "wall_s": time.perf_counter() - w0,
                  "code": str(Path(ambdesign.__file__).resolve().parents[1])}))
"""


SCHEDULE_CHILD = r"""
import json, sys, time
from pathlib import Path
from ambdesign import runtime
from ambdesign.runtime import pin_blas_threads
pin_blas_threads()
batches = []
def recorded(tasks, workers=None):
    out, cpu = [], []
    for fn, args in tasks:
        c = time.process_time()
        out.append(fn(*args))
        cpu.append(time.process_time() - c)
    batches.append(cpu)
    return out
runtime.run_independent = recorded  # the stages import it at call time
from ambdesign.contracts import STAGES
from ambdesign.pipeline import run_stage
from ambdesign.recipe import load_recipe
stage, recipe, out = sys.argv[1:4]
c0 = time.process_time()
run_stage(next(s for s in STAGES if s.name == stage), load_recipe(Path(recipe)), Path(recipe), Path(out), force=True,
          quiet=True, figures=False)
total = time.process_time() - c0
def makespan(d, k=2):
    free = [0.0] * k
    for x in sorted(d, reverse=True):
        i = free.index(min(free))
        free[i] += x
    return max(free)
inside = sum(map(sum, batches))
print(json.dumps({"stage_cpu_s": total, "serial_cpu_s": total - inside,
                  "batches_task_cpu_s": [[round(x, 3) for x in b] for b in batches],
                  "wall_2_workers_estimate_s": total - inside + sum(makespan(b) for b in batches)}))
"""


def _items(path: Path) -> dict:
    """Every dataset and attribute of an HDF5 file but the timings and the files read."""
    import h5py
    import numpy as np

    out = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset) and not name.endswith("seconds"):
            out["D:" + name] = np.asarray(obj[()])
        for k, a in obj.attrs.items():
            if not name.endswith("seconds"):
                out[f"A:{name}@{k}"] = a

    with h5py.File(path, "r") as f:
        f.visititems(visit)
        out.update({f"A:/@{k}": a for k, a in f.attrs.items() if k not in ("files_read", "created_utc")})
    return out


def differing(a: Path, b: Path) -> list[str]:
    """The items (:func:`_items`) in which two artefacts differ."""
    import numpy as np

    x, y = _items(a), _items(b)
    bad = []
    for k in sorted(set(x) | set(y)):
        if k not in x or k not in y:
            bad.append(k)
            continue
        try:
            same = np.array_equal(np.asarray(x[k]), np.asarray(y[k]), equal_nan=True)
        except TypeError:
            same = np.array_equal(np.asarray(x[k]), np.asarray(y[k]))
        if not same:
            bad.append(k)
    return bad


def run_once(code: Path, stage: str, recipe: Path, out: Path, figures: str, child: str = CHILD) -> dict:
    env = dict(os.environ, **PINNED, PYTHONPATH=str(code), AMB_WORKERS="1" if child is SCHEDULE_CHILD else
               os.environ.get("AMB_WORKERS", "2"))
    args = [stage, str(recipe), str(out)] + ([figures] if child is CHILD else [])
    p = subprocess.run([sys.executable, "-c", child, *args], env=env, capture_output=True, text=True, cwd=str(code))
    if p.returncode != 0:
        raise RuntimeError(f"{code}: exit {p.returncode}\n{p.stderr[-3000:]}")
    rec = json.loads(p.stdout.strip().splitlines()[-1])
    assert child is SCHEDULE_CHILD or Path(rec["code"]) == code.resolve(), (rec["code"], code)
    return rec


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage")
    ap.add_argument("recipe", type=Path)
    ap.add_argument("dir", type=Path)
    ap.add_argument("--base", default="main")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--figures", default="on", choices=["on", "off"])
    ap.add_argument("--schedule", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    art = a.dir / f"{a.stage}.h5"
    rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", a.base], capture_output=True, text=True,
                         check=True).stdout.strip()
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()
    runs = {"base": [], "new": []}
    with tempfile.TemporaryDirectory(prefix="stage_ab_") as tmp:
        base = Path(tmp) / "code"
        base.mkdir()
        subprocess.run(f"git -C {ROOT} archive {rev} | tar -x -C {base}", shell=True, check=True)
        ref = Path(tmp) / "reference.h5"
        for k in range(a.rounds):
            for name, code in (("base", base), ("new", ROOT)):
                rec = run_once(code, a.stage, a.recipe.resolve(), a.dir.resolve(), a.figures)
                if not ref.exists():
                    shutil.copy(art, ref)
                rec["differing"] = differing(ref, art)
                runs[name].append(rec)
        schedule = {name: run_once(code, a.stage, a.recipe.resolve(), a.dir.resolve(), a.figures, SCHEDULE_CHILD)
                    for name, code in (("base", base), ("new", ROOT))} if a.schedule else None
    med = {n: {k: statistics.median(r[k] for r in rs) if rs else None for k in ("cpu_s", "wall_s")}
           for n, rs in runs.items()}
    out = {"stage": a.stage, "recipe": str(a.recipe), "base": rev, "head": head, "figures": a.figures,
           "rounds": a.rounds, "load_average_1min_end": os.getloadavg()[0], "median": med,
           "cpu_saving_s": med["base"]["cpu_s"] - med["new"]["cpu_s"] if a.rounds else None,
           "identical": all(not r["differing"] for rs in runs.values() for r in rs),
           "runs": {n: [{k: r[k] for k in ("cpu_s", "wall_s", "differing")} for r in rs] for n, rs in runs.items()},
           "schedule": schedule}
    return emit(out, a.json)


def emit(out: dict, path: Path | None) -> dict:
    """Print ``out`` as indented JSON (and write it to ``path``, if given); returns it."""
    text = json.dumps(out, indent=1)
    if path:
        path.write_text(text + "\n")
    print(text)
    return out


if __name__ == "__main__":
    main()
