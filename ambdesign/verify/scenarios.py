"""Closed-loop verification scenarios on the truth plant (thesis ch. 3.4, 4.5, 6.4).

Each scenario returns a :class:`ScenarioResult`: gates (pass/fail with the measured value and
its limit), metrics, and decimated time series for the figures.  A gate compares one measured
number with one limit; nothing here tunes anything.
"""

from __future__ import annotations

import control as ct
import numpy as np

from ..bench import experiments as ex
from ..bench import truth
from ..bench.spindle import Spindle
from ..recipe import LevitateScenario, LiftoffLQGiScenario, StepForceScenario
from ..numerics import HANDOVER_TAIL_S, handover_transient, smooth_ramp  # noqa: F401 (deploy imports them here)
from .result import Gate, ScenarioResult


def levitate(sc: LevitateScenario, sp: Spindle, K: ct.StateSpace, dt: float, substeps: int, noise_std_um: float,
             u_lim: float, decimate: int = 10) -> ScenarioResult:
    """Lift from rest on the touchdown bearings (gravity side) to the centre with the initial
    controller, then hold for ``hold_s`` with sensor noise; integrated with at least
    ``sc.substeps`` substeps (:func:`lift_substeps`)."""
    substeps = lift_substeps(substeps, sc)
    n_lift = int(round(sc.lift_s / dt))
    n = n_lift + int(round(sc.hold_s / dt))
    x0 = truth.initial_state(sp, -sp.clearance_m)
    # sensor reading at rest (noise-free) is where the reference starts
    y0 = np.zeros(4)
    truth.spindle_output(*truth.pack(sp, dt, substeps), x0, np.zeros(4), 0.0, y0, np.zeros(4), np.zeros(2))
    ref = np.outer(1.0 - smooth_ramp(n, n_lift), y0)
    rec = ex.truth_loop(sp, K, dt, substeps, n, ref=ref, noise_std_um=noise_std_um, seed=sc.seed, x0={"plant": x0})
    lift_idx, gates = _lift_gates(rec.gap, rec.u, rec.i, sp, u_lim, sc.lift_margin_um, n, dt)
    gates["overshoot_um"] = _overshoot_gate(rec.y, y0, lift_idx, sc.overshoot_fraction)
    hold = slice(n_lift, n)
    tail = slice(max(n_lift, n - int(round(0.5 / dt))), n)
    gates["final_position_error_um"] = Gate(float(np.abs(rec.y[tail].mean(axis=0)).max()), sc.centre_tolerance_um, "<", "um")
    metrics = {
        "lift_time_s": lift_idx * dt,
        "hold_position_rms_um": float(np.sqrt(np.mean(rec.y[hold] ** 2))),
        "final_position_error_um": float(np.abs(rec.y[tail].mean(axis=0)).max()),
        "overshoot_um": gates["overshoot_um"].value,
        "max_gap_after_lift_um": float(rec.gap[lift_idx:].max()) if lift_idx < n else None,
        "max_command_v": float(np.abs(rec.u).max()),
        "max_current_a": float(np.abs(rec.i).max()),
    }
    sl = slice(None, None, decimate)
    series = dict(t=np.arange(n)[sl] * dt, y=rec.y[sl], u=rec.u[sl], gap=rec.gap[sl], i=rec.i[sl], ref=ref[sl])
    return ScenarioResult(sc.name, gates, metrics, series)


def lift_substeps(substeps: int, sc) -> int:
    """The truth's integration substeps per sample for a run from rest on the touchdown bearings:
    the larger of the plant's ``substeps`` and the scenario's own ``sc.substeps``.  The resting
    rotor is a stiff contact (the bearing's contact spring on the rotor's share of the mass, and
    the flexible modes' local mass at the bearing), which the explicit sub-steps must resolve as
    the contact record does (:func:`ambdesign.bench.experiments.contact_record`); otherwise the
    simulated rotor chatters on its bearings with no controller at all (zoo-s0-022 at 4 substeps:
    gap 190-203 um, where at 16 or 64 it rests 3.6 um in the contact)."""
    return max(int(substeps), int(sc.substeps))


