"""Timing budget of the deployed controller (issue 17, section 3): total states, flops per step
and the measured time per ``amb_step`` (median and 99th percentile over 10^6 steps, cc -O2) for
the whole controller and each block alone (the LQGi plus that block; ``marginal`` subtracts the
LQGi alone).  Needs the design artefacts (``make run``).  Prints JSON.

    python benchmarks/bench_deploy.py [--artefacts artefacts] [--steps 1000000] [--precision double]

Each step is timed on its own with clock_gettime(CLOCK_MONOTONIC) (the timer's own cost,
measured on an empty pair, is reported and not subtracted).  The input is open loop: a 37 Hz
sine plus pseudo-random noise on y, the encoder at 500 Hz; the command saturates at times, which
costs nothing extra.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
from pathlib import Path

from ambdesign.deploy.binding import mode
from ambdesign.deploy.codegen import flops, generate
from ambdesign.deploy.spec import build_spec

HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "amb_controller.h"

static amb_state S;
static float T[%(steps)d];

static int cmp(const void *a, const void *b)
{
    float x = *(const float *)a, y = *(const float *)b;
    return (x > y) - (x < y);
}

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(int argc, char **argv)
{
    long k, n = %(steps)d;
    unsigned long lcg = 12345u;
    double y[4], u[4], sink = 0.0, t0, t1, ovh = 0.0;
    amb_status st;
    int i;
    unsigned mode = (unsigned)strtoul(argv[1], 0, 10);
    (void)argc;
    amb_init(&S, mode);
    for (k = 0; k < 1000; ++k) { t0 = now(); t1 = now(); ovh += t1 - t0; }
    for (k = 0; k < n; ++k) {
        for (i = 0; i < 4; ++i) {
            lcg = lcg * 6364136223846793005ul + 1442695040888963407ul;
            y[i] = 0.5 * sin(2.0 * 3.141592653589793 * 37.0 * 1e-4 * (double)k + i)
                 + 0.3 * ((double)(lcg >> 11) / 9007199254740992.0 - 0.5);
        }
        t0 = now();
        amb_step(&S, y, 2.0 * 3.141592653589793 * 500.0 * 1e-4 * (double)k, 500.0, u, &st);
        t1 = now();
        T[k] = (float)(t1 - t0);
        sink += u[0];
    }
    qsort(T, (size_t)n, sizeof(float), cmp);
    printf("{\"median_us\": %%.4f, \"p99_us\": %%.4f, \"max_us\": %%.3f, \"timer_overhead_us\": %%.4f, \"sink\": %%g}\n",
           1e6 * T[n / 2], 1e6 * T[(long)(0.99 * (double)n)], 1e6 * T[n - 1], 1e6 * ovh / 1000.0, sink);
    return 0;
}
"""

MODES = {
    "lqgi": (["LQGI", "SAT"], ["lqgi"]),
    "liftoff": (["LQGI", "LIFTOFF", "SAT"], ["lqgi", "liftoff"]),
    "bank": (["LQGI", "BANK", "SAT"], ["lqgi", "bank", "decision"]),
    "dobc": (["LQGI", "BANK", "DOBC", "SAT"], ["lqgi", "bank", "decision", "dobc_r", "dobc_q"]),
    "iafc": (["LQGI", "IAFC", "SAT"], ["lqgi", "f_r", "iafc_law"]),
    "est": (["LQGI", "EST", "SAT"], ["lqgi", "est"]),
    "default": (["LQGI", "BANK", "DOBC", "IAFC", "SAT"], ["lqgi", "bank", "decision", "dobc_r", "dobc_q", "f_r", "iafc_law"]),
    "everything": (["LQGI", "LIFTOFF", "BANK", "DOBC", "IAFC", "EST", "SAT", "AW"],
                   ["lqgi", "liftoff", "bank", "decision", "dobc_r", "dobc_q", "f_r", "iafc_law", "est"]),
}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--artefacts", type=Path, default=Path("artefacts"))
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--precision", choices=["double", "single"], default="double")
    a = ap.parse_args()
    spec = build_spec(a.artefacts)
    fl = flops(spec)
    work = Path(tempfile.mkdtemp(prefix="bench_deploy_"))
    src = generate(spec, work / "src", a.precision)
    (src / "bench.c").write_text(HARNESS % {"steps": a.steps})
    exe = work / "bench"
    subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", str(src / "bench.c"), str(src / "amb_controller.c"),
                    "-I", str(src), "-lm", "-o", str(exe)], check=True)
    out = {"precision": a.precision, "steps": a.steps, "compiler_flags": "-std=c99 -O2", "sample_period_us": spec.dt * 1e6,
           "budget_us": 0.1 * spec.dt * 1e6, "total_states": spec.total_states, "flops_per_step_total": fl["total"],
           "states_by_block": {k: b.nx for k, b in spec.blocks.items()},
           "flops_by_block": fl, "modes": {}}
    if not spec.have_dobc:
        MODES.pop("dobc")
    for name, (bits, parts) in MODES.items():
        bits = [b for b in bits if spec.have_dobc or b != "DOBC"]
        p = subprocess.run([str(exe), str(mode(*bits))], capture_output=True, text=True, check=True)
        r = json.loads(p.stdout)
        r.pop("sink")
        r["flops"] = int(sum(fl[x] for x in parts if x in fl))
        r["states"] = int(sum(spec.blocks[x].nx for x in parts if x in spec.blocks))
        out["modes"][name] = r
    base = out["modes"]["lqgi"]["median_us"]
    for name, r in out["modes"].items():
        r["marginal_median_us"] = round(r["median_us"] - base, 4) if name != "lqgi" else r["median_us"]
    out["within_budget"] = out["modes"]["everything"]["p99_us"] < out["budget_us"]
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
