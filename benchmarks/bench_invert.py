"""Speed of the invert stage's kernels (issue 19).

Two measurements, one JSON line each run:

- ``right_inverse`` (default): speed and optimality of the H-infinity right inverse (eq. 5.37,
  M = 1): the 4x4 F_R of the closed loop G_ur1 (identified model with the LQGi, eq. 6.3) with
  d = 10.  Needs ``stabilise.h5``.
- ``--dobc RECIPE``: the DOBC weight rule's checks (``invert.dobc.weights: auto``,
  :mod:`ambdesign.invert.weights`) on the artefacts of RECIPE's chain (plant, identify,
  stabilise, detect), the code before issue 19 (python-control's ``feedback`` + ``poles`` per
  frozen alpha, :func:`ambdesign.invert.dobc.worst_frozen_radius_feedback`; the small-gain index
  one alpha at a time with the SVD, :func:`ambdesign.invert.weights.small_gain_index_loop`)
  against the current one in the same process, alternating, on ``--candidates`` syntheses of the
  rule's family; plus the final safety gate's radii on every plant of the gate (truth included)
  and the SB10DD syntheses' own time for scale.  Wall (``time.perf_counter``) and CPU
  (``time.process_time``) seconds per candidate, the largest relative difference of the numbers.

- ``--gamma RECIPE``: the DOBC estimator syntheses of the weight rule's family (the q0 problem of
  every candidate, ``--candidates`` of them spread over the family) with the legacy gamma
  iteration (every gamma of the doubling and bisection attempted, the default) and with the
  replay steered by 1 / rho(X Z) (``hinf_estimator(predict=True)``, issue 19), alternating in
  the same process: SB10DD calls, wall and CPU seconds, and which candidates end with another
  bracket or filter.

- ``--stage RECIPE --artefacts DIR``: the whole invert stage (``amb invert RECIPE --force
  --figures off``) with this tree's code and with the code of ``--old`` (a commit; its tree is
  exported by ``git archive`` into a temporary directory, so the old path stays callable),
  alternating, ``--repeat`` times each, each run in a fresh copy of DIR (its plant, identify,
  stabilise and detect artefacts; the recipe's relative paths resolved as from DIR): wall and
  CPU seconds (the child's user + sys, its workers included, ``resource.getrusage``) per run, and
  every metric of invert.h5 that differs between the two (timing metrics ``*_seconds`` left out;
  relative difference above ``--rtol``).  ``AMB_WORKERS`` is passed through (1: everything in the
  stage's own process).

- ``--checks RECIPE --artefacts DIR``: the weight rule's checks (:func:`ambdesign.invert.weights._check`)
  on ``--candidates`` syntheses spread over both tiers of the family, as before issue 19's s41
  changes and now, alternating in one process (CPU seconds per check, and whether every trial's
  verdict, reason and numbers are the same).

    python benchmarks/bench_invert.py [--delay 10] [--artefacts artefacts]
    python benchmarks/bench_invert.py --dobc recipes/ambs.yaml --artefacts DIR [--candidates 6] [--repeat 2]
    python benchmarks/bench_invert.py --gamma recipes/ambs.yaml --artefacts DIR [--candidates 54]
    python benchmarks/bench_invert.py --stage recipes/ambs.yaml --artefacts DIR [--old 86eecb7] [--repeat 1]
    python benchmarks/bench_invert.py --checks recipes/ambs_variant.yaml --artefacts DIR [--candidates 16] [--repeat 2]

Recorded (issue 19, inv19, ``--stage``, AMB_WORKERS=1, a machine loaded by other jobs, load 13;
old 86eecb7 against new): in ``benchmarks/results/bench_invert_stage.json``.  Session s41 (inv19,
``--stage`` against 8dd3f15 and ``--checks``, AMB_WORKERS=1, load 9-12 on 2 cores): in
``benchmarks/results/bench_invert_s41.json`` (stage: the variant 99.2 -> 83.1 CPU-s, own_spindle_fe
126.9 -> 96.5; checks per candidate: the variant 0.31 -> 0.17, own_spindle_fe 0.49 -> 0.28,
zoo-s0-000 0.11 -> 0.06; the bench unchanged, 23.7 -> 23.9, its cost the 54 syntheses' SB10DD calls;
invert.h5's content digest the same on all seven CI recipes).
"""

