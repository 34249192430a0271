"""What the detect stage checks and reports about a detection-filter bank (thesis ch. 3, 4.3):
the stability of each GTDF and estimator, the frequency metrics of the bank on the design model
and (labelled) on the truth plants in closed loop, the thresholds from a healthy noise-only
record, and the data of Figs. 4.5-4.8."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import control as ct
import numpy as np

from ..bench import experiments as ex
from ..bench.spindle import Spindle
from ..errors import GateError
from ..numerics import spectral_radius
from . import bank as bk
from . import decision as dn
from .closedloop import apply, bank_inputs, decisions, run_loop
from .gtdf import design_gtdf, direct_space, stacked_singular_values

#: Fraction of the Nyquist frequency at which the frequency grid of the metrics ends.
GRID_NYQUIST_FRACTION = 0.98
#: Seconds the bench spindle is levitated (no noise) before the healthy record starts.
HEALTHY_SETTLE_S = 0.5


def convergence_q_limit(gamma: float, v: float) -> float:
    """Upper bound on the GTDF weight Q for the convergence condition of (3.25),
    C^T (gamma V^-1 - H Q H) C > 0: lambda_min(gamma V^-1 - H Q H) = gamma / v - q for a
    projector H != 0, so q < gamma / v."""
    return gamma / v


#: Singular values below this count as zero in the rank of a GTDF projector H.
PROJECTOR_RANK_TOL = 1e-8


def projector_rank(H: np.ndarray) -> int:
    """Rank of a GTDF output projector H (p x p), singular values above PROJECTOR_RANK_TOL."""
    return int(np.linalg.matrix_rank(H, PROJECTOR_RANK_TOL))


def filter_radii(bank: bk.Bank) -> list[float]:
    """Spectral radius of A - L_i C of each GTDF of the bank (the error dynamics of (3.25))."""
    return [spectral_radius(f.A - f.L @ f.C) for f in bank.filters]


def estimator_radius(bank: bk.Bank) -> float:
    """Largest spectral radius over the (reduced) target-fault estimators of the bank (0 for
    static ones); below 1 when every estimator is Schur stable."""
    return max((spectral_radius(e.sys.A) for e in bank.estimators), default=0.0)


def frequency_grid(dt: float) -> np.ndarray:
    """(500,) log grid (Hz) from 0.5 Hz to 0.98 of the Nyquist frequency of sample time ``dt`` (s)."""
    return np.geomspace(0.5, 0.5 / dt * GRID_NYQUIST_FRACTION, 500)


def in_band(f_hz: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Boolean mask of ``lo`` <= f <= ``hi`` (Hz)."""
    return (f_hz >= lo) & (f_hz <= hi)


@dataclass
class FrequencyReport:
    """The bank's frequency maps: on the design model in open loop (``model``) and in closed
    loop with the LQGi (``model_cl``), and on each truth plant in closed loop (``truths``, name
    -> Maps); ``band`` masks ``f_hz`` to the metric band; ``separation_model_db`` (F, m)."""

    f_hz: np.ndarray
    band: np.ndarray
    model: bk.Maps
    model_cl: bk.Maps
    truths: dict
    separation_model_db: np.ndarray


def frequency_report(bank: bk.Bank, model, K: ct.StateSpace, truths: dict, band_hz) -> FrequencyReport:
    """Maps of :class:`FrequencyReport` for the bank on the design ``model`` (A, B, C, D) and on
    ``truths`` (name -> (A, B, C, D)), closed with ``K``, over :func:`frequency_grid`."""
    fg = frequency_grid(bank.dt)
    mm = bk.open_loop_maps(bank, fg)
    tm = {k: bk.closed_loop_maps(bank, T, K, fg) for k, T in truths.items()}
    mc = bk.closed_loop_maps(bank, model, K, fg)  # the model in closed loop (same as open loop)
    return FrequencyReport(fg, in_band(fg, *band_hz), mm, mc, tm, bk.residual_separation_db(mm))


def report_and_thresholds(bank: bk.Bank, model, K: ct.StateSpace, truths: dict, band_hz, plant, substeps: int,
                          noise_std_um: float, dec, speeds_hz=(0.0,), ramp_hz_per_s: float | None = None
                          ) -> tuple[FrequencyReport, "Thresholds"]:
    """(:func:`frequency_report`, :func:`healthy_thresholds`) of the bank.  The maps and the healthy
    records are independent of each other (frequency responses of the bank with the models; one
    simulated closed loop per speed of :func:`healthy_speeds`), so they run as tasks of
    :func:`ambdesign.runtime.run_independent` (forked workers, or one after the other in this
    process): the maps and each record's closed loop (:func:`healthy_loop`) in one batch, then each
    record's residual (:func:`healthy_record_of`, which needs the standstill record's operating
    point u0) in a second; each task computes exactly what it computes alone, so the thresholds
    are those of :func:`healthy_thresholds` computing its records one after the other, bit for bit.
    The spindle's levitation, which every record starts from, is run here once before the workers
    fork (:func:`ambdesign.bench.experiments.levitated_state` keeps it on the spindle), not once per
    worker.  Issue 19, measured on the default recipe (figures off, each task's CPU seconds in one
    process): the thresholds were one task of 5.0 CPU-s (the four records and the rules) beside the
    maps' 0.6 s, the second worker idle for most of it; now the records are 0.3-0.7 s a task and the
    stage's wall on two idle workers is estimated 7.4 -> 5.4 s, for about 0.4 CPU-s more (the forks
    and pickles of the three batches: benchmarks/results/dv19_detect_stabilise_2026-12-25.json).
    ``ramp_hz_per_s``: the ramp the notch rule tracks (:func:`healthy_thresholds`)."""
    from ..runtime import run_independent

    dec = dec.model_copy()  # a plain copy of the section crosses to the worker (a view of the recipe does not pickle)
    speeds = healthy_speeds(plant, speeds_hz)
    if isinstance(plant, Spindle):
        ex.levitated_state(plant, K, bank.dt, substeps, HEALTHY_SETTLE_S)
    rep, *loops = run_independent([(frequency_report, (bank, model, K, truths, band_hz))]
                                  + [(healthy_loop, (plant, K, bank.dt, substeps, noise_std_um, dec, s, dec.seed + k))
                                     for k, s in enumerate(speeds)])
    first = healthy_record_of(bank, loops[0])
    records = [first] + run_independent([(healthy_record_of, (bank, lp, first.u0)) for lp in loops[1:]])
    return rep, healthy_thresholds(bank, plant, K, substeps, noise_std_um, dec, speeds_hz, ramp_hz_per_s, records)