def _lift_gates(rec_gap, rec_u, rec_i, sp, u_lim, lift_margin_um, n, dt):
    """Lifted = both touchdown gaps inside the clearance by the lift margin; after that, no
    contact; commands and currents inside their limits.  (No gate on the largest gap after the
    lift: it is below the clearance exactly when there is no contact, which
    ``touchdowns_after_lift`` already gates.)"""
    clearance_um = sp.clearance_m * 1e6
    contact = (rec_gap >= clearance_um).any(axis=1)
    free = np.nonzero((rec_gap < clearance_um - lift_margin_um).all(axis=1))[0]
    lift_idx = int(free[0]) if len(free) else n
    return lift_idx, {
        "lifted": Gate(float(lift_idx < n), 1.0, ">="),
        "touchdowns_after_lift": Gate(float(contact[lift_idx:].sum()), 0.0, "<=", "samples"),
        "max_command_v": Gate(float(np.abs(rec_u).max()), u_lim, "<", "V"),
        "max_current_fraction": Gate(float(np.abs(rec_i).max() / sp.i_lim), 1.0, "<"),
    }


def overshoot(y: np.ndarray, y0: np.ndarray, lift_idx: int) -> float:
    """Largest excursion past the centre in the direction of the lift (um): the lift moves each
    sensor channel from its resting reading ``y0_j`` to 0, so the overshoot of channel j is
    ``-sign(y0_j) y_j(t)`` after the lift (0 when it never crosses the centre)."""
    if lift_idx >= len(y):
        return np.inf
    return float(max((-np.sign(y0)[None, :] * y[lift_idx:]).max(), 0.0))


def _overshoot_gate(y, y0, lift_idx, fraction) -> Gate:
    """Overshoot past the centre within ``fraction`` of the travel max|y0| (the lift is a
    smoothed step of the reference; 10 % is the overshoot of a well-damped servo, zeta ~ 0.6)."""
    return Gate(overshoot(y, y0, lift_idx), fraction * float(np.abs(y0).max()), "<=", "um")


#: a predicted hand-over transient at or below this (um) is no transient (identical controllers: rounding)
PREDICTED_FLOOR_UM = 1e-6


def vs_predicted(measured_um: float, predicted_um: float | None) -> float | None:
    """Measured over predicted hand-over transient; None without a prediction or when the prediction is
    no transient (at most :data:`PREDICTED_FLOOR_UM`)."""
    if predicted_um is None or not predicted_um > PREDICTED_FLOOR_UM:
        return None
    return float(measured_um / predicted_um)