import argparse
import functools
import json
import time
from pathlib import Path

import control as ct
import numpy as np


def right_inverse_bench(a):
    from ambdesign.artefacts import StabiliseArtefact
    from ambdesign.invert.matching import right_inverse

    s = StabiliseArtefact.read(a.artefacts / "stabilise.h5").G_r1
    G = (s.A, s.B, s.C[:4], s.D[:4])  # r1 -> u
    t0 = time.perf_counter()
    r = right_inverse(*G, s.dt, a.delay, reduce_tol=None)
    secs = time.perf_counter() - t0
    return {"delay": a.delay, "seconds": round(secs, 3), "achieved_norm": r.achieved_norm,
            "bound": r.pick_bound, "gap_percent": r.gap_percent, "single_zero_floor": r.floor,
            "filter_states": r.F.nstates, "filter_hinf_gain": float(ct.norm(r.F, p="inf")),
            "gamma_infeasible": r.gamma_infeasible}


def _timed(fn, *args):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn(*args)
    return out, time.perf_counter() - t0, time.process_time() - c0


def _rule_inputs(d: Path, recipe: Path):
    """What the weight rule works on, from the artefacts in ``d`` of ``recipe``'s chain: (the stage's
    inputs, the recipe's ``invert.dobc``, the LQGi, dt, the frozen alphas, the gate's plants, the
    rig-visible ones, the estimator synthesis (W, W_u) -> DOBC, the sweep FRD (f, P))."""
    from ambdesign.artefacts import DetectArtefact, IdentifyArtefact, PlantArtefact, StabiliseArtefact
    from ambdesign.invert import dobc as db
    from ambdesign.recipe import load_recipe
    from ambdesign.stages.invert import Inputs, _dobc_plants, _estimator_makers

    inp = Inputs(stab=StabiliseArtefact.read(d / "stabilise.h5"), ident=IdentifyArtefact.read(d / "identify.h5"),
                 det=DetectArtefact.read(d / "detect.h5"), plant=PlantArtefact.read(d / "plant.h5"))
    spec = load_recipe(recipe).invert.dobc
    K, dt = inp.stab.lqgi.to_control(), inp.ident.model.dt
    gate_plants = _dobc_plants(inp)
    rig = {k: gate_plants[k] for k in ("model", "model_at_speed") if k in gate_plants}
    design = _estimator_makers(inp, spec, gate_plants, K)[0][spec.estimator]
    frd = (inp.ident.frd["freq_hz"], inp.ident.frd["P_re"] + 1j * inp.ident.frd["P_im"])
    return inp, spec, K, dt, db.frozen_alphas(spec.alpha_grid), gate_plants, rig, design, frd


