"""The afc stage's timeline, a base revision's code against this tree's, alternated (issue 19: where
afc's two cores idle).  Prints JSON.

    python benchmarks/afc_timeline_ab.py RECIPE DIR [--base REV] [--rounds N] [--json FILE]

``DIR`` holds the chain's artefacts up to afc's inputs (CI's, never written: each run works on a
fresh copy).  Each round runs the base, then this tree, each :mod:`benchmarks.chain_timeline` with
``--stages afc`` (a fresh process, figures on, the stage forced, a separate sampler reading the
tree's CPU and runnable threads from ``/proc``); the base is ``git archive REV`` in a temporary
folder.  Per run, summed over afc's sections (its run, the wait for its deferred figures, the
publishing): wall, CPU of the main process and of its descendants (figure processes), and the
*lone* seconds, the sampled intervals at whose end at most one thread of the tree was runnable (on
an idle machine a core idles there; on a loaded one a thread waiting for a core is still runnable,
so the count does not depend on the load, the seconds scale with it).  Medians over the rounds.
Each run's afc.h5 is compared with the first base run's, every dataset and attribute bit for bit
but the timings and the paths read (:func:`benchmarks.bench_stage_ab.differing`).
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
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_stage_ab import differing, emit  # noqa: E402

KEYS = ("wall_s", "main_cpu_s", "workers_cpu_s", "lone_s")


def one_run(code: Path, recipe: Path, src: Path, tmp: Path) -> tuple[dict, Path]:
    """chain_timeline of afc on a fresh copy of ``src`` with the code in ``code``: (afc's sums, afc.h5)."""
    out = tmp / f"run-{len(list(tmp.iterdir()))}"
    shutil.copytree(src, out, ignore=shutil.ignore_patterns("*.json", "*.html", "README.md"))
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "chain_timeline.py"), "--recipe", str(recipe),
                        "--out", str(out), "--stages", "afc", "--code", str(code), "--period", "0.05"],
                       capture_output=True, text=True, cwd=str(ROOT))
    if p.returncode != 0:
        raise RuntimeError(f"{code}: exit {p.returncode}\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}")
    sec = json.loads(p.stdout)["sections"]
    tot = {k: round(sum(sec[s][k] for s in ("afc.run", "afc.figures", "afc")), 3) for k in KEYS}
    tot["cpu_s"] = round(tot["main_cpu_s"] + tot["workers_cpu_s"], 3)
    tot["lone_share"] = round(tot["lone_s"] / tot["wall_s"], 3)
    return tot, out / "afc.h5"


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recipe", type=Path)
    ap.add_argument("dir", type=Path)
    ap.add_argument("--base", default="main")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    git = lambda *x: subprocess.run(["git", "-C", str(ROOT), *x], capture_output=True, text=True,  # noqa: E731
                                    check=True).stdout.strip()
    rev, head = git("rev-parse", "--short", a.base), git("rev-parse", "--short", "HEAD")
    runs = {"base": [], "new": []}
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="afc_timeline_ab_") as t:
        tmp = Path(t)
        base = tmp / "code"
        base.mkdir()
        subprocess.run(f"git -C {ROOT} archive {rev} | tar -x -C {base}", shell=True, check=True)
        work = tmp / "runs"
        work.mkdir()
        ref = None
        for _ in range(a.rounds):
            for name, code in (("base", base), ("new", ROOT)):
                rec, art = one_run(code, a.recipe.resolve(), a.dir.resolve(), work)
                ref = ref or art
                rec["differing"] = differing(ref, art)
                runs[name].append(rec)
    med = {n: {k: statistics.median(r[k] for r in rs) for k in KEYS + ("cpu_s", "lone_share")} for n, rs in runs.items()}
    out = {"what": "benchmarks/afc_timeline_ab.py: chain_timeline --stages afc, figures on, alternated",
           "recipe": str(a.recipe), "base": rev, "head": head, "rounds": a.rounds,
           "load_average_1min": round(load0, 2), "load_average_1min_end": round(os.getloadavg()[0], 2),
           "median": med, "identical": all(not r["differing"] for rs in runs.values() for r in rs), "runs": runs}
    return emit(out, a.json)


if __name__ == "__main__":
    main()
