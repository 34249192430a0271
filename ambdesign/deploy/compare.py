"""The compiled controller against the Python controller, scenario by scenario: the same truth
plant, noise, faults, disturbances and speed profile; the Python run is verify's own code
(:mod:`ambdesign.verify`, :mod:`ambdesign.afc.sim`), the compiled run :func:`.simblock.run`.

Error measure: for each signal, max_t |x_C(t) - x_py(t)| / max_t |x_py(t)| over the whole
scenario (a relative error per sample is meaningless at zero crossings)."""

from __future__ import annotations

import numpy as np

from ..bench import experiments as ex
from ..bench import truth
from .binding import Controller, mode
from .simblock import run


def rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    den = float(np.max(np.abs(b)))
    return float(np.max(np.abs(a - b)) / den) if den > 0 else float(np.max(np.abs(a - b)))


class Env:
    """What a comparison needs from the recipe: the truth spindle and the loop settings."""

    def __init__(self, recipe):
        from ..bench.spindle import build_spindle

        self.recipe = recipe
        self.dec = recipe.detect.decision  # the decision as designed once detect.h5 is read (designs)
        self.sp = build_spindle(recipe.plant)
        self.dt = recipe.dt_s
        self.substeps = recipe.plant.substeps
        self.noise = recipe.plant.sensors.noise_std_um
        self.u_lim = recipe.plant.amplifier.command_limit_v

    def scenario(self, kind: str, name: str | None = None):
        for sc in self.recipe.verify.scenarios:
            if sc.kind == kind and (name is None or sc.name == name):
                return sc
        return None


def _noise(std, seed, n):
    return std * np.random.default_rng(seed).standard_normal((n, 4))


def step_force(env: Env, spec, so, sc, K) -> dict:
    """LQGi alone: levitated, a step force (verify ``step_force``)."""
    from ..verify.scenarios import step_force as ref_run

    ref = ref_run(sc, env.sp, K, env.dt, env.substeps, env.noise, env.u_lim, decimate=1)
    x0 = ex.levitated_state(env.sp, K, env.dt, env.substeps, 0.5)
    n = int(round(sc.duration_s / env.dt))
    k0 = int(round(sc.step_at_s / env.dt))
    fe = np.zeros((n, 4))
    fe[k0:, sc.axis - 1] = sc.force_n
    c = Controller(so, spec, mode("LQGI", "SAT"))
    c.set_block_state("lqgi", x0["K"])
    log = run(c, env.sp, env.dt, env.substeps, n, noise=_noise(env.noise, sc.seed, n), x0_plant=x0["plant"], f_ext=fe)
    return {"u": rel(log.u, ref.series["u"]), "y": rel(log.y, ref.series["y"]), "n": n,
            "_log": log, "_ref": ref.series}


def liftoff(env: Env, spec, so, sc, K_lift, K, handover_s) -> dict:
    """Lift-off LQGi from touchdown, hand-over to the LQGi (verify ``liftoff_lqgi``, with its
    integration substeps, :func:`ambdesign.verify.scenarios.lift_substeps`)."""
    from ..verify.scenarios import lift_substeps, liftoff_lqgi, smooth_ramp

    ref = liftoff_lqgi(sc, env.sp, K_lift, K, handover_s, env.dt, env.substeps, env.noise, env.u_lim, decimate=1)
    substeps = lift_substeps(env.substeps, sc)
    dt = env.dt
    n_lift = int(round(sc.lift_s / dt))
    n_ho0 = n_lift + int(round(sc.settle_s / dt))
    n_ho = max(1, int(round(handover_s / dt)))
    n = n_ho0 + n_ho + int(round(sc.hold_s / dt))
    x0 = truth.initial_state(env.sp, -env.sp.clearance_m)
    f, hdr = truth.pack(env.sp, dt, substeps)
    y0 = np.zeros(4)
    truth.spindle_output(f, hdr, x0, np.zeros(4), 0.0, y0, np.zeros(4), np.zeros(2))
    r = np.outer(1.0 - smooth_ramp(n, n_lift), y0)
    c = Controller(so, spec, mode("LQGI", "LIFTOFF", "SAT"))
    log = run(c, env.sp, dt, substeps, n, noise=_noise(env.noise, sc.seed, n), x0_plant=x0, ref=r,
              events={n_ho0: lambda ct_: ct_.start_handover()})
    return {"u": rel(log.u, ref.series["u"]), "y": rel(log.y, ref.series["y"]), "n": n, "_log": log,
            "_ref": ref.series}