def dobc_bench(a):
    from ambdesign.invert import dobc as db
    from ambdesign.invert import weights as wt

    _, spec, K, dt, alphas, gate_plants, rig, design, frd = _rule_inputs(a.artefacts, a.dobc)
    unc = wt.uncertainty_set(rig["model"], frd[0], frd[1], dt)
    loops = {k: wt.loop_on_grid(P, K, unc) for k, P in rig.items()}
    f1 = wt.first_flexible_hz(list(rig.values()), dt)
    fam = wt._family_below_nyquist(spec, f1, dt)
    pick = np.linspace(0, len(fam) - 1, min(a.candidates, len(fam))).round().astype(int)
    memo, top = {}, db.first_flexible_hz(rig["model"][0], dt)
    acc = {k: [0.0, 0.0] for k in ("synthesis", "radius_old", "radius_new", "small_gain_old", "small_gain_new")}
    worst_rel = {"radius": 0.0, "small_gain": 0.0}
    designs = []
    for i in pick:
        W, Wu, _ = wt.candidate_weights(spec, fam[i], dt, top, memo)
        dd, w, c = _timed(design, W, Wu)
        acc["synthesis"][0] += w
        acc["synthesis"][1] += c
        designs.append(dd)
    for _ in range(a.repeat):
        for dd in designs:
            for tag, rad, sgi in (("old", db.worst_frozen_radius_feedback, wt.small_gain_index_loop),
                                  ("new", db.worst_frozen_radius, None)):
                r, w, c = _timed(rad, rig, K, dd, alphas)
                acc[f"radius_{tag}"][0] += w
                acc[f"radius_{tag}"][1] += c
                t0, c0 = time.perf_counter(), time.process_time()
                if tag == "old":
                    sg = {k: sgi(P, K, dd, alphas, unc, loops[k])[0] for k, P in rig.items()}
                else:  # as the rule's check does: the estimator's response once for both sets
                    H = wt.estimator_response(dd, unc.f_hz, dt)
                    sg = {k: wt.small_gain_index(P, K, dd, alphas, unc, loops[k], H)[0] for k, P in rig.items()}
                acc[f"small_gain_{tag}"][0] += time.perf_counter() - t0
                acc[f"small_gain_{tag}"][1] += time.process_time() - c0
                if tag == "old":
                    r_old, sg_old = r, sg
            worst_rel["radius"] = max(worst_rel["radius"], max(abs(r[k] - r_old[k]) / r_old[k] for k in r))
            worst_rel["small_gain"] = max(worst_rel["small_gain"], max(abs(sg[k] - sg_old[k]) / sg_old[k] for k in sg))
    n = len(designs) * a.repeat
    per = {k: {"wall": round(v[0] / (len(designs) if k == "synthesis" else n), 4),
               "cpu": round(v[1] / (len(designs) if k == "synthesis" else n), 4)} for k, v in acc.items()}
    gate = {}
    for tag, rad in (("old", db.worst_frozen_radius_feedback), ("new", db.worst_frozen_radius)):
        r, w, c = _timed(rad, gate_plants, K, designs[0], alphas)
        gate[tag] = {"wall": round(w, 3), "cpu": round(c, 3), "radii": r}
    return {"recipe": str(a.dobc), "candidates": [fam[i].label() for i in pick], "repeat": a.repeat,
            "family_size": len(fam), "per_candidate_seconds": per,
            "check_speedup_cpu": round((per["radius_old"]["cpu"] + per["small_gain_old"]["cpu"])
                                       / (per["radius_new"]["cpu"] + per["small_gain_new"]["cpu"]), 2),
            "largest_relative_difference": worst_rel, "final_gate": gate,
            "gate_plants": {k: int(P[0].shape[0]) for k, P in gate_plants.items()}}