def _finite(x: float) -> float | None:
    """``x``, or None (not applicable) where it is not finite."""
    return float(x) if np.isfinite(x) else None


def design_metrics(bank: bk.Bank, rep: FrequencyReport, spec) -> dict:
    """Metrics of the bank on the design model (keys are the detect stage's metric names):
    decoupling of residuals and estimates (dB, min over the band), estimator bandwidth (Hz),
    noise blocking (dB re 1 um/V), the direct and virtual-plant UIO existence, the GTDF
    convergence margins and spectral radii, Algorithm 1's figures and the closed-loop consistency
    of the estimates on the model (dB)."""
    band, mm, mc = rep.band, rep.model, rep.model_cl
    sep = rep.separation_model_db
    bw = bk.bandwidth_hz(mm)
    return {
        "decoupling_db_min": float(sep[band].min()),
        "decoupling_db_per_filter": [float(x) for x in sep[band].min(axis=0)],
        "estimate_decoupling_db_min": float(bk.estimate_separation_db(mm)[band].min()),
        "estimator_bandwidth_hz_min": float(bw.min()),
        "estimator_bandwidth_hz": [float(x) for x in bw],
        "noise_blocking_db_min": float(bk.noise_blocking_db(mm)[band].min()),
        "estimator_delay_samples": int(bank.delay),
        "estimator_delay_rule": spec.estimator.delay_rule,
        "estimator_delay_trace": [x for row in (bank.delay_trace or []) for x in row],
        "estimator_orders": [int(e.sys.nstates) for e in bank.estimators],
        "estimator_h2_error": [e.h2_error for e in bank.estimators],
        "direct_uio_exists_case1": int(bank.direct["case1"].existence.exists),
        "direct_uio_exists_case2": int(bank.direct["case2"].existence.exists),
        "direct_uio_shift_case1": bank.direct["case1"].existence.shift,
        "direct_uio_shift_case2": bank.direct["case2"].existence.shift,
        "direct_uio_shift_rule_case1": bank.direct["case1"].existence.shift_rule,
        "direct_uio_shift_rule_case2": bank.direct["case2"].existence.shift_rule,
        **{f"direct_uio_{k}_{c}": _finite(getattr(bank.direct[c].existence, a))
           for c in ("case1", "case2") for k, a in (("ce_ratio", "ce_ratio"), ("neglect_error", "neglect_error"))},
        "direct_uio_shift_tolerance": spec.uio.shift_tolerance,
        "direct_uio_undetectable_case2": len(bank.direct["case2"].existence.undetectable),
        "virtual_uio_exists": [int(f.existence.exists) for f in bank.filters],
        "virtual_uio_undetectable_modes": [len(f.existence.undetectable) for f in bank.filters],
        "gtdf_convergence_margin": [f.convergence_margin for f in bank.filters],
        "gtdf_spectral_radius": filter_radii(bank),
        "gtdf_printed_rho": [f.rho_printed for f in bank.filters],
        "algorithm1_sigma_min_before": [f.space.sigma_min_before for f in bank.filters],
        "algorithm1_sigma_min_after": [f.space.sigma_min_after for f in bank.filters],
        "algorithm1_iterations": [f.space.iterations for f in bank.filters],
        "residual_rank": [int(e.U.shape[1]) for e in bank.estimators],
        **estimator_choice_metrics(bank, spec),
        # the same estimates through the closed loop with the model: equal but for the reduction of the estimators
        "model_closed_loop_consistency_db": float(np.abs(20 * np.log10(
            np.abs(np.einsum("fii->fi", mc.estimate[band])) / np.abs(np.einsum("fii->fi", mm.estimate[band])))).max()),
    }


def estimator_choice_metrics(bank: bk.Bank, spec) -> dict:
    """Which estimator each filter got and why (``detect.estimator.kind``, issue 18): the kinds
    in filter order, the reason per filter (the rule and the existence test (3.30)), lambda_i of
    (3.34) where every virtual-plant UIO exists (else not applicable), and whether R_i of eq.
    4.21 is weighted (1) or the identity (0) per filter."""
    lam = [f.lam for f in bank.filters] if all(f.uio is not None for f in bank.filters) else None
    return {"estimator_rule": spec.estimator.kind,
            "estimator_kind": ", ".join(e.kind for e in bank.estimators),
            "estimator_virtual_uio": [int(e.kind == "virtual_uio") for e in bank.estimators],
            **{f"estimator_reason_{i}": e.reason for i, e in enumerate(bank.estimators, start=1)},
            "virtual_uio_lambda": lam,
            "residual_weighted": [int(w is not None) for w in (bank.weights or [None] * len(bank.filters))]}


