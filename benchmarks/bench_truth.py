"""Nonlinear truth speed: samples/s of the closed loop verify's levitate scenario runs (the bench
spindle with the initial PID, sensor noise, unbalance, runout and gravity, 4 sub-steps at
10 kHz), at standstill and spinning, the spinning rotor propagated by the dense whole-rotor
propagators (``gyro="dense"``, the path before issue 19) and by the block-diagonal modal path
(``gyro="modal"``, the default), measured side by side in the same run; each timing is the best
of ``--repeat`` runs (the machine may be shared: wall-clock and, beside it, per CPU-second of
this process, ``time.process_time``).  Also the agreement of the two paths (largest
difference of y, u, i and gap over the run, relative to the largest value) and the cost of the
propagator tables (the modal one computed, and read back from its disk cache by a fresh spindle,
which includes building that spindle).  Prints one JSON line.

    python benchmarks/bench_truth.py [--seconds 2] [--repeat 3] [--speeds 0,250,500]

:func:`rates` returns the same dictionary for ``benchmarks/bench_chain.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from ambdesign.bench import experiments as ex
from ambdesign.bench import truth
from ambdesign.bench.pid import pid_controller
from ambdesign.bench.spindle import build_spindle
from ambdesign.recipe import BenchPlant, PIDSpec

DT = 1e-4
SUBSTEPS = 4


def _run(sp, K, x0, n, speed, gyro, seed=0):
    """(wall seconds, CPU seconds of this process, record) of one closed-loop run."""
    old = truth.GYRO_PATH
    truth.GYRO_PATH = gyro
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        rec = ex.truth_loop(sp, K, DT, SUBSTEPS, n, speed_hz=speed, noise_std_um=sp.noise_std_um, seed=seed, x0=x0)
        return time.perf_counter() - t0, time.process_time() - c0, rec
    finally:
        truth.GYRO_PATH = old


def rates(seconds: float = 2.0, repeat: int = 3, speeds=(0.0, 250.0, 500.0)) -> dict:
    sp = build_spindle(BenchPlant())
    K = pid_controller(PIDSpec(), DT)
    x0 = ex.levitated_state(sp, K, DT, SUBSTEPS, 0.2)
    n = int(round(seconds / DT))
    tables = {}
    h, ng = DT / SUBSTEPS, int(np.ceil(max(speeds) / 2.0)) + 1
    for gyro, fn in [("dense", lambda: truth.gyro_table(sp, h, max(speeds))),
                     ("modal", lambda: truth._build_modal_table(sp, h, 2.0, ng, 3.0)),  # computed
                     ("modal_from_disk", lambda: truth.modal_table(build_spindle(BenchPlant()), h, max(speeds)))]:
        if gyro == "modal_from_disk":
            truth.modal_table(sp, h, max(speeds))  # stored (if not yet): the next spindle reads it
        t0 = time.perf_counter()
        fn()
        tables[gyro] = round(time.perf_counter() - t0, 3)
    for gyro in ("dense", "modal"):  # compile outside the timing
        _run(sp, K, x0, 50, max(speeds), gyro)
    out = {"samples": n, "substeps": SUBSTEPS, "dt": DT, "repeat": repeat, "table_seconds": tables,
           "modal_cond_max": round(float(sp.__dict__.get("_modal_cond_max", np.nan)), 4),
           "load_average_1min": round(os.getloadavg()[0], 2), "rates": {}}
    for speed in speeds:
        row, recs = {}, {}
        for gyro in (("modal",) if speed == 0 else ("dense", "modal")):
            best, best_cpu = np.inf, np.inf
            for _ in range(repeat):
                t, c, recs[gyro] = _run(sp, K, x0, n, speed, gyro)
                best, best_cpu = min(best, t), min(best_cpu, c)
            row[f"{gyro}_samples_per_s"] = round(n / best)
            row[f"{gyro}_samples_per_cpu_s"] = round(n / best_cpu)  # on a shared machine: the CPU it got
        if speed != 0:
            row["speedup"] = round(row["modal_samples_per_s"] / row["dense_samples_per_s"], 2)
            a, b = recs["dense"], recs["modal"]
            row["max_rel_diff"] = float(max(np.abs(getattr(a, k) - getattr(b, k)).max() / np.abs(getattr(a, k)).max()
                                            for k in ("y", "u", "i", "gap")))
        out["rates"][f"{speed:g}hz"] = row
    out["load_average_1min_end"] = round(os.getloadavg()[0], 2)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--speeds", default="0,250,500")
    a = ap.parse_args()
    print(json.dumps(rates(a.seconds, a.repeat, tuple(float(s) for s in a.speeds.split(",")))))


if __name__ == "__main__":
    main()