def gamma_bench(a):
    import slycot

    from ambdesign.artefacts import IdentifyArtefact, StabiliseArtefact
    from ambdesign.invert import dobc as db
    from ambdesign.invert import weights as wt
    from ambdesign.recipe import load_recipe

    d = a.artefacts
    ident, stab = IdentifyArtefact.read(d / "identify.h5"), StabiliseArtefact.read(d / "stabilise.h5")
    spec = load_recipe(a.gamma).invert.dobc
    m = ident.model
    E0 = ct.ss(m.A - stab.lqgi_gains["L0"] @ m.C, m.B, m.C, np.zeros((m.C.shape[0], m.B.shape[1])), m.dt)
    models = [(m.A,)] + ([(ident.model_at_speed.A,)] if ident.model_at_speed is not None else [])
    fam = wt._family_below_nyquist(spec, wt.first_flexible_hz(models, m.dt), m.dt)
    pick = np.linspace(0, len(fam) - 1, min(a.candidates, len(fam))).round().astype(int)
    memo, top = {}, db.first_flexible_hz(m.A, m.dt)
    real, calls = slycot.sb10dd, [0]

    def counting(*args, **kw):
        calls[0] += 1
        return real(*args, **kw)
    slycot.sb10dd = counting
    acc = {k: {"sb10dd_calls": 0, "wall": 0.0, "cpu": 0.0} for k in ("legacy", "predict")}
    moved = []
    try:
        for i in pick:
            W, Wu, _ = wt.candidate_weights(spec, fam[i], m.dt, top, memo)
            res = {}
            for tag in ("legacy", "predict"):  # alternating, the same process
                calls[0] = 0
                res[tag], w, c = _timed(lambda: db.hinf_estimator(E0, W, Wu, spec.rho, m.dt, predict=tag == "predict"))
                acc[tag]["sb10dd_calls"] += calls[0]
                acc[tag]["wall"] += w
                acc[tag]["cpu"] += c
            (F0, hi0, lo0), (F1, hi1, lo1) = res["legacy"], res["predict"]
            if (hi0, lo0) != (hi1, lo1) or not all(np.array_equal(getattr(F0, x), getattr(F1, x)) for x in "ABCD"):
                moved.append({"candidate": fam[i].label(), "gamma_legacy": hi0, "gamma_predict": hi1})
    finally:
        slycot.sb10dd = real
    for v in acc.values():
        v["wall"], v["cpu"] = round(v["wall"], 3), round(v["cpu"], 3)
    return {"recipe": str(a.gamma), "candidates": len(pick), "family_size": len(fam), "totals": acc,
            "cpu_ratio": round(acc["legacy"]["cpu"] / max(acc["predict"]["cpu"], 1e-12), 3), "moved": moved}


def _rule_context(inp, spec, K, dt, design, alphas, rig, frd):
    """The weight rule's search context (:class:`ambdesign.invert.weights._Search`: its sets, limits,
    FRD loop and the LQGi's radius on the model) as :func:`ambdesign.invert.weights.choose` builds it."""
    from ambdesign.invert import weights as wt

    got, run = [], wt._Search.run
    wt._Search.run = lambda self, out, fam: got.append(self)
    try:
        wt.choose(spec, rig, K, frd, dt, design, alphas, workers=1, L0=inp.stab.lqgi_gains["L0"])
    finally:
        wt._Search.run = run
    return got[0]


