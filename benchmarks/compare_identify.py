"""Identification choices on the bench spindle (issue: identify and stabilise).

For each configuration: states, the worst relative error of the unstable poles against the
truth, the median model-vs-truth FRD error, the closed-loop validation fit and whether both
flexible modes (1.1, 2 kHz) are present.  Experiments are re-run on the bench where the data
length or the PRBS settings change.  Prints a markdown table.

    python benchmarks/compare_identify.py
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from ambdesign.bench import experiments as ex
from ambdesign.bench.pid import pid_controller
from ambdesign.bench.spindle import build_spindle
from ambdesign.identify import validate as val
from ambdesign.identify.refine import refit_bc
from ambdesign.lti import freqresp
from ambdesign.recipe import PRBSSpec, Recipe
from ambdesign.stages.identify import identify_model

warnings.simplefilter("ignore")
DT = 1e-4


def main():
    r = Recipe()
    sp = build_spindle(r.plant)
    K = pid_controller(r.experiment.pid, DT)
    x0 = ex.levitated_state(sp, K, DT, 4, 0.3)
    T = sp.discrete(0.0, DT)
    Tm = (T[0], T[1][:, :4], T[2], T[3][:, :4])
    tu = val.unstable_poles_hz(T[0], DT)
    fd = np.geomspace(10, 2500, 400)
    Pt = freqresp(Tm, fd, DT)
    f_sw, P_sw, _, _ = ex.sine_sweep(sp, K, DT, 4, r.experiment.sweep, 0.05, x0)
    cache = {}

    def data(duration, amp, div):
        key = (duration, amp, div)
        if key not in cache:
            spec = PRBSSpec(amplitude_v=amp, clock_divider=div)
            rec, _ = ex.prbs_record(sp, K, DT, 4, spec, duration, 1, 0.05, x0)
            vrec, vexc = ex.prbs_record(sp, K, DT, 4, spec, 3.0, 2, 0.05, x0)
            cache[key] = (rec.u, rec.y, vexc, vrec.y)
        return cache[key]

    rows = []
    configs = [
        # (label, na, nb, nk, order, duration, amplitude, divider, refine)
        ("thesis ARX(5,5,1)", 5, 5, 1, None, 6.0, 0.3, 1, False),
        ("ARX(5,4,2)", 5, 4, 2, None, 6.0, 0.3, 1, False),
        ("ARX(5,5,2)", 5, 5, 2, None, 6.0, 0.3, 1, False),
        ("ARX(5,4,2) + FRD B/C refit", 5, 4, 2, None, 6.0, 0.3, 1, True),
        ("ARX(10,10,2)", 10, 10, 2, None, 6.0, 0.3, 1, False),
        ("ARX(10,10,2) -> 20", 10, 10, 2, 20, 6.0, 0.3, 1, False),
        ("ARX(15,15,2) -> 20", 15, 15, 2, 20, 6.0, 0.3, 1, False),
        ("ARX(20,20,2)", 20, 20, 2, None, 6.0, 0.3, 1, False),
        ("ARX(20,20,2) -> 16", 20, 20, 2, 16, 6.0, 0.3, 1, False),
        ("ARX(20,20,2) -> 18", 20, 20, 2, 18, 6.0, 0.3, 1, False),
        ("ARX(20,20,2) -> 20", 20, 20, 2, 20, 6.0, 0.3, 1, False),
        ("ARX(20,20,2) -> 20 + FRD B/C refit", 20, 20, 2, 20, 6.0, 0.3, 1, True),
        ("ARX(30,30,2) -> 20", 30, 30, 2, 20, 6.0, 0.3, 1, False),
        ("ARX(20,20,2) -> 20, 2 s record", 20, 20, 2, 20, 2.0, 0.3, 1, False),
        ("ARX(20,20,2) -> 20, 12 s record", 20, 20, 2, 20, 12.0, 0.3, 1, False),
        ("ARX(20,20,2) -> 20, PRBS 0.15 V", 20, 20, 2, 20, 6.0, 0.15, 1, False),
        ("ARX(20,20,2) -> 20, PRBS 0.6 V", 20, 20, 2, 20, 6.0, 0.6, 1, False),
        ("ARX(20,20,2) -> 20, PRBS clock /3", 20, 20, 2, 20, 6.0, 0.3, 3, False),
        ("ARX(20,20,2) -> 16, PRBS clock /3", 20, 20, 2, 16, 6.0, 0.3, 3, False),
        ("ARX(20,20,2) -> 18, PRBS clock /3 (default)", 20, 20, 2, 18, 6.0, 0.3, 3, False),
        ("ARX(20,20,2) -> 18, PRBS clock /3 + FRD B/C refit", 20, 20, 2, 18, 6.0, 0.3, 3, True),
    ]
    for label, na, nb, nk, order, dur, amp, div, refine in configs:
        u, y, vexc, vy = data(dur, amp, div)
        t0 = time.perf_counter()
        _, full, model, _ = identify_model(u, y, na, nb, nk, order)
        if refine:
            model = refit_bc(*model, f_sw, P_sw, DT)
        secs = time.perf_counter() - t0
        uns = val.unstable_poles_hz(model[0], DT)
        e = np.abs(20 * np.log10(np.abs(freqresp(model, fd, DT)) / np.abs(Pt)))
        fit = val.closed_loop_fit(model, K, vexc, vy, DT)
        flex = val.flexible_modes_hz(model[0], DT)
        # present = in both bending planes, as in the truth (two poles near each mode)
        has = all(np.sum(np.abs(flex - m) / m < 0.05) >= 2 for m in (1100.0, 2000.0))
        rows.append((label, model[0].shape[0], val.pole_error_percent(uns, tu), np.round(uns, 1).tolist(),
                     float(np.median(e)), float(np.mean(fit)) if np.all(np.isfinite(fit)) else float("nan"), has, secs))
    print("| configuration | states | unstable-pole error vs truth (%) | unstable poles (Hz) | "
          "FRD error vs truth, median (dB) | validation fit, mean (%) | 1.1 & 2 kHz modes, both planes | seconds |")
    print("|---|---|---|---|---|---|---|---|")
    for r_ in rows:
        print(f"| {r_[0]} | {r_[1]} | {r_[2]:.1f} | {r_[3]} | {r_[4]:.2f} | {r_[5]:.1f} | {'yes' if r_[6] else 'no'} | {r_[7]:.2f} |")
    print(f"\ntruth unstable poles: {np.round(tu, 2).tolist()} Hz")


if __name__ == "__main__":
    main()
