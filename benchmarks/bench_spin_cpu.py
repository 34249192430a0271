"""The spinning truth's rate in samples per CPU-second, this tree beside another commit's, in the
same run (issue 19's last target: >= 2e5 samples/s at 500 Hz).

The closed loop is :mod:`bench_truth`'s (the bench spindle with the initial PID, sensor noise,
unbalance, runout and gravity, 4 sub-steps at 10 kHz, started levitated), timed with
``time.process_time`` (CPU seconds of this process: on a shared machine wall time measures the
neighbours).  Each code runs in its own fresh process (its own numba cache, compiled outside the
timing); the processes alternate, ``--rounds`` times, and each takes the best of ``--repeat`` runs,
so the comparison sees the same load.  Also the largest difference of y, u, i and gap between the
two codes over the run, relative to the largest value (0 = bit for bit).  Prints one JSON object.

    python benchmarks/bench_spin_cpu.py [--baseline-rev REV] [--seconds 2] [--repeat 3] [--rounds 2]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PINNED = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
DT = 1e-4
SUBSTEPS = 4


def measure(seconds: float, repeat: int, speeds, gyros, save: str | None) -> dict:
    """Best-of-``repeat`` samples per CPU-second of the closed loop at each speed and path."""
    import numpy as np

    from ambdesign.bench import experiments as ex
    from ambdesign.bench import truth
    from ambdesign.bench.pid import pid_controller
    from ambdesign.bench.spindle import build_spindle
    from ambdesign.recipe import BenchPlant, PIDSpec
    from ambdesign.runtime import pin_blas_threads

    pin_blas_threads()
    sp = build_spindle(BenchPlant())
    K = pid_controller(PIDSpec(), DT)
    x0 = ex.levitated_state(sp, K, DT, SUBSTEPS, 0.2)
    n = int(round(seconds / DT))

    def run(speed, gyro, m):
        old = truth.GYRO_PATH
        truth.GYRO_PATH = gyro
        try:
            c = time.process_time()
            rec = ex.truth_loop(sp, K, DT, SUBSTEPS, m, speed_hz=speed, noise_std_um=sp.noise_std_um, seed=0, x0=x0)
            return time.process_time() - c, rec
        finally:
            truth.GYRO_PATH = old

    out, logs = {}, {}
    for speed in speeds:
        for gyro in (("modal",) if speed == 0 else gyros):
            run(speed, gyro, 50)  # compile / load the cache, build the tables, outside the timing
            best = float("inf")
            for _ in range(repeat):
                t, rec = run(speed, gyro, n)
                best = min(best, t)
            out[f"{speed:g}hz_{gyro}"] = n / best
            logs[f"{speed:g}hz_{gyro}"] = np.hstack([rec.y, rec.u, rec.i, rec.gap])
    if save:
        np.savez(save, **logs)
    import ambdesign

    return {"code": str(Path(ambdesign.__file__).resolve().parents[1]), "samples": n, "samples_per_cpu_s": out}


def _child(code: Path, args: list[str]) -> dict:
    env = dict(os.environ, **PINNED, PYTHONPATH=str(code))
    p = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", *args], env=env, cwd=str(code),
                       capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(p.stderr[-3000:])
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline-rev", default=None, help="also time this commit (git archive), alternating")
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--speeds", default="0,500")
    ap.add_argument("--gyros", default="dense,modal")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--save", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    speeds = tuple(float(s) for s in a.speeds.split(","))
    gyros = tuple(a.gyros.split(","))
    if a.child:
        print(json.dumps(measure(a.seconds, a.repeat, speeds, gyros, a.save)))
        return 0
    import numpy as np

    scratch = Path(tempfile.mkdtemp(prefix="bench_spin_cpu_"))
    codes = {"new": ROOT}
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    dirty = bool(subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "ambdesign"], capture_output=True,
                                text=True).stdout.strip())
    if a.baseline_rev:
        dest = scratch / "old"
        dest.mkdir()
        arch = subprocess.run(["git", "-C", str(ROOT), "archive", a.baseline_rev], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=arch, check=True)
        codes = {"old": dest, "new": ROOT}
    res = {"load_average_1min": round(os.getloadavg()[0], 2), "cpus": len(os.sched_getaffinity(0)),
           "head": head + ("+dirty" if dirty else ""), "baseline_rev": a.baseline_rev, "dt": DT, "substeps": SUBSTEPS,
           "repeat": a.repeat, "rounds": a.rounds, "clock": "time.process_time (CPU seconds)", "runs": {k: [] for k in codes}}
    args = ["--seconds", str(a.seconds), "--repeat", str(a.repeat), "--speeds", a.speeds, "--gyros", a.gyros]
    for r in range(a.rounds):
        for label, code in codes.items():
            save = str(scratch / f"{label}.npz") if r == 0 else None
            res["runs"][label].append(_child(code, args + (["--save", save] if save else []))["samples_per_cpu_s"])
    res["best_samples_per_cpu_s"] = {label: {k: round(max(run[k] for run in runs)) for k in runs[0]}
                                     for label, runs in res["runs"].items()}
    if "old" in codes:
        old, new = np.load(scratch / "old.npz"), np.load(scratch / "new.npz")
        res["speedup"] = {k: round(res["best_samples_per_cpu_s"]["new"][k] / v, 3)
                          for k, v in res["best_samples_per_cpu_s"]["old"].items()}
        res["max_rel_diff_new_vs_old"] = {k: float(np.abs(new[k] - old[k]).max() / np.abs(old[k]).max()) for k in old}
    res["load_average_1min_end"] = round(os.getloadavg()[0], 2)
    text = json.dumps(res, indent=1)
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
