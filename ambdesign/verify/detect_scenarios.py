"""Fault-detection scenarios (thesis ch. 3.4, Figs. 3.1-3.4): the LQGi holds the rotor, faults
enter the actuator channels, the bank of ``detect.h5`` estimates and flags them.

The direct UIO has *diverged* when its worst NRMSE over the faulty channels exceeds
``direct_uio_diverged_nrmse`` (1: worse than estimating zero).  That is reported as the metric
``direct_uio_diverged``; the comparison gate ``gtdf_over_direct_nrmse`` is applied only against
a direct UIO that exists and did not diverge (a diverged or absent one is no yardstick: a ratio
against NRMSE 212 passes for any GTDF).

Scores.  NRMSE_i = rms(f_hat_i - f_i(t - lag)) / rms(f_i) over [onset + score_after_s, end],
with lag the estimator's design delay (GTDF bank: ``delay_samples``; direct UIO: 1 + shift, eq.
3.14).  A detector *fires* when alpha_i >= alarm_level after the arming time; its detection
delay is the time from the onset to the first beta_i = 1.
"""

from __future__ import annotations

import numpy as np

from ..bench import experiments as ex
from ..detect import notch
from ..detect.bank import parallel
from ..detect.closedloop import apply, bank_inputs, decisions, fault_signals, run_loop
from ..detect.decision import as_designed
from ..artefacts import metric_or_na
from .result import Gate, ScenarioResult


class DetectBank:
    """What verify needs from ``detect.h5``."""

    def __init__(self, art, decision_spec):
        """``art``: the :class:`ambdesign.artefacts.DetectArtefact`; ``decision_spec``: the recipe's
        ``detect.decision``."""
        self.res = parallel([s.to_control() for s in art.residual.values()])
        self.est = parallel([s.to_control() for s in art.estimator.values()])
        self.direct = {k: s.to_control() for k, s in art.direct.items()}
        self.direct_channels = {k: [int(c) - 1 for c in np.atleast_1d(v["channels"])] for k, v in art.direct_info.items()}
        self.direct_shift = {k: int(v["shift"]) for k, v in art.direct_info.items()}
        self.eps = np.asarray(art.threshold, float)
        self.u0 = np.asarray(art.u0, float)
        self.window = int(art.window_samples)
        self.norm_window = int(art.norm_window_samples) if art.norm_window_samples is not None else 1
        self.sizes = [int(s) for s in np.atleast_1d(art.residual_sizes)]
        self.delay = int(art.estimate_delay_samples)
        self.dec = as_designed(decision_spec, art)  # the notch bandwidth and arming detect.h5 chose (auto: the rules')
        #: seeds of the thresholds' calibration records (one per recorded speed, detect.report.healthy_thresholds)
        n_rec = len(np.atleast_1d((getattr(art, "metrics", None) or {}).get("threshold_record_speeds_hz", [0.0])))
        self.calibration_seeds = [decision_spec.seed + k for k in range(max(n_rec, 1))]

    @property
    def split(self):
        """The stacked residual generator as its u part (strictly proper) and its y part."""
        from .dobc_scenarios import _split

        return _split(self.res, 4)


def _lagged(f: np.ndarray, lag: int) -> np.ndarray:
    out = np.zeros_like(f)
    out[lag:] = f[: len(f) - lag]
    return out


def _nrmse(est, ref, sl):
    den = np.sqrt(np.mean(ref[sl] ** 2, axis=0))
    return np.sqrt(np.mean((est[sl] - ref[sl]) ** 2, axis=0)) / np.where(den > 0, den, np.nan)


def direct_comparison(sc, worst_gtdf: float, worst_direct: float, direct_ok: bool):
    """The GTDF-against-direct-UIO comparison of a fault scenario (thesis ch. 3.4, Figs. 3.2-3.4).

    Parameters
    ----------
    sc : FaultScenario
        ``gtdf_better_than_direct`` (apply the gate) and ``direct_uio_diverged_nrmse`` (the
        divergence limit, 1: worse than estimating zero).
    worst_gtdf, worst_direct : float
        Largest NRMSE over the faulty channels of the GTDF estimators and of the direct UIO.
    direct_ok : bool
        Whether the direct UIO exists for these channels (condition 3.13).

    Returns
    -------
    gates : dict
        ``gtdf_over_direct_nrmse`` (< 1) when asked for and the direct UIO exists and did not
        diverge; empty otherwise (an absent or diverged direct UIO is no yardstick).
    metrics : dict
        ``direct_uio_diverged`` (0/1; None without a direct UIO) and ``gtdf_over_direct_nrmse``
        (None when not comparable).
    """
    diverged = bool(direct_ok and not worst_direct <= sc.direct_uio_diverged_nrmse)  # NaN counts as diverged
    comparable = direct_ok and not diverged
    gates = {}
    if sc.gtdf_better_than_direct and comparable:
        gates["gtdf_over_direct_nrmse"] = Gate(worst_gtdf / worst_direct, 1.0, "<")
    metrics = {"direct_uio_diverged": float(diverged) if direct_ok else None,
               "gtdf_over_direct_nrmse": worst_gtdf / worst_direct if comparable else None}
    return gates, metrics