def fault(env: Env, spec, so, sc, bank, K) -> dict:
    """LQGi + bank on the truth plant with actuator faults (verify ``fault``, plant truth): u, y,
    and the bank's estimates and activations against verify's (offline) bank; at speed
    (``sc.speed_hz`` > 0) with verify's speed profile, the decision through the notches."""
    from ..detect.closedloop import fault_signals
    from ..verify.detect_scenarios import fault as ref_run
    from ..verify.detect_scenarios import healthy_profile

    ref = ref_run(sc, bank, env.sp, K, env.dt, env.substeps, env.noise, env.sp.clearance_m * 1e6, decimate=1)
    n = int(round(sc.duration_s / env.dt))
    f = fault_signals(sc.faults, n, env.dt, sc.onset_s)
    speed, angle, x0 = healthy_profile(sc, env.sp, K, env.dt, env.substeps)  # verify's start, at speed too
    c = Controller(so, spec, mode("LQGI", "BANK", "EST", "SAT"))
    c.set_block_state("lqgi", x0["K"])
    log = run(c, env.sp, env.dt, env.substeps, n, noise=_noise(env.noise, sc.seed, n), x0_plant=x0["plant"], u_extra=f,
              speed=speed, angle=angle)
    s = ref.series
    a_ref = s["alpha"]
    return {"u": rel(log.u, s["u"]), "y": rel(log.y, s["y"]), "f_hat": rel(log.status["f_hat"], s["f_hat"]),
            "alpha": rel(log.status["alpha"], a_ref), "n": n,
            "alpha_samples_differing": int(np.sum(np.abs(log.status["alpha"] - a_ref) > 1e-9)),
            "_log": log, "_ref": s}


def healthy(env: Env, spec, so, sc, bank, K) -> dict:
    """LQGi + bank, noise only (verify ``healthy``); at speed with verify's speed profile, the
    unbalance and runout of the truth plant, the decision through the notches."""
    from ..verify.detect_scenarios import healthy as ref_run
    from ..verify.detect_scenarios import healthy_profile

    ref = ref_run(sc, bank, env.sp, K, env.dt, env.substeps, env.noise, env.sp.clearance_m * 1e6, decimate=1)
    n = int(round(sc.duration_s / env.dt))
    speed, angle, x0 = healthy_profile(sc, env.sp, K, env.dt, env.substeps)  # verify's start, at speed too
    c = Controller(so, spec, mode("LQGI", "BANK", "SAT"))
    c.set_block_state("lqgi", x0["K"])
    log = run(c, env.sp, env.dt, env.substeps, n, noise=_noise(env.noise, sc.seed, n), x0_plant=x0["plant"],
              speed=speed, angle=angle)
    s = ref.series
    return {"u": rel(log.u, s["u"]), "y": rel(log.y, s["y"]), "alpha": rel(log.status["alpha"], s["alpha"]), "n": n,
            "alpha_samples_differing": int(np.sum(np.abs(log.status["alpha"] - s["alpha"]) > 1e-9)),
            "_log": log, "_ref": s}


def dobc(env: Env, spec, so, sc, dsys, bank, K) -> dict:
    """LQGi + bank + DOBC (verify ``dobc``, the compensated run)."""
    from ..verify.dobc_scenarios import disturbance, run_dobc

    dt = env.dt
    dist = disturbance(sc, dt)
    n = len(dist)
    x0 = ex.levitated_state(env.sp, K, dt, env.substeps, 0.5)
    ref = run_dobc(env.sp, K, dsys, bank, dist, dt, env.substeps, env.noise, sc.seed, x0, True)
    c = Controller(so, spec, mode("LQGI", "BANK", "DOBC", "SAT"))
    c.set_block_state("lqgi", x0["K"])
    log = run(c, env.sp, dt, env.substeps, n, noise=_noise(env.noise, sc.seed, n), x0_plant=x0["plant"], u_extra=dist)
    return {"u": rel(log.u, ref["u"]), "y": rel(log.y, ref["y"]), "alpha": rel(log.status["alpha"], ref["alpha_o"]),
            "d_hat": rel(log.status["d_hat"], ref["d_hat"]), "n": n, "_log": log, "_ref": ref}


