"""The chain's cost (issue 19): wall and CPU time per stage of the default recipe and of one zoo
spindle, the truth simulator's rates, the kernels issue 19 replaced against the old code kept
callable, and the speed-up against the code before issue 19.  Prints one JSON object.

    python benchmarks/bench_chain.py [--out DIR] [--baseline-rev REV] [--no-zoo] [--json FILE]
    make bench-chain

How each number is measured:

- **chains**: each chain (default recipe; zoo spindle ``amb zoo --n 1 --seed 0`` then
  ``amb commission``) runs in a fresh process with BLAS on one thread, every stage forced, timed
  with ``time.perf_counter`` (wall) and ``time.process_time`` (CPU of every thread of the process,
  so a stage running two threads shows more CPU than wall) plus that of the worker processes it
  forked and reaped (``RUSAGE_CHILDREN``: stabilise's searches, verify's scenarios).  One untimed
  run first fills numba's on-disk cache, so no chain pays a compile the other does not (the simulator's diagram
  kernel is cached too, under the hash of its source and of ``bench/truth.py``: see
  :func:`ambdesign.sim.engine.kernel`).  By default (``--warm plant``) that run is the plant stage;
  detect (the notch's ``_cancel``) and verify (``truth.spindle_output`` called with Python floats
  by the levitate scenario) compile kernels the plant stage does not, so a baseline checked out
  fresh (``--baseline-rev``, no cache of its own) pays those compiles in its timed chain: measured
  on b8c4a5f's fresh archive (first run against second, CPU incl. children), detect 5.79 -> 5.43 s,
  verify 25.81 -> 24.96 s, about 1.2 CPU-s in all, by which the speed-up against it is
  overstated.  ``--warm chain`` runs the whole chain without figures first instead (a chain's
  CPU more per code) and leaves no compile in either timed chain.
- **before**: with ``--baseline-rev REV`` (e.g. ``fee8683``, main before this branch) the same
  chains run on the code of REV, checked out with ``git archive`` into a temporary folder, in the
  same run, beside the current code; ``speedup`` is before / after per stage.  Without it the
  figures of issue 19's table (:data:`ISSUE_TABLE`, one BLAS thread, idle machine, commit
  :data:`ISSUE_COMMIT`) are the reference.
- **simulator**: ``benchmarks/bench_truth.py``'s :func:`rates` (best of ``--repeat`` wall times,
  standstill and spinning, dense gyroscopic propagators against the block-diagonal modal path).
  On a shared machine ``benchmarks/bench_spin_cpu.py --baseline-rev REV`` measures the same loop
  in samples per CPU-second beside the code of REV, alternating fresh processes.
- **kernels**: the replaced inner loops side by side on this run's data (CPU seconds): the IAFC
  realisation through the transfer-function conversion (``iafc_lti_tf``) against the direct one,
  and the Schur-form frequency response through scipy's ``solve_triangular``
  (``lti.freqresp_schur(..., solver="scipy")``) against the direct LAPACK call (the default).

The machine may be shared: ``load_average_1min`` is recorded at the start and end; compare CPU
times when it is above the core count.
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

#: Issue 19's table (default recipe, one BLAS thread, fresh clone, idle machine), seconds.
ISSUE_TABLE = {"plant": 8.4, "identify": 3.2, "stabilise": 39.1, "detect": 2.6, "invert": 11.3, "afc": 13.0,
               "verify": 42.3, "total_wall": 121.9, "total_cpu": 120.0}
#: The commit those figures describe: main before the first commit of issue 19 (d2ff5af).
ISSUE_COMMIT = "ad86cba"


# ------------------------------------------------------------------ child: one chain ---------
def _cpu() -> float:
    """CPU seconds of this process (every thread) and of its reaped children (the stages' Dask
    worker processes, reaped when their pool shuts down)."""
    import resource

    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def _child(recipe: str, out: str, commission: bool, code: str) -> dict:
    """Run every stage of ``recipe`` (or of a zoo spindle, commissioned first) into ``out`` with the
    ambdesign found first on sys.path; per stage wall and CPU seconds."""
    t_wall, t_cpu = time.perf_counter(), _cpu()
    from ambdesign.runtime import pin_blas_threads

    pin_blas_threads()
    from ambdesign.contracts import STAGES
    from ambdesign.pipeline import run_stage
    from ambdesign.recipe import load_recipe

    import ambdesign

    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    rec = {"code": str(Path(ambdesign.__file__).resolve().parents[1]), "stages": {}}
    assert rec["code"] == str(Path(code).resolve()), (rec["code"], code)
    rec["import"] = {"wall_s": time.perf_counter() - t_wall, "cpu_s": _cpu() - t_cpu}
    if commission:
        from ambdesign.zoo import commission_command

        w, c = time.perf_counter(), _cpu()
        target = out_dir / "spindle.yaml"
        commission_command(Path(recipe), target)
        rec["stages"]["commission"] = {"wall_s": time.perf_counter() - w, "cpu_s": _cpu() - c}
        recipe = str(target)
    from ambdesign.errors import AmbError

    r = load_recipe(Path(recipe))
    rec["refused"] = None
    for st in STAGES:
        w, c = time.perf_counter(), _cpu()
        try:
            run_stage(st, r, Path(recipe), out_dir, force=True, quiet=True)
        except AmbError as exc:  # a zoo spindle's design may refuse a gate: its time still counts, the chain ends
            rec["refused"] = {"stage": st.name, "reason": str(exc).splitlines()[0][:300]}
            break
        finally:
            rec["stages"][st.name] = {"wall_s": time.perf_counter() - w, "cpu_s": _cpu() - c}
    rec["total_wall_s"] = time.perf_counter() - t_wall
    rec["total_cpu_s"] = _cpu() - t_cpu
    return rec


def _spawn(code: Path, args: list[str]) -> dict:
    env = dict(os.environ, **PINNED, PYTHONPATH=str(code))
    p = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", "--code", str(code), *args],
                       env=env, cwd=str(code), capture_output=True, text=True)
    if p.returncode != 0:  # reported, never fatal to the rest of the benchmark
        return {"error": f"exit {p.returncode}", "stderr_tail": p.stderr[-2000:]}
    return json.loads(p.stdout.strip().splitlines()[-1])


def _zoo_recipe(code: Path, seed: int, out: Path) -> Path:
    """Zoo spindle 0 of ``seed`` written by the code in ``code`` (its recipe schema)."""
    env = dict(os.environ, **PINNED, PYTHONPATH=str(code))
    p = subprocess.run([sys.executable, "-c", "import sys; from ambdesign.zoo import zoo_command; "
                        f"print(zoo_command(1, {int(seed)}, sys.argv[1])[0])", str(out)],
                       env=env, cwd=str(code), check=True, capture_output=True, text=True)
    return Path(p.stdout.strip().splitlines()[-1])


def chain(code: Path, recipe: Path, out: Path, zoo_seed: int | None = None, warm: str = "plant") -> dict:
    """One chain in a fresh process on the code in ``code``, after an untimed run (the numba
    cache: the whole chain without figures, or with ``warm`` "plant" the plant stage alone); the zoo
    chain's first stage is the commissioning."""
    warm_dir = out.parent / (out.name + "_warm")
    warm_recipe = recipe
    if zoo_seed is not None:  # commission into the warm-up folder so the plant stage can run
        env = dict(os.environ, **PINNED, PYTHONPATH=str(code))
        subprocess.run([sys.executable, "-m", "ambdesign.cli", "commission", str(recipe), "--out",
                        str(warm_dir / "spindle.yaml")], env=env, cwd=str(code), check=True, capture_output=True)
        warm_recipe = warm_dir / "spindle.yaml"
    env = dict(os.environ, **PINNED, PYTHONPATH=str(code))
    if warm == "plant":
        subprocess.run([sys.executable, "-m", "ambdesign.cli", "plant", str(warm_recipe), "--out", str(warm_dir), "--force"],
                       env=env, cwd=str(code), check=True, capture_output=True)
    else:  # a gate a zoo spindle's design refuses ends the warm-up there (as it ends the timed chain): not checked
        subprocess.run([sys.executable, "-m", "ambdesign.cli", "-q", "run", str(warm_recipe), "--out", str(warm_dir),
                        "--force", "--figures", "off"], env=env, cwd=str(code), capture_output=True)
    args = ["--recipe", str(recipe), "--out", str(out)] + ([] if zoo_seed is None else ["--child-commission"])
    return _spawn(code, args)