def checks_bench(a):
    """The weight rule's checks (:func:`ambdesign.invert.weights._check`) on ``--candidates``
    syntheses spread over both tiers of the family, as computed before issue 19's s41 changes (the
    frozen-alpha radius on the model from the assembled loop's eigenvalues, the small-gain index and
    the verdict by frequency from two stacks with sigma_max at every point, the residual generator's
    response once per candidate) and now, alternating in one process: CPU seconds and whether every
    trial (verdict, reason, numbers) is the same."""
    from ambdesign.invert import dobc as db
    from ambdesign.invert import weights as wt
    from ambdesign.lti import freqresp

    inp, spec, K, dt, alphas, _, rig, design, frd = _rule_inputs(a.artefacts, a.checks)
    synth = functools.partial(design, predict=wt.PREDICTED_GAMMA)  # as the stage hands it to the rule
    ctx = _rule_context(inp, spec, K, dt, design, alphas, rig, frd)
    f1 = wt.first_flexible_hz(list(rig.values()), dt)
    fam = wt._family_below_nyquist(spec, f1, dt) + wt.extended_family(spec, rig, dt)
    pick = np.linspace(0, len(fam) - 1, min(a.candidates, len(fam))).round().astype(int)

    def old_indices(P, K, dd, alphas, u, loop, H, by_frequency=False):  # two stacks, every point's sigma_max
        Pf, Kf = loop
        al = np.asarray([np.asarray(x, float) for x in alphas])[:, None, :, None]
        M = np.linalg.solve(np.eye(4)[None, None] + al * H[None, :, :, :4] + (Kf[None] + al * H[None, :, :, 4:]) @ Pf[None],
                            Kf[None] + al * H[None, :, :, 4:])
        j, k, s = wt.ScaledSigma(M, u.bound).largest()
        return (s, float(u.f_hz[k])) + (wt.no_worse_by_frequency_full(P, K, dd, alphas, u, loop, H) if by_frequency else ())

    old_patch = {(db, "q0_model_radius"): lambda *x: None, (wt, "robust_indices"): old_indices,
                 (wt, "_residual_response"): lambda R, f, dt: freqresp(R, f, dt)}
    args = (ctx.plants, K, alphas, ctx.unc, ctx.sets, ctx.limits, ctx.frd_loop, ctx.model_loop_radius)
    cpu = {"old": [], "new": []}
    same, memo, differ = True, {}, []
    for i in pick:
        W, Wu, _ = wt.candidate_weights(spec, fam[i], dt, ctx.top_hz, memo)
        dd, err = wt._synthesise(synth, W, Wu, fam[i].noise)
        if dd is None:
            continue
        pred = wt.predicted_reduction_db(spec, dd, ctx.plants["model"], K, dt)
        trials = {}
        for _ in range(a.repeat):
            for tag in ("old", "new"):
                saved = {k: getattr(*k) for k in old_patch} if tag == "old" else {}
                for (mod, name), fn in (old_patch.items() if tag == "old" else ()):
                    setattr(mod, name, fn)
                try:
                    c0 = time.process_time()
                    trials[tag] = wt._check(fam[i], dd, pred, *args)
                    cpu[tag].append(time.process_time() - c0)
                finally:
                    for (mod, name), fn in saved.items():
                        setattr(mod, name, fn)
        o, n = trials["old"], trials["new"]
        ok = (o.check, o.reason, o.small_gain_by) == (n.check, n.reason, n.small_gain_by) and all(
            x == y or (x != x and y != y) for x, y in ((o.value, n.value), (o.small_gain, n.small_gain),
                                                       (o.frd_increment, n.frd_increment))) and all(
            abs(o.rho[k] - n.rho[k]) < 1e-12 for k in o.rho) and o.rho.keys() == n.rho.keys()  # NaN: not applicable
        if not ok:
            differ.append({"candidate": fam[i].label(), "old": [o.check, o.reason, o.small_gain_by, o.rho, o.frd_increment],
                           "new": [n.check, n.reason, n.small_gain_by, n.rho, n.frd_increment]})
        same &= ok
    return {"recipe": str(a.checks), "candidates": len(cpu["new"]) // a.repeat, "repeat": a.repeat,
            "check_cpu_median_s": {k: round(float(np.median(v)), 4) for k, v in cpu.items()},
            "check_cpu_total_s": {k: round(float(np.sum(v)) / a.repeat, 3) for k, v in cpu.items()},
            "trials_same": bool(same), "trials_differing": differ}


def _invert_metrics(path: Path) -> dict:
    """invert.h5's metrics without the timing ones (``*_seconds``: outside the content digest)."""
    import h5py

    with h5py.File(path, "r") as f:
        out = {}
        for k, v in f["metrics"].items():
            if k.endswith("_seconds"):
                continue
            x = v[()]
            out[k] = x.decode() if isinstance(x, bytes) else (x.tolist() if hasattr(x, "tolist") else x)
        return out


def _differs(x, y, rtol: float) -> bool:
    if isinstance(x, str) or isinstance(y, str):
        return x != y
    x, y = np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float))
    if x.shape != y.shape:
        return True
    both_nan = np.isnan(x) & np.isnan(y)
    return bool(np.any(~both_nan & (np.abs(x - y) > np.maximum(rtol * np.maximum(np.abs(x), np.abs(y)), 1e-12))))


