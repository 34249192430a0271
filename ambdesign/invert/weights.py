"""The DOBC estimator weights chosen by a rule on rig-visible data (issue 14, thesis ch. 4.3-4.4).

``invert.dobc.weights: auto`` replaces the bench-chosen constants of the estimator weights (the
resonant peak height, the order and corner of W_u for ``weighting: tones``; the level of m(z) and
the order of the shelf w(z) for ``weighting: broadband``) by the **strongest setting of a small
ordered family whose frozen-alpha gate passes on what a rig gives**:

(a) the identified model,
(b) the model identified at speed (where the plant stage recorded one),
(c) an uncertainty set derived from the sweep FRD's residual against the model.

The family (:func:`family`) is ordered from strongest to weakest: the peak first (what the user
gets: the rejection, eq. 4.17), from the largest of ``auto_peaks`` down; for each peak the effort
weight from the least to the most penalising (W_u order 1 before 2, its corner from the highest
to the lowest fraction of the first flexible mode; broadband: the shelf w(z) of the lowest order
first).  The first candidate that passes every check is chosen; each refused candidate is
recorded with the check that refused it and its number.

The uncertainty set (c) is additive, unstructured and stable: P_true = P + Delta with Delta
stable and sigma_max(Delta(e^{j w dt})) <= delta(f), delta the FRD residual's per-frequency
largest singular value sigma_max(P_frd(f) - P(f)), interpolated log-log between the sweep's
frequencies and held at its end values outside them (the rig has not measured there; the
sweep's top end is the best it knows).  By the small-gain theorem the loop u = -C_alpha y
(C_alpha = (I + diag(alpha) Q R_u)^-1 (K + diag(alpha) Q R_y), the LQGi K plus the DOBC frozen at
alpha; the same loop as :func:`ambdesign.invert.dobc.closed_loop_poles`) stays stable for every
such Delta iff the nominal loop (check a) is stable and

    max_f sigma_max(C_alpha (I + P C_alpha)^-1)(f) delta(f) < 1,

the index :func:`small_gain_index` (for complex unstructured Delta the condition is also
necessary).  Additive rather than multiplicative (P_true = (I + Delta) P): the residual is what
the sweep measures, without inverting P, which is ill conditioned at the transmission zeros of
the non-collocated sensors.  When the LQGi alone (alpha = 0) already fails the test, the set says
nothing about the DOBC; the rule then asks the DOBC not to raise the index above the LQGi's own
(``robust_rule`` "no_worse_than_lqgi", recorded).

Nothing here reads the truth plant.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..lti import freqresp
from . import dobc as db


@dataclass(frozen=True)
class Candidate:
    """One setting of the estimator weights.

    Attributes
    ----------
    peak : float
        tones: height of the resonant peaks of W at the tones; broadband: the in-band level of m(z).
    order : int
        tones: order of W_u; broadband: order of the shelf w(z).
    fu_hz : float or None
        tones: corner of W_u (Hz) (``fu_fraction`` times the first flexible mode); broadband: None.
    fu_fraction : float or None
        The corner as a fraction of the first flexible mode (tones).
    """

    peak: float
    order: int
    fu_hz: float | None = None
    fu_fraction: float | None = None

    def label(self) -> str:
        s = f"peak {self.peak:g}, order {self.order}"
        return s + (f", corner {self.fu_hz:.1f} Hz ({self.fu_fraction:g} f1)" if self.fu_hz is not None else "")


@dataclass
class Trial:
    """The verdict on one candidate: ``check`` is the first check that refused it ("synthesis",
    "model", "model_at_speed", "uncertainty") or "" when it passed; ``value`` that check's
    number (spectral radius, or small-gain index), ``reason`` a sentence."""

    candidate: Candidate
    check: str
    value: float
    reason: str
    rho: dict = field(default_factory=dict)
    small_gain: float = float("nan")

    @property
    def passed(self) -> bool:
        return self.check == ""


@dataclass
class WeightChoice:
    """The rule's outcome: the chosen candidate (None: every one refused), its design, and the trials."""

    rule: str
    flexible_hz: float
    robust_rule: str
    lqgi_small_gain: float
    trials: list
    chosen: Candidate | None = None
    design: object = None
    weights: tuple | None = None  # (W, W_u, BroadbandRule or None) of the chosen candidate
    refusal: str = ""  # when every candidate is refused: the stage's reason and what to change

    def metrics(self) -> dict:
        """The artefact's record: rule name, chosen values, and per candidate why it was refused."""
        out = {"dobc_weights_rule": self.rule, "dobc_weights_flexible_hz": self.flexible_hz,
               "dobc_weights_robust_rule": self.robust_rule, "dobc_weights_lqgi_small_gain": self.lqgi_small_gain,
               "dobc_weights_candidates_tried": len(self.trials),
               "dobc_weights_refused": "; ".join(f"{t.candidate.label()}: {t.reason}" for t in self.trials
                                                 if not t.passed) or "none"}
        if self.chosen is not None:
            c, t = self.chosen, self.trials[-1]
            out.update(dobc_weights_peak=c.peak, dobc_weights_order=c.order, dobc_weights_small_gain=t.small_gain)
            if c.fu_hz is not None:
                out.update(dobc_weights_fu_hz=c.fu_hz, dobc_weights_fu_fraction=c.fu_fraction)
        return out