def detection_space_curves(bank: bk.Bank, thr: float) -> dict:
    """Fig. 4.5 per filter i: sigma_min of [W_i* N_c] over the iterations of Algorithm 1
    (``history``, iteration 0 = W* = Im E_bar), and the singular values of [W N_c] with W from
    the direct computation (3.18) (``direct``) and from Algorithm 1 (``algorithm1``), relative
    to the largest."""
    out = {}
    for f in bank.filters:
        Eb = np.delete(f.B, f.index, axis=1)
        Wd = direct_space(f.A - f.L @ f.C, Eb, thr)
        out[f.index + 1] = {"history": np.asarray(f.space.history), "direct": stacked_singular_values(Wd, f.C, thr),
                            "algorithm1": stacked_singular_values(f.space.W, f.C, thr)}
    return out


def truth_metrics(rep: FrequencyReport) -> dict:
    """Labelled truth metrics: decoupling and noise blocking (dB, min over the band) on each truth
    plant in closed loop (suffix: the speed of ``truth_<speed>``), and the worst over them."""
    out = {}
    for key, tm in rep.truths.items():
        sfx = key.replace("truth_", "")
        out[f"decoupling_db_min_truth_{sfx}"] = float(bk.residual_separation_db(tm)[rep.band].min())
        out[f"estimate_decoupling_db_min_truth_{sfx}"] = float(bk.estimate_separation_db(tm)[rep.band].min())
        out[f"noise_blocking_db_min_truth_{sfx}"] = float(bk.noise_blocking_db(tm)[rep.band].min())
    if rep.truths:
        out["decoupling_db_min_truth"] = min(v for k, v in out.items() if k.startswith("decoupling_db_min_truth_"))
        out["estimate_decoupling_db_min_truth"] = min(
            v for k, v in out.items() if k.startswith("estimate_decoupling_db_min_truth_"))
    return out


# ------------------------------------------------------------------ thresholds ---------------------
@dataclass
class Thresholds:
    """Detection thresholds eps_i after the recipe's rule (``rule``: ``safety_factor`` or
    ``false_alarm_rate``, :mod:`ambdesign.detect.decision`), the healthy RMS and maximum of each
    norm after the arming time (standstill record), the operating point u0 (V), the residual
    sizes, and per residual the Gumbel fit of the healthy block maxima of the record that set its
    threshold (``fits``; None where the record is too short for the fit and the rule does not
    need it) with the false-alarm rate per hour it predicts for the chosen eps_i
    (``rate_per_hour``, under either rule).  ``speeds_hz``: the speed of each healthy record (0:
    standstill); ``eps_by_speed`` (records x residuals): the threshold each record alone gives;
    ``governing_speed_hz``: per residual, the record whose threshold was taken (the largest)."""

    eps: np.ndarray
    healthy_rms: np.ndarray
    u0: np.ndarray
    sizes: list
    rule: str = "safety_factor"
    healthy_max: np.ndarray | None = None
    fits: list = field(default_factory=list)
    rate_per_hour: np.ndarray | None = None
    speeds_hz: list = field(default_factory=lambda: [0.0])
    eps_by_speed: np.ndarray | None = None
    governing_speed_hz: list = field(default_factory=list)
    record_s: float = float("nan")
    #: the false-alarm (or safety-factor) part of eps before the model-error floor, and the floor
    #: (:class:`~ambdesign.detect.robust.ModelErrorFloor`; None: no floor, ``detect.decision.threshold_floor`` none)
    eps_healthy: np.ndarray | None = None
    floor: object = None
    floor_truth: dict = field(default_factory=dict)  # labelled truth checks of the floor (metric -> per residual)
    #: the notches' bandwidth the records were read with and how it was chosen (:class:`NotchChoice`)
    notch: object = None
    #: the arming time the records were read with and how it was chosen (:class:`ArmChoice`)
    arm: object = None

    def metrics(self) -> dict:
        """The rule, the statistics of its fit and what it chose, per residual (``nan`` where no
        fit was made)."""
        def col(name):
            return [float(getattr(g, name)) if g is not None else float("nan") for g in self.fits]

        g0 = next((g for g in self.fits if g is not None), None)
        return {"threshold_rule": self.rule,
                "threshold_factor_over_max": (self.eps / self.healthy_max).tolist(),
                "threshold_false_alarms_per_hour": self.rate_per_hour.tolist(),
                "threshold_gumbel_loc_sq": col("loc"),
                "threshold_gumbel_scale_sq": col("scale"),
                "threshold_blocks": [g0.n_blocks, g0.block_samples] if g0 else [0, 0],
                "threshold_ml": col("eps_ml"),
                "threshold_confidence": float(g0.confidence) if g0 else float("nan"),
                "threshold_quantile_se_sq": col("quantile_se_sq"),
                "threshold_gumbel_ks_pvalue": col("ks_pvalue"),
                "threshold_block_maxima_lag1_corr": col("lag1_corr"),
                "threshold_effective_blocks": col("n_effective"),
                "threshold_p_block": float(g0.p_block) if g0 else float("nan"),
                "threshold_record_s": float(self.record_s),
                "threshold_record_speeds_hz": [float(x) for x in self.speeds_hz],
                "threshold_governing_speed_hz": [float(x) for x in self.governing_speed_hz],
                "threshold_by_speed": np.asarray(self.eps_by_speed).ravel().tolist(),
                **(self.notch.metrics(self.eps if self.eps_healthy is None else self.eps_healthy) if self.notch else {}),
                **(self.arm.metrics() if self.arm else {}),
                **self.floor_metrics()}

    def floor_metrics(self) -> dict:
        """Which part set each eps_i (``threshold_set_by``, comma-separated in filter order: the
        healthy-record rule or ``frd_leak``),
        both parts, and the floor's figures (:mod:`ambdesign.detect.robust`); the floor keys are
        absent without a floor."""
        healthy = self.eps if self.eps_healthy is None else self.eps_healthy
        out = {"threshold_healthy_part": [float(x) for x in healthy]}
        if self.floor is None:
            return {**out, "threshold_floor": "none", "threshold_set_by": ",".join([self.rule] * len(self.eps))}
        fl = self.floor
        return {**out, "threshold_floor": "frd_leak",
                "threshold_set_by": ",".join("frd_leak" if m > h else self.rule for h, m in zip(healthy, fl.eps)),
                "threshold_model_error_part": [float(x) for x in fl.eps],
                "threshold_isolation_fault_v": fl.fault_v,
                "threshold_cross_leak_frd_per_v": [float(x) for x in fl.leak_per_v],
                "threshold_cross_leak_frd_hz": [float(x) for x in fl.leak_hz],
                "threshold_cross_leak_model_per_v": [float(x) for x in fl.leak_model_per_v],
                "threshold_target_frd_min_per_v": [float(x) for x in fl.target_min_per_v],
                "threshold_detectable_fault_v": [float(e / t) for e, t in zip(self.eps, fl.target_min_per_v)],
                **({} if fl.target_tone_min_per_v is None or np.isnan(fl.target_tone_min_per_v).all() else {
                    "threshold_detectable_tone_v": [float(e / t) if t > 0 else float("inf")
                                                    for e, t in zip(self.eps, fl.target_tone_min_per_v)]}),
                "threshold_leak_band_hz": list(fl.band_hz),
                **{k: [float(x) for x in v] for k, v in self.floor_truth.items()}}