def isolation_facts(alpha: np.ndarray, beta: np.ndarray, k0: int, arm: int, alarm_level: float, ch: list[int],
                    dt: float) -> tuple[np.ndarray, int, list[float], bool]:
    """What the decision logic (eqs. 4.21-4.23) did in one fault run (also applied by ``amb deploy``
    to the compiled bank's in-loop decision).

    Parameters
    ----------
    alpha, beta : ndarray, shape (n, 4)
        Activation and binary decision per detector and sample.
    k0, arm : int
        Fault-onset sample and the sample from which the decision is armed.
    alarm_level : float
        Activation at which a detector fires.
    ch : list of int
        Faulty channels (0-based).
    dt : float
        Sample time (s).

    Returns
    -------
    fired_after : ndarray of bool, shape (4,)
        Which detectors fired after the onset (and after arming).
    false_before : int
        Samples between arming and onset where any detector fired.
    delays : list of float
        Per detector, time from onset to its first positive decision (s; inf: never).
    isolation_ok : bool
        The faulty channels fired and no other did.
    """
    fired_after = (alpha[max(k0, arm):] >= alarm_level).any(axis=0)
    false_before = int((alpha[arm:k0] >= alarm_level).any(axis=1).sum())
    delays = []
    for i in range(4):
        hit = np.nonzero(beta[k0:, i] > 0)[0]
        delays.append(hit[0] * dt if len(hit) else np.inf)
    isolation_ok = all(bool(fired_after[i]) == (i in ch) for i in range(4))
    return fired_after, false_before, delays, isolation_ok


def isolation_gates(sc, false_before: int, delays: list[float], isolation_ok: bool, ch: list[int]) -> dict:
    """The gates ``isolation``, ``false_alarms_before_onset`` and ``detection_delay_s`` (the worst
    faulty channel's delay against ``sc.detection_delay_max_s``) from :func:`isolation_facts`."""
    return {"isolation": Gate(float(isolation_ok), 1.0, ">="),
            "false_alarms_before_onset": Gate(float(false_before), 0.0, "<=", "samples"),
            "detection_delay_s": Gate(float(max(delays[i] for i in ch)), sc.detection_delay_max_s, "<", "s")}


