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
                          noise_std_um: float, dec, speeds_hz=(0.0,)) -> tuple[FrequencyReport, "Thresholds"]:
    """(:func:`frequency_report`, :func:`healthy_thresholds`) of the bank: independent of each
    other (the maps are frequency responses of the bank with the models, the thresholds come
    from a simulated healthy record), so they run as two tasks of
    :func:`ambdesign.runtime.run_independent` (two forked workers, or one after the other in this
    process); each computes exactly what it computes alone.  Measured on the default recipe
    (issue 19): 1.3 s and 1.1 s CPU, one after the other before."""
    from ..runtime import run_independent

    dec = dec.model_copy()  # a plain copy of the section crosses to the worker (a view of the recipe does not pickle)
    rep, th = run_independent([(frequency_report, (bank, model, K, truths, band_hz)),
                               (healthy_thresholds, (bank, plant, K, substeps, noise_std_um, dec, speeds_hz))])
    return rep, th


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


def healthy_record(bank: bk.Bank, plant, K: ct.StateSpace, substeps: int, noise_std_um: float, dec, speed_hz: float,
                   seed: int, u0: np.ndarray | None = None):
    """One healthy, noise-only closed-loop record as the decision reads it: (norms after the
    arming time (N x m), u0).  ``plant`` the bench :class:`Spindle` (nonlinear truth, levitated
    first; spinning: held at ``speed_hz`` for 0.5 s beforehand, the residual read through the
    decision's notches and DC tracker, read :func:`~ambdesign.detect.notch.dc_settling_s` after
    the arming time, as verify's constant-speed runs) or a linear (A, B, C, D) (from zero state;
    u0 = 0).
    ``u0`` None: the mean command of this record (standstill) is the operating point."""
    from ..afc.sim import spinning_state
    from . import notch

    dt = bank.dt
    n = int(round(dec.healthy_duration_s / dt))
    angle = speed = None
    if isinstance(plant, Spindle):
        x0 = spinning_state(plant, K, dt, substeps, speed_hz, HEALTHY_SETTLE_S) if speed_hz > 0 else \
            ex.levitated_state(plant, K, dt, substeps, HEALTHY_SETTLE_S)
        x0 = {k: v for k, v in x0.items() if k in ("plant", "K")}
        log = run_loop(plant, K, n, dt, substeps, noise_std_um, seed, x0=x0, speed_hz=speed_hz)
        u0 = log.u_cmd.mean(axis=0) if u0 is None else u0
        if speed_hz > 0:
            speed = np.full(n, float(speed_hz))
            angle = 2 * np.pi * speed_hz * dt * np.arange(n)
    else:
        log = run_loop(plant, K, n, dt, 1, noise_std_um, seed)
        u0 = np.zeros(plant[1].shape[1])
    res = notch.evaluate(apply(bank.residuals(), bank_inputs(log, u0)), angle, speed, dec, dt)
    sizes = [e.U.shape[1] for e in bank.estimators]
    skip = int(round((dec.arm_s + (notch.dc_settling_s(dec) if speed_hz > 0 else 0.0)) / dt))
    norms, _, _ = decisions(res, sizes, np.full(len(sizes), np.inf), dec.window_samples, dt, dec.norm_window_samples)
    return norms[skip:], u0


def healthy_thresholds(bank: bk.Bank, plant, K: ct.StateSpace, substeps: int, noise_std_um: float, dec,
                       speeds_hz=(0.0,)) -> Thresholds:
    """Thresholds from healthy, noise-only closed-loop records of ``dec.healthy_duration_s``, one
    per speed of :func:`healthy_speeds` (``speeds_hz``: the plant's operating speeds), each
    :func:`healthy_record` (record k with seed ``dec.seed + k``; u0 from the standstill one).

    ``dec`` is the recipe's decision section.  Rule ``false_alarm_rate``: per record and residual
    the Gumbel bound of :func:`~ambdesign.detect.decision.gumbel_threshold` at
    ``false_alarms_per_hour`` / m (m residuals), confidence ``threshold_confidence``, at least
    ``threshold_min_blocks`` blocks (fewer: :class:`~ambdesign.detect.decision.RecordTooShort`);
    eps_i is the largest over the records, so at each recorded speed the bank's rate is at most
    the target with that confidence.  Rule ``safety_factor``: ``safety_factor`` times the largest
    healthy norm over the records (the fits only report the rate it implies).
    """
    dt = bank.dt
    far = dec.threshold_rule == "false_alarm_rate"
    conf = getattr(dec, "threshold_confidence", 0.5)
    min_blocks = getattr(dec, "threshold_min_blocks", 10)
    speeds = healthy_speeds(plant, speeds_hz)
    block = dec.norm_window_samples + dec.window_samples  # the decision's memory: independent blocks
    records, u0 = [], None
    for k, s in enumerate(speeds):
        h, u0 = healthy_record(bank, plant, K, substeps, noise_std_um, dec, s, dec.seed + k, u0)
        records.append(h)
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
    return Thresholds(eps, np.sqrt(np.mean(h0**2, axis=0)), u0, [e.U.shape[1] for e in bank.estimators], dec.threshold_rule,
                      np.max([h.max(axis=0) for h in records], axis=0), chosen, rate, speeds, by_speed,
                      [speeds[g] for g in gov], h0.shape[0] * dt)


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