def spin(env: Env, spec, so, sc, des, K, kind: str = "iafc", duration_s: float | None = None) -> dict:
    """LQGi + IAFC through the speed profile of a verify ``spin`` scenario (optionally cut to
    ``duration_s``), against :func:`ambdesign.afc.sim.run`."""
    from ..afc.sim import run as afc_run
    from ..verify.afc_scenarios import _params, spin_profile

    dt = env.dt
    f = sc.speed_hz
    speed, angle, x0 = spin_profile(sc, env.sp, K, dt, env.substeps)
    if duration_s is not None:
        m = int(round(duration_s / dt))
        speed, angle = speed[:m], angle[:m]
    n = len(speed)
    on_from = int(round(sc.afc_on_s / dt))
    prm = _params(kind, des, f, on_from)
    ref = afc_run(env.sp, des.Kr1, speed, angle, dt, env.substeps, sc.noise_std_um, sc.seed, x0, prm)
    c = Controller(so, spec, mode("LQGI", "SAT"))
    c.set_block_state("lqgi", x0["K"])
    if "dcb" in spec.blocks:  # the blocker has run since the lift-off, as in verify (afc.sim.dc_block_state)
        from ..afc.sim import dc_block, dc_block_state

        e_dc = (x0.get("u_dc"), x0.get("u_settle")) if spec.objective == "u" else (np.zeros(4), None)
        c.set_block_state("dcb", dc_block_state(dc_block(spec.dc_block_hz, dt), *e_dc))
    ev = {on_from: lambda ct_: ct_.set_mode(mode("LQGI", "SAT", "IAFC"))}
    log = run(c, env.sp, dt, env.substeps, n, noise=_noise(sc.noise_std_um, sc.seed, n), x0_plant=x0["plant"],
              speed=speed, angle=angle, events=ev, record_status=False)
    return {"u": rel(log.u, ref["u"]), "y": rel(log.y, ref["y"]), "n": n, "_log": log, "_ref": ref}


def designs(folder, recipe) -> dict:
    """verify's design objects (``DetectBank``, ``AFCDesign``, the DOBC triple, the LQGi) built
    from the typed artefacts (verify itself reads the raw files)."""
    from pathlib import Path

    from ..artefacts import AFCArtefact, DetectArtefact, InvertArtefact, StabiliseArtefact
    from ..detect.bank import parallel
    from ..detect.decision import as_designed
    from ..verify.afc_scenarios import AFCDesign
    from ..verify.detect_scenarios import DetectBank

    folder = Path(folder)
    st = StabiliseArtefact.read(folder / StabiliseArtefact.FILENAME)
    de = DetectArtefact.read(folder / DetectArtefact.FILENAME)
    iv = InvertArtefact.read(folder / InvertArtefact.FILENAME)
    af = AFCArtefact.read(folder / AFCArtefact.FILENAME)
    b = object.__new__(DetectBank)
    b.res = parallel([de.residual[i].to_control() for i in sorted(de.residual)])
    b.est = parallel([de.estimator[i].to_control() for i in sorted(de.estimator)])
    b.direct = {k: s.to_control() for k, s in de.direct.items()}
    b.direct_channels = {k: [int(c) - 1 for c in np.atleast_1d(de.direct_info.get(k, {}).get("channels", []))]
                         for k in ("case1", "case2")}
    b.direct_shift = {k: int(np.asarray(de.direct_info.get(k, {}).get("shift", 0))) for k in ("case1", "case2")}
    b.eps = np.asarray(de.threshold, float)
    b.u0 = np.asarray(de.u0, float)
    b.window = int(np.asarray(de.window_samples).item())
    b.norm_window = int(np.asarray(de.norm_window_samples).item()) if de.norm_window_samples is not None else 1
    b.sizes = [int(s) for s in np.atleast_1d(de.residual_sizes)]
    b.delay = int(de.estimate_delay_samples)
    b.dec = as_designed(recipe.detect.decision, de)  # the notch bandwidth and arming detect.h5 chose (auto: the rules')
    a = AFCDesign(af)  # verify's own reading of afc.h5 (the DC blocker's corner and F_L included)
    dsys = tuple(s.to_control() for s in (iv.dobc_Q, iv.dobc_Ru, iv.dobc_Ry)) if iv.dobc_available else None
    return {"lqgi": st.lqgi.to_control(), "liftoff": st.liftoff.to_control(), "handover_s": float(st.metrics["handover_s"]),
            "bank": b, "afc": a, "dobc": dsys}