def with_model_error_floor(th: Thresholds, floor, truth_checks: dict | None = None) -> Thresholds:
    """``th`` with eps_i = max(eps_i, floor.eps_i) (:func:`~ambdesign.detect.robust.model_error_floor`;
    ``floor`` None: unchanged), the healthy part kept in ``eps_healthy`` and the false-alarm rate
    the fits predict re-evaluated at the new eps; ``truth_checks`` (metric name -> per residual)
    the floor's labelled truth checks, recorded beside it."""
    if floor is None:
        return th
    eps = np.maximum(th.eps, floor.eps)
    rate = np.array([g.rate_per_hour(e) if g is not None else np.nan for g, e in zip(th.fits, eps)])
    return replace(th, eps=eps, rate_per_hour=rate, eps_healthy=np.asarray(th.eps), floor=floor,
                   floor_truth=dict(truth_checks or {}))


def healthy_speeds(plant, speeds_hz) -> list[float]:
    """The speeds of the healthy records: standstill, and on a bench or FE spindle (``plant`` a
    :class:`Spindle`) every positive speed of ``plant.speeds_hz`` (the operating points the rig
    records; a linear plant file has no rotation)."""
    if not isinstance(plant, Spindle):
        return [0.0]
    return [0.0] + sorted({float(s) for s in speeds_hz if s > 0})


@dataclass
class HealthyRecord:
    """One healthy, noise-only closed-loop record of the bank's residual, before the decision
    reads it: ``r`` (n, m) the stacked projected residuals, ``angle`` and ``speed`` (n,) the
    encoder angle (rad) and speed (Hz) while spinning (None at standstill), ``speed_hz`` the
    record's constant speed, ``u0`` the operating point its inputs were taken about (V)."""

    r: np.ndarray
    angle: np.ndarray | None
    speed: np.ndarray | None
    speed_hz: float
    u0: np.ndarray
    u: np.ndarray | None = None  # the bank's inputs [u - u0, y] (n, 8), for the start-up transients


@dataclass
class HealthyLoop:
    """The closed loop of one healthy record (:func:`healthy_loop`), before the bank reads it:
    the commanded ``u_cmd`` (n, 4) (V) and measured ``y`` (n, 4) (um), the record's constant
    ``speed_hz`` and whether it ran on the bench spindle (``spindle``)."""

    u_cmd: np.ndarray
    y: np.ndarray
    speed_hz: float
    spindle: bool


def healthy_loop(plant, K: ct.StateSpace, dt: float, substeps: int, noise_std_um: float, dec, speed_hz: float,
                 seed: int) -> HealthyLoop:
    """The healthy, noise-only closed loop of :func:`healthy_record` (``plant`` the bench
    :class:`Spindle`, levitated first and, spinning, held at ``speed_hz`` for 0.5 s beforehand; or a
    linear (A, B, C, D) from zero state), ``dec.healthy_duration_s`` long."""
    from ..afc.sim import spinning_state

    n = int(round(dec.healthy_duration_s / dt))
    if not isinstance(plant, Spindle):
        log = run_loop(plant, K, n, dt, 1, noise_std_um, seed)
        return HealthyLoop(log.u_cmd, log.y, float(speed_hz), False)
    x0 = spinning_state(plant, K, dt, substeps, speed_hz, HEALTHY_SETTLE_S) if speed_hz > 0 else \
        ex.levitated_state(plant, K, dt, substeps, HEALTHY_SETTLE_S)
    x0 = {k: v for k, v in x0.items() if k in ("plant", "K")}
    log = run_loop(plant, K, n, dt, substeps, noise_std_um, seed, x0=x0, speed_hz=speed_hz)
    return HealthyLoop(log.u_cmd, log.y, float(speed_hz), True)


def healthy_record_of(bank: bk.Bank, loop: HealthyLoop, u0: np.ndarray | None = None) -> HealthyRecord:
    """The :class:`HealthyRecord` of the bank on the closed loop ``loop`` (:func:`healthy_loop`):
    its inputs taken about ``u0`` (None: on the spindle the record's own mean command, the
    standstill record's operating point; on a linear plant 0)."""
    n, dt = loop.u_cmd.shape[0], bank.dt
    angle = speed = None
    if loop.spindle:
        u0 = loop.u_cmd.mean(axis=0) if u0 is None else u0
        if loop.speed_hz > 0:
            speed = np.full(n, float(loop.speed_hz))
            angle = 2 * np.pi * loop.speed_hz * dt * np.arange(n)
    else:
        u0 = np.zeros(loop.u_cmd.shape[1])
    u = bank_inputs(loop, u0)
    return HealthyRecord(apply(bank.residuals(), u), angle, speed, float(loop.speed_hz), u0, u)


