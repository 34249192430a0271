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
    """Lift-off LQGi from touchdown, hand-over to the LQGi (verify ``liftoff_lqgi``)."""
    from ..verify.scenarios import liftoff_lqgi, smooth_ramp

    ref = liftoff_lqgi(sc, env.sp, K_lift, K, handover_s, env.dt, env.substeps, env.noise, env.u_lim, decimate=1)
    dt = env.dt
    n_lift = int(round(sc.lift_s / dt))
    n_ho0 = n_lift + int(round(sc.settle_s / dt))
    n_ho = max(1, int(round(handover_s / dt)))
    n = n_ho0 + n_ho + int(round(sc.hold_s / dt))
    x0 = truth.initial_state(env.sp, -env.sp.clearance_m)
    f, hdr = truth.pack(env.sp, dt, env.substeps)
    y0 = np.zeros(4)
    truth.spindle_output(f, hdr, x0, np.zeros(4), 0.0, y0, np.zeros(4), np.zeros(2))
    r = np.outer(1.0 - smooth_ramp(n, n_lift), y0)
    c = Controller(so, spec, mode("LQGI", "LIFTOFF", "SAT"))
    log = run(c, env.sp, dt, env.substeps, n, noise=_noise(env.noise, sc.seed, n), x0_plant=x0, ref=r,
              events={n_ho0: lambda ct_: ct_.start_handover()})
    return {"u": rel(log.u, ref.series["u"]), "y": rel(log.y, ref.series["y"]), "n": n, "_log": log,
            "_ref": ref.series}


def fault(env: Env, spec, so, sc, bank, K) -> dict:
    """LQGi + bank on the truth plant with actuator faults (verify ``fault``, plant truth): u, y,
    and the bank's estimates and activations against verify's (offline) bank."""
    from ..detect.closedloop import fault_signals
    from ..verify.detect_scenarios import fault as ref_run

    ref = ref_run(sc, bank, env.sp, K, env.dt, env.substeps, env.noise, env.sp.clearance_m * 1e6, decimate=1)
    n = int(round(sc.duration_s / env.dt))
    f = fault_signals(sc.faults, n, env.dt, sc.onset_s)
    x0 = ex.levitated_state(env.sp, K, env.dt, env.substeps, 0.5)
    c = Controller(so, spec, mode("LQGI", "BANK", "EST", "SAT"))
    c.set_block_state("lqgi", x0["K"])
    log = run(c, env.sp, env.dt, env.substeps, n, noise=_noise(env.noise, sc.seed, n), x0_plant=x0["plant"], u_extra=f)
    s = ref.series
    a_ref = s["alpha"]
    return {"u": rel(log.u, s["u"]), "y": rel(log.y, s["y"]), "f_hat": rel(log.status["f_hat"], s["f_hat"]),
            "alpha": rel(log.status["alpha"], a_ref), "n": n,
            "alpha_samples_differing": int(np.sum(np.abs(log.status["alpha"] - a_ref) > 1e-9)),
            "_log": log, "_ref": s}


def dobc(env: Env, spec, so, sc, dsys, bank, K) -> dict:
    """LQGi + bank + DOBC (verify ``dobc``, the compensated run)."""
    from ..verify.dobc_scenarios import run_dobc

    dt = env.dt
    n = int(round(sc.duration_s / dt))
    k0 = int(round(sc.onset_s / dt))
    t = np.arange(n) * dt
    dist = np.zeros((n, 4))
    for ds in sc.disturbances:
        dist[k0:, ds.channel - 1] += ds.amplitude_v * np.sin(2 * np.pi * ds.freq_hz * (t[k0:] - sc.onset_s))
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
    from ..afc.sim import profile, run as afc_run, spinning_state
    from ..verify.afc_scenarios import _params

    dt = env.dt
    f = sc.speed_hz
    if sc.profile == "ramp":
        speed, angle = profile([(sc.ramp_s, 0.0, f), (sc.hold_s, f, f), (sc.ramp_s, f, 0.0)], dt)
        x0 = spinning_state(env.sp, K, dt, env.substeps, 0.0, 0.0)
    else:
        speed, angle = profile([(sc.hold_s, f, f)], dt)
        x0 = spinning_state(env.sp, K, dt, env.substeps, f, 0.5)
    if duration_s is not None:
        m = int(round(duration_s / dt))
        speed, angle = speed[:m], angle[:m]
    n = len(speed)
    on_from = int(round(sc.afc_on_s / dt))
    prm = _params(kind, des, f, on_from)
    ref = afc_run(env.sp, des.Kr1, speed, angle, dt, env.substeps, sc.noise_std_um, sc.seed, x0, prm)
    c = Controller(so, spec, mode("LQGI", "SAT"))
    c.set_block_state("lqgi", x0["K"])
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
    b.dec = recipe.detect.decision
    a = object.__new__(AFCDesign)
    a.Kr1, a.F_R = af.lqgi_r1.to_control(), af.F_R.to_control()
    a.configuration = int(af.configuration or 1)
    a.G = af.G_ur[a.configuration].to_control()
    m = af.metrics
    a.d, a.d1, a.d2 = int(m["delay"]), int(m["d1"]), int(m["d2"])
    a.mu, a.mu_double = float(m["mu"]), float(m["mu_double"])
    a.objective = str(af.objective or "u")
    a.speed_model_hz = float(m.get("speed_model_hz", -1.0))
    a.p_at_speed_model = float(m.get("p_predicted_at_speed_model", -1.0))
    a.engage_hz = float(m.get("engage_speed_hz", 0.0))
    dsys = tuple(s.to_control() for s in (iv.dobc_Q, iv.dobc_Ru, iv.dobc_Ry)) if iv.dobc_available else None
    return {"lqgi": st.lqgi.to_control(), "liftoff": st.liftoff.to_control(), "handover_s": float(st.metrics["handover_s"]),
            "bank": b, "afc": a, "dobc": dsys}