# ------------------------------------------------------------------ the verify gates, recomputed
def _gate(value, limit, op):
    from ..verify.result import Gate

    g = Gate(float(value), float(limit), op)
    return {"value": g.value, "limit": g.limit, "op": op, "passed": g.passed}


def gates_step_force(env, sc, log):
    """verify's step-force gates (:func:`ambdesign.verify.scenarios.step_force_gates`) on the compiled run."""
    from ..verify.scenarios import step_force_gates

    g, _, _ = step_force_gates(sc, log.y, log.u, log.gap, env.dt, env.sp.clearance_m * 1e6, env.u_lim)
    return {k: _gate(v.value, v.limit, v.op) for k, v in g.items()}


def gates_liftoff(env, sc, log):
    from ..verify.scenarios import _lift_gates

    n = len(log.y)
    _, g = _lift_gates(log.gap, log.u, log.i, env.sp, env.u_lim, sc.lift_margin_um, n, env.dt)
    out = {k: _gate(v.value, v.limit, v.op) for k, v in g.items()}
    tail = slice(n - int(round(0.5 / env.dt)), n)
    out["steady_error_um"] = _gate(np.abs(log.y[tail].mean(axis=0)).max(), sc.steady_error_um, "<")
    return out


def gates_fault(env, sc, log, bank, f):
    """verify's fault gates from the compiled run; beta/alpha are the compiled bank's own
    (in-loop) decision, not the offline one."""
    from ..verify.detect_scenarios import _lagged, _nrmse, isolation_facts, isolation_gates

    dt = env.dt
    n = len(log.y)
    k0 = int(round(sc.onset_s / dt))
    ch = sorted({fs.channel - 1 for fs in sc.faults})
    sl = slice(k0 + int(round(sc.score_after_s / dt)), n)
    nr = _nrmse(log.status["f_hat"], _lagged(f, bank.delay), sl)
    alpha, beta = log.status["alpha"], log.status["beta"]
    from ..verify.detect_scenarios import spinning_start_s

    arm = int(round((bank.dec.arm_s + spinning_start_s(sc, bank.dec)) / dt))  # verify's arming, at speed too
    _, false_before, delays, isolation_ok = isolation_facts(alpha, beta, k0, arm, bank.dec.alarm_level, ch, dt)
    out = {"no_touchdown": _gate(log.gap.max(), env.sp.clearance_m * 1e6, "<")}
    if sc.gtdf_nrmse_max is not None:
        out["gtdf_nrmse"] = _gate(np.nanmax(nr[ch]), sc.gtdf_nrmse_max, "<")
    if sc.isolation:
        out.update({k: _gate(v.value, v.limit, v.op) for k, v in isolation_gates(sc, false_before, delays, isolation_ok, ch).items()})
    return out


def gates_dobc(env, sc, log, base_y, base_gap, alarm, arm_s: float = 0.0):
    """verify's dobc gates on the compiled run, with verify's own measures (``_measured``: every
    tone, or the band for band-limited noise; ``alarms_before_onset``); "undisturbed detectors
    off" only where a channel is left undisturbed, as in verify.  The prediction gates need the
    identified model's prediction, which does not depend on the controller's arithmetic: they
    are verify's, not recomputed here."""
    from ..verify.dobc_scenarios import _measured, alarms_before_onset

    dt = env.dt
    n = len(log.y)
    k0 = int(round(sc.onset_s / dt))
    sl = slice(n - int(round(sc.score_window_s / dt)), n)
    measured = _measured(sc, base_y, log.y, dt, sl)
    alpha = log.status["alpha"]
    ch = sorted({ds.channel - 1 for ds in sc.disturbances})
    after = slice(k0 + int(round(sc.transient_s / dt)), n)
    off = [bool(alpha[after, i].max() < alarm) for i in range(4) if i not in ch]
    tr = slice(k0, k0 + int(round(sc.transient_s / dt)))
    out = {"disturbed_detectors_active": _gate(float(all(alpha[after, i].min() >= alarm for i in ch)), 1.0, ">="),
           "detectors_off_before_onset": _gate(alarms_before_onset(alpha, int(round(arm_s / dt)), k0, alarm), 0.0, "<="),
           ("reduction_db_worst_tone" if "band" not in measured else "reduction_db_band"):
               _gate(min(measured.values()), sc.reduction_min_db, ">="),
           "no_touchdown": _gate(max(log.gap.max(), base_gap.max()), env.sp.clearance_m * 1e6, "<"),
           "activation_transient_ratio": _gate(np.abs(log.y[tr]).max() / np.abs(base_y[tr]).max(),
                                               sc.transient_max_ratio, "<=")}
    if off:
        out["undisturbed_detectors_off"] = _gate(float(all(off)), 1.0, ">=")
    return out


