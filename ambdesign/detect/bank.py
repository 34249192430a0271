"""The detection-filter bank of thesis ch. 3 on one design model: a GTDF per actuator channel
(Algorithm 1, eqs. 3.19, 3.25, 3.26), the target-fault estimator on each residual
(:mod:`ambdesign.detect.estimator`), the thesis's virtual-plant UIO existence test (3.30), and
the direct UIOs of fault cases 1 and 2 (3.2-3.14, existence 3.9).

Frequency maps for the metrics and figures: open loop on the design model (where the residual
does not depend on u), and in closed loop with a controller K (error convention e = r - y) on
any other plant, for the labelled truth checks.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import control as ct
import numpy as np

from ..lti import freqresp  # noqa: F401 (re-exported for the stage figures)
from ..numerics import is_schur, spectral_radius
from .decision import weight_factor, weight_matrix
from .estimator import FaultEstimator, choose_kind, design_estimator, virtual_uio_estimator
from .gtdf import GTDF, GTDFDesignError, choose_weights, design_gtdf
from .uio import UIO, UIOExistence, design_uio


@dataclass
class DirectUIO:
    channels: list[int]  # 0-based input channels of the fault matrix E = B[:, channels]
    uio: UIO | None
    existence: UIOExistence

    def estimator(self, dt: float) -> ct.StateSpace:
        """[u, y] -> f_hat(t - 1 - shift) (eq. 3.14)."""
        return self.uio.estimator(dt)


@dataclass
class Bank:
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    dt: float
    filters: list[GTDF]
    estimators: list[FaultEstimator]
    direct: dict[str, DirectUIO]
    #: per filter: the decision weighting R_i of eq. 4.21 (p x p) and its factor S_i on Im H_i
    #: (:func:`~ambdesign.detect.decision.weight_factor`); None for R_i = I
    weights: list = None
    factors: list = None
    #: the estimates' lag (samples) and the lags tried by its rule (:func:`choose_delay`)
    delay: int = 0
    delay_trace: list = None
    #: per filter, the weights ``detect.gtdf.weights_rule`` chose (:class:`~ambdesign.detect.gtdf.WeightChoice`),
    #: and the rig data it chose them on (:class:`WeightData`); None where the recipe's weights were used
    weight_choices: list = None
    weight_data: "WeightData" = None

    def residual_generator(self, i: int) -> ct.StateSpace:
        """[u, y] -> S_i U_i^T r_i: the residual in the coordinates of Im H_i, weighted so that its
        Euclidean norm is ||r_i||_{R_i} of eq. 4.21 (S_i = I, nothing applied, for R_i = I)."""
        R = self.filters[i].residual_filter(self.dt)
        U = self.estimators[i].U
        S = self.factors[i] if self.factors else None
        W = U.T if S is None else S @ U.T
        return ct.ss(R.A, R.B, W @ R.C, W @ R.D, self.dt)

    def residuals(self) -> ct.StateSpace:
        return parallel([self.residual_generator(i) for i in range(len(self.filters))])

    def estimates(self) -> ct.StateSpace:
        """[u, y] -> [f_hat_1(t - d), ..., f_hat_m(t - d)]."""
        return parallel([e.sys for e in self.estimators])


@dataclass
class WeightData:
    """The rig-visible data of ``detect.gtdf.weights_rule`` model_decoupling
    (:func:`~ambdesign.detect.gtdf.choose_weights`): the sensor-noise variance ``V`` (um^2) and where
    it came from (``v_source``, with the per-channel estimate ``sigma_um``), the physical nuisance
    weight ``N_phys`` = 2 / a^2 of the isolation fault a (V), and the decoupling sources; with
    ``noise`` (the sensor-noise path of the closed loop on the identified model,
    :func:`~ambdesign.detect.robust.noise_loop`) the rule scores the smallest detectable fault
    instead of the decoupling (:func:`~ambdesign.detect.gtdf.choose_weights`)."""

    V: float
    v_source: str
    sigma_um: np.ndarray
    N_phys: float
    sources: list
    noise: object = None

    @property
    def fault_v(self) -> float:
        """The isolation fault a (V) of N_phys = 2 / a^2."""
        return float(np.sqrt(2.0 / self.N_phys))


def parallel(systems: list[ct.StateSpace]) -> ct.StateSpace:
    """Systems that read the same input, outputs stacked (block-diagonal A)."""
    import scipy.linalg as sla

    A = sla.block_diag(*[np.asarray(s.A) for s in systems])
    B = np.vstack([np.asarray(s.B) for s in systems])
    C = sla.block_diag(*[np.asarray(s.C) for s in systems])
    D = np.vstack([np.asarray(s.D) for s in systems])
    return ct.ss(A, B, C, D, systems[0].dt)


def design_bank(A, B, C, dt: float, spec, rig: WeightData | None = None) -> Bank:
    """``spec`` is a :class:`ambdesign.recipe.DetectSpec`.  Each filter's weights: with
    ``spec.gtdf.weights_rule`` model_decoupling and the rig data ``rig``, those
    :func:`~ambdesign.detect.gtdf.choose_weights` chooses; otherwise (``fixed``, or no ``rig``: a
    bank on a bare model) the recipe's gamma, q, v, n with ``q_rule``.  Each filter's estimator is the one
    ``spec.estimator.kind`` chooses (:func:`~ambdesign.detect.estimator.choose_kind`: the
    virtual-plant UIO of (3.27-3.34) or the H2 fixed-lag estimator), recorded with its reason;
    each residual is weighted by the R_i of ``spec.decision`` (eq. 4.21)."""
    g, e, u = spec.gtdf, spec.estimator, spec.uio
    m, p = B.shape[1], C.shape[0]
    filters, choices = [], None
    by_rule = rig is not None and g.weights_rule == "model_decoupling"
    kw = dict(thr=g.algorithm1_threshold, uio_q=u.lqr_q, uio_r=u.lqr_r, gain_form=g.gain_form)
    dec = spec.decision
    weights = [weight_matrix(dec.residual_weight_by_filter.get(i + 1, dec.residual_weight), p) for i in range(m)]
    chosen = _weights_by_rule(A, B, C, dt, g, rig, weights, kw) if by_rule else None
    for i in range(m):
        if by_rule:
            f, ch = chosen[i]
            choices = (choices or []) + [ch]
        else:
            f = design_gtdf(A, B, C, i, gamma=g.gamma, Q=g.q, V=g.v, N=g.n, q_rule=g.q_rule, **kw)
        if not is_schur(f.A - f.L @ f.C):
            raise GTDFDesignError(
                f"GTDF {i + 1}: A - L C is unstable (spectral radius {spectral_radius(f.A - f.L @ f.C):.6f}, {g.gain_form} "
                f"gain (3.26) at q = {f.q:g}, q_rule {g.q_rule}): set detect.gtdf.q_rule to largest_stable, or lower "
                f"detect.gtdf.q (only q / gamma matters; the game gain over-corrects as q approaches gamma / v)")
        filters.append(f)
    delay, ests, trace = choose_delay(filters, dt, e)
    factors = [weight_factor(est.U, R) for est, R in zip(ests, weights)]
    direct = {}
    for name, ch in (("case1", [c - 1 for c in u.case1_channels]), ("case2", list(range(m)))):
        uio, ex = design_uio(A, B, C, B[:, ch], q=u.lqr_q, r=u.lqr_r, tol=u.existence_tolerance,
                             shift_tol=u.shift_tolerance)
        direct[name] = DirectUIO(ch, uio, ex)
    return Bank(np.asarray(A), np.asarray(B), np.asarray(C), dt, filters, ests, direct, weights, factors, delay, trace,
                choices, rig if by_rule else None)


def _weights_by_rule(A, B, C, dt: float, g, rig: WeightData, weights: list, kw: dict) -> list:
    """(GTDF, WeightChoice) of :func:`~ambdesign.detect.gtdf.choose_weights` for each filter i (its
    residual weight R_i ``weights[i]`` in the noise loop), in filter order.  The filters' choices are
    independent, so they run as tasks of :func:`ambdesign.runtime.run_independent` (forked workers,
    or one after the other in this process), each computing exactly what it computes alone; a task
    returns its exception instead of raising it, and the first filter's (in filter order) is raised
    here, as the loop over the filters raised it (issue 19: the four choices were 1.2 CPU-s one
    after the other on the default recipe, 0.27-0.32 s each)."""
    from ..runtime import run_independent

    g = g.model_copy()  # a plain copy of the section crosses to the workers (a view of the recipe does not pickle)
    out = run_independent([(_choose_one, (A, B, C, dt, i, g, rig, weights[i], kw)) for i in range(len(weights))])
    for r in out:
        if isinstance(r, Exception):
            raise r
    return out


def _choose_one(A, B, C, dt: float, i: int, g, rig: WeightData, weight, kw: dict):
    """Filter i's :func:`~ambdesign.detect.gtdf.choose_weights` (the recipe's ``detect.gtdf`` section
    ``g``, the rig data ``rig``), or the exception it raised."""
    noise = None if rig.noise is None else replace(rig.noise, weight=weight)
    try:
        return choose_weights(A, B, C, dt, i, rig.sources, gamma=g.gamma, V=rig.V, N_phys=rig.N_phys,
                              n_decades=g.n_decades, rho_max=g.rho_max, rho_halvings=g.rho_halvings,
                              tol_db=g.decoupling_tolerance_db, noise=noise,
                              fault_v=rig.fault_v if noise is not None else None, **kw)
    except Exception as exc:  # noqa: BLE001 - raised by the caller, in filter order
        return exc


def _estimator_kw(e) -> dict:
    return dict(bandwidth_hz=e.bandwidth_hz, rho_n=e.nuisance_ratio, rho_w=e.noise_weight_um / e.fault_rms_v)


def estimators_at(filters: list[GTDF], dt: float, e, delay: int, smoothers: list | None = None) -> list[FaultEstimator]:
    """Each filter's target-fault estimator at the lag ``delay`` (the kind ``e.kind`` chooses,
    :func:`~ambdesign.detect.estimator.choose_kind`, with its reason); ``e`` the recipe's
    ``detect.estimator``; ``smoothers`` the filters' :func:`~ambdesign.detect.estimator.filter_smoother`
    where already computed (None: computed here)."""
    kw = dict(delay=delay, **_estimator_kw(e), reduce_tol=e.reduce_tolerance)
    ests = []
    for i, f in enumerate(filters):
        kind, why = choose_kind(f, e.kind, delay)
        if kind == "virtual_uio":
            ests.append(virtual_uio_estimator(f, dt, reason=why, **kw))
        else:
            ests.append(design_estimator(f, dt, smoother=smoothers[i] if smoothers else None, **kw))
            ests[-1].reason = why
    return ests


#: Longest lag the ``converged`` rule may choose (samples; the recipe's bound on delay_samples).
MAX_DELAY = 400


def choose_delay(filters: list[GTDF], dt: float, e) -> tuple[int, list[FaultEstimator], list]:
    """The estimates' lag d and the estimators at it (thesis ch. 3.3: more lag, a more accurate
    fixed-lag estimate, down to a floor set by the noise and the nuisance).

    ``e.delay_rule`` ``fixed``: d = ``e.delay_samples``.  ``converged``: starting at
    ``delay_samples``, double d until every estimator's normalised H2 error (the steady error
    variance over the fault variance on the design model, :func:`~ambdesign.detect.estimator.error_variance`)
    at d is within ``delay_tolerance`` (relative) of its value at 2 d: the smallest lag past which
    waiting longer no longer buys accuracy, from the model alone.  Stops at :data:`MAX_DELAY`.

    The H2 fixed-lag estimators' errors at every lag come from one Kalman filter per filter in
    closed form (:func:`~ambdesign.detect.estimator.fixed_lag_smoother`, the same numbers as
    the estimator built at each lag), so only the chosen lag's estimators are built (a
    virtual-plant UIO is still built at each lag tried, to rate it).

    Returns
    -------
    delay : int
    estimators : list of FaultEstimator
        At ``delay``.
    trace : list of [d, worst ratio h2(d) / h2(2 d) - 1]
        One row per lag tried (empty for ``fixed``).
    """
    from .estimator import filter_smoother

    d = int(e.delay_samples)
    trace = []
    if getattr(e, "delay_rule", "fixed") == "fixed":
        return d, estimators_at(filters, dt, e, d), trace
    top = d
    while 2 * top <= MAX_DELAY and top > 0:
        top *= 2
    smoothers = [filter_smoother(f, dt, lags=top, **_estimator_kw(e)) for f in filters]

    def errors(lag):
        out = []
        for f, sm in zip(filters, smoothers):
            if choose_kind(f, e.kind, lag)[0] == "virtual_uio":
                out.append(estimators_at([f], dt, e, lag)[0].h2_error)
            else:
                out.append(sm.error(lag))
        return out

    now = errors(d)
    while 2 * d <= MAX_DELAY and d > 0:
        nxt = errors(2 * d)
        gain = max(a / b - 1.0 for a, b in zip(now, nxt))
        trace.append([d, float(gain)])
        if gain <= e.delay_tolerance:
            break
        d, now = 2 * d, nxt
    return d, estimators_at(filters, dt, e, d, smoothers), trace


# ------------------------------------------------------------------ frequency maps --------------
@dataclass
class Maps:
    """Per frequency: fault -> residual of each filter (list of (k_i x m)), fault -> estimates
    (m x m, row = estimator), sensor noise -> estimates (m x p)."""

    f_hz: np.ndarray
    residual: list[np.ndarray]
    estimate: np.ndarray
    noise: np.ndarray


def open_loop_maps(bank: Bank, f_hz: np.ndarray) -> Maps:
    """On the design model itself (the residual is independent of u there): y = P f + w, u = 0."""
    p = bank.C.shape[0]
    P = freqresp((bank.A, bank.B, bank.C, np.zeros((p, bank.B.shape[1]))), f_hz, bank.dt)
    return _maps(bank, f_hz, P, None)


def closed_loop_maps(bank: Bank, plant, K, f_hz: np.ndarray) -> Maps:
    """Filters running on ``plant`` (A, B, C, D) in closed loop with K (u = -K y_meas): fault at
    the plant input, noise at the sensor."""
    P = freqresp(plant, f_hz, bank.dt)
    Kd = freqresp(K, f_hz, bank.dt)
    return _maps(bank, f_hz, P, Kd)


def _loop(P, Kd, nf: int, m: int, p: int):
    """(Uf, Yf, Uw, Yw): the plant input and output per volt of actuator fault (f) and per unit of
    sensor noise (w), on the plant response ``P`` (nf, p, m) closed with ``Kd`` (nf, m, p),
    u = -K y; ``Kd`` None: open loop."""
    if Kd is None:
        return np.zeros((nf, m, m)), P, np.zeros((nf, m, p)), np.broadcast_to(np.eye(p), (nf, p, p))
    S = np.linalg.inv(np.eye(p)[None] + P @ Kd)
    Yf = S @ P
    return -Kd @ Yf, Yf, -Kd @ S, S


def residual_maps(bank: Bank, f_hz, P, Kd) -> list:
    """The residuals' responses to the actuator faults, [i] (nf, q_i, m): residual generator i on
    the loop of :func:`_loop` (``P``, ``Kd`` as there)."""
    m, p = bank.B.shape[1], bank.C.shape[0]
    Uf, Yf, _, _ = _loop(P, Kd, len(f_hz), m, p)
    return [_residual(bank, i, f_hz, Uf, Yf) for i in range(len(bank.filters))]


def _residual(bank: Bank, i: int, f_hz, Uf, Yf):
    R = freqresp(bank.residual_generator(i), f_hz, bank.dt)
    m = Uf.shape[2]
    return R[:, :, :m] @ Uf + R[:, :, m:] @ Yf


def estimates_response(bank: Bank, f_hz) -> np.ndarray:
    """:func:`~ambdesign.lti.freqresp` of ``bank.estimates()`` on ``f_hz``, (nf, m, m + p), computed once
    per bank and grid and kept on the bank (it depends on neither the plant nor K: the frequency
    report's open-loop map and its closed-loop maps on the model and each truth plant read the
    same array).  The estimates are the parallel of the fixed-lag estimators (order 49 each at the
    bench's lag 40, 196 states), one dense solve per frequency: 0.96 s CPU per grid of 500 (issue
    19, chain60), paid once instead of four times; the same bits as computed each time."""
    f = np.asarray(f_hz, float)
    cache = bank.__dict__.setdefault("_estimates_response", {})
    key = (f.shape, f.tobytes())
    if key not in cache:
        cache[key] = freqresp(bank.estimates(), f, bank.dt)
    return cache[key]


def _maps(bank: Bank, f_hz, P, Kd) -> Maps:
    m, p = bank.B.shape[1], bank.C.shape[0]
    Uf, Yf, Uw, Yw = _loop(P, Kd, len(f_hz), m, p)
    res = [_residual(bank, i, f_hz, Uf, Yf) for i in range(m)]
    E = estimates_response(bank, f_hz)
    est = E[:, :, :m] @ Uf + E[:, :, m:] @ Yf
    noise = E[:, :, :m] @ Uw + E[:, :, m:] @ Yw
    return Maps(np.asarray(f_hz), res, est, noise)


def residual_separation_db(maps: Maps) -> np.ndarray:
    """(nf x m): target-to-worst-nuisance gain ratio of each residual, dB."""
    out = []
    for i, R in enumerate(maps.residual):
        t = np.linalg.norm(R[:, :, i], axis=1)
        nu = np.linalg.norm(np.delete(R, i, axis=2), ord=2, axis=(1, 2))
        out.append(20 * np.log10(t / np.maximum(nu, 1e-300)))
    return np.array(out).T


def estimate_separation_db(maps: Maps) -> np.ndarray:
    """(nf x m): |f_i -> f_hat_i| over the largest |f_j -> f_hat_i|, j != i, dB."""
    E = maps.estimate
    m = E.shape[1]
    out = []
    for i in range(m):
        t = np.abs(E[:, i, i])
        nu = np.abs(np.delete(E[:, i, :], i, axis=1)).max(axis=1)
        out.append(20 * np.log10(t / np.maximum(nu, 1e-300)))
    return np.array(out).T


def noise_blocking_db(maps: Maps) -> np.ndarray:
    """(nf x m): target gain (V/V) over the noise gain (row 2-norm, V/um), dB re 1 um/V."""
    t = np.abs(np.einsum("fii->fi", maps.estimate))
    w = np.linalg.norm(maps.noise, axis=2)
    return 20 * np.log10(t / np.maximum(w, 1e-300))


def bandwidth_hz(maps: Maps) -> np.ndarray:
    """-3 dB frequency of each |f_i -> f_hat_i| (relative to its low-frequency gain)."""
    t = np.abs(np.einsum("fii->fi", maps.estimate))
    out = []
    for i in range(t.shape[1]):
        below = np.nonzero(t[:, i] < t[0, i] / np.sqrt(2))[0]
        out.append(float(maps.f_hz[below[0]]) if len(below) else float(maps.f_hz[-1]))
    return np.array(out)