# ------------------------------------------------------------------ kernels (old vs new) -----
def kernels(run_dir: Path, spin_baseline_rev: str = "adc2b6b") -> dict:
    """The replaced inner loops against the old code kept callable, on the default recipe's
    artefacts in ``run_dir`` (CPU seconds, best of three); and the spinning truth's modal kernel
    against the one of ``spin_baseline_rev`` (the layout before its rows were vectorised, not
    kept in the tree): ``benchmarks/bench_spin_cpu.py``'s closed loop at 500 Hz in samples per
    CPU-second, the two codes in fresh processes alternating twice, best of three each."""
    import control as ct
    import numpy as np

    from ambdesign.afc.analysis import dominant_afc_pole, iafc_lti_tf, iafc_matrices
    from ambdesign.artefacts import InvertArtefact, StabiliseArtefact
    from ambdesign.invert.matching import error_system
    from ambdesign.lti import freqresp_schur

    def best(fn, k=3):
        t = []
        for _ in range(k):
            c = time.process_time()
            r = fn()
            t.append(time.process_time() - c)
        return min(t), r

    stab, inv = StabiliseArtefact.read(run_dir / "stabilise.h5"), InvertArtefact.read(run_dir / "invert.h5")
    S = stab.G_r1
    G = ct.ss(S.A, S.B, S.C[:4], S.D[:4], S.dt)
    d = max(inv.F_R)
    F = inv.F_R[d].to_control()
    GF = G * F
    speeds = np.linspace(20.0, 500.0, 16)
    w = [2 * np.pi * s * S.dt for s in speeds]
    mu = 0.02
    t_old, p_old = best(lambda: [dominant_afc_pole(GF, iafc_lti_tf(mu, [x], d, 4, S.dt)) for x in w])
    t_new, p_new = best(lambda: [dominant_afc_pole(GF, iafc_matrices(mu, [x], d, 4)) for x in w])
    E = error_system(G, F, d)
    f = np.linspace(0.0, 0.5 / S.dt, 4000)
    s_old, r_old = best(lambda: freqresp_schur(E, f, S.dt, solver="scipy"))
    s_new, r_new = best(lambda: freqresp_schur(E, f, S.dt))
    return {
        "afc_dominant_pole_16_speeds": {"d": d, "states": GF.nstates + 8, "old_tf_conversion_cpu_s": t_old,
                                        "direct_cpu_s": t_new, "speedup": t_old / t_new,
                                        "max_rel_diff": float(np.max(np.abs(np.subtract(p_old, p_new)) / np.abs(p_old)))},
        "invert_schur_grid_4000": {"d": d, "states": E.nstates, "old_solve_triangular_cpu_s": s_old,
                                   "direct_ztrtrs_cpu_s": s_new, "speedup": s_old / s_new,
                                   "identical": bool(np.array_equal(r_old, r_new))},
        "spinning_truth_500hz_modal": _spin_kernel(spin_baseline_rev),
    }