# ------------------------------------------------------------------ the uncertainty set (c) ---
@dataclass
class UncertaintySet:
    """Additive uncertainty bound delta(f) on a grid (see the module docstring).

    Attributes
    ----------
    f_hz, bound : (F,) arrays
        The check's grid (Hz) and delta there (plant units, um/V).
    f_measured, residual : (M,) arrays
        The sweep's frequencies and sigma_max(P_frd - P) there.
    """

    f_hz: np.ndarray
    bound: np.ndarray
    f_measured: np.ndarray
    residual: np.ndarray


def uncertainty_set(model, frd_f_hz, frd_P, dt: float, n_grid: int = 1200) -> UncertaintySet:
    """delta(f) = sigma_max(P_frd(f) - P(f)) of the model (A, B, C, D) against the sweep FRD
    (frequencies ``frd_f_hz`` (M,), responses ``frd_P`` (M, p, m)), interpolated log-log onto
    ``n_grid`` log-spaced frequencies from the sweep's lowest frequency to 0.999 Nyquist (held at
    its end values outside the sweep)."""
    f = np.asarray(frd_f_hz, float)
    Pm = freqresp(tuple(np.asarray(x, float) for x in model), f, dt)
    res = np.linalg.norm(np.asarray(frd_P) - Pm, ord=2, axis=(1, 2))
    grid = np.unique(np.concatenate([np.geomspace(f.min(), 0.5 / dt * 0.999, n_grid), f]))
    bound = np.exp(np.interp(np.log(grid), np.log(f), np.log(np.maximum(res, 1e-300))))
    return UncertaintySet(grid, bound, f, res)


def small_gain_index(model, K, dobc, alphas, unc: UncertaintySet, loop: tuple | None = None) -> tuple[float, float]:
    """max over the frozen activations ``alphas`` and the grid of sigma_max(C_alpha (I + P
    C_alpha)^-1) delta (the small-gain theorem for additive uncertainty, not a thesis equation: the
    test of the module docstring, beside the frozen-alpha gate of ch. 4; < 1: every plant of the set
    is stabilised, given the nominal loop is).  ``dobc`` None: the LQGi alone.  Returns (index,
    frequency (Hz) where it peaks).  ``loop``: (P, K) on the grid, as :func:`loop_on_grid` gives
    them (computed here when None; the rule evaluates them once for all its candidates)."""
    f, dt = unc.f_hz, K.dt
    P, Kf = loop_on_grid(model, K, unc) if loop is None else loop
    I = np.eye(P.shape[2])
    H = freqresp(dobc.estimator(), f, dt) if dobc is not None else None
    m = P.shape[2]
    worst, at = -np.inf, float("nan")
    for al in ([np.zeros(m)] if dobc is None else alphas):
        if H is None:
            Ce = Kf
        else:
            Al = np.diag(np.asarray(al, float))
            Ce = np.linalg.solve(I + Al @ H[:, :, :m], Kf + Al @ H[:, :, m:])
        M = Ce @ np.linalg.inv(np.eye(P.shape[1]) + P @ Ce)
        s = np.linalg.norm(M, ord=2, axis=(1, 2)) * unc.bound
        k = int(np.argmax(s))
        if s[k] > worst:
            worst, at = float(s[k]), float(f[k])
    return worst, at


def loop_on_grid(model, K, unc: UncertaintySet) -> tuple[np.ndarray, np.ndarray]:
    """(P, K) of the model (A, B, C, D) and the LQGi on the uncertainty set's grid, (F, n, n) each."""
    return freqresp(tuple(np.asarray(x, float) for x in model), unc.f_hz, K.dt), freqresp(K, unc.f_hz, K.dt)


# ------------------------------------------------------------------------------ the family ---
def first_flexible_hz(models, dt: float) -> float:
    """The lowest first flexible mode (Hz) of the rig-visible models (the model and the model at
    speed, where the gyroscopic split moves it down): :func:`ambdesign.invert.dobc.first_flexible_hz`."""
    return float(min(db.first_flexible_hz(np.asarray(M[0], float), dt) for M in models))


def family(spec, f1_hz: float) -> list[Candidate]:
    """The ordered candidates, strongest first (see the module docstring), for the recipe's
    ``invert.dobc`` section ``spec`` and the first flexible mode ``f1_hz`` (Hz)."""
    peaks = sorted(spec.auto_peaks, reverse=True)
    if spec.weighting == "tones":
        return [Candidate(float(p), int(o), float(fr * f1_hz), float(fr))
                for p in peaks for o in sorted(spec.auto_wu_orders)
                for fr in sorted(spec.auto_fu_fractions, reverse=True)]
    return [Candidate(float(p), int(o)) for p in peaks for o in sorted(spec.auto_highpass_orders)]