def fault(sc, bank: DetectBank, plant, K, dt: float, substeps: int, noise_std_um: float, clearance_um: float | None,
          decimate: int = 10) -> ScenarioResult:
    """``plant`` is the bench Spindle (sc.plant = truth) or the identified (A, B, C, D) (model)."""
    n = int(round(sc.duration_s / dt))
    k0 = int(round(sc.onset_s / dt))
    f = fault_signals(sc.faults, n, dt, sc.onset_s)
    speed = angle = None
    if sc.plant == "truth" and sc.speed_hz > 0:
        speed, angle, x0 = healthy_profile(sc, plant, K, dt, substeps)
        log = run_loop(plant, K, n, dt, substeps, noise_std_um, sc.seed, fault=f, x0=x0, speed_hz=speed)
        u0 = bank.u0
    elif sc.plant == "truth":
        x0 = ex.levitated_state(plant, K, dt, substeps, 0.5)
        log = run_loop(plant, K, n, dt, substeps, noise_std_um, sc.seed, fault=f, x0=x0)
        u0 = bank.u0
    else:
        log = run_loop(plant, K, n, dt, 1, 0.0, sc.seed, fault=f)
        u0 = np.zeros(4)
    inp = bank_inputs(log, u0)
    fh = apply(bank.est, inp)
    ch = sorted({fs.channel - 1 for fs in sc.faults})
    sl = slice(k0 + int(round(sc.score_after_s / dt)), n)
    nr_gtdf = _nrmse(fh, _lagged(f, bank.delay), sl)
    case = "case1" if set(ch) <= set(bank.direct_channels["case1"]) else "case2"
    direct_ok = case in bank.direct
    if direct_ok:
        dch = bank.direct_channels[case]
        fd = np.zeros((n, 4))
        fd[:, dch] = apply(bank.direct[case], inp)
        nr_direct = _nrmse(fd, _lagged(f, 1 + bank.direct_shift[case]), sl)
    else:
        dch = []
        fd = np.zeros((n, 4))
        nr_direct = np.full(4, np.nan)
    res = notch.evaluate(apply(bank.res, inp), angle, speed, bank.dec, dt)
    norms, beta, alpha = decisions(res, bank.sizes, bank.eps, bank.window, dt, bank.norm_window)
    extra = spinning_start_s(sc, bank.dec)
    arm = int(round((bank.dec.arm_s + extra) / dt))
    if extra > 0 and arm >= k0:
        raise ValueError(f"{sc.name}: the decision is armed at {arm * dt:g} s (arm_s plus the DC tracker's settling when "
                         f"spinning), not before the onset {sc.onset_s:g} s; move onset_s later")
    fired_after, false_before, delays, isolation_ok = isolation_facts(alpha, beta, k0, arm, bank.dec.alarm_level, ch, dt)

    gates = {}
    worst_g = float(np.nanmax(nr_gtdf[ch]))
    worst_d = float(np.nanmax(nr_direct[ch])) if direct_ok else np.inf
    if sc.direct_uio_nrmse_max is not None:
        gates["direct_uio_nrmse"] = Gate(worst_d, sc.direct_uio_nrmse_max, "<")
    if sc.gtdf_nrmse_max is not None:
        gates["gtdf_nrmse"] = Gate(worst_g, sc.gtdf_nrmse_max, "<")
    cmp_gates, cmp_metrics = direct_comparison(sc, worst_g, worst_d, direct_ok)
    gates.update(cmp_gates)
    if sc.direct_uio_expected != "any":
        gates[f"direct_uio_{sc.direct_uio_expected}"] = Gate(float(direct_ok == (sc.direct_uio_expected == "exists")), 1.0, ">=")
    if sc.isolation:
        gates.update(isolation_gates(sc, false_before, delays, isolation_ok, ch))
    if clearance_um is not None:
        gates["no_touchdown"] = Gate(float(log.gap.max()), clearance_um, "<", "um")
    metrics = {"direct_uio_exists": int(direct_ok), "false_alarm_samples_before_onset": false_before, **cmp_metrics}
    for i in ch:  # scores of the faulty channels only (the others have no fault to normalise by)
        metrics[f"gtdf_nrmse_ch{i + 1}"] = float(nr_gtdf[i])
        metrics[f"direct_uio_nrmse_ch{i + 1}"] = metric_or_na(nr_direct[i])  # None: no direct UIO, not applicable
        metrics[f"detection_delay_s_ch{i + 1}"] = metric_or_na(delays[i])  # None: never detected
    metrics["fired"] = [int(x) for x in fired_after]  # isolation row: which detectors fired
    metrics["residual_peak_over_threshold"] = [float(x) for x in (norms[max(k0, arm):] / bank.eps).max(axis=0)]
    s = slice(None, None, decimate)
    series = dict(t=np.arange(n)[s] * dt, fault=f[s], fault_lagged=_lagged(f, bank.delay)[s], f_hat=fh[s], f_direct=fd[s], direct_mask=np.isin(np.arange(4), dch).astype(float),
                  alpha=alpha[s], y=log.y[s], u=log.u_cmd[s], gap=log.gap[s], residual_norm=(norms / bank.eps)[s])
    return ScenarioResult(sc.name, gates, _flat(metrics), series)


#: Levitated at standstill before a healthy ramp starts (s): the bank and the notches run from the levitation on, as
#: on a rig, so the record does not start the bank from zero state on a spinning rotor.
RAMP_LEAD_S = 1.0