def liftoff_lqgi(sc: LiftoffLQGiScenario, sp: Spindle, K_lift: ct.StateSpace, K_lqgi: ct.StateSpace, handover_s: float,
                 dt: float, substeps: int, noise_std_um: float, u_lim: float, decimate: int = 10,
                 predicted_um: float | None = None) -> ScenarioResult:
    """Lift from touchdown with the lift-off controller (reference ramp from the resting
    position), then blend its command into the LQGi's over ``handover_s`` (both run on the same
    error from the start, so the hand-over needs no state transfer), then hold with noise.

    ``predicted_um``: the stabilise stage's prediction of the hand-over transient on the identified
    model (:func:`ambdesign.stabilise.handover.predict`), reported beside the measured one with
    their ratio (None for a stabilise.h5 without it, and for a prediction of no transient at all,
    at most :data:`PREDICTED_FLOOR_UM`: the LQGi lifting and handing over to itself, where the measured
    transient is the sensor noise's and a ratio to a rounding error would read 1e12).  Integrated
    with at least ``sc.substeps`` substeps (:func:`lift_substeps`)."""
    from ..sim.engine import Diagram

    substeps = lift_substeps(substeps, sc)
    n_lift = int(round(sc.lift_s / dt))
    n_ho0 = n_lift + int(round(sc.settle_s / dt))
    n_ho = max(1, int(round(handover_s / dt)))
    n = n_ho0 + n_ho + int(round(sc.hold_s / dt))
    x0 = truth.initial_state(sp, -sp.clearance_m)
    f, hdr = truth.pack(sp, dt, substeps)
    y0 = np.zeros(4)
    truth.spindle_output(f, hdr, x0, np.zeros(4), 0.0, y0, np.zeros(4), np.zeros(2))
    ref = np.outer(1.0 - smooth_ramp(n, n_lift), y0)
    s = np.zeros(n)
    s[n_ho0:] = smooth_ramp(n - n_ho0, n_ho)
    rng = np.random.default_rng(sc.seed)
    d = Diagram(dt)
    d.exogenous("r", ref)
    d.exogenous("noise", noise_std_um * rng.standard_normal((n, 4)))
    d.exogenous("s", np.repeat(s[:, None], 4, axis=1))
    d.exogenous("one_minus_s", np.repeat(1.0 - s[:, None], 4, axis=1))
    d.constant("f_ext", np.zeros(4))
    d.constant("speed", [0.0])
    d.constant("angle", [0.0])
    d.spindle("plant", sp, substeps, dict(u="u", f="f_ext", noise="noise", speed_hz="speed", angle="angle"),
              dict(y="y", i="i", gap="gap"), x0=x0)
    d.gain("err", np.hstack([np.eye(4), -np.eye(4)]), ["r", "y"], ["e"])
    d.lti("K_lift", K_lift, ["e"], ["u_lift"])
    d.lti("K_lqgi", K_lqgi, ["e"], ["u_lqgi"])
    d.product("w_lift", "u_lift", "one_minus_s", "u_lift_w")
    d.product("w_lqgi", "u_lqgi", "s", "u_lqgi_w")
    d.gain("blend", np.hstack([np.eye(4), np.eye(4)]), ["u_lift_w", "u_lqgi_w"], ["u"])
    rec = d.run(n, log=["y", "u", "i", "gap"])
    lift_idx, gates = _lift_gates(rec["gap"], rec["u"], rec["i"], sp, u_lim, sc.lift_margin_um, n, dt)
    over = overshoot(rec["y"], y0, lift_idx)
    if sc.overshoot_fraction is not None:  # None: reported only
        gates["overshoot_um"] = _overshoot_gate(rec["y"], y0, lift_idx, sc.overshoot_fraction)
    tail = slice(n - int(round(0.5 / dt)), n)
    hold = slice(n_ho0 + n_ho, n)
    gates["steady_error_um"] = Gate(float(np.abs(rec["y"][tail].mean(axis=0)).max()), sc.steady_error_um, "<", "um")
    transient = handover_transient(rec["y"], n_ho0, n_ho + int(round(HANDOVER_TAIL_S / dt)))
    if sc.handover_transient_max_fraction is not None:  # None: reported only
        gates["handover_transient_um"] = Gate(transient, sc.handover_transient_max_fraction * sp.clearance_m * 1e6,
                                              "<=", "um")
    metrics = {
        "lift_time_s": lift_idx * dt,
        "handover_start_s": n_ho0 * dt,
        "handover_transient_um": transient,
        "handover_transient_predicted_um": None if predicted_um is None else float(predicted_um),
        "handover_transient_vs_predicted": vs_predicted(transient, predicted_um),
        "overshoot_um": over,
        "max_gap_after_lift_um": float(rec["gap"][lift_idx:].max()) if lift_idx < n else None,
        "hold_position_rms_um": float(np.sqrt(np.mean(rec["y"][hold] ** 2))),
        "max_command_v": float(np.abs(rec["u"]).max()),
    }
    sl = slice(None, None, decimate)
    series = dict(t=np.arange(n)[sl] * dt, y=rec["y"][sl], u=rec["u"][sl], gap=rec["gap"][sl], s=s[sl])
    return ScenarioResult(sc.name, gates, metrics, series)


