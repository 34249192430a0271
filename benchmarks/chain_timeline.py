"""Where the default chain's two cores idle (issue 19): the chain (``amb run``'s stages, in one
process, as :mod:`benchmarks.bench_chain`'s child) with a *separate* sampler process reading the
CPU of the chain's process tree from ``/proc`` every ``--period`` seconds, so that the chain stays
single-threaded (a sampler thread inside it would stop the stages forking their workers:
:func:`ambdesign.runtime.can_fork`).  Prints one JSON object.

    python benchmarks/chain_timeline.py [--recipe R] [--out DIR] [--period 0.1] [--json FILE]
        [--raw FILE] [--stages invert,...] [--code CHECKOUT]

``--stages`` runs only those stages on the artefacts already in ``--out`` (copy CI's there first);
``--code`` times another checkout (e.g. main, alternated with this one); ``--raw`` keeps the
samples, the marks and the stages' log lines, each stamped as it arrived.

Per section (the import, then for each stage ``<stage>.run``, its own run; ``<stage>.figures``,
the wait for its deferred figures; ``<stage>``, the publishing): wall seconds; CPU seconds of the
main process and of its descendants (Dask workers, figure processes, live or reaped); the idle
core-seconds ``cores * wall - CPU`` (meaningful on an idle machine only); the *serial* seconds,
the sampled intervals in which the main process ran alone (descendants below 0.2 of a core while
the main process was above 0.5); and the *lone* seconds and their share of the wall, the sampled
intervals at whose end at most one process of the tree was runnable (``/proc`` state R, running
or waiting for a core): on an idle machine a core idles there, whatever the load was when
measured, so the share carries over to an idle machine (the seconds scale with the load).  The
sampler reads ``utime + stime`` (and ``cutime + cstime``, the reaped children) of each process in
the tree from ``/proc/<pid>/stat``; one tick is ``os.sysconf("SC_CLK_TCK")`` (10 ms), so a stage's
CPU here agrees with ``getrusage`` to a few ticks.  The stage boundaries are the chain's
``time.monotonic`` stamps (the same clock in both processes); the figure wait is stamped by
wrapping :func:`ambdesign.pipeline.deferred_figures` in the chain's process (the same figures).

Measured 2026-12-25 on 12d4005 (load 7-9, so seconds inflated about 4x, shares not): the lone
share of each stage's own run: afc 0.98 (its main process computes alone, 9.7 of its 13 CPU-s),
identify 0.51, plant 0.48, detect 0.37, stabilise 0.19, invert 0.17, verify 0.04; the figure
waits 2.4 s (detect), 0.6 (invert), 0.5 (afc), 0 elsewhere (loaded seconds).  Those shares counted
runnable *processes*; since s42 the count is of runnable threads, and afc's threaded tasks show:
on e585d50 (load ~5, stages afc and stabilise only) afc's lone share is 0.68 (9.5 of its 13.2
CPU-s in the main process, most of it serial), stabilise's 0.21; on 44a6b82 (idle, afc only) afc
0.69: 7.4 of its 10.7 s with one core idle.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PINNED = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
TICK = os.sysconf("SC_CLK_TCK")


def _fields(path: str) -> list[str] | None:
    """The fields of a ``/proc`` stat file from field 3 (state) on, or None if it is gone."""
    try:
        with open(path) as f:
            s = f.read()
    except OSError:
        return None
    return s[s.rindex(")") + 2:].split()


def _stat(pid: int) -> tuple[int, float, float] | None:
    """(parent pid, own CPU s, reaped children's CPU s) of ``pid``, or None if it is gone."""
    v = _fields(f"/proc/{pid}/stat")
    return None if v is None else (int(v[1]), (int(v[11]) + int(v[12])) / TICK, (int(v[13]) + int(v[14])) / TICK)


def _running_threads(pid: int) -> int:
    """How many of ``pid``'s threads are runnable (``/proc/<pid>/task/<tid>/stat`` state R): the
    process's own state is its main thread's only, so a stage computing on threads (afc's tasks,
    stabilise's fit factors) would read as one runnable process."""
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return 0
    return sum(1 for t in (_fields(f"/proc/{pid}/task/{tid}/stat") for tid in tids) if t and t[0] == "R")


def sample(root: int) -> tuple[float, float, float, int] | None:
    """(time, main process CPU, descendants' CPU, runnable threads) of the tree under ``root``:
    the descendants' own CPU (live) plus what the main process has reaped, and how many processes
    (threads) of the tree are runnable (state R: running or waiting for a core, so the count does not
    depend on the machine's load); None once ``root`` is gone."""
    procs = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            st = _stat(int(d))
            if st is not None:
                procs[int(d)] = st
    if root not in procs:
        return None
    kids, frontier = {}, [root]
    while frontier:
        p = frontier.pop()
        for q, st in procs.items():
            if st[0] == p and q not in kids:
                kids[q] = st
                frontier.append(q)
    main = procs[root]
    runnable = _running_threads(root) + sum(_running_threads(q) for q in kids)
    return time.monotonic(), main[1], main[2] + sum(st[1] + st[2] for st in kids.values()), runnable


def _child(recipe: str, out: str, stamps: str, only: str = "") -> None:
    """The chain (or the stages named in ``only``, comma-separated, on the artefacts already in
    ``out``), every stage forced, its stage boundaries (monotonic) written to ``stamps``."""
    marks = [("start", time.monotonic())]
    from ambdesign.runtime import pin_blas_threads

    pin_blas_threads()
    from ambdesign.contracts import STAGES
    from ambdesign import pipeline
    from ambdesign.recipe import load_recipe

    r = load_recipe(Path(recipe))
    Path(out).mkdir(parents=True, exist_ok=True)
    marks.append(("import", time.monotonic()))
    deferred, current = pipeline.deferred_figures, [""]

    @contextlib.contextmanager
    def timed(on):  # the stage's own run ends where the wait for its deferred figures begins
        with deferred(on) as wait:
            def stamped():
                marks.append((f"{current[0]}.run", time.monotonic()))
                wait()
                marks.append((f"{current[0]}.figures", time.monotonic()))
            yield stamped

    pipeline.deferred_figures = timed
    for st in STAGES:
        if only and st.name not in only.split(","):
            continue
        current[0] = st.name
        pipeline.run_stage(st, r, Path(recipe), Path(out), force=True, quiet=False)
        marks.append((st.name, time.monotonic()))
    Path(stamps).write_text(json.dumps(marks))


def summarise(samples: list, marks: list, cores: int = 2) -> dict:
    """Per section between two marks: wall, main and descendants' CPU, idle core-seconds, the
    serial seconds (main above 0.5 of a core, descendants below 0.2, per sampled interval) and
    the lone seconds (at most one process of the tree runnable at the interval's end: on an idle
    machine a core idles there)."""
    import numpy as np

    t, m, c = (np.array(x) for x in list(zip(*samples))[:3])
    runnable = np.array([x[3] for x in samples])
    out = {}
    for (_, t0), (name, t1) in zip(marks[:-1], marks[1:]):
        i0, i1 = np.searchsorted(t, t0), min(np.searchsorted(t, t1), len(t) - 1)
        k = np.arange(max(i0 - 1, 0), max(i0, i1))  # the sampled intervals (t[k], t[k + 1]] meeting the section
        span = t[k + 1] - t[k]
        dt = np.clip(np.minimum(t[k + 1], t1) - np.maximum(t[k], t0), 0.0, None)  # each one's part inside it
        rm, rc = (m[k + 1] - m[k]) / span, (c[k + 1] - c[k]) / span
        out[name] = {"wall_s": round(t1 - t0, 3), "main_cpu_s": round(float(m[i1] - m[i0]), 2),
                     "workers_cpu_s": round(float(c[i1] - c[i0]), 2),
                     "idle_core_s": round(cores * (t1 - t0) - float(m[i1] - m[i0] + c[i1] - c[i0]), 2),
                     "serial_s": round(float(np.sum(dt[(rm > 0.5) & (rc < 0.2)])), 2),
                     "lone_s": round(float(np.sum(dt[runnable[k + 1] <= 1])), 2)}
        out[name]["lone_share"] = round(out[name]["lone_s"] / (t1 - t0), 3) if t1 > t0 else 0.0
    tot = {k: round(sum(v[k] for v in out.values()), 2) for k in next(iter(out.values())) if k != "lone_share"}
    out["total"] = tot | {"lone_share": round(tot["lone_s"] / tot["wall_s"], 3) if tot["wall_s"] > 0 else 0.0}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", type=Path, default=ROOT / "recipes" / "ambs.yaml")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--period", type=float, default=0.05)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--raw", type=Path, default=None, help="also write the samples and marks here")
    ap.add_argument("--code", type=Path, default=ROOT, help="the ambdesign checkout to time (default: this one)")
    ap.add_argument("--stages", default="", help="only these stages (comma-separated), on the artefacts in --out")
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        _child(*a.child)
        return 0
    out = a.out or Path(tempfile.mkdtemp(prefix="chain_timeline_"))
    stamps = out.parent / (out.name + ".stamps.json")
    env = dict(os.environ, **PINNED, PYTHONPATH=str(a.code))
    load = os.getloadavg()[0]
    p = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--child", str(a.recipe), str(out), str(stamps), a.stages],
                         env=env, cwd=str(a.code), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []  # the stages' log lines, stamped as they arrive (a thread here, none in the chain)
    reader = threading.Thread(target=lambda: [lines.append((time.monotonic(), x.rstrip())) for x in p.stdout], daemon=True)
    reader.start()
    samples = []
    while p.poll() is None:
        s = sample(p.pid)
        if s is not None:
            samples.append(s)
        time.sleep(a.period)
    reader.join(5)
    if p.returncode != 0:
        print(json.dumps({"error": f"exit {p.returncode}"}))
        return 3
    res = {"load_average_1min": round(load, 2), "load_average_1min_end": round(os.getloadavg()[0], 2),
           "git_head": subprocess.run(["git", "-C", str(a.code), "rev-parse", "--short", "HEAD"], capture_output=True,
                                      text=True).stdout.strip(),
           "sections": summarise(samples, json.loads(stamps.read_text()))}
    if a.raw:
        a.raw.write_text(json.dumps({"samples": samples, "marks": json.loads(stamps.read_text()), "log": lines}))
    text = json.dumps(res, indent=1)
    print(text)
    if a.json:
        a.json.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