def healthy_record(bank: bk.Bank, plant, K: ct.StateSpace, substeps: int, noise_std_um: float, dec, speed_hz: float,
                   seed: int, u0: np.ndarray | None = None) -> HealthyRecord:
    """One healthy, noise-only closed-loop record (:class:`HealthyRecord`): :func:`healthy_loop`
    read by the bank (:func:`healthy_record_of`).  ``plant`` the bench :class:`Spindle` (nonlinear
    truth, levitated first; spinning: held at ``speed_hz`` for 0.5 s beforehand, as verify's
    constant-speed runs) or a linear (A, B, C, D) (from zero state; u0 = 0).  ``u0`` None: the mean
    command of this record (standstill) is the operating point.  :func:`read_norms` reads it as
    the decision does."""
    return healthy_record_of(bank, healthy_loop(plant, K, bank.dt, substeps, noise_std_um, dec, speed_hz, seed), u0)


def read_norms(rec: HealthyRecord, sizes: list, dec, dt: float) -> np.ndarray:
    """The windowed residual norms (N x residuals) of a healthy record as the decision reads
    them: through the decision's notches and DC tracker (:func:`~ambdesign.detect.notch.evaluate`,
    ``dec.notch_bandwidth_hz`` a number), after the arming time and, spinning,
    :func:`~ambdesign.detect.notch.dc_settling_s` after it, as verify's constant-speed runs."""
    from . import notch

    res = notch.evaluate(rec.r, rec.angle, rec.speed, dec, dt)
    skip = int(round((dec.arm_s + (notch.dc_settling_s(dec) if rec.speed_hz > 0 else 0.0)) / dt))
    norms, _, _ = decisions(res, sizes, np.full(len(sizes), np.inf), dec.window_samples, dt, dec.norm_window_samples)
    return norms[skip:]


def healthy_thresholds(bank: bk.Bank, plant, K: ct.StateSpace, substeps: int, noise_std_um: float, dec,
                       speeds_hz=(0.0,), ramp_hz_per_s: float | None = None, records: list | None = None) -> Thresholds:
    """Thresholds from healthy, noise-only closed-loop records of ``dec.healthy_duration_s``, one
    per speed of :func:`healthy_speeds` (``speeds_hz``: the plant's operating speeds), each
    :func:`healthy_record` (record k with seed ``dec.seed + k``; u0 from the standstill one) read
    by :func:`read_norms` with the notch bandwidth :func:`resolve_notch` gives (the recipe's, or
    with ``notch_bandwidth_hz`` auto the rule's on these records and ``ramp_hz_per_s``), recorded
    in ``Thresholds.notch``.

    ``dec`` is the recipe's decision section.  Rule ``false_alarm_rate``: per record and residual
    the Gumbel bound of :func:`~ambdesign.detect.decision.gumbel_threshold` at
    ``false_alarms_per_hour`` / m (m residuals), confidence ``threshold_confidence``, at least
    ``threshold_min_blocks`` blocks (fewer: :class:`~ambdesign.detect.decision.RecordTooShort`);
    eps_i is the largest over the records, so at each recorded speed the bank's rate is at most
    the target with that confidence.  Rule ``safety_factor``: ``safety_factor`` times the largest
    healthy norm over the records (the fits only report the rate it implies).

    ``records``: those records (:class:`HealthyRecord`, in the order of :func:`healthy_speeds`)
    when the caller has made them (:func:`report_and_thresholds`, in parallel); None makes them here.
    """
    speeds = healthy_speeds(plant, speeds_hz)
    if records is None:
        records, u0 = [], None
        for k, s in enumerate(speeds):
            records.append(healthy_record(bank, plant, K, substeps, noise_std_um, dec, s, dec.seed + k, u0))
            u0 = records[-1].u0
    u0 = records[-1].u0
    sizes = [e.U.shape[1] for e in bank.estimators]

    def eps_of(d, recs):
        return _fit_thresholds([read_norms(r, sizes, d, bank.dt) for r in recs], d, bank.dt).eps

    arm = resolve_arm(records, bank, dec, sizes, eps_of)
    dec = with_values(dec, arm_s=arm.arm_s)
    choice = resolve_notch(records, dec, bank.dt, ramp_hz_per_s, eps_of)
    dec = with_values(dec, notch_bandwidth_hz=choice.bandwidth_hz, notch_dc_bandwidth_hz=choice.dc_bandwidth_hz)
    th = _fit_thresholds([read_norms(r, sizes, dec, bank.dt) for r in records], dec, bank.dt)
    return replace(th, u0=u0, sizes=sizes, speeds_hz=speeds, governing_speed_hz=[speeds[g] for g in th.governing_speed_hz],
                   notch=choice, arm=arm)


def _fit_thresholds(records: list, dec, dt: float) -> Thresholds:
    """The thresholds of :func:`healthy_thresholds` from the records' norms (``governing_speed_hz``
    as record indices, ``u0``, ``sizes`` and ``speeds_hz`` left for the caller)."""
    far = dec.threshold_rule == "false_alarm_rate"
    conf = getattr(dec, "threshold_confidence", 0.5)
    min_blocks = getattr(dec, "threshold_min_blocks", 10)
    block = dec.norm_window_samples + dec.window_samples  # the decision's memory: independent blocks
    m = records[0].shape[1]
    lam = dec.false_alarms_per_hour / m  # Bonferroni: the bank's rate at most the recipe's

    def fit(h, i):
        try:
            return dn.gumbel_threshold(h[:, i], block, dt, lam, conf, min_blocks)
        except dn.RecordTooShort:
            if far:
                raise
            return None

    fits = [[fit(h, i) for i in range(m)] for h in records]
    if far:
        by_speed = np.array([[g.eps for g in row] for row in fits])
    else:
        by_speed = np.array([dec.safety_factor * h.max(axis=0) for h in records])
    gov = by_speed.argmax(axis=0)
    eps = by_speed[gov, np.arange(m)]
    chosen = [fits[gov[i]][i] for i in range(m)]
    rate = np.array([g.rate_per_hour(e) if g is not None else np.nan for g, e in zip(chosen, eps)])
    h0 = records[0]
    return Thresholds(eps, np.sqrt(np.mean(h0**2, axis=0)), None, [], dec.threshold_rule,
                      np.max([h.max(axis=0) for h in records], axis=0), chosen, rate, [], by_speed,
                      [int(g) for g in gov], h0.shape[0] * dt)