def predicted_step_peak(model, K: ct.StateSpace, axis: int, force_n: float, force_per_volt: float, n: int) -> float:
    """Peak |y| (um) of the design's own prediction of a step force: the identified model
    (A, B, C, D) (u in V -> y in um) in closed loop with the LQGi, y = (I + P K)^-1 P d, with the
    force as its input-equivalent command d = force_n / force_per_volt on actuator ``axis``
    (1..4) for ``n`` samples.

    ``force_per_volt`` is the rig's data-sheet gain k_i k_a (N/V) of that axis: the force of a
    command at DC through the current amplifier.  The prediction neglects the amplifier's lag on
    an external force (a command step reaches the rotor through the amplifier, the force step
    does not) and the force law's nonlinearity."""
    A, B, C, D = (np.asarray(x, float) for x in model)
    P = ct.ss(A, B, C, D, K.dt)
    T = ct.feedback(P, K)  # d (input disturbance, V) -> y (um); K reads e = -y
    d = np.zeros((4, n))
    d[axis - 1] = force_n / force_per_volt
    return float(np.abs(ct.forced_response(T, T=np.arange(n) * K.dt, U=d).outputs).max())


def peak_factor_gate(measured: float, predicted: float, factor: float) -> Gate:
    """Measured peak within ``factor`` of the predicted one either way: max(r, 1/r) <= factor,
    r = measured / predicted."""
    r = measured / predicted if predicted > 0 else np.inf
    return Gate(float(max(r, 1.0 / r)) if r > 0 else np.inf, factor, "<=")


def step_force_gates(sc: StepForceScenario, y: np.ndarray, u: np.ndarray, gap: np.ndarray, dt: float,
                     clearance_um: float, u_lim: float) -> tuple[dict, np.ndarray, float]:
    """The step-force gates of one run (also applied by ``amb deploy`` to the compiled controller's run).

    Parameters
    ----------
    sc : StepForceScenario
    y, u : ndarray, shape (n, 4)
        Measured displacement (um) and amplifier command (V) per sample.
    gap : ndarray, shape (n,)
        Largest radial excursion at the touchdown bearings (um).
    dt : float
        Sample time (s).
    clearance_um, u_lim : float
        Touchdown clearance (um) and amplifier command limit (V).

    Returns
    -------
    gates : dict of Gate
        ``no_touchdown``, ``max_command_v``, ``steady_error_um`` (largest axis mean over the last
        0.3 s), ``settling_time_s`` (last exit from the band ``settle_band_um`` around the
        pre-step mean, after the step).
    dev : ndarray, shape (n,)
        Largest axis deviation from the pre-step mean (um).
    t_settle : float
        Settling time (s).
    """
    n = len(y)
    k0 = int(round(sc.step_at_s / dt))
    dev = np.abs(y - y[:k0].mean(axis=0)).max(axis=1)
    outside = np.nonzero(dev[k0:] > sc.settle_band_um)[0]
    t_settle = (outside[-1] + 1) * dt if len(outside) else 0.0
    tail = slice(n - int(round(0.3 / dt)), n)
    gates = {
        "no_touchdown": Gate(float(gap.max()), clearance_um, "<", "um"),
        "max_command_v": Gate(float(np.abs(u).max()), u_lim, "<", "V"),
        "steady_error_um": Gate(float(np.abs(y[tail].mean(axis=0)).max()), sc.steady_error_um, "<", "um"),
        "settling_time_s": Gate(t_settle, sc.settling_time_max_s, "<", "s"),
    }
    return gates, dev, t_settle