def healthy_profile(sc, sp, K, dt: float, substeps: int):
    """(speed (Hz) or None, encoder angle (rad) or None, initial state) of a healthy run (or of a
    fault run at speed, always profile constant): at
    standstill levitated for 0.5 s (None, None: no rotation); spinning, the spin scenarios' own
    profile and state (:func:`ambdesign.afc.sim.profile`, :func:`ambdesign.afc.sim.spinning_state`):
    ``constant`` levitated and held at ``speed_hz`` for 0.5 s beforehand, ``ramp`` levitated at rest for
    :data:`RAMP_LEAD_S`, up in ``ramp_s``, held, down in ``ramp_s``.  A linear plant file's (A, B, C, D)
    has no rotation: spinning there is refused (``ValueError``, recorded as failed)."""
    from ..afc.sim import profile, spinning_state

    n = int(round(sc.duration_s / dt))
    if sc.speed_hz > 0 and isinstance(sp, tuple):
        raise ValueError(f"{sc.name}: speed_hz {sc.speed_hz:g} on a linear plant file, which has no rotation")
    if sc.speed_hz == 0:
        return None, None, ex.levitated_state(sp, K, dt, substeps, 0.5)
    f = sc.speed_hz
    if getattr(sc, "profile", "constant") == "ramp":
        lead = RAMP_LEAD_S
        speed, angle = profile([(lead, 0.0, 0.0), (sc.ramp_s, 0.0, f), (sc.duration_s - lead - 2 * sc.ramp_s, f, f),
                                (sc.ramp_s, f, 0.0)], dt)
        x0 = spinning_state(sp, K, dt, substeps, 0.0, 0.0)
    else:
        speed, angle = profile([(sc.duration_s, f, f)], dt)
        x0 = spinning_state(sp, K, dt, substeps, f, 0.5)
    speed, angle = np.resize(speed, n), np.resize(angle, n)
    return speed, angle, {k: v for k, v in x0.items() if k in ("plant", "K")}


def spinning_start_s(sc, dec) -> float:
    """Extra arming time (s) of a healthy or fault run that starts spinning (profile constant): its record
    starts the bank and the DC tracker from zero state on a spinning rotor (on a rig they run from
    the levitation on), so the decision is armed :func:`ambdesign.detect.notch.dc_settling_s`
    later (six DC-tracker time constants, 1.91 s at the bench's 0.5 Hz; the thresholds'
    calibration records at speed are read alike); 0 at standstill and for a ramp from rest."""
    if sc.speed_hz == 0 or getattr(sc, "profile", "constant") == "ramp":
        return 0.0
    return notch.dc_settling_s(dec)


def healthy(sc, bank: DetectBank, sp, K, dt: float, substeps: int, noise_std_um: float, clearance_um: float | None,
            decimate: int = 10) -> ScenarioResult:
    """Noise only, the LQGi alone holding the rotor, at standstill or spinning (``sc.speed_hz``,
    ``sc.profile``) with the plant's unbalance and runout: no detector may fire.  ``sp`` is the
    bench Spindle or a linear plant file's (A, B, C, D) (then ``clearance_um`` is None and the
    touchdown gate is left out: the file models no touchdown bearing; a file has no rotation, so a
    spinning healthy run is refused there).

    The record must be independent of the ones the thresholds were calibrated on (the detect
    stage's healthy runs, seeds ``detect.decision.seed`` + k, one per recorded speed): the same
    seed would replay one, so a scenario with such a seed is refused (``ValueError``, recorded as
    failed).  Gates: the false-alarm rate
    (alarm events, rising edges of "some alpha_i >= alarm_level", per hour) within the design's
    target ``detect.decision.false_alarms_per_hour`` (on a record of T s one event is 3600/T per
    hour, so the gate means: no alarm), and no threshold crossing at all (largest
    ||r_i|| / eps_i < 1).

    Spinning, the decision reads the residual through the speed-tracking notches and the DC
    tracker of ``detect.decision`` (:mod:`ambdesign.detect.notch`), fed by the encoder's speed and
    angle, as the AFC is.  Why that and not the alternatives (measured on the bench, LQGi alone,
    thresholds of the base chain): with the residual as printed the unbalance and runout reach
    1.4-3.4 thresholds at 500 Hz and 2.8-3.7 at 50 Hz; the 1x and 2x notches leave a DC shift of
    the operating point (residual 2 at 2.1, the rotor re-centred when the runout averages out),
    which the DC tracker removes (0.28-0.30 thresholds at the hold, the standstill level).  (a) An
    IAFC running does not help: the residual is an open-loop quantity, r = M (y - P u), and reads
    the unbalance force whatever the controller does with it; feeding it u minus the AFC's
    injection adds a second synchronous input instead.  (c) Thresholds calibrated at speed would
    have to sit above the 1x line, 3.7 times higher, for every fault at every tone.

    The bench runs it at constant speed (spun up beforehand, :func:`spinning_start_s`).  A spin-up
    from rest (profile ramp) is not fit for the gates yet: in the first rotations the runout
    changes from its standstill value below the notches' bandwidth, and the residual reaches 4.5
    thresholds 0.1-0.2 s into a 100 Hz/s ramp (then at most 0.5); see :mod:`ambdesign.detect.notch`."""
    if sc.seed in getattr(bank, "calibration_seeds", [bank.dec.seed]):
        raise ValueError(f"the healthy scenario's seed {sc.seed} is the seed of a record the thresholds were calibrated "
                         f"on (detect.decision.seed + k, k = 0.. one per recorded speed: {bank.calibration_seeds if hasattr(bank, 'calibration_seeds') else [bank.dec.seed]}): "
                         "it would replay that record; choose another seed")
    n = int(round(sc.duration_s / dt))
    speed, angle, x0 = healthy_profile(sc, sp, K, dt, substeps)
    log = run_loop(sp, K, n, dt, substeps, noise_std_um, sc.seed, x0=x0, speed_hz=0.0 if speed is None else speed)
    res = notch.evaluate(apply(bank.res, bank_inputs(log, bank.u0)), angle, speed, bank.dec, dt)
    norms, beta, alpha = decisions(res, bank.sizes, bank.eps, bank.window, dt, bank.norm_window)
    arm = int(round((bank.dec.arm_s + spinning_start_s(sc, bank.dec)) / dt))
    fired = (alpha[arm:] >= bank.dec.alarm_level).any(axis=1)
    fa = int(fired.sum())
    events = alarm_events(fired)
    hours = (n - arm) * dt / 3600.0
    peak = (norms[arm:] / bank.eps).max(axis=0)
    gates = {"false_alarms_per_hour": Gate(events / hours, bank.dec.false_alarms_per_hour, "<=", "1/h"),
             "residual_peak_over_threshold": Gate(float(peak.max()), 1.0, "<")}
    if clearance_um is not None:
        gates["no_touchdown"] = Gate(float(log.gap.max()), clearance_um, "<", "um")
    metrics = {"false_alarm_samples": fa, "false_alarm_events": events, "false_alarms_per_hour": events / hours,
               "false_alarm_rate_resolution_per_hour": 1.0 / hours, "beta_samples": int(beta[arm:].sum()),
               "residual_peak_over_threshold": [float(x) for x in peak]}
    if speed is not None:
        metrics["speed_hz"] = float(sc.speed_hz)
    s = slice(None, None, decimate)
    series = dict(t=np.arange(n)[s] * dt, y=log.y[s], u=log.u_cmd[s], gap=log.gap[s], alpha=alpha[s],
                  residual_norm=(norms / bank.eps)[s])
    return ScenarioResult(sc.name, gates, _flat(metrics), series)