def stage_bench(a):
    """Old and new code's invert stage on the same artefacts, alternating (see the module docstring)."""
    import os
    import resource
    import shutil
    import subprocess
    import sys
    import tempfile

    repo = Path(__file__).resolve().parents[1]
    recipe, src = a.stage.resolve(), a.artefacts.resolve()
    tmp = Path(tempfile.mkdtemp(prefix="bench_invert_"))
    try:
        old_tree = tmp / "old_src"
        old_tree.mkdir()
        tar = subprocess.run(["git", "-C", str(repo), "archive", a.old], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(old_tree)], input=tar, check=True)
        runs, metrics = {"old": [], "new": []}, {}
        for r in range(a.repeat):
            for tag, tree in (("old", old_tree), ("new", repo)):
                out = tmp / f"{tag}{r}" / src.name
                shutil.copytree(src, out, ignore=shutil.ignore_patterns("invert.h5", "afc.h5", "verify.h5", "figures"))
                env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
                           MPLBACKEND="Agg")
                r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                t0 = time.perf_counter()
                p = subprocess.run([sys.executable, "-m", "ambdesign.cli", "invert", str(recipe), "--out", str(out),
                                    "--force", "--figures", "off"], env=env, cwd=str(recipe.parent),
                                   capture_output=True, text=True)
                wall = time.perf_counter() - t0
                r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
                runs[tag].append({"wall": round(wall, 2), "cpu": round(cpu, 2), "exit": p.returncode})
                metrics[tag] = _invert_metrics(out / "invert.h5")
                if a.keep is not None and tag == "new" and r == a.repeat - 1:  # the new code's invert.h5 for a metric table check
                    shutil.copy2(out / "invert.h5", a.keep / "invert.h5")
        o, n = metrics["old"], metrics["new"]
        moved = {k: {"old": o.get(k), "new": n.get(k)} for k in sorted(set(o) | set(n))
                 if k not in o or k not in n or _differs(o[k], n[k], a.rtol)}
        cpu = {t: float(np.mean([x["cpu"] for x in v])) for t, v in runs.items()}
        return {"recipe": str(a.stage), "artefacts": str(src), "old": a.old, "workers": os.environ.get("AMB_WORKERS", "2"),
                "runs": runs, "cpu_old_over_new": round(cpu["old"] / max(cpu["new"], 1e-9), 3),
                "metrics_compared": len(set(o) | set(n)), "rtol": a.rtol, "metrics_moved": moved}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--delay", type=int, default=10)
    ap.add_argument("--artefacts", type=Path, default=Path("artefacts"))
    ap.add_argument("--dobc", type=Path, default=None, help="recipe: bench the DOBC weight rule's checks instead")
    ap.add_argument("--gamma", type=Path, default=None, help="recipe: bench the gamma iteration (legacy vs predict)")
    ap.add_argument("--candidates", type=int, default=6)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--stage", type=Path, default=None, help="recipe: the whole invert stage, old code against new")
    ap.add_argument("--checks", type=Path, default=None, help="recipe: the weight rule's checks, before s41 and now")
    ap.add_argument("--old", default="86eecb7", help="--stage: the commit whose code is the old path")
    ap.add_argument("--rtol", type=float, default=1e-9, help="--stage: relative difference reported as moved")
    ap.add_argument("--keep", type=Path, default=None, help="--stage: copy the new code's last invert.h5 into this directory")
    a = ap.parse_args()
    if a.stage is not None:
        print(json.dumps(stage_bench(a)))
        return
    if a.gamma is not None:
        print(json.dumps(gamma_bench(a)))
        return
    if a.checks is not None:
        print(json.dumps(checks_bench(a)))
        return
    print(json.dumps(dobc_bench(a) if a.dobc is not None else right_inverse_bench(a)))


if __name__ == "__main__":
    main()
