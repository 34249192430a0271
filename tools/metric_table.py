"""The metric table of a run: every metric of every artefact in a folder, stored as JSON and
compared against a stored table (the refactoring guard of issue 12: results must not change).

    python tools/metric_table.py write DIR TABLE.json [--why "a deliberate design change, and why"]
        (the table's ``explained`` entries move into its ``rebased`` history: a rebased table
        excuses no later difference)
    python tools/metric_table.py check DIR TABLE.json [--rtol 1e-6]

``check`` exits 1 and lists every metric that differs beyond ``rtol`` (relative, with an
absolute floor of 1e-12 for values near zero), is missing or is new; 0 when all agree.  Each
entry of the table's ``explained`` map (``"stage.metric": "why"``) is reported, not failed.

``write`` also stores the numerical environment (Python, the numerical packages' versions, the
CPU model and its vector extensions); ``check`` prints where the environment differs from the
stored one, because the chain amplifies rounding: another LAPACK build or CPU moves results by
up to ~1e-3 relative (measured 2026-12-23: 34 of 603 bench metrics beyond 1e-6, the largest the
sweep's median error, 0.0143 -> 0.0144 dB).  A differing environment is said, never excused: the
check still fails, and the table is rebased (``write --why``) on the environment CI runs on.

A metric an artefact records as not applicable (issue 16) is collected as NaN and stored as JSON
``null``; NaN (or null) equals NaN, and differs from any number.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

STAGES = ["plant", "identify", "stabilise", "detect", "invert", "afc", "verify"]
#: wall-clock timings of the design computations: measurements of the machine, not results
TIMINGS = re.compile(r"(^|_)seconds$")


def collect(folder: Path) -> dict:
    from ambdesign.artefact import read_artefact
    from ambdesign.artefacts import not_applicable

    out = {}
    for st in STAGES:
        p = folder / f"{st}.h5"
        if p.is_file():
            art = read_artefact(p)
            for k, v in list(art.metrics.items()) + [(k, math.nan) for k in not_applicable(art.attrs)]:
                if not TIMINGS.search(k):
                    out[f"{st}.{k}"] = v
    return out


def _nan(x) -> bool:
    """Not applicable: NaN, or None (how a table stores NaN)."""
    return x is None or (isinstance(x, float) and math.isnan(x))


def _show(v) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_show(x) for x in v) + "]"
    return "n/a" if _nan(v) else str(v)


def _json(v):
    """NaN as null (strict JSON)."""
    if isinstance(v, list):
        return [_json(x) for x in v]
    return None if _nan(v) else v


def _flat(v):
    if isinstance(v, (list, tuple)):
        return [x for e in v for x in _flat(e)]
    return [v]


PACKAGES = ("numpy", "scipy", "control", "slycot", "numba", "llvmlite", "cvxpy", "clarabel", "h5py")


def environment() -> dict:
    """The numerical environment: Python, the packages of :data:`PACKAGES` and the CPU (model
    and the vector extensions that select BLAS kernels)."""
    import importlib.metadata as md
    import platform

    env = {"python": platform.python_version(), "machine": platform.machine()}
    for p in PACKAGES:
        try:
            env[p] = md.version(p)
        except md.PackageNotFoundError:
            env[p] = None
    try:
        info = Path("/proc/cpuinfo").read_text().split("\n\n")[0]
        fields = dict(line.split(":", 1) for line in info.splitlines() if ":" in line)
        env["cpu"] = fields.get("model name\t", "").strip()
        flags = set(fields.get("flags\t\t", "").split())
        env["cpu_vector"] = sorted(f for f in flags if f.startswith(("avx", "fma", "sse4")))
    except OSError:
        env["cpu"] = platform.processor()
    return env


def differs(a, b, rtol: float) -> bool:
    fa, fb = _flat(a), _flat(b)
    if len(fa) != len(fb):
        return True
    for x, y in zip(fa, fb):
        if isinstance(x, str) or isinstance(y, str):
            if x != y:
                return True
            continue
        if _nan(x) or _nan(y):
            if not (_nan(x) and _nan(y)):
                return True
            continue
        if abs(x - y) > max(rtol * max(abs(x), abs(y)), 1e-12):
            return True
    return False


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=["write", "check"])
    ap.add_argument("folder", type=Path)
    ap.add_argument("table", type=Path)
    ap.add_argument("--rtol", type=float, default=1e-6)
    ap.add_argument("--why", default=None, help="write: why the stored results change (kept in the table's 'rebased' "
                                                "history; required when the table exists)")
    a = ap.parse_args(argv)
    now = collect(a.folder)
    if not now:
        print(f"{a.folder}: no artefacts", file=sys.stderr)
        return 2
    if a.mode == "write":
        old = json.loads(a.table.read_text()) if a.table.is_file() else {}
        if old and not a.why:
            print(f"{a.table} exists: say with --why which deliberate change replaces its results", file=sys.stderr)
            return 2
        was = old.get("metrics", {})
        changed = sum(1 for k in set(was) | set(now) if k not in now or k not in was or differs(was[k], now[k], a.rtol))
        # the explanations were for differences from the old results: the new ones are the
        # reference now, so they move into the history and excuse no future difference
        rebase = {"why": a.why, "metrics_changed": changed, "explained_before": old.get("explained", {})}
        history = old.get("rebased", []) + ([rebase] if old else [])
        a.table.write_text(json.dumps({"metrics": {k: _json(v) for k, v in now.items()},
                                       "explained": {}, "rebased": history,
                                       "environment": environment()},
                                      indent=1, sort_keys=True, allow_nan=False))
        print(f"{a.table}: {len(now)} metrics")
        return 0
    ref = json.loads(a.table.read_text())
    want, explained = ref["metrics"], ref.get("explained", {})
    here, stored = environment(), ref.get("environment")
    if stored is None:
        print(f"{a.table}: no environment stored (written before 2026-12-23); here: {json.dumps(here)}")
    elif stored != here:
        diff = {k: f"{stored.get(k)} -> {here.get(k)}" for k in sorted(set(stored) | set(here)) if stored.get(k) != here.get(k)}
        print(f"{a.table}: the numerical environment differs from the stored one (rounding moves results): {json.dumps(diff)}")
    bad = []
    for k in sorted(set(want) | set(now)):
        if k not in now:
            bad.append(f"missing  {k} (was {_show(want[k])})")
        elif k not in want:
            bad.append(f"new      {k} = {_show(now[k])}")
        elif differs(want[k], now[k], a.rtol):
            bad.append(f"changed  {k}: {_show(want[k])} -> {_show(now[k])}")
    failed = [b for b in bad if b.split()[1].rstrip(":") not in explained]
    for b in bad:
        key = b.split()[1].rstrip(":")
        print(("explained " if key in explained else "") + b + (f"  [{explained[key]}]" if key in explained else ""))
    print(f"{a.folder} against {a.table}: {len(now)} metrics, {len(failed)} unexplained differences")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