def step_force(sc: StepForceScenario, sp: Spindle, K: ct.StateSpace, dt: float, substeps: int, noise_std_um: float,
               u_lim: float, model=None, decimate: int = 10) -> ScenarioResult:
    """Levitated with the LQGi (gravity, noise), a step force of ``force_n`` along one actuator
    axis; settling time = last exit from the band |y| < settle_band_um after the step.  With the
    identified ``model`` (A, B, C, D), the peak deviation is gated within ``peak_factor_max`` of
    :func:`predicted_step_peak`."""
    x0 = ex.levitated_state(sp, K, dt, substeps, 0.5)
    n = int(round(sc.duration_s / dt))
    k0 = int(round(sc.step_at_s / dt))
    fe = np.zeros((n, 4))
    fe[k0:, sc.axis - 1] = sc.force_n
    rec = ex.truth_loop(sp, K, dt, substeps, n, f_ext=fe, noise_std_um=noise_std_um, seed=sc.seed, x0=x0)
    gates, dev, t_settle = step_force_gates(sc, rec.y, rec.u, rec.gap, dt, sp.clearance_m * 1e6, u_lim)
    metrics = {"settling_time_s": t_settle, "peak_deviation_um": float(dev[k0:].max()),
               "steady_error_um": gates["steady_error_um"].value}
    if model is not None:
        pred = predicted_step_peak(model, K, sc.axis, sc.force_n, float(sp.ki[sc.axis - 1] * sp.amp_k), n - k0)
        metrics["peak_deviation_predicted_um"] = pred
        gates["peak_over_predicted"] = peak_factor_gate(metrics["peak_deviation_um"], pred, sc.peak_factor_max)
    sl = slice(None, None, decimate)
    series = dict(t=np.arange(n)[sl] * dt, y=rec.y[sl], u=rec.u[sl], gap=rec.gap[sl])
    return ScenarioResult(sc.name, gates, metrics, series)


# ------------------------------------------------------------- registration ------------------
def _levitation_figure(title: str):
    def figure(fig_dir, sc, res, c):
        from ..figures.verify import levitation

        levitation(fig_dir / f"verify_{sc.name}.png", res.series, c.clearance_um,
                   f"{sc.name}: {title(sc)} (truth plant, noise)")
    return figure


def _run_levitate(sc, c):
    return levitate(sc, c.spindle, c.design("initial controller"), c.dt, c.substeps, c.noise_std_um, c.command_limit_v)


def _run_liftoff_lqgi(sc, c):
    from .registry import DesignUnavailable

    try:  # reported beside the measured transient; optional (an older stabilise.h5 has none)
        predicted = c.design("handover prediction")
    except DesignUnavailable:
        predicted = None
    return liftoff_lqgi(sc, c.spindle, c.design("liftoff"), c.design("lqgi"), c.design("handover_s"), c.dt, c.substeps,
                        c.noise_std_um, c.command_limit_v, predicted_um=predicted)


def _run_step_force(sc, c):
    return step_force(sc, c.spindle, c.design("lqgi"), c.dt, c.substeps, c.noise_std_um, c.command_limit_v,
                      c.design("identified model"))


#: why the lift scenarios do not run on a linear plant file (ambdesign.verify.linear)
_FROM_REST = ("it lifts the rotor from rest on the touchdown bearings, which needs the touchdown contact and the "
              "nonlinear AMB force law; a linear plant file has neither")


def _register():
    from .registry import register

    register("levitate", _run_levitate,
             _levitation_figure(lambda sc: "lift from the touchdown bearings with the initial controller and hold"),
             needs=("initial controller",), linear_plant=_FROM_REST)
    register("liftoff_lqgi", _run_liftoff_lqgi,
             _levitation_figure(lambda sc: "lift with the lift-off LQGi, hand over to the LQGi, hold"),
             needs=("liftoff", "lqgi", "handover_s"), linear_plant=_FROM_REST)
    register("step_force", _run_step_force,
             _levitation_figure(lambda sc: f"step force {sc.force_n:g} N on actuator axis {sc.axis} with the LQGi"),
             needs=("lqgi", "identified model"),
             linear_plant="a step force (N) needs a force input, and the plant file maps the commands u (V) to y (um) only")


_register()
