"""The zoo benchmark (issue 13, item 4): commission -> every stage -> verify on N zoo spindles, in
parallel on Dask.

    python benchmarks/zoo.py --n 24 --seed 0 --json zoo.json
    python benchmarks/zoo.py --n 2 --scenarios levitate step_force --json /tmp/zoo.json
    python benchmarks/zoo.py --n 24 --seed 1 --only 7 17 --json /tmp/zoo.json   (two of seed 1's spindles)
    python benchmarks/zoo.py --n 24 --scheduler tcp://host:8786 --json zoo.json

Default cluster: a ``dask.distributed.LocalCluster`` with 2 single-threaded worker processes;
``--scheduler`` uses an existing cluster instead.  Each spindle is one task (``retries=2``: a
lost worker re-runs it elsewhere; the report lists every spindle that ran more than once).  A
spindle whose chain fails (a stage refusing its gate, an internal error) is reported with the
stage and the reason; it never stops the run.

Per spindle: its drawn and derived parameters, every gate with value and limit (commission,
each stage's artefact metrics against the recipe's limits, a stage that raised as a failed gate
with its message, and every verify.json gate), stage times.  Summary: pass rate per gate and
overall, worst margin per gate (value relative to its limit), median time per spindle.

Figures are not drawn by default (``--figures off``: nobody looks at 24-48 spindles' figures, and
they cost about a third of a stage's time; the artefacts and gates are the same either way);
``--figures on`` draws every stage's figures into each spindle's work folder.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


# ------------------------------------------------------------------ one spindle (a task) ------
def _gate(value, limit, op, unit="", passed=None, reason=""):
    value = float(value) if value is not None else float("nan")
    if passed is None:
        passed = {"<": value < limit, "<=": value <= limit, ">": value > limit, ">=": value >= limit}[op]
    g = {"passed": bool(passed), "value": value, "limit": float(limit), "op": op, "unit": unit}
    if reason:
        g["reason"] = reason
    return g


def stage_gates(gates) -> dict:
    """The gates a stage recorded (its artefact's GateBook, or the one carried by the GateError
    that refused the write), as JSON-able dicts."""
    return {k: _gate(g.value, g.limit, g.op, g.unit, g.passed) for k, g in gates.items()}


def run_spindle(recipe_path: str, out_dir: str, scenarios: list[str] | None = None, figures: bool = False) -> dict:
    """commission -> every stage of ambdesign.contracts.STAGES -> verify.json; never raises."""
    import numpy as np
    import yaml

    from ambdesign.contracts import STAGES
    from ambdesign.errors import AmbError
    from ambdesign.pipeline import run_stage
    from ambdesign.recipe import load_recipe
    from ambdesign.zoo.commission import commission_command

    recipe_path, out = Path(recipe_path), Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = recipe_path.stem
    params_file = recipe_path.with_suffix(".params.json")
    rec = {"spindle": name, "recipe": str(recipe_path), "host": socket.gethostname(), "pid": os.getpid(),
           "params": json.loads(params_file.read_text()) if params_file.is_file() else {},
           "gates": {}, "times_s": {}, "failed_stage": None, "error": None}
    attempts = out / "attempts.txt"  # survives a lost worker: the retry finds it
    with attempts.open("a") as f:
        f.write(f"{time.time():.3f} {socket.gethostname()} {os.getpid()}\n")
    rec["attempts"] = len(attempts.read_text().splitlines())
    t_all = time.time()
    stage = "commission"
    try:
        t = time.time()
        target = out / f"{name}.yaml"
        commission_command(recipe_path, target)
        rec["times_s"]["commission"] = time.time() - t
        cj = json.loads(target.with_suffix(".commission.json").read_text())["check"]
        rec["gates"]["commission.spectral_radius"] = _gate(cj["worst_spectral_radius"], 1.0, "<")
        rec["gates"]["commission.sensitivity_peak_db"] = _gate(cj["worst_sensitivity_peak_db"], 9.5, "<=", "dB")
        rec["commission"] = cj
        if scenarios is not None:
            raw = yaml.safe_load(target.read_text())
            raw["verify"]["scenarios"] = [s for s in raw["verify"]["scenarios"]
                                          if s["name"] in scenarios or s["kind"] in scenarios]
            target.write_text(yaml.safe_dump(raw, sort_keys=False, default_flow_style=None, width=110))
        recipe = load_recipe(target)
        for st in STAGES:
            stage = st.name
            t = time.time()
            try:
                art, _ = run_stage(st, recipe, target, out, force=True, quiet=True, figures=figures)
            except AmbError as exc:  # a refused design: keep the gates it applied, failing one included
                for k, g in stage_gates(getattr(exc, "gates", {})).items():
                    rec["gates"][f"{st.name}.{k}"] = g
                raise
            finally:  # a stage that refuses still took its time
                rec["times_s"][st.name] = time.time() - t
            for k, g in stage_gates(st.artefact.read(art).gates).items():
                rec["gates"][f"{st.name}.{k}"] = g
        vj = json.loads((out / "verify.json").read_text())
        for sc, r in vj.get("scenarios", {}).items():
            for k, g in r.get("gates", {}).items():
                rec["gates"][f"verify.{sc}.{k}"] = {kk: g.get(kk) for kk in ("passed", "value", "limit", "op", "unit", "reason")
                                                    if kk in g}
    except AmbError as exc:
        rec["failed_stage"], rec["error"] = stage, str(exc)
        rec["gates"][f"{stage}.completed"] = _gate(0, 1, ">=", reason=str(exc).splitlines()[0][:400])
    except Exception as exc:  # an internal error: reported, never fatal to the run
        rec["failed_stage"], rec["error"] = stage, f"{type(exc).__name__}: {exc}"
        rec["traceback"] = traceback.format_exc()
        rec["gates"][f"{stage}.completed"] = _gate(0, 1, ">=", reason=f"internal error: {type(exc).__name__}: {exc}"[:400])
    rec["times_s"]["total"] = time.time() - t_all
    rec["passed"] = rec["failed_stage"] is None and all(g["passed"] for g in rec["gates"].values())
    return json.loads(json.dumps(rec, default=lambda o: float(o) if isinstance(o, (np.floating, np.integer)) else str(o)))


# ------------------------------------------------------------------ summary -----------------
def _done_line(r: dict, k: int, n: int, elapsed_s: float) -> str:
    """One line per finished spindle (dask's progress bar redraws ten times a second, which in a
    log file left 4,500 lines of bar per hour of run)."""
    gates = r.get("gates", {})
    ok = sum(bool(g.get("passed")) for g in gates.values())
    failed = [name for name, g in gates.items() if not g.get("passed")]
    tail = f"; failed: {', '.join(failed[:4])}{' ...' if len(failed) > 4 else ''}" if failed else ""
    return f"[{k}/{n} after {elapsed_s:.0f} s] {r.get('spindle', '?')}: {ok}/{len(gates)} gates{tail}"


def _margin(g: dict) -> float | None:
    """Signed margin relative to the limit: > 0 passes (value below an upper limit, above a lower)."""
    v, lim = g.get("value"), g.get("limit")
    if v is None or lim is None or not all(map(lambda x: isinstance(x, (int, float)), (v, lim))):
        return None
    if v != v or lim != lim:
        return None
    scale = abs(lim) if lim else 1.0
    return (lim - v) / scale if g.get("op", "<=") in ("<", "<=") else (v - lim) / scale


def summarise(results: list[dict], retried: list[str] | None = None) -> dict:
    """Pass rate per gate and overall, worst margin per gate, median time per spindle."""
    names = sorted({k for r in results for k in r["gates"]})
    per_gate = {}
    for k in names:
        have = [(r["spindle"], r["gates"][k]) for r in results if k in r["gates"]]
        margins = [(s, _margin(g)) for s, g in have if _margin(g) is not None]
        worst = min(margins, key=lambda x: x[1]) if margins else (None, None)
        per_gate[k] = {"n": len(have), "passed": sum(g["passed"] for _, g in have),
                       "pass_rate": sum(g["passed"] for _, g in have) / len(have),
                       "worst_margin": worst[1], "worst_spindle": worst[0],
                       "worst_value": next((g["value"] for s, g in have if s == worst[0]), None),
                       "limit": have[0][1].get("limit"), "op": have[0][1].get("op")}
    times = [r["times_s"].get("total", float("nan")) for r in results]
    return {
        "n_spindles": len(results),
        "overall_pass_rate": sum(r["passed"] for r in results) / max(len(results), 1),
        "spindles_passed": [r["spindle"] for r in results if r["passed"]],
        "failed_stage": {r["spindle"]: r["failed_stage"] for r in results if r["failed_stage"]},
        "median_time_per_spindle_s": statistics.median(times) if times else None,
        "median_stage_time_s": {st: statistics.median([r["times_s"][st] for r in results if st in r["times_s"]])
                                for st in sorted({s for r in results for s in r["times_s"]})},
        "retried": sorted(set(retried or []) | {r["spindle"] for r in results if r.get("attempts", 1) > 1}),
        "gates": per_gate,
    }


def table(summary: dict) -> str:
    lines = [f"{'gate':58s} {'pass':>9s} {'worst value':>12s} {'limit':>10s} {'margin':>8s}  worst spindle"]
    for k, g in summary["gates"].items():
        wv = "n/a" if g["worst_value"] is None or g["worst_value"] != g["worst_value"] else f"{g['worst_value']:.4g}"
        lim = "" if g["limit"] is None else f"{g['op']} {g['limit']:.4g}"
        mg = "" if g["worst_margin"] is None else f"{100 * g['worst_margin']:+.0f}%"
        lines.append(f"{k:58s} {g['passed']:>4d}/{g['n']:<4d} {wv:>12s} {lim:>10s} {mg:>8s}  {g['worst_spindle'] or ''}")
    lines.append(f"overall: {100 * summary['overall_pass_rate']:.0f} % of {summary['n_spindles']} spindles pass every gate; "
                 f"median {summary['median_time_per_spindle_s']:.0f} s per spindle; retried: {summary['retried'] or 'none'}")
    return "\n".join(lines)


# ------------------------------------------------------------------ driver ------------------
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler")
    ap.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes (1 thread each)")
    ap.add_argument("--scenarios", nargs="*", default=None, help="verify scenario names or kinds to keep (default: all)")
    ap.add_argument("--only", type=int, nargs="+", default=None,
                    help="run only these indices of the seed's N spindles (the same spindles as in the full run)")
    ap.add_argument("--out", default=None, help="work folder (default: next to --json)")
    ap.add_argument("--json", required=True, dest="json_out")
    ap.add_argument("--figures", choices=("on", "off"), default="off",
                    help="draw every stage's figures (default off: the gates and artefacts are the same)")
    a = ap.parse_args(argv)

    from dask.distributed import Client, LocalCluster, as_completed

    from ambdesign.zoo import zoo_command  # noqa: F401  (the spindles are generated here, commissioned per task)
    from ambdesign.zoo.generator import generate

    json_out = Path(a.json_out)
    work = Path(a.out) if a.out else json_out.with_suffix("") .parent / f"{json_out.stem}_work"
    zoo_dir = work / "recipes"
    recipes = generate(a.n, a.seed, zoo_dir)
    if a.only is not None:  # the generator draws every spindle of the seed in order: index i is the same one
        bad = [i for i in a.only if not 0 <= i < a.n]
        if bad:
            ap.error(f"--only {bad}: indices must be within 0 .. {a.n - 1} (--n {a.n})")
        recipes = [recipes[i] for i in sorted(set(a.only))]
    env = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg",
           "AMB_THREADS": "1", "AMB_WORKERS": "1"}  # one spindle per single-threaded worker
    os.environ.update(env)
    if a.scheduler:
        client, cluster = Client(a.scheduler), None
    else:
        cluster = LocalCluster(n_workers=a.workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    client.run(lambda: os.environ.update(env))
    t0 = time.time()
    futures = {client.submit(run_spindle, str(p), str(work / p.stem), a.scenarios, a.figures == "on", key=f"zoo-{p.stem}",
                             retries=2,
                             pure=False): p.stem for p in recipes}
    results, retried = [], []
    for fut in as_completed(list(futures)):
        name = futures[fut]
        try:
            results.append(fut.result())
        except Exception as exc:  # the task itself was lost more often than the retries allow
            results.append({"spindle": name, "recipe": "", "params": {}, "gates": {
                "task.completed": _gate(0, 1, ">=", reason=f"{type(exc).__name__}: {exc}"[:400])},
                "times_s": {}, "failed_stage": "task", "error": str(exc), "passed": False, "attempts": 3})
            retried.append(name)
        print(_done_line(results[-1], len(results), len(futures), time.time() - t0), flush=True)
    results.sort(key=lambda r: r["spindle"])
    summ = summarise(results, retried)
    summ["wall_time_s"] = time.time() - t0
    summ["scheduler"] = a.scheduler or f"LocalCluster({a.workers} workers x 1 thread)"
    report = {"n": a.n, "seed": a.seed, "only": a.only, "scenarios": a.scenarios, "summary": summ, "spindles": results}
    json_out.parent.mkdir(parents=True, exist_ok=True)
    json_out.write_text(json.dumps(report, indent=1))
    print()
    print(table(summ))
    client.close()
    if cluster is not None:
        cluster.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