# ------------------------------------------------------------------ the notch bandwidth by its rule --
#: B (Hz) where no rule applies: ``notch_bandwidth_hz`` auto without two recorded positive speeds
#: (no lines to read; the notches then act in no record of the stage, only in what is deployed):
#: the former hand-set value (issue 18, fb17fd3), recorded as rule ``no_speed_records``
NOTCH_NO_RECORDS_HZ = 10.0
#: the rule's fixed point: B and the thresholds solved together until B moves by less than this share
NOTCH_RULE_RTOL = 0.01
NOTCH_RULE_MAX_ITER = 10


def with_values(dec, **values):
    """The decision section ``dec`` with ``values`` (``dec`` itself when it already says so)."""
    if all(getattr(dec, k) == v for k, v in values.items()):
        return dec
    return dec.model_copy(update={k: float(v) for k, v in values.items()})


@dataclass
class NotchChoice:
    """How the notch bandwidth B the decision reads the records with was chosen: ``rule``
    (``recipe``: the recipe's number; ``speed_ramp_tracking``: :func:`ambdesign.detect.notch.bandwidth_rule`;
    ``no_speed_records`` or ``no_harmonics``: :data:`NOTCH_NO_RECORDS_HZ`), ``bandwidth_hz`` B, the rule's outcome
    ``choice`` (:class:`~ambdesign.detect.notch.BandwidthChoice` at the thresholds read with the
    fixed point's last-but-one B, within :data:`NOTCH_RULE_RTOL` of the final B; None without the rule; its ``dc_bandwidth_hz`` is the DC tracker's lower bound) and ``trace`` (B
    at each step of the fixed point)."""

    rule: str
    bandwidth_hz: float
    choice: object = None
    trace: list = field(default_factory=list)
    #: the DC tracker's corner f_c the records were read with and how it was chosen (:func:`dc_corner`)
    dc_rule: str = "recipe"
    dc_bandwidth_hz: float = 0.0

    def metrics(self, eps_healthy) -> dict:
        """``notch_bandwidth_rule`` and ``notch_bandwidth_hz``; with the rule, its data (ramp,
        fraction, line slopes per residual, blind band, the DC tracker's lower bound
        ``notch_dc_bandwidth_min_hz``), the fixed point's trace and the share of each threshold's
        false-alarm part the tracking lag takes at the chosen B (``notch_tracking_share``)."""
        fc = float(self.dc_bandwidth_hz)
        out = {"notch_bandwidth_rule": self.rule, "notch_bandwidth_hz": float(self.bandwidth_hz),
               "notch_dc_bandwidth_rule": self.dc_rule, "notch_dc_bandwidth_hz": fc,
               "notch_dc_memory_s": 1 / (2 * np.pi * fc) if fc > 0 else 0.0}
        c = self.choice
        if c is None:
            return out
        from .notch import ramp_lag_norm

        share = [ramp_lag_norm(np.array([s]), c.ramp_hz_per_s, self.bandwidth_hz) / e
                 for s, e in zip(c.line_slope, np.asarray(eps_healthy, float))]
        return {**out, "notch_ramp_hz_per_s": c.ramp_hz_per_s, "notch_tracking_fraction": c.fraction,
                "notch_line_slope_per_hz": [float(x) for x in c.line_slope], "notch_blind_band_hz": self.bandwidth_hz / 2,
                "notch_governing_residual": c.governing[0] + 1, "notch_dc_bandwidth_min_hz": c.dc_bandwidth_hz,
                "notch_dc_slope_per_hz": [float(x) for x in c.dc_slope], "notch_rule_trace_hz": list(self.trace),
                "notch_tracking_share": [float(x) for x in share]}


#: ``notch_dc_bandwidth_rule`` of :func:`dc_corner` when the settling floor sets f_c
DC_FLOOR_RULE = "settling_floor"


def dc_corner(dec, choice=None) -> tuple[str, float]:
    """The DC tracker's corner f_c (Hz) of ``dec.notch_dc_bandwidth_hz`` and the rule that chose it.

    A number is the recipe's (rule ``recipe``).  ``auto``: the narrowest corner meeting both lower bounds,
    f_c = max(f_floor, f_ramp), with f_floor ``dec.notch_dc_bandwidth_floor_hz`` (the settling
    specification: the decision reads 6 / (2 pi f_c) after a start at speed, :func:`~ambdesign.detect.notch.dc_settling_s`)
    and f_ramp = alpha max_i ||d_i'|| / (2 pi kappa eps_i) the ramp rule's (:func:`~ambdesign.detect.notch.bandwidth_rule`,
    ``choice.dc_bandwidth_hz``; none without the rule): rule ``speed_ramp_tracking`` where the ramp's bound is the
    larger, else ``settling_floor``.  The narrowest, since a bias fault at speed stays flagged about 1 / (2 pi f_c)."""
    from . import notch

    fc = dec.notch_dc_bandwidth_hz
    if fc != "auto":
        return "recipe", float(fc)
    floor = float(dec.notch_dc_bandwidth_floor_hz)
    if choice is not None and choice.dc_bandwidth_hz > floor:
        return notch.BANDWIDTH_RULE, float(choice.dc_bandwidth_hz)
    return DC_FLOOR_RULE, floor