def gates_healthy(env, sc, log):
    """verify's healthy gates on the compiled run: alarm events per hour (verify's
    ``alarm_events``) within ``detect.decision.false_alarms_per_hour``, and no touchdown; armed
    as verify arms it (``arm_s``, plus the DC tracker's settling on a run that starts spinning)."""
    from ..verify.detect_scenarios import alarm_events, spinning_start_s

    dec = env.dec
    extra = spinning_start_s(sc, dec) if sc is not None else 0.0  # sc None: a record at standstill
    arm = int(round((dec.arm_s + extra) / env.dt))
    fired = (log.status["alpha"][arm:] >= dec.alarm_level).any(axis=1)
    hours = len(fired) * env.dt / 3600.0
    return {"false_alarms_per_hour": _gate(alarm_events(fired) / hours, dec.false_alarms_per_hour, "<="),
            "no_touchdown": _gate(log.gap.max(), env.sp.clearance_m * 1e6, "<")}


def gates_spin(env, sc, log, base, speed, angle, objective, kind):
    from ..afc.sim import synchronous

    dt = env.dt
    n = len(speed)
    f = sc.speed_hz
    if sc.profile == "ramp":
        hold = slice(int(round((sc.ramp_s + 1.0) / dt)), int(round((sc.ramp_s + sc.hold_s) / dt)))
    else:
        hold = slice(int(round(max(sc.afc_on_s + 0.5 * (sc.hold_s - sc.afc_on_s), 0.0) / dt)), n)
    sig = log.u if objective == "u" else log.y
    bsig = base["u"] if objective == "u" else base["y"]
    h = 2 if kind == "iafc_double" else 1
    red = -20 * np.log10(np.linalg.norm(synchronous(sig, angle, h, hold)) / np.linalg.norm(synchronous(bsig, angle, h, hold)))
    out = {"no_touchdown": _gate(max(log.gap.max(), base["gap"].max()), env.sp.clearance_m * 1e6, "<")}
    if kind == "iafc_double":
        if sc.harmonic2_reduction_min_db is not None:
            out["double_tone_2x_reduction_db"] = _gate(red, sc.harmonic2_reduction_min_db, ">=")
        return out
    if sc.hold_reduction_min_db is not None:
        out["iafc_hold_reduction_db"] = _gate(red, sc.hold_reduction_min_db, ">=")
    if sc.profile == "ramp" and sc.ramp_reduction_min_db is not None:
        from ..verify.afc_scenarios import ramp_reduction_db, ramp_track, ramp_windows

        win = int(round(0.05 / dt))
        red = ramp_reduction_db(ramp_track(sig, angle, win), ramp_track(bsig, angle, win), ramp_windows(sc, speed, win, dt))
        out["iafc_ramp_reduction_db"] = _gate(red, sc.ramp_reduction_min_db, ">=")
    return out