def candidate_weights(spec, c: Candidate, dt: float, top_hz: float):
    """(W, W_u, rule) of candidate ``c``: the ``tones`` weights of :func:`ambdesign.invert.dobc.weights`
    with its peak, W_u order and corner (zeta, wu, wu_ratio from the recipe), or the ``broadband``
    ones with its level and shelf order (band, droop, start factor from the recipe; the shelf's top
    at ``top_hz``)."""
    if spec.weighting == "tones":
        W, Wu = db.weights(spec.tones_hz, c.peak, spec.zeta, spec.wu, c.fu_hz, spec.wu_ratio, dt, order=c.order)
        return W, Wu, None
    top = spec.highpass_top_hz if spec.highpass_top_hz is not None else top_hz
    rule = db.broadband_rule(spec.band_hz, spec.lowpass_droop_db, spec.lowpass_order, spec.highpass_start_factor,
                             c.order, top)
    return (*db.broadband_weights(rule, c.peak, spec.wu, dt), rule)


def choose(spec, plants: dict, K, frd, dt: float, design: Callable, alphas, log=lambda s: None) -> WeightChoice:
    """The rule: the strongest candidate of :func:`family` whose frozen-alpha gate passes.

    Parameters
    ----------
    spec : DOBCSpec
        The recipe's ``invert.dobc`` (``auto_*`` keys give the family).
    plants : dict
        Rig-visible plants name -> (A, B, C, D): ``"model"`` (required) and ``"model_at_speed"``
        (optional).  Never the truth.
    K : control.StateSpace
        The LQGi (e = -y -> u).
    frd : (f_hz, P)
        The sweep FRD: frequencies (M,) and responses (M, 4, 4).
    design : callable
        (W, W_u) -> DOBC: the synthesis of the recipe's estimator (q0 or bank, hinf or h2).  A
        ``ValueError`` (no admissible gamma, unstable H2 estimator) refuses the candidate.
    alphas : list of arrays
        The frozen activations of the stage's gate (:func:`ambdesign.invert.dobc.frozen_alphas`).

    Returns
    -------
    WeightChoice
    """
    model = plants["model"]
    f1 = first_flexible_hz(list(plants.values()), dt)
    unc = uncertainty_set(model, frd[0], frd[1], dt)
    loop = loop_on_grid(model, K, unc)  # the same for every candidate
    top_hz = db.first_flexible_hz(model[0], dt)  # the broadband shelf's top: the model's first flexible mode
    lqgi_sg, _ = small_gain_index(model, K, None, alphas, unc, loop)
    robust_rule = "small_gain" if lqgi_sg < 1 else "no_worse_than_lqgi"
    sg_limit = 1.0 if lqgi_sg < 1 else lqgi_sg
    out = WeightChoice("strongest_passing", f1, robust_rule, lqgi_sg, [])
    for c in _family_below_nyquist(spec, f1, dt):
        W, Wu, rule = candidate_weights(spec, c, dt, top_hz)
        try:
            dd = design(W, Wu)
        except ValueError as exc:
            out.trials.append(Trial(c, "synthesis", float("nan"), f"synthesis failed ({exc})"))
            log(f"dobc weights: {c.label()} refused: synthesis failed ({exc})")
            continue
        trial = Trial(c, "", float("nan"), "passed")
        for name in ("model", "model_at_speed"):
            if name not in plants:
                continue
            rho = db.worst_frozen_radius({name: plants[name]}, K, dd, alphas)[name]
            trial.rho[name] = rho
            if rho >= 1:
                trial.check, trial.value = name, rho
                trial.reason = f"frozen-alpha loop unstable on the {name.replace('_', ' ')} (spectral radius {rho:.6f})"
                break
        if trial.passed:
            sg, at = small_gain_index(model, K, dd, alphas, unc, loop)
            trial.small_gain = sg
            if sg >= sg_limit:
                trial.check, trial.value = "uncertainty", sg
                trial.reason = (f"small-gain index {sg:.3f} at {at:.0f} Hz >= {sg_limit:.3f} on the FRD-residual "
                                "uncertainty set")
        out.trials.append(trial)
        log(f"dobc weights: {c.label()} " + ("chosen" if trial.passed else f"refused: {trial.reason}"))
        if trial.passed:
            out.chosen, out.design, out.weights = c, dd, (W, Wu, rule)
            return out
    return out


def _family_below_nyquist(spec, f1_hz: float, dt: float) -> list[Candidate]:
    nyq = 0.5 / dt
    return [c for c in family(spec, f1_hz) if c.fu_hz is None or c.fu_hz < nyq]