def resolve_notch(records: list, dec, dt: float, ramp_hz_per_s: float | None, eps_of) -> NotchChoice:
    """The notch bandwidth B of ``dec.notch_bandwidth_hz`` and the DC tracker's corner f_c of
    ``dec.notch_dc_bandwidth_hz`` (thesis eq. 4.21's residual read through the canceller of
    :mod:`ambdesign.detect.notch`): the recipe's numbers, or for ``auto`` the rule
    speed_ramp_tracking on the healthy ``records`` (:class:`HealthyRecord`, one per recorded
    speed): the lines g_h and DC part d of each raw residual at each positive speed
    (:func:`~ambdesign.detect.notch.line_amplitudes`, after the arming time) and the thresholds'
    false-alarm part eps_i give B = alpha max_i ||g_i'|| / (sqrt(2) pi kappa eps_i)
    (:func:`~ambdesign.detect.notch.bandwidth_rule`, kappa ``notch_tracking_fraction``, alpha
    ``ramp_hz_per_s``) and f_c by :func:`dc_corner`.  eps_i depends on B and f_c (the canceller's
    noise, the settling skipped), so they are solved together: B_0, f_c,0 from the standstill
    record's thresholds (which no notch touches), then (B, f_c)_{k+1} = rule(eps(B_k, f_c,k)) until
    both move by less than :data:`NOTCH_RULE_RTOL` of themselves.  ``eps_of(dec, records)``: the
    thresholds' false-alarm part of ``records`` read with ``dec``."""
    from . import notch

    B = dec.notch_bandwidth_hz
    if B != "auto":
        return NotchChoice("recipe", float(B), None, [], *dc_corner(dec))
    pos = [r for r in records if r.speed_hz > 0]
    for rule_name, lacking in (("no_harmonics", not dec.notch_harmonics), ("no_speed_records", len(pos) < 2)):
        if lacking:  # no ramp data read: f_c the recipe's number or the floor
            return NotchChoice(rule_name, NOTCH_NO_RECORDS_HZ, None, [], *dc_corner(dec))
    skip = int(round(dec.arm_s / dt))
    lines = [notch.line_amplitudes(r.r[skip:], r.angle[skip:], dec.notch_harmonics) for r in pos]

    def rule(eps):
        return notch.bandwidth_rule([r.speed_hz for r in pos], [x[0] for x in lines], [x[1] for x in lines], eps,
                                    ramp_hz_per_s, dt, dec.notch_tracking_fraction)

    c = rule(eps_of(with_values(dec, notch_bandwidth_hz=NOTCH_NO_RECORDS_HZ), [r for r in records if r.speed_hz == 0]
                    or records[:1]))
    trace, dc = [c.bandwidth_hz], [dc_corner(dec, c)]
    for _ in range(NOTCH_RULE_MAX_ITER):
        c = rule(eps_of(with_values(dec, notch_bandwidth_hz=trace[-1], notch_dc_bandwidth_hz=dc[-1][1]), records))
        trace.append(c.bandwidth_hz)
        dc.append(dc_corner(dec, c))
        if all(abs(x[-1] - x[-2]) <= NOTCH_RULE_RTOL * x[-2] for x in (trace, [f for _, f in dc])):
            break
    else:
        raise GateError(f"detect: the notch bandwidth rule ({notch.BANDWIDTH_RULE}) did not converge in "
                        f"{NOTCH_RULE_MAX_ITER} rounds (B = {', '.join(f'{b:.4g}' for b in trace)} Hz, DC tracker "
                        f"{', '.join(f'{f:.4g}' for _, f in dc)} Hz); set detect.decision.notch_bandwidth_hz and "
                        "notch_dc_bandwidth_hz to numbers (Hz) in the recipe")
    return NotchChoice(notch.BANDWIDTH_RULE, trace[-1], c, trace, *dc[-1])


# ------------------------------------------------------------------ figure data --------------------
def residual_curves(bank: bk.Bank, filt, f_hz: np.ndarray, label: str, style: dict | None = None) -> list[tuple]:
    """Fault -> residual of ``filt`` on the design model (u = 0): (label, |.|, style) of the target
    f1 column (2-norm) and of the nuisance f2-f4 block (max singular value)."""
    A, B, C, dt = bank.A, bank.B, bank.C, bank.dt
    R = filt.residual_filter(dt)
    P = bk.freqresp((A, B, C, np.zeros((C.shape[0], B.shape[1]))), f_hz, dt)
    T = bk.freqresp(R, f_hz, dt)[:, :, B.shape[1]:] @ P  # f -> r (u = 0)
    t = np.linalg.norm(T[:, :, 0], axis=1)
    nu = np.linalg.norm(T[:, :, 1:], ord=2, axis=(1, 2))
    return [(f"{label}: target f1", t, style), (f"{label}: nuisance f2-f4", nu, dict(ls="--", **(style or {})))]


def _gtdf_kw(g) -> dict:
    return dict(gamma=g.gamma, Q=g.q, V=g.v, N=g.n, thr=g.algorithm1_threshold, gain_form=g.gain_form)


def algorithm1_curves(bank: bk.Bank, g, f_hz: np.ndarray) -> tuple[list, list]:
    """Fig. 4.6: residual curves of GTDF 1 with W* = Im E_bar (no Algorithm 1 iteration) and of
    the bank's GTDF 1 (after Algorithm 1); ``g`` is the recipe's gtdf section."""
    before = design_gtdf(bank.A, bank.B, bank.C, 0, max_iter=0, **_gtdf_kw(g))
    return residual_curves(bank, before, f_hz, "before"), residual_curves(bank, bank.filters[0], f_hz, "after")