def report(folder, recipe_path, build_dir, log=print) -> dict:
    """Every scenario of the recipe that runs the deployed controller (not ``levitate``: the
    initial controller; not the GAFCs, not ``plant: model``), compiled in double and single:
    the double run's error against verify's Python run, the single run's deviation from the
    double one, and verify's gates recomputed on the single run."""
    from pathlib import Path

    from ..recipe import load_recipe
    from .codegen import generate
    from .binding import compile_library
    from .spec import build_spec

    folder, build_dir = Path(folder), Path(build_dir)
    env = Env(load_recipe(recipe_path))
    D = designs(folder, env.recipe)
    env.dec = D["bank"].dec
    libs = {}
    for harm in ((1,), (1, 2)):
        # the notches from detect.h5; the recipe verify's comparison runs on checked against it
        spec = build_spec(folder, harmonics=harm, recipe=env.recipe, recipe_path=recipe_path)
        for prec in ("double", "single"):
            tag = f"{prec}_h{''.join(map(str, harm))}"
            libs[(harm, prec)] = (spec, compile_library(generate(spec, build_dir / f"src_{tag}", prec), build_dir / tag))
    out = {}

    def both(fn, harm=(1,)):
        rd = fn(*libs[(harm, "double")])
        rs = fn(*libs[(harm, "single")])
        return rd, rs

    for sc in env.recipe.verify.scenarios:
        K = D["lqgi"]
        if sc.kind == "step_force":
            rd, rs = both(lambda s, so: step_force(env, s, so, sc, K))
            g = gates_step_force(env, sc, rs["_log"])
        elif sc.kind == "liftoff_lqgi":
            rd, rs = both(lambda s, so: liftoff(env, s, so, sc, D["liftoff"], K, D["handover_s"]))
            g = gates_liftoff(env, sc, rs["_log"])
        elif sc.kind == "fault" and sc.plant == "truth":
            from ..detect.closedloop import fault_signals

            rd, rs = both(lambda s, so: fault(env, s, so, sc, D["bank"], K))
            g = gates_fault(env, sc, rs["_log"], D["bank"], fault_signals(sc.faults, len(rs["_log"].y), env.dt, sc.onset_s))
        elif sc.kind == "healthy":
            rd, rs = both(lambda s, so: healthy(env, s, so, sc, D["bank"], K))
            g = gates_healthy(env, sc, rs["_log"])
        elif sc.kind == "dobc" and D["dobc"] is not None:
            from ..verify.dobc_scenarios import run_dobc

            rd, rs = both(lambda s, so: dobc(env, s, so, sc, D["dobc"], D["bank"], K))
            base = _dobc_base(env, sc, D, K, run_dobc)
            g = gates_dobc(env, sc, rs["_log"], base["y"], base["gap"], env.dec.alarm_level, env.dec.arm_s)
        elif sc.kind == "spin" and any(k in ("iafc", "iafc_double") for k in sc.runs):
            from ..afc.sim import AFCParams, run as afc_run
            from ..verify.afc_scenarios import spin_profile

            kinds = [k for k in sc.runs if k in ("iafc", "iafc_double")]
            for kind in kinds:
                harm = (1, 2) if kind == "iafc_double" else (1,)
                rd, rs = both(lambda s, so: spin(env, s, so, sc, D["afc"], K, kind), harm)
                dt = env.dt
                speed, angle, x0 = spin_profile(sc, env.sp, K, dt, env.substeps)
                base = afc_run(env.sp, D["afc"].Kr1, speed, angle, dt, env.substeps, sc.noise_std_um, sc.seed, x0,
                               AFCParams("none"))
                g = gates_spin(env, sc, rs["_log"], base, speed, angle, D["afc"].objective, kind)
                out[f"{sc.name}.{kind}"] = _entry(rd, rs, g)
                log(f"{sc.name}.{kind}: {json_line(out[f'{sc.name}.{kind}'])}")
            continue
        else:
            continue
        out[sc.name] = _entry(rd, rs, g)
        log(f"{sc.name}: {json_line(out[sc.name])}")
    return out


def _dobc_base(env, sc, D, K, run_dobc):
    from ..verify.dobc_scenarios import disturbance

    dt = env.dt
    dist = disturbance(sc, dt)
    x0 = ex.levitated_state(env.sp, K, dt, env.substeps, 0.5)
    return run_dobc(env.sp, K, D["dobc"], D["bank"], dist, dt, env.substeps, env.noise, sc.seed, x0, False)


def _entry(rd, rs, g):
    e = {"samples": rd["n"], "double_vs_python": {k: v for k, v in rd.items() if not k.startswith("_") and k != "n"},
         "single_vs_double": {"u": rel(rs["_log"].u, rd["_log"].u), "y": rel(rs["_log"].y, rd["_log"].y)},
         "single_gates": g, "single_gates_passed": all(x["passed"] for x in g.values())}
    return e


def json_line(e):
    import json

    return json.dumps({"double": e["double_vs_python"], "single": e["single_vs_double"],
                       "single_gates_passed": e["single_gates_passed"]})


if __name__ == "__main__":
    import json
    import sys

    res = report(sys.argv[1], sys.argv[2], sys.argv[3])
    print(json.dumps(res, indent=1))