def alarm_events(fired: np.ndarray) -> int:
    """Number of alarm events in a boolean record: rising edges (a record that starts in alarm
    counts one)."""
    f = np.asarray(fired, bool)
    return int(f[:1].sum() + (f[1:] & ~f[:-1]).sum())


def _flat(metrics: dict) -> dict:
    """Lists become name_1..name_k entries (verify.h5 stores scalar metrics)."""
    out = {}
    for k, v in metrics.items():
        if isinstance(v, list):
            for j, x in enumerate(v):
                out[f"{k}_{j + 1}"] = float(x)
        elif isinstance(v, str):
            continue
        else:
            out[k] = None if v is None else float(v)
    return out


# ------------------------------------------------------------- registration ------------------
def _run_fault(sc, c):
    bank, K = c.design("detect bank"), c.design("lqgi")
    if sc.plant == "model":
        return fault(sc, bank, c.design("identified model"), K, c.dt, 1, 0.0, None)
    return fault(sc, bank, c.plant, K, c.dt, c.substeps, c.noise_std_um, c.clearance_um)


def _fault_figure(fig_dir, sc, res, c):
    from ..figures.verify import detect

    title = (f"faults on channels {sorted({f.channel for f in sc.faults})}, "
             f"{'identified model, no noise' if sc.plant == 'model' else c.plant_label + ', noise'}"
             + (f", {sc.speed_hz:g} Hz with unbalance and runout" if sc.speed_hz > 0 else ""))
    detect(fig_dir / f"verify_{sc.name}.png", res.series, f"{sc.name}: {title}")


def _run_healthy(sc, c):
    return healthy(sc, c.design("detect bank"), c.plant, c.design("lqgi"), c.dt, c.substeps, c.noise_std_um,
                   c.clearance_um)


def _healthy_figure(fig_dir, sc, res, c):
    from ..figures.verify import detect

    where = "at standstill" if sc.speed_hz == 0 else f"{sc.profile} {sc.speed_hz:g} Hz, unbalance and runout"
    detect(fig_dir / f"verify_{sc.name}.png", res.series, f"{sc.name}: healthy: noise only, LQGi {where} ({c.plant_label})")


def _register():
    from .registry import register

    register("fault", _run_fault, _fault_figure, needs=("detect bank", "lqgi"), linear_plant=True)
    register("healthy", _run_healthy, _healthy_figure, needs=("detect bank", "lqgi"), linear_plant=True)


_register()