def _spin_kernel(rev: str) -> dict:
    """:func:`kernels`' spinning-truth entry (bench_spin_cpu against ``rev``)."""
    import contextlib
    import io

    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_spin_cpu

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        bench_spin_cpu.main(["--baseline-rev", rev, "--seconds", "1", "--repeat", "3", "--rounds", "2",
                             "--speeds", "500", "--gyros", "modal"])
    r = json.loads(buf.getvalue())
    best = r["best_samples_per_cpu_s"]
    return {"baseline_rev": rev, "old_samples_per_cpu_s": best["old"]["500hz_modal"],
            "new_samples_per_cpu_s": best["new"]["500hz_modal"], "speedup": r["speedup"]["500hz_modal"],
            "max_rel_diff": r["max_rel_diff_new_vs_old"]["500hz_modal"], "load_average_1min": r["load_average_1min"]}


# ------------------------------------------------------------------ driver -------------------
def _git_archive(rev: str, dest: Path) -> Path:
    dest.mkdir(parents=True, exist_ok=True)
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arch, check=True)
    return dest


def _speedup(before: dict, after: dict) -> dict:
    """before / after wall and CPU time per stage and in all (two chains of :func:`chain`)."""
    out = {k: {"wall": before["stages"][k]["wall_s"] / v["wall_s"], "cpu": before["stages"][k]["cpu_s"] / v["cpu_s"]}
           for k, v in after["stages"].items() if k in before["stages"]}
    out["total"] = {"wall": before["total_wall_s"] / after["total_wall_s"], "cpu": before["total_cpu_s"] / after["total_cpu_s"]}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="scratch folder (default: a temporary one)")
    ap.add_argument("--recipe", type=Path, default=ROOT / "recipes" / "ambs.yaml")
    ap.add_argument("--zoo-seed", type=int, default=0)
    ap.add_argument("--no-zoo", action="store_true", help="skip the zoo spindle")
    ap.add_argument("--baseline-rev", default=None, help="also time the chains on this commit, in the same run")
    ap.add_argument("--sim-seconds", type=float, default=2.0)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None, help="also write the JSON here")
    ap.add_argument("--warm", choices=("plant", "chain"), default="plant",
                    help="the untimed run before each chain that fills numba's cache: the plant stage (default) or the "
                         "whole chain without figures (no compile left in either timed chain)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--child-commission", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--code", default=str(ROOT), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        sys.path.insert(0, a.code)
        print(json.dumps(_child(str(a.recipe), str(a.out), a.child_commission, a.code)))
        return 0
    for k, v in PINNED.items():
        os.environ.setdefault(k, v)
    scratch = Path(a.out or tempfile.mkdtemp(prefix="bench_chain_"))
    scratch.mkdir(parents=True, exist_ok=True)
    res = {"load_average_1min": round(os.getloadavg()[0], 2), "cpus": len(os.sched_getaffinity(0)),
           "amb_threads": os.environ.get("AMB_THREADS", "2"), "recipe": str(a.recipe), "warm": a.warm,
           "git_head": subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                                      text=True).stdout.strip(),
           "issue_table": {"commit": ISSUE_COMMIT, "seconds": ISSUE_TABLE}}
    codes = {"after": ROOT}
    if a.baseline_rev:
        codes["before"] = _git_archive(a.baseline_rev, scratch / f"code_{a.baseline_rev}")
        res["baseline_rev"] = a.baseline_rev
    res["chains"] = {}
    recipe = a.recipe.resolve()
    for label, code in codes.items():
        # each code runs its own copy of the recipe and its own zoo spindle: the recipe keys of
        # one commit need not be valid for another (new keys are refused as unknown)
        own = code / recipe.relative_to(ROOT) if recipe.is_relative_to(ROOT) else recipe
        res["chains"][label] = {"default": chain(code, own if own.is_file() else recipe, scratch / f"{label}_default",
                                                    warm=a.warm)}
        if not a.no_zoo:
            zoo_recipe = _zoo_recipe(code, a.zoo_seed, scratch / f"zoo_{label}")
            res.setdefault("zoo_spindle", str(zoo_recipe))
            res["chains"][label]["zoo"] = chain(code, zoo_recipe, scratch / f"{label}_zoo", a.zoo_seed, a.warm)
    after = res["chains"]["after"]["default"]
    if "stages" not in after:
        print(json.dumps(res, indent=1, default=float))
        return 1
    res["speedup_vs_issue_table"] = {k: ISSUE_TABLE[k] / after["stages"][k]["wall_s"] for k in after["stages"]}
    res["speedup_vs_issue_table"]["total_wall"] = ISSUE_TABLE["total_wall"] / after["total_wall_s"]
    if "before" in res["chains"]:
        res["speedup_vs_baseline"] = {name: _speedup(res["chains"]["before"][name], res["chains"]["after"][name])
                                      for name in res["chains"]["after"]
                                      if "stages" in res["chains"]["before"][name] and "stages" in res["chains"]["after"][name]}
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from ambdesign.runtime import pin_blas_threads

    pin_blas_threads()
    from bench_truth import rates

    res["simulator"] = rates(a.sim_seconds, a.repeat, (0.0, 500.0))
    res["kernels"] = kernels(scratch / "after_default")
    res["targets"] = {"chain_wall_le_60s": after["total_wall_s"] <= 60.0,
                      "spinning_truth_ge_2e5_samples_per_s": res["simulator"]["rates"]["500hz"]["modal_samples_per_s"] >= 2e5}
    res["load_average_1min_end"] = round(os.getloadavg()[0], 2)
    text = json.dumps(res, indent=1, default=float)
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