def gamma_curves(bank: bk.Bank, g, f_hz: np.ndarray, multipliers=(1.0, 3.0, 10.0)) -> list[tuple]:
    """Fig. 4.7: residual curves of GTDF 1 designed with gamma x each multiplier (Q fixed); a
    gamma the Riccati equation cannot take is left out."""
    out = []
    for mult in multipliers:
        try:
            gi = design_gtdf(bank.A, bank.B, bank.C, 0, **{**_gtdf_kw(g), "gamma": g.gamma * mult})
        except Exception:  # noqa: BLE001 - a gamma the Riccati cannot take is simply not drawn
            continue
        out += residual_curves(bank, gi, f_hz, f"gamma {g.gamma * mult:.1g}")
    return out


def estimate_curves(maps: bk.Maps) -> list[tuple]:
    """Fig. 4.8: |f_i -> f_hat_i| and the largest nuisance |f_j -> f_hat_i| of each estimator."""
    m = maps.estimate.shape[1]
    cur = [(f"f{i + 1} -> f_hat{i + 1}", np.abs(maps.estimate[:, i, i]), None) for i in range(m)]
    cur += [(f"nuisance -> f_hat{i + 1}", np.abs(np.delete(maps.estimate[:, i, :], i, axis=1)).max(axis=1), dict(ls="--"))
            for i in range(m)]
    return cur


def noise_curves(maps: bk.Maps) -> list[tuple]:
    """Fig. 4.8: sensor noise -> each estimate (row 2-norm)."""
    return [(f"w -> f_hat{i + 1}", np.linalg.norm(maps.noise[:, i, :], axis=1), None) for i in range(maps.noise.shape[1])]


# ------------------------------------------------------------------ the arming time by its rule ------
#: the longest start-up transient the arming rule reads (s), and the starts it takes on the standstill record
ARM_SEARCH_S = 1.0
ARM_STARTS = 8


@dataclass
class ArmChoice:
    """How the decision's arming time was chosen: ``rule`` (``recipe``: the recipe's number;
    ``start_transient``: :func:`resolve_arm`), ``arm_s``; with the rule, ``transient_s`` (n_t dt
    of :func:`~ambdesign.detect.decision.arm_samples`), ``fraction`` kappa, ``peak`` (per residual,
    the transient's largest windowed norm over the starts, as a share of its threshold's
    false-alarm part, which is what it is held against) and ``starts_s`` (the start times read)."""

    rule: str
    arm_s: float
    transient_s: float = float("nan")
    fraction: float = float("nan")
    peak: list = field(default_factory=list)
    starts_s: list = field(default_factory=list)

    def metrics(self) -> dict:
        out = {"decision_arm_rule": self.rule, "decision_arm_s": float(self.arm_s)}
        if self.rule == "recipe":
            return out
        return {**out, "decision_arm_transient_s": self.transient_s, "decision_arm_transient_fraction": self.fraction,
                "decision_arm_transient_peak": [float(x) for x in self.peak],
                "decision_arm_starts_s": [float(x) for x in self.starts_s]}


def start_transients(R: ct.StateSpace, rec: HealthyRecord, starts, length: int, sizes: list, norm_window: int,
                     dt: float) -> np.ndarray:
    """(len(starts), length, residuals): the windowed norm (the decision's norm window, eq. 4.21)
    of the bank's start-up transient at each start t0 of the record: d(k) = r(t0 + k) - r_{t0}(k),
    the residual of the bank running through the record minus that of the bank ``R`` started from
    zero state at t0 on the same inputs: by linearity C A^k x(t0), the free response of the
    designed filters from the running bank's state."""
    out = []
    for t0 in starts:
        d = rec.r[t0:t0 + length] - apply(R, rec.u[t0:t0 + length])
        out.append(decisions(d, sizes, np.full(len(sizes), np.inf), 1, dt, norm_window)[0])
    return np.asarray(out)


def resolve_arm(records: list, bank: bk.Bank, dec, sizes: list, eps_of) -> ArmChoice:
    """The decision's arming time ``dec.arm_s``: the recipe's number, or for ``auto`` the rule
    start_transient: on the standstill healthy record (:class:`HealthyRecord`; a rig's bank starts
    from zero state when the decision is switched on, the rotor levitated), the bank started from
    zero at :data:`ARM_STARTS` times t0 spread over it (:func:`start_transients`, up to
    :data:`ARM_SEARCH_S` each), and the arming time n_arm dt of
    :func:`~ambdesign.detect.decision.arm_samples`: after it every start's transient stays within
    ``arm_transient_fraction`` of each threshold's false-alarm part and alpha remembers none of the
    beta it raised.  The false-alarm part is that of the standstill record read after
    :data:`ARM_SEARCH_S` (no transient in it).  ``eps_of(dec, records)`` as for
    :func:`resolve_notch`."""
    if dec.arm_s != "auto":
        return ArmChoice("recipe", float(dec.arm_s))
    dt = bank.dt
    rec = next(r for r in records if r.speed_hz == 0)
    n = rec.r.shape[0]
    length = min(int(round(ARM_SEARCH_S / dt)), n // 2)
    starts = sorted({int(x) for x in np.linspace(length, n - length, ARM_STARTS)})
    eps = eps_of(with_values(dec, arm_s=length * dt), [rec])
    tr = start_transients(bank.residuals(), rec, starts, length, sizes, dec.norm_window_samples, dt)
    n_t, n_arm = dn.arm_samples(tr, eps, dec.arm_transient_fraction, dec.window_samples)
    return ArmChoice("start_transient", n_arm * dt, n_t * dt, float(dec.arm_transient_fraction),
                     (tr.max(axis=(0, 1)) / eps).tolist(), [t * dt for t in starts])
