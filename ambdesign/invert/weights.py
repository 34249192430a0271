"""The DOBC estimator weights chosen by a rule on rig-visible data (issue 14, thesis ch. 4.3-4.4).

``invert.dobc.weights: auto`` replaces the bench-chosen constants of the estimator weights (the
resonant peak height, the order and corner of W_u for ``weighting: tones``; the level of m(z) and
the order of the shelf w(z) for ``weighting: broadband``) by the setting of a small ordered family
**with the largest predicted reduction (eq. 4.17 on the model) among those whose checks pass on
what a rig gives** (``auto_select: prediction``; ``peak``: the first passing in the family's
order, the rule's first version):

(a) the frozen-alpha gate on the identified model,
(b) the frozen-alpha gate on the model identified at speed (where the plant stage recorded one),
(c) an uncertainty set derived from the sweep FRD's residual against the model, around the model
    and around the model at speed.

The family (:func:`family`) is ordered from strongest to weakest peak, from the largest of
``auto_peaks`` down; for each peak the effort weight from the least to the most penalising (W_u
order from the lowest, its corner from the highest to the lowest fraction of the first flexible
mode; broadband: the shelf w(z) of the lowest order first).  Each refused candidate is recorded
with the check that refused it and its number.  Why the prediction and not the peak decides:
the H-infinity cost gamma bounds |W (1 - G_ii)| at the tones, so the residual ratio there is at
most gamma / peak (and on the bench and its variant within 4 % of it: the design sits on the
bound), and gamma grows with the peak and with the effort weight W_u (on the bench variant: peak 80 with a second-order W_u from 56 Hz has gamma 8.65 and
predicts 19.5 dB; peak 40 with a fourth-order W_u from 224 Hz has gamma 3.99 and predicts 20.3 dB,
both passing every check).

The uncertainty set (c) is additive, unstructured and stable: P_true = P + Delta with Delta
stable and sigma_max(Delta(e^{j w dt})) <= delta(f), delta the FRD residual's per-frequency
largest singular value sigma_max(P_frd(f) - P(f)), between the sweep's frequencies the larger of
its log-log interpolation and the interpolated relative residual times the gain of the plant the
set is around (:func:`uncertainty_set`, rule :data:`INTERPOLATION_RULE`: a lightly damped mode
between two sweep points), at least the peak of a mode fitted to the residual where the residual
shows one the sweep does not resolve and the model lacks (rule :data:`RESONANCE_RULE`,
:func:`unmodelled_resonances`, zoo-s0-016), and held at its end values outside them (the rig has
not measured there; the sweep's top end is the best it knows).  By the small-gain theorem the loop u = -C_alpha y
(C_alpha = (I + diag(alpha) Q R_u)^-1 (K + diag(alpha) Q R_y), the LQGi K plus the DOBC frozen at
alpha; the same loop as :func:`ambdesign.invert.dobc.closed_loop_poles`) stays stable for every
such Delta iff the nominal loop (check a) is stable and

    max_f sigma_max(C_alpha (I + P C_alpha)^-1)(f) delta(f) < 1,

the index :func:`small_gain_index` (for complex unstructured Delta the condition is also
necessary).  Additive rather than multiplicative (P_true = (I + Delta) P): the residual is what
the sweep measures, without inverting P, which is ill conditioned at the transmission zeros of
the non-collocated sensors.  When the LQGi alone (alpha = 0) already fails the test, the set says
nothing about the DOBC (it holds plants the LQGi does not stabilise).  Around the model the rule
then asks the measured plant instead (``robust_rule`` "frd_increment", :func:`frd_increment_index`:
the small-gain index of the DOBC's increment on the LQGi loop of the swept plant, below 1); around
the model at speed, where the rig has no sweep, the DOBC may not make the test worse than the
LQGi's own, frequency by frequency (:func:`no_worse_by_frequency`; "no_worse_than_lqgi", recorded
with ``_at_speed`` when the set around the model uses the FRD).  The rule's first version compared
the two maxima, which no candidate can pass (the frozen set holds alpha = 0, so the DOBC's maximum
is never below the LQGi's): on zoo-s0-000 (the LQGi's index 1.712 around the model, 1.474 around
the model at speed, both at the first bending mode, 1260 Hz) it refused all 54 candidates.

The extended family (issue 14, zoo-s0-004; :func:`extended_family`), searched only where the best
passing setting above predicts less than ``invert.dobc.required_db`` (20 dB, which no dobc scenario
may exceed): the same settings with the estimator's noise entering through the observer as in the
thesis's virtual model (eqs. 4.6/4.7, :class:`ambdesign.invert.dobc.NoisePath`) instead of white
noise of weight rho on the residual, and W_u raised at the first flexible modes of the model and the
model at speed (:func:`mode_bump`, heights ``auto_wu_bumps``).  On zoo-s0-004 the LQGi's observer
is fast: sigma_min(E_0) is 0.021 at 20-80 Hz against rho 0.1, so with white residual noise no peak
or W_u can invert E_0 there (:func:`ambdesign.invert.dobc.noise_limit_db`: 0.38 dB in E_0's weakest
direction; the best passing setting of the family predicts 2.29 dB); through the observer the noise
shrinks with E_0 and the stronger estimators then meet the small-gain checks at the first flexible
mode (640 Hz), which the W_u bump penalises.  The stage states a written DOBC predicting less than
required_db (invert.h5 gate ``dobc_predicted_meets_verify``).

The speed schedule (issue 14, rule ``identified_speeds``, :func:`_standstill_fallback`): a filter
is declared valid at the identified speeds where it passed every check above.  Where no setting
of either tier passes on the model identified at speed (zoo-s0-000: the model at 755 Hz differs
from the standstill model by 0.88 / 3.41 / 7.64 relative at 20 / 40 / 80 Hz, and 153 of 162
settings are unstable there for a frozen alpha), the rule takes the choice the same checks make at
standstill alone and the stage writes it valid at standstill only, the DOBC unavailable above
(invert.h5 ``dobc_speed_max_hz``, ``dobc_weights_standstill_only``); the at-speed refusals stay in
the record.  No gate is loosened: a filter is never declared valid at a speed whose checks it
failed.  A filter designed on the model at speed is not built (its residual generator would need
an observer of the model at speed, which the LQGi does not have).

Nothing here reads the truth plant.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import control as ct
import numpy as np

from ..lti import freqresp
from . import dobc as db


#: The candidates' syntheses use the replayed gamma iteration (:func:`ambdesign.invert.dobc.hinf_estimator`
#: ``predict=True``, issue 19): 620 -> 505 SB10DD calls over the bench's 54 candidates (613 -> 485 on the
#: variant), the same bracket and filter for every candidate but one of the bench's (peak 5, fourth-order
#: W_u from 125.8 Hz: gamma 1.2129 -> 1.2090, SB10DD failing at 1.2109 between two successes; it is not
#: among the candidates checked, and the record, the choice and every metric are the same).  The chosen
#: candidate's design is the written q0; the bank and the fixed weights keep the legacy iteration.
PREDICTED_GAMMA = True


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
    noise: str = "residual"  # the estimator's noise path (:class:`ambdesign.invert.dobc.NoisePath`): "residual" | "observer"
    bump: float | None = None  # tones, extended family: W_u's resonant rise at the flexible modes (:func:`mode_bump`)
    bump_hz: float | None = None  # ... its centre (Hz)

    def label(self) -> str:
        s = f"peak {self.peak:g}, order {self.order}"
        s += f", corner {self.fu_hz:.1f} Hz ({self.fu_fraction:g} f1)" if self.fu_hz is not None else ""
        s += f", W_u x{self.bump:g} at {self.bump_hz:.1f} Hz" if self.bump is not None else ""
        return s + (", noise through the observer (eq. 4.6/4.7)" if self.noise == "observer" else "")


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
    predicted_db: float = float("nan")  # eq. 4.17 on the model (:func:`predicted_reduction_db`)
    small_gain_by: dict = field(default_factory=dict)  # uncertainty set name -> small-gain index
    alpha: tuple | None = None  # frozen-alpha refusal: the alpha of the worst radius (:func:`ambdesign.invert.dobc.worst_frozen_pole`)
    pole_hz: float = float("nan")  # ... and the frequency (Hz) of that loop's largest pole
    frd_increment: float = float("nan")  # :func:`frd_increment_index` (robust rule frd_increment only)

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
    lqgi_small_gain_at_speed: float = float("nan")  # the LQGi's index on the set around the model at speed
    speed_error: dict = field(default_factory=dict)  # tone (Hz) -> :func:`speed_error_at_tones` (log and refusal only)
    chosen_trial: Trial | None = None  # the chosen candidate's trial
    required_db: float = float("nan")  # invert.dobc.required_db (no dobc scenario asks more); NaN: none
    tiers_searched: int = 1  # 1: the family of :func:`family`; 2: also :func:`extended_family`
    noise_limit_db: dict = field(default_factory=dict)  # tone (Hz) -> :func:`ambdesign.invert.dobc.noise_limit_db` (residual path)
    standstill_only: bool = False  # :func:`_standstill_fallback`: the choice passes the standstill checks only
    at_speed_refusal: str = ""  # ... and why no setting passed at the identified speed (:meth:`refusal_summary`)
    valid_at_speed_db: float = float("nan")  # ... the prediction of the setting it replaced, valid at every identified speed (NaN: none)
    resonances: tuple = ()  # the :class:`Resonance` s that raised the uncertainty set (:func:`unmodelled_resonances`)

    def refusal_summary(self) -> str:
        """Why every candidate was refused, in numbers (the stage's refusal text; not a metric): the
        count per check, where the frozen-alpha refusals' worst poles sit (below 300 Hz, the rigid
        band where :func:`ambdesign.identify.validate.flexible_modes_hz` starts counting flexible
        modes, or above), the weakest refused radius, and the model at speed's relative error at
        the tones (:func:`speed_error_at_tones`)."""
        parts = []
        for check in ("synthesis", "model", "model_at_speed", "frd_increment", "uncertainty", "uncertainty_at_speed"):
            ts = [t for t in self.trials if t.check == check]
            if not ts:
                continue
            s = f"{len(ts)} on {check.replace('_', ' ')}"
            poles = np.array([t.pole_hz for t in ts if np.isfinite(t.pole_hz)])
            if poles.size:
                lo = poles[poles < 300.0]
                s += (f" (worst radius {min(t.value for t in ts):.6f} to {max(t.value for t in ts):.6f}; "
                      f"worst pole below 300 Hz for {lo.size}" + (f", at {lo.min():.0f}-{lo.max():.0f} Hz" if lo.size else "")
                      + (f"; above for {poles.size - lo.size}, at {poles[poles >= 300].min():.0f}-"
                         f"{poles[poles >= 300].max():.0f} Hz" if poles.size > lo.size else "") + ")")
            parts.append(s)
        out = "refused: " + ", ".join(parts)
        if self.speed_error:
            out += ("; model at speed vs model, sigma_max((P_speed - P) P^-1) at the tones: "
                    + ", ".join(f"{f:g} Hz {v:.2f}" for f, v in self.speed_error.items()))
        return out

    def metrics(self) -> dict:
        """The artefact's record: rule name, chosen values, and per candidate why it was refused."""
        out = {"dobc_weights_rule": self.rule, "dobc_weights_flexible_hz": self.flexible_hz,
               "dobc_weights_robust_rule": self.robust_rule, "dobc_weights_lqgi_small_gain": self.lqgi_small_gain,
               "dobc_weights_uncertainty_interpolation": INTERPOLATION_RULE,
               "dobc_weights_candidates_tried": len(self.trials),
               "dobc_weights_refused": "; ".join(f"{t.candidate.label()}: {t.reason}" for t in self.trials
                                                 if not t.passed) or "none"}
        if self.resonances:  # only where the sweep shows a mode it does not resolve (zoo-s0-016); else the record unchanged
            out.update(dobc_weights_uncertainty_resonance_rule=RESONANCE_RULE,
                       dobc_weights_uncertainty_resonance_hz=[m.f_hz for m in self.resonances],
                       dobc_weights_uncertainty_resonance_zeta=[m.zeta for m in self.resonances],
                       dobc_weights_uncertainty_resonance_misfit=[m.misfit for m in self.resonances])
        if np.isfinite(self.lqgi_small_gain_at_speed):  # NaN without a model at speed (a plant file): not a metric
            out["dobc_weights_lqgi_small_gain_at_speed"] = self.lqgi_small_gain_at_speed
        out["dobc_weights_tiers_searched"] = self.tiers_searched
        if np.isfinite(self.required_db):
            out["dobc_weights_required_db"] = self.required_db
        out.update({f"dobc_weights_noise_limit_db_{f:g}hz": v for f, v in self.noise_limit_db.items()})
        if self.chosen is not None:
            c, t = self.chosen, self.chosen_trial
            out.update(dobc_weights_peak=c.peak, dobc_weights_order=c.order, dobc_weights_small_gain=t.small_gain,
                       dobc_weights_predicted_db=t.predicted_db)
            if "uncertainty_at_speed" in t.small_gain_by:  # not for a standstill-only choice (:func:`_standstill_fallback`)
                out["dobc_weights_small_gain_at_speed"] = t.small_gain_by["uncertainty_at_speed"]
            if np.isfinite(t.frd_increment):
                out["dobc_weights_frd_increment"] = t.frd_increment
            if c.fu_hz is not None:
                out.update(dobc_weights_fu_hz=c.fu_hz, dobc_weights_fu_fraction=c.fu_fraction)
            if self.standstill_only:  # only where no setting passes at the identified speed: the bench's record unchanged
                out.update(dobc_weights_standstill_only=1, dobc_weights_at_speed_refusal=self.at_speed_refusal)
                if np.isfinite(self.valid_at_speed_db):
                    out["dobc_weights_valid_at_speed_predicted_db"] = self.valid_at_speed_db
            if self.tiers_searched > 1:  # only where the extended family was searched: the bench's record unchanged
                out["dobc_weights_noise_observer"] = int(c.noise == "observer")
                if c.bump is not None:
                    out.update(dobc_weights_wu_bump=c.bump, dobc_weights_wu_bump_hz=c.bump_hz)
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
    resonances: tuple = ()  # the :class:`Resonance` s of :func:`unmodelled_resonances` that raised the bound


#: How :func:`uncertainty_set` reads the sweep between its frequencies (invert.h5
#: ``dobc_weights_uncertainty_interpolation``): the larger of the residual and the relative
#: residual times the gain of the model the set is around (issue 14, zoo-s0-001).
INTERPOLATION_RULE = "max_absolute_relative"

#: How :func:`uncertainty_set` bounds the residual between two sweep points where the residual
#: itself shows a resonance the sweep does not resolve (invert.h5 ``dobc_weights_uncertainty_resonance_rule``,
#: written where one is found; issue 14, zoo-s0-016): :func:`unmodelled_resonances`.
RESONANCE_RULE = "modal_fit"


@dataclass(frozen=True)
class Resonance:
    """A lightly damped mode of the sweep residual between two sweep points (:func:`unmodelled_resonances`).

    Attributes
    ----------
    f_hz, zeta : float
        The fitted mode's natural frequency (Hz) and damping ratio.
    bracket_hz : (float, float)
        The two sweep frequencies it lies between (Hz).
    window_hz : (4,) array
        The sweep frequencies fitted (the bracket and one either side, Hz).
    poles : (2,) complex array
        The fitted discrete poles p, conj(p) (z-plane, sample time dt).
    coef : (3, p, m) complex array
        Residues at p and conj(p) and the constant of the fit (plant units).
    misfit : float
        The fit's relative least-squares error over the window, ||fit - data|| / ||data||.
    """

    f_hz: float
    zeta: float
    bracket_hz: tuple
    window_hz: np.ndarray
    poles: np.ndarray
    coef: np.ndarray
    misfit: float

    def response(self, f_hz, dt: float) -> np.ndarray:
        """The fitted residual R_1 / (z - p) + R_2 / (z - conj(p)) + C at ``f_hz`` (F,): (F, p, m)."""
        return np.tensordot(_mode_basis(np.asarray(f_hz, float), self.poles, dt), self.coef, axes=1)

    @property
    def half_power_hz(self) -> float:
        """The mode's half-power bandwidth 2 zeta f_n (Hz)."""
        return 2.0 * self.zeta * self.f_hz

    def grid_hz(self) -> np.ndarray:
        """Frequencies (Hz) across the mode's half-power band inside its bracket, where the check's
        grid must sample it (a peak of half-power width 2 zeta f_n falls between log-spaced points)."""
        f = self.f_hz * (1.0 + self.zeta * np.array([-2.0, -1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0, 2.0]))
        return f[(f > self.bracket_hz[0]) & (f < self.bracket_hz[1])]


def _mode_basis(f_hz: np.ndarray, poles: np.ndarray, dt: float) -> np.ndarray:
    """[1 / (z - p), 1 / (z - conj(p)), 1] at z = exp(j 2 pi f dt): (F, 3)."""
    z = np.exp(2j * np.pi * f_hz * dt)[:, None]
    return np.concatenate([1.0 / (z - poles[None, :]), np.ones_like(z)], axis=1)


def _discrete_poles(f_n: float, zeta: float, dt: float) -> np.ndarray:
    s = 2 * np.pi * f_n * (-zeta + 1j * np.sqrt(1.0 - zeta ** 2))
    return np.exp(np.array([s, np.conj(s)]) * dt)


#: ln of the damping ratios :func:`_fit_mode` searches (1e-4 .. 0.3)
ZETA_SEARCH_LOG = (float(np.log(1e-4)), float(np.log(0.3)))
#: :func:`unmodelled_resonances` keeps a fit whose relative error over its four points is at most this
RESONANCE_MISFIT_MAX = 0.2


def _fit_mode(f4: np.ndarray, D4: np.ndarray, dt: float, lo: float, hi: float):
    """Least-squares fit of one mode and a constant to the residual ``D4`` (4, p, m) at ``f4`` (Hz):
    the pole pair searched on a grid of natural frequencies inside (``lo``, ``hi``) and damping
    ratios 1e-4 .. 0.3 (log), the best polished by Nelder-Mead; the residues and the constant
    linear (lstsq) for each pole.  Deterministic.  Returns (f_n, zeta, poles, coef, misfit)."""
    from scipy.optimize import minimize

    Y = D4.reshape(len(f4), -1)
    scale = float(np.linalg.norm(Y))

    def solve(x):
        fn, zeta = float(x[0]), float(np.exp(x[1]))
        if not (0.0 < zeta < 1.0 and fn > 0.0):
            return np.inf, None, None
        poles = _discrete_poles(fn, zeta, dt)
        Phi = _mode_basis(f4, poles, dt)
        c = np.linalg.lstsq(Phi, Y, rcond=None)[0]
        return float(np.linalg.norm(Phi @ c - Y)) / scale, poles, c

    starts = [(fn, lz) for fn in np.linspace(lo, hi, 23)[1:-1] for lz in np.linspace(*ZETA_SEARCH_LOG, 24)]
    x0 = min(starts, key=lambda x: solve(x)[0])
    x = minimize(lambda x: solve(x)[0], np.array(x0), method="Nelder-Mead", bounds=[(lo, hi), ZETA_SEARCH_LOG],
                 options={"xatol": 1e-9, "fatol": 1e-12, "maxiter": 2000}).x
    misfit, poles, c = solve(x)
    return float(x[0]), float(np.exp(x[1])), poles, c.reshape((3,) + D4.shape[1:]), misfit


def unmodelled_resonances(frd_f_hz, residual, dt: float, model=None) -> list[Resonance]:
    """The resonances of the sweep residual D_k = P_frd(f_k) - P(f_k) that the sweep does not
    resolve (rule :data:`RESONANCE_RULE`; not a thesis equation: a modal fit of an FRD, as a rig's
    modal analysis makes it).

    Where the residual's largest singular value r_k = sigma_max(D_k) has a bump spanning two
    neighbouring sweep points f_j, f_j+1 (both above the sweep points either side, f_j-1 and
    f_j+2), the residual at those four points is fitted with one mode and a constant,

        D(z) ~ R_1 / (z - p) + R_2 / (z - conj(p)) + C,   p = exp(s dt),
        s = 2 pi f_n (-zeta + j sqrt(1 - zeta^2)),

    (the residues R and the constant C complex matrices, the pole common to every channel, as a
    structural mode is).  The fit is kept where it explains the four points (relative error at
    most :data:`RESONANCE_MISFIT_MAX`, its damping above the search's lower end: identified), its
    natural frequency lies between f_j and f_j+1 and its half-power bandwidth 2 zeta f_n is
    narrower than f_j+1 - f_j, and where the ``model`` (A, B, C, D) has no lightly damped pole
    (:func:`ambdesign.identify.validate.flexible_modes_hz`'s zeta < 0.05, from 5 Hz) between f_j-1
    and f_j+2 (a mode it has moves the relative reading of :data:`INTERPOLATION_RULE` with its
    gain; the bench's residual bumps at 1129 and 2011 Hz sit beside its model's modes at 1100 and
    2004 Hz): a mode the sweep cannot resolve and the model lacks, whose peak between the two
    points the interpolation of r does not see (zoo-s0-016:
    the first bending mode at 1088 Hz, which the identified model lacks, between the sweep points
    at 1060 and 1120 Hz where r is 0.32, against 0.13 and 0.11 at 1000 and 1200 Hz; the fit puts
    it at 1089.9 Hz with zeta 0.0063 and a peak of 1.36 (the truth's error there: 1.68), where the log-log interpolation of r
    stays at 0.32).  A wider mode is resolved by the sweep's own points (the interpolation bounds
    it), and a mode the fit places outside the bracket is not between these two points.

    Parameters
    ----------
    frd_f_hz : (M,) array
        The sweep's frequencies (Hz), increasing.
    residual : (M, p, m) complex array
        P_frd - P at them (plant units).
    dt : float
        Sample time (s).
    model : (A, B, C, D) or None
        The model the residual is of (None: every fit kept whatever the model's modes).

    Returns
    -------
    list of Resonance
    """
    from ..identify.validate import flexible_modes_hz

    f = np.asarray(frd_f_hz, float)
    D = np.asarray(residual)
    r = sigma_max(D)
    own = flexible_modes_hz(np.asarray(model[0], float), dt, f_min=5.0) if model is not None else np.zeros(0)
    out = []
    for j in range(1, len(f) - 2):
        if min(r[j], r[j + 1]) <= max(r[j - 1], r[j + 2]) or np.any((own >= f[j - 1]) & (own <= f[j + 2])):
            continue
        w = slice(j - 1, j + 3)
        fn, zeta, poles, coef, misfit = _fit_mode(f[w], D[w], dt, f[j], f[j + 1])
        identified = misfit <= RESONANCE_MISFIT_MAX and np.log(zeta) > ZETA_SEARCH_LOG[0] + 1e-6
        if identified and f[j] < fn < f[j + 1] and 2.0 * zeta * fn < f[j + 1] - f[j]:
            out.append(Resonance(fn, zeta, (float(f[j]), float(f[j + 1])), f[w].copy(), poles, coef, misfit))
    return out


def uncertainty_set(model, frd_f_hz, frd_P, dt: float, n_grid: int = 1200, around=None) -> UncertaintySet:
    """delta(f) of the additive set around ``around`` (A, B, C, D; None: the ``model``) from the
    residual r_k = sigma_max(P_frd(f_k) - P(f_k)) of the model (A, B, C, D) against the sweep FRD
    (frequencies ``frd_f_hz`` (M,), responses ``frd_P`` (M, p, m)), on ``n_grid`` log-spaced
    frequencies from the sweep's lowest frequency to 0.999 Nyquist.  Not a thesis equation.

    Inside the sweep (rule :data:`INTERPOLATION_RULE`), delta(f) = max(r(f), e(f) sigma_max(P_c(f))):
    r interpolated log-log between the sweep's frequencies, and the relative residual e_k =
    r_k / sigma_max(P(f_k)) interpolated log-log, times the gain of the centre P_c (``around``).
    Why both: between two sweep points the rig knows the error's size, but not whether it is
    absolute or relative to the plant's gain, and a lightly damped mode between them has a gain
    far above theirs, with an error of its damping or frequency that scales with it.  The
    absolute reading alone takes the residual of the off-peak points as the bound at the peak
    (zoo-s0-001: sweep points at 680 / 720 / 760 Hz, the first bending mode at 706 Hz with zeta
    0.005 in the plant and 0.0067-0.0073 in every identified model, its forward whirl at 744 Hz
    at 445 Hz spin: the DOBC that passed every check on that reading is unstable on the labelled
    truth check there).  Around the model at speed the relative reading moves the bound with
    the spinning plant's split modes, where the standstill residual holds no peak.  Outside the
    sweep r is held at its end values (the rig has not measured there; the sweep's top end is
    the best it knows), as before the rule; at the sweep's frequencies and around the model
    delta is r_k itself.

    Where the residual shows a lightly damped mode between two sweep points that the sweep does
    not resolve and the centre's gain does not carry (the model lacks the mode: zoo-s0-016's first
    bending mode at 1088 Hz, residual 0.32 at 1060 and 1120 Hz, the truth's error 1.68 at the
    peak), rule :data:`RESONANCE_RULE`: between those two points delta is at least the largest
    singular value of the mode fitted to the residual (:func:`unmodelled_resonances`), and the
    grid holds points across the fitted mode's half-power band (:meth:`Resonance.grid_hz`); only
    where the fitted peak is above the interpolated bound around the model (:func:`_raising`), so
    elsewhere the set and its grid are as before the rule (the seven CI recipes: no fit kept)."""
    f = np.asarray(frd_f_hz, float)
    Pm = freqresp(tuple(np.asarray(x, float) for x in model), f, dt)
    res = np.linalg.norm(np.asarray(frd_P) - Pm, ord=2, axis=(1, 2))
    modes = _raising(unmodelled_resonances(f, np.asarray(frd_P) - Pm, dt, model), model, f, res, Pm, dt)
    grid = np.unique(np.concatenate([np.geomspace(f.min(), 0.5 / dt * 0.999, n_grid), f]
                                    + [m.grid_hz() for m in modes]))

    def interp(v):
        return np.exp(np.interp(np.log(grid), np.log(f), np.log(np.maximum(v, 1e-300))))

    bound = interp(res)
    centre = model if around is None else around
    gain = sigma_max(freqresp(tuple(np.asarray(x, float) for x in centre), grid, dt))
    relative = interp(res / sigma_max(Pm)) * gain
    inside = grid <= f.max()
    bound[inside] = np.maximum(bound[inside], relative[inside])
    for m in modes:  # rule RESONANCE_RULE: the fitted mode's peak between the two sweep points it lies between
        k = (grid > m.bracket_hz[0]) & (grid < m.bracket_hz[1])
        bound[k] = np.maximum(bound[k], sigma_max(m.response(grid[k], dt)))
    return UncertaintySet(grid, bound, f, res, tuple(modes))


def _raising(modes: list, model, f: np.ndarray, res: np.ndarray, Pm: np.ndarray, dt: float) -> list:
    """The resonances of ``modes`` whose fitted peak (at their natural frequency) is above the
    interpolated bound of the set around ``model`` there (:data:`INTERPOLATION_RULE`): those the
    rule :data:`RESONANCE_RULE` raises the set with; the others leave the set and its grid as
    before the rule (the same for the set around the model at speed: one grid for both)."""
    out = []
    for m in modes:
        at = np.array([m.f_hz])
        lf = np.log(at)
        gain = sigma_max(freqresp(tuple(np.asarray(x, float) for x in model), at, dt))
        before = max(np.exp(np.interp(lf, np.log(f), np.log(np.maximum(res, 1e-300))))[0],
                     (np.exp(np.interp(lf, np.log(f), np.log(np.maximum(res / sigma_max(Pm), 1e-300)))) * gain)[0])
        if sigma_max(m.response(at, dt))[0] > before:
            out.append(m)
    return out


def small_gain_index(model, K, dobc, alphas, unc: UncertaintySet, loop: tuple | None = None,
                     H: np.ndarray | None = None) -> tuple[float, float]:
    """max over the frozen activations ``alphas`` and the grid of sigma_max(C_alpha (I + P
    C_alpha)^-1) delta (the small-gain theorem for additive uncertainty, not a thesis equation: the
    test of the module docstring, beside the frozen-alpha gate of ch. 4; < 1: every plant of the set
    is stabilised, given the nominal loop is).  ``dobc`` None: the LQGi alone.  Returns (index,
    frequency (Hz) where it peaks).  ``loop``: (P, K) on the grid, as :func:`loop_on_grid` gives
    them (computed here when None; the rule evaluates them once for all its candidates); ``H``:
    the estimator's response on the grid, :func:`estimator_response` (computed here when None; the
    rule computes it once per candidate for both of its sets).

    Evaluated for every alpha at once, with C_alpha = X^-1 Y (X = I + diag(alpha) H_u, Y = K +
    diag(alpha) H_y) in the push-through form C_alpha (I + P C_alpha)^-1 = (I + C_alpha P)^-1
    C_alpha = (X + Y P)^-1 Y: one batched solve per point instead of a solve, an inverse and a
    product (the same matrix in exact arithmetic; :func:`small_gain_index_loop` is the form before
    issue 19, kept as the test's reference).  sigma_max is the largest singular value
    (:func:`sigma_max`), evaluated exactly wherever the maximum can be (:class:`ScaledSigma`:
    a point is left out only when a certified upper bound of its value, the Frobenius norm, is
    below the certified lower bound of another's): the same index and frequency as at every point."""
    return robust_indices(model, K, dobc, alphas, unc, loop, H)[:2]


def robust_indices(model, K, dobc, alphas, unc: UncertaintySet, loop: tuple | None = None,
                   H: np.ndarray | None = None, by_frequency: bool = False) -> tuple:
    """(index, its frequency (Hz)) of :func:`small_gain_index` and, with ``by_frequency`` (and a
    ``dobc``), the verdict (refused, value, frequency (Hz)) of :func:`no_worse_by_frequency`
    appended, both from one stack of loop gains (X + Y P)^-1 Y and one :class:`ScaledSigma` (the
    weight rule's check needs both on a set the LQGi alone fails: issue 19, the variant's 123
    at-speed refusals).  Each number is the one the function alone computes, bit for bit: the
    same solve of the same matrices (LAPACK per matrix, whatever the stack) and the same
    sigma_max where it is evaluated.  Arguments as :func:`small_gain_index`."""
    f = unc.f_hz
    P, Kf = loop_on_grid(model, K, unc) if loop is None else loop
    m = P.shape[2]
    if dobc is None:
        X, Y = np.broadcast_to(np.eye(m, dtype=complex), Kf.shape)[None], Kf[None]
        al, rows = np.zeros((1, m)), slice(None)
    else:
        H = estimator_response(dobc, f, K.dt) if H is None else H
        al = np.asarray([np.asarray(a, float) for a in alphas])
        rows = slice(None)
        if by_frequency and not np.any(np.all(al == 0, axis=1)):  # s_0 of the LQGi alone, not an index row
            al, rows = np.vstack([np.zeros((1, m)), al]), slice(1, None)
        X = np.eye(m)[None, None] + al[:, None, :, None] * H[None, :, :, :m]  # diag(alpha) on the left
        Y = Kf[None] + al[:, None, :, None] * H[None, :, :, m:]
    sig = ScaledSigma(np.linalg.solve(X + Y @ P[None], Y), unc.bound)
    j, k, s = sig.largest(rows)
    out = (s, float(f[k]))
    if by_frequency and dobc is not None:
        worse, value, at = sig.no_worse(int(np.flatnonzero(np.all(al == 0, axis=1))[0]))
        out += (worse, value, float(f[at]))
    return out


#: Rounding allowance of the Frobenius-norm brackets of :class:`ScaledSigma` (relative).
_BRACKET_SLACK = 1e-12


class ScaledSigma:
    """sigma_max(M) bound(f) over a stack ``M`` (n_alpha, F, r, c) of loop gains, each point's
    value :func:`sigma_max` itself but evaluated only where a question about the stack needs it
    (issue 19).  Not a thesis equation.

    Certified pruning: for an r x c matrix ||M||_F / sqrt(min(r, c)) <= sigma_max(M) <= ||M||_F,
    so a point whose upper bracket (the Frobenius norm times bound) is below a value another point
    is known to reach, or below a threshold a question asks about, cannot change the answer; the
    brackets are widened by a relative 1e-12 against the rounding of the Frobenius norm.  A point
    evaluated is the same LAPACK call as on the full stack, so the same number (the Gram matrix and
    its eigenvalues are computed matrix by matrix, whatever the batch)."""

    def __init__(self, M: np.ndarray, bound: np.ndarray):
        self.flat = M.reshape((-1,) + M.shape[-2:])
        self.shape = M.shape[:2]
        self.b = np.ascontiguousarray(np.broadcast_to(bound[None], self.shape)).ravel()
        fro = np.sqrt(np.sum(M.real ** 2 + M.imag ** 2, axis=(-2, -1))) * bound[None]  # (n_alpha, F)
        self.upper = fro * (1 + _BRACKET_SLACK)
        self.lower = fro / np.sqrt(min(M.shape[-2:])) * (1 - _BRACKET_SLACK)
        self.s = np.full(self.shape, -np.inf)  # sigma_max times bound where evaluated
        self.done = np.zeros(self.shape, bool)

    def evaluate(self, where: np.ndarray) -> None:
        """sigma_max times bound at the points of the boolean mask ``where`` (n_alpha, F) not yet evaluated."""
        idx = np.flatnonzero(where.ravel() & ~self.done.ravel())
        if idx.size:
            self.s.ravel()[idx] = sigma_max(self.flat[idx]) * self.b[idx]
            self.done.ravel()[idx] = True

    def largest(self, rows=slice(None)) -> tuple[int, int, float]:
        """(alpha index, grid index, value) of the largest value over the alpha rows ``rows`` (a
        slice): the same maximiser (the first in (alpha, f) order, as ``np.argmax`` on the full
        evaluation) and the same value; evaluated where the upper bracket reaches the largest lower one."""
        mask = np.zeros(self.shape, bool)
        mask[rows] = True
        self.evaluate(mask & (self.upper >= self.lower[rows].max()))
        s = np.where(mask, self.s, -np.inf)
        j, k = np.unravel_index(int(np.argmax(s)), self.shape)
        return int(j), int(k), float(s[j, k])

    def no_worse(self, zero: int) -> tuple[bool, float, int]:
        """:func:`no_worse_by_frequency`'s verdict with s_0(f) the row ``zero`` (alpha = 0) and s(f)
        the maximum over every row: (refused, the worst offending value or, when none offends, the
        largest s, its grid index).  A point is evaluated where its upper bracket reaches the
        frequency's threshold (1 where s_0 < 1, s_0 (1 + 1e-12) where s_0 >= 1): any point above the
        threshold, and so every offending maximiser, is evaluated exactly; when none offends, also
        where it reaches the largest s known (the maximiser of s)."""
        row = np.zeros(self.shape, bool)
        row[zero] = True
        self.evaluate(row)
        s0 = self.s[zero]
        self.evaluate(self.upper >= np.where(s0 < 1, 1.0, s0 * (1 + _BRACKET_SLACK))[None])
        s = self.s.max(axis=0)  # exact wherever a point reaches the threshold
        bad = np.where(s0 < 1, s >= 1, s > s0 * (1 + _BRACKET_SLACK))  # the slack: rounding, not a margin
        if bad.any():
            k = int(np.flatnonzero(bad)[np.argmax(s[bad])])
            return True, float(s[k]), k
        self.evaluate(self.upper >= s.max())
        s = self.s.max(axis=0)
        k = int(np.argmax(s))
        return False, float(s[k]), k


def _largest_scaled_sigma(M: np.ndarray, bound: np.ndarray) -> tuple[int, int, float]:
    """(alpha index, grid index, value) of max over the stack ``M`` (n_alpha, F, r, c) of
    sigma_max(M) bound(f): :meth:`ScaledSigma.largest` (the same maximiser and the same value as
    :func:`sigma_max` at every point, the first maximiser in (alpha, f) order)."""
    return ScaledSigma(M, bound).largest()


def sigma_max(M: np.ndarray) -> np.ndarray:
    """Largest singular value of each matrix of the stack ``M`` (..., r, c): sqrt(lambda_max(M^H M))
    by the batched Hermitian eigenvalue solver, half the time of the SVD of ``np.linalg.norm(ord=2)``
    on the 4x4 stacks here.  Not an approximation: lambda_max(M^H M) = sigma_max(M)^2 exactly, and the
    computed largest eigenvalue of the Hermitian Gram matrix has an absolute error of a few eps
    ||M||^2 (Weyl), so sigma_max to a relative few eps (the test compares it with the SVD)."""
    G = np.conj(np.swapaxes(M, -1, -2)) @ M
    return np.sqrt(np.maximum(np.linalg.eigvalsh(G)[..., -1], 0.0))


def estimator_response(dobc, f_hz, dt: float) -> np.ndarray:
    """[u, y] -> d_hat of ``dobc`` on the grid ``f_hz`` (F, q, 2 p): Q(z) [R_u(z), R_y(z)], the two
    factors' responses multiplied (the series connection of :meth:`ambdesign.invert.dobc.DOBC.estimator`
    has the same transfer function; its product realisation costs (n_Q + n_R)^3 per point against
    n_Q^3 + n_R^3 here)."""
    R = (dobc.Ru.A, np.hstack([dobc.Ru.B, dobc.Ry.B]), dobc.Ru.C, np.hstack([dobc.Ru.D, dobc.Ry.D]))
    return freqresp(dobc.Q, f_hz, dt) @ _residual_response(R, f_hz, dt)


#: :func:`_residual_response`'s memo: (realisation bytes, grid bytes, dt) -> [R_u, R_y] on the grid.
#: Every candidate of the weight rule has the same residual generator (the LQGi's observer, or
#: detect's bank) and only its Q differs, so its response is computed once per process (issue 19;
#: keyed by the matrices' bytes, not the object: a worker gets its tasks' designs unpickled).
_RESIDUAL_RESPONSES: dict = {}


def _residual_response(R: tuple, f_hz, dt: float) -> np.ndarray:
    """:func:`ambdesign.lti.freqresp` of the residual generator R = (A, B, C, D) on ``f_hz``,
    memoised by the realisation and the grid (:data:`_RESIDUAL_RESPONSES`): the very array the
    first evaluation gave."""
    f = np.ascontiguousarray(np.asarray(f_hz, float))
    key = tuple(np.ascontiguousarray(np.asarray(x, float)).tobytes() + str(np.shape(x)).encode() for x in R) + (
        f.tobytes(), float(dt))
    out = _RESIDUAL_RESPONSES.get(key)
    if out is None:
        if len(_RESIDUAL_RESPONSES) > 16:
            _RESIDUAL_RESPONSES.clear()
        out = freqresp(R, f, dt)
        out.setflags(write=False)
        _RESIDUAL_RESPONSES[key] = out
    return out


def small_gain_index_loop(model, K, dobc, alphas, unc: UncertaintySet, loop: tuple | None = None) -> tuple[float, float]:
    """:func:`small_gain_index` as computed before issue 19 (one alpha at a time: C_alpha by a
    solve, then C_alpha (I + P C_alpha)^-1 by an inverse, the estimator's response through its
    product realisation): the reference of the test and of ``benchmarks/bench_invert.py``."""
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


def no_worse_by_frequency(model, K, dobc, alphas, unc: UncertaintySet, loop: tuple | None = None,
                          H: np.ndarray | None = None) -> tuple[bool, float, float]:
    """The robust rule ``no_worse_than_lqgi`` where the LQGi alone fails the additive set (its
    small-gain index of :func:`small_gain_index` is 1 or more): frequency by frequency, with
    s(f) = max over the frozen ``alphas`` of sigma_max(C_alpha (I + P C_alpha)^-1)(f) delta(f) and
    s_0(f) the LQGi's own (alpha = 0), the DOBC is refused where s(f) >= 1 while s_0(f) < 1 (there
    the set is informative and the small-gain theorem applies) and where s(f) > s_0(f) while
    s_0(f) >= 1 (there the set holds plants the LQGi does not stabilise: the DOBC may not make it
    worse; "worse" beyond a relative 1e-12, the rounding of the two evaluations, where a DOBC that
    is negligible at that frequency ties the LQGi).  Not a thesis equation.  Returns (refused, the
    worst offending value, its frequency (Hz)); (False, max s, its frequency) when none offends.

    Why by frequency: the maximum over the set includes alpha = 0 (every frozen set of
    :func:`ambdesign.invert.dobc.frozen_alphas` does), so the DOBC's maximum is never below the
    LQGi's and the comparison of the two maxima (the rule's first version, "index >= the LQGi's"
    refuses) refused every candidate; and a DOBC whose index stays below the LQGi's peak can still
    fail the test at a frequency where the LQGi passes it (zoo-s0-000 at speed: the LQGi's index
    1.474 at the first bending mode, 1260 Hz, and a candidate's 1.14 at 26 Hz, where the LQGi's is
    below 1).

    Evaluated by :func:`robust_indices` (sigma_max only where the verdict can depend on it,
    :meth:`ScaledSigma.no_worse`); :func:`no_worse_by_frequency_full`, every point evaluated, is the
    form before it, kept as the test's reference: the same verdict, value and frequency."""
    return robust_indices(model, K, dobc, alphas, unc, loop, H, by_frequency=True)[2:]


def no_worse_by_frequency_full(model, K, dobc, alphas, unc: UncertaintySet, loop: tuple | None = None,
                               H: np.ndarray | None = None) -> tuple[bool, float, float]:
    """:func:`no_worse_by_frequency` with sigma_max evaluated at every alpha and frequency (the
    computation before issue 19's pruning): the reference of its test."""
    f = unc.f_hz
    P, Kf = loop_on_grid(model, K, unc) if loop is None else loop
    m = P.shape[2]
    H = estimator_response(dobc, f, K.dt) if H is None else H
    al = np.asarray([np.asarray(a, float) for a in alphas])
    if not np.any(np.all(al == 0, axis=1)):
        al = np.vstack([np.zeros((1, m)), al])
    X = np.eye(m)[None, None] + al[:, None, :, None] * H[None, :, :, :m]
    Y = Kf[None] + al[:, None, :, None] * H[None, :, :, m:]
    sv = sigma_max(np.linalg.solve(X + Y @ P[None], Y)) * unc.bound[None]  # (n_alpha, F)
    s0 = sv[int(np.flatnonzero(np.all(al == 0, axis=1))[0])]
    s = sv.max(axis=0)
    bad = np.where(s0 < 1, s >= 1, s > s0 * (1 + _BRACKET_SLACK))  # the slack: rounding, not a margin
    if bad.any():
        k = int(np.flatnonzero(bad)[np.argmax(s[bad])])
        return True, float(s[k]), float(f[k])
    k = int(np.argmax(s))
    return False, float(s[k]), float(f[k])


def robust_rules(limits: dict) -> tuple[str, bool]:
    """(the robust rule's name, whether the FRD increment test replaces the set around the model)
    from ``limits`` (set name -> (the LQGi's own small-gain index, limit)): ``small_gain`` when the
    LQGi alone passes every set (index < 1); otherwise, when it passes the set around the model
    but not the one around the model at speed, ``no_worse_than_lqgi`` (the rule's first version);
    when it fails the set around the model, ``frd_increment`` (:func:`frd_increment_index` on the
    sweep FRD in place of that set), with ``+no_worse_than_lqgi_at_speed`` when it also fails the
    set around the model at speed."""
    at_speed = limits.get("uncertainty_at_speed", (0.0,))[0] >= 1
    if limits["uncertainty"][0] < 1:
        return ("no_worse_than_lqgi" if at_speed else "small_gain"), False
    return "frd_increment" + ("+no_worse_than_lqgi_at_speed" if at_speed else ""), True


@dataclass
class FRDLoop:
    """The LQGi's loop on the swept plant, once for every candidate of :func:`choose`.

    Attributes
    ----------
    f_hz : (M,) array
        The frequencies (Hz): the sweep's, and ``n_ext`` below and above it (:func:`frd_increment_loop`).
    P : (M, p, m) complex array
        The plant there (um/V): the measured P_frd at the sweep's frequencies, the model with the
        sweep's end relative error outside them.
    S : (M, m, m) complex array
        (I + K P)^-1, K the LQGi (e = -y -> u), on the same frequencies.
    measured : (M,) bool array
        True at the sweep's own frequencies.
    """

    f_hz: np.ndarray
    P: np.ndarray
    S: np.ndarray
    measured: np.ndarray


def frd_increment_loop(K, f_hz, P, dt: float, model, n_ext: int = 40) -> FRDLoop:
    """:class:`FRDLoop` of the LQGi ``K`` on the sweep FRD (frequencies ``f_hz`` (M,), responses
    ``P`` (M, p, m)), extended below the sweep down to a hundredth of its lowest frequency and
    above it up to 0.999 Nyquist (``n_ext`` log-spaced points each) by the ``model`` (A, B, C, D)
    times the output-multiplicative error the sweep measured at its nearer end, P_t = (I + E) P,
    E = (P_frd - P) P^-1 there (the rig has not measured outside the sweep; its end values are
    the best it knows, as :func:`uncertainty_set` holds the residual there).  Below the sweep is
    where a DOBC that inverts the model at the tones can move a real pole of the loop through
    z = 1 (the test plant of ``tests/test_dobc_robust_rules.py``: unstable at 0 Hz with an index
    of 0.65 on the sweep's frequencies alone)."""
    f = np.asarray(f_hz, float)
    Pm = np.asarray(P)
    mdl = tuple(np.asarray(x, float) for x in model)
    lo = np.geomspace(f.min() / 100, f.min(), n_ext, endpoint=False)
    hi = np.geomspace(f.max(), 0.999 * 0.5 / dt, n_ext + 1)[1:]
    hi = hi[hi > f.max()]
    parts, meas = [], []
    for ext, end in ((lo, 0), (None, None), (hi, -1)):
        if ext is None:
            parts.append(Pm)
            meas.append(np.ones(len(f), bool))
            continue
        if not ext.size:
            continue
        P_end = freqresp(mdl, f[[end]], dt)[0]
        E = np.linalg.solve(P_end.T, (Pm[end] - P_end).T).T  # (P_frd - P) P^-1 at the sweep's end
        parts.append((np.eye(E.shape[0]) + E)[None] @ freqresp(mdl, ext, dt))
        meas.append(np.zeros(len(ext), bool))
    ff = np.concatenate([lo, f, hi])
    Pt = np.concatenate(parts)
    Kf = freqresp(K, ff, dt)
    return FRDLoop(ff, Pt, np.linalg.inv(np.eye(Kf.shape[1])[None] + Kf @ Pt), np.concatenate(meas))


def frd_increment_index(K, dobc, alphas, loop: FRDLoop) -> tuple[float, float]:
    """max over the frozen activations ``alphas`` and the sweep's frequencies of

        sigma_max(diag(alpha) Q (R_u + R_y P_frd) (I + K P_frd)^-1),

    the small-gain index of the DOBC's increment on the loop the rig runs (not a thesis equation:
    the robustness test of the weight rule when the LQGi alone fails the additive set around the
    model, ``robust_rule`` ``frd_increment``).  Returns (index, frequency (Hz) where it peaks).

    Why it decides: with u = -C_alpha y, C_alpha = X^-1 Y, X = I + diag(alpha) Q R_u, Y = K +
    diag(alpha) Q R_y (the loop of :func:`small_gain_index`), the return difference on a plant P_t
    factors as

        X + Y P_t = (I + K P_t) (I + (I + K P_t)^-1 diag(alpha) Q (R_u + R_y P_t)),

    and det(I + M) = det(I + M') with M' = diag(alpha) Q (R_u + R_y P_t) (I + K P_t)^-1 (Sylvester).
    Q, R_u, R_y are stable, so the loop's open-loop unstable poles are those of the LQGi loop; when
    the LQGi stabilises P_t (the stabilise stage's FRD Nyquist check) and sigma_max(M') < 1 at
    every frequency, det(I + lambda M') never vanishes for lambda in [0, 1] and the winding number
    stays the LQGi's: the LQGi + DOBC loop is stable for that alpha (and for lambda alpha).  On the
    design model R_u + R_y P = 0 (the residual does not see u, eq. 4.14) and the index is 0: the
    Youla parameterisation of eq. 4.8; on the measured plant R_u + R_y P_frd = R_y (P_frd - P), the
    index is the DOBC seeing the model's error through the LQGi's sensitivity.  The additive set
    of :func:`uncertainty_set` says nothing about the DOBC when the LQGi alone fails it (it holds
    plants the LQGi does not stabilise); the FRD is the swept plant itself.  Evaluated at the
    sweep's frequencies (what the rig measured; a resonance between two of them is not seen, as
    the additive set's interpolated residual does not see it either) and outside the sweep on the
    model with the sweep's end error (:func:`frd_increment_loop`)."""
    H = estimator_response(dobc, loop.f_hz, K.dt)
    m = loop.S.shape[1]
    inc = (H[:, :, :m] + H[:, :, m:] @ loop.P) @ loop.S  # (M, q, m)
    al = np.asarray([np.asarray(a, float) for a in alphas])[:, None, :, None]
    s = sigma_max(al * inc[None]).max(axis=0)
    k = int(np.argmax(s))
    return float(s[k]), float(loop.f_hz[k])


def speed_error_at_tones(model, model_at_speed, tones_hz, dt: float) -> dict:
    """tone (Hz) -> sigma_max((P_s - P) P^-1) at z = e^{j 2 pi f dt}: the output-multiplicative
    relative error of the model at speed P_s against the model P (both (A, B, C, D), square), the
    rig's measure of how far the spinning plant moves from the one the DOBC inverts (eq. 4.9 matches
    d_hat to d through the model's residual map at the tones).  Not a thesis equation and no gate: a
    diagnostic of the weight rule's refusal (issue 14: on zoo-s0-000 it is 0.88, 3.4 and 7.6 at 20,
    40 and 80 Hz, where the gyroscopic coupling at 755 Hz turns the rigid modes into a whirling pair
    at 62 Hz, and every candidate's frozen-alpha loop is unstable on the model at speed)."""
    f = np.asarray(tones_hz, float)
    P = freqresp(tuple(np.asarray(x, float) for x in model), f, dt)
    Ps = freqresp(tuple(np.asarray(x, float) for x in model_at_speed), f, dt)
    rel = np.linalg.solve(np.swapaxes(P, 1, 2), np.swapaxes(Ps - P, 1, 2))  # ((Ps - P) P^-1)^T
    return {float(t): float(v) for t, v in zip(f, sigma_max(rel))}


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


def extended_family(spec, plants: dict, dt: float) -> list[Candidate]:
    """The second tier of the rule (searched only when the best passing setting of :func:`family`
    predicts less than ``invert.dobc.required_db``, :func:`choose` ``required_db``): every setting
    of :func:`family` below Nyquist again, with the estimator's noise through the observer as in the thesis's
    virtual model (eqs. 4.6/4.7, :class:`ambdesign.invert.dobc.NoisePath`) in place of white
    noise on the residual, and W_u raised at the rig-visible first flexible modes by each height
    of ``auto_wu_bumps`` (:func:`mode_bump`).  Why: with white residual noise of weight rho the
    estimator cannot invert a residual map E_0 whose gain at the tones is below rho
    (:func:`ambdesign.invert.dobc.noise_limit_db`: zoo-s0-004's sigma_min(E_0) is 0.021 against
    rho 0.1, the fast observer of its LQGi tracking the output), whatever the peak or W_u; through
    the observer the noise is as small as E_0 wherever the observer tracks, and the stronger
    inversion then meets the robustness checks at the first flexible mode, which the bump
    penalises where the FRD residual is largest.  Only for ``weighting: tones`` and the ``q0``
    estimator (the bank's GTDF residual has one output for four sensor noises); [] otherwise."""
    if spec.weighting != "tones" or spec.estimator != "q0" or not spec.auto_wu_bumps:
        return []
    f1 = first_flexible_hz(list(plants.values()), dt)
    modes = [db.first_flexible_hz(np.asarray(M[0], float), dt) for M in plants.values()]
    centre = float(np.sqrt(min(modes) * max(modes)))
    return [Candidate(c.peak, c.order, c.fu_hz, c.fu_fraction, "observer", float(h), centre)
            for h in spec.auto_wu_bumps for c in _family_below_nyquist(spec, f1, dt)]


def mode_bump(f_hz: float, height: float, zeta: float, dt: float) -> ct.StateSpace:
    """(s^2 + 2 h zeta w s + w^2) / (s^2 + 2 zeta w s + w^2) at w = 2 pi ``f_hz`` by Tustin at dt:
    1 away from f_hz, ``height`` (h) at it; the factor of W_u in :func:`extended_family` (its
    zeta is the resonant weights' own, ``invert.dobc.zeta``).  Not a thesis equation."""
    s = ct.tf("s")
    w = 2 * np.pi * f_hz
    return ct.c2d(ct.ss((s ** 2 + 2 * height * zeta * w * s + w ** 2) / (s ** 2 + 2 * zeta * w * s + w ** 2)), dt, "tustin")


def candidate_weights(spec, c: Candidate, dt: float, top_hz: float, memo: dict | None = None):
    """(W, W_u, rule) of candidate ``c``: the ``tones`` weights of :func:`ambdesign.invert.dobc.weights`
    with its peak, W_u order and corner (zeta, wu, wu_ratio from the recipe), or the ``broadband``
    ones with its level and shelf order (band, droop, start factor from the recipe; the shelf's top
    at ``top_hz``).  ``memo`` (a dict the caller keeps over the family): W is built once per peak
    and W_u once per (order, corner), the same objects as built one candidate at a time (the
    construction is deterministic); 54 candidates of the bench need 6 W and 9 W_u."""
    if spec.weighting == "tones":
        memo = {} if memo is None else memo
        kw, ku = ("W", c.peak), ("Wu", c.order, c.fu_hz) + ((c.bump, c.bump_hz) if c.bump is not None else ())
        if kw not in memo:
            memo[kw] = db.resonant_weight(spec.tones_hz, c.peak, spec.zeta, dt)
        if ku not in memo:
            memo[ku] = db.effort_weight(spec.wu, c.fu_hz, spec.wu_ratio, dt, c.order)
            if c.bump is not None:
                memo[ku] = memo[ku] * mode_bump(c.bump_hz, c.bump, spec.zeta, dt)
        return memo[kw], memo[ku], None
    top = spec.highpass_top_hz if spec.highpass_top_hz is not None else top_hz
    rule = db.broadband_rule(spec.band_hz, spec.lowpass_droop_db, spec.lowpass_order, spec.highpass_start_factor,
                             c.order, top)
    return (*db.broadband_weights(rule, c.peak, spec.wu, dt), rule)


def predicted_reduction_db(spec, dd, model, K, dt: float) -> float:
    """What a candidate gives the user, eq. 4.17 on the identified ``model`` with every channel on
    (alpha = 1): ``tones``: the smallest worst-channel reduction over ``tones_hz``; ``broadband``:
    the smallest over ``band_hz`` (200 points) (:func:`ambdesign.invert.dobc.worst_channel_reduction_db`, dB)."""
    return reduction_db_on(dd, model, K, prediction_grid(spec))


def prediction_grid(spec) -> np.ndarray:
    """The frequencies (Hz) :func:`predicted_reduction_db` takes the smallest reduction over."""
    return np.asarray(spec.tones_hz, float) if spec.weighting == "tones" else np.linspace(*spec.band_hz, 200)


def reduction_db_on(dd, model, K, f_hz: np.ndarray) -> float:
    """:func:`predicted_reduction_db` on the grid ``f_hz`` (:func:`prediction_grid`), dB."""
    G0, G = db.disturbance_maps(dd, model, K, f_hz, np.ones(4))
    return float(db.worst_channel_reduction_db(G0, G).min())


def _synthesise(design, W, Wu, noise: str = "residual"):
    """One candidate's synthesis, the ValueError's text in place of the design when it fails
    (``noise`` "observer": ``design(W, Wu, noise="observer")``, :class:`ambdesign.invert.dobc.NoisePath`)."""
    try:
        return (design(W, Wu) if noise == "residual" else design(W, Wu, noise=noise)), ""
    except ValueError as exc:
        return None, str(exc)


def _synthesise_predicted(design, W, Wu, noise: str, model, K, f_hz: np.ndarray) -> tuple:
    """:func:`_synthesise` and the design's :func:`reduction_db_on` (-inf for a failed synthesis)
    as one task: the prediction (eq. 4.17 on each of the bench's 54 candidates: 1.2 % of the stage,
    1.3 of 105 s under cProfile on one process at load 9) runs where the design was made, beside the
    other worker's, instead of one after the other in the stage's process with the second core
    idle; the same function on the same design, so the same number (invert.h5's content digest
    unchanged on the seven CI recipes)."""
    dd, err = _synthesise(design, W, Wu, noise)
    return dd, err, (reduction_db_on(dd, model, K, f_hz) if dd is not None else -np.inf)


def _refuse_synthesis(out: "WeightChoice", c: Candidate, err: str, log) -> None:
    """Record and log a candidate refused because its synthesis failed."""
    out.trials.append(Trial(c, "synthesis", float("nan"), f"synthesis failed ({err})"))
    log(f"dobc weights: {c.label()} refused: synthesis failed ({err})")


def choose(spec, plants: dict, K, frd, dt: float, design: Callable, alphas, log=lambda s: None,
           workers: int | None = None, flexible_hz: float | None = None, required_db: float | None = None,
           L0=None) -> WeightChoice:
    """The rule: among the candidates of :func:`family` whose checks all pass, the one that gives
    the largest predicted reduction (``auto_select: prediction``), or the first in the family's
    order (``auto_select: peak``, the rule of issue 14's first version).

    ``prediction``: every candidate is synthesised (on ``workers`` processes,
    :func:`ambdesign.runtime.run_independent`), ordered by :func:`predicted_reduction_db` (largest
    first; ties in the family's order) and checked in that order; the first that passes is the
    largest-predicted passing one.  Why: the rejection is what the user gets, and the peak is not
    it: the H-infinity cost gamma bounds |W (1 - G_ii)| at the tones, so the residual ratio is at
    most gamma / peak (on the bench within 4 % of it), and gamma grows with the peak and with the
    effort weight; a lower peak with a steeper, higher-cornered W_u can reject more than a higher
    peak with a low corner, at the same robustness.

    Why every candidate is synthesised (no branch and bound): the bound above runs the wrong way
    for one.  sigma_max(W (1 - G)) <= gamma bounds the residual from above, so 20 log10(peak /
    gamma) (less the mixing of G_0yd) is a *lower* bound of a candidate's prediction; pruning
    needs an *upper* bound before the synthesis, i.e. a lower bound of the residual at the tones,
    and the cost gives none: at a tone the effort and noise terms allow |F| up to gamma / (rho
    peak) and gamma / |W_u|, enough for F E = I, and the tradeoff that keeps the residual up is
    global (an H-infinity optimum need not be pointwise optimal), nor is the prediction monotone
    in the peak (the example above).  The synthesis is made cheaper instead
    (:func:`ambdesign.invert.dobc.matching_plant`: the same problem in fewer states; the gamma
    iteration skips the gammas below :func:`ambdesign.invert.dobc.weight_bound`, a certified lower
    bound from the weights alone, so it visits the same gammas with fewer SB10DD calls), W is built
    once per peak and W_u once per (order, corner), and the checks run in the prediction's order
    as one task per worker that stops at the first pass found (:func:`checks_in_order`; the record stops at the first that passes, as
    one after the other).  The checks themselves (issue 19): the frozen-alpha radii from the
    loop's state matrix for every alpha at once (:func:`ambdesign.invert.dobc.frozen_radii`), the
    small-gain index for every alpha at once with the estimator's response computed once per
    candidate and the exact sigma_max only where the maximum can be
    (:func:`small_gain_index`), on a set the LQGi alone fails the index and the verdict by
    frequency from one stack (:func:`robust_indices`), the residual generator's response once per
    process, and on the model a q0 DOBC's radius from the loop's structure
    (:func:`ambdesign.invert.dobc.q0_model_radius`; the variant's checks 0.32 -> 0.18 CPU-s each,
    ``benchmarks/bench_invert.py --checks``); every refused candidate's printed number is the same
    maximum over the same alphas and grid as before (the frozen-alpha refusal prints the worst
    radius, so a refusal does not stop at the first unstable alpha).  No candidate's synthesis is skipped:
    an upper bound of the prediction before the synthesis would be needed (above), and the
    pointwise (Parrott) minimum of the cost over constant F, max(|W||W_u| / sqrt(|W|^2 +
    |W_u|^2), |W| / sqrt(1 + sigma_min(E)^2 / rho^2)), adds nothing to :func:`ambdesign.invert.dobc.weight_bound`
    on the bench but for one candidate (peak 160, second-order W_u from 0.25 f1: 3.19 against
    2.59, gamma 8.30), so it would not save SB10DD calls either.  On the bench three candidates with the W_u corner below a tone (0.0625
    f1 = 62.9 Hz < 80 Hz) had been accepted by SB10DD below that bound (peak 40 order 4: 3.75 <
    5.43): numerically unsound syntheses; with the bound they stop just above it (7.36).

    The checks, in order: the frozen-alpha loop stable on the model and on the model at speed,
    then the small-gain index of the FRD-residual uncertainty set around the model and (where the
    rig recorded one) around the model at speed, each below 1; where the LQGi alone already fails
    the set around the model, the FRD increment index below 1 in its place (:func:`frd_increment_index`,
    "frd_increment"; the additive index is still recorded), and where it fails the set around the
    model at speed, no worse than the LQGi there frequency by frequency (:func:`no_worse_by_frequency`,
    "no_worse_than_lqgi"); :func:`robust_rules` names the combination.  The set around the model at
    speed takes the standstill sweep's residual as the bound of the at-speed model's error: the
    rig sweeps only at standstill, and the model at speed comes from the same ARX + reduction of a
    PRBS record of the same length, so that residual is the rig's measure of the method's error;
    it is the only check that sees the spinning plant's split modes (the backward whirl of the
    first bending mode) with an error bar.

    Parameters
    ----------
    spec : DOBCSpec
        The recipe's ``invert.dobc`` (``auto_*`` keys give the family and the selection).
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
    workers : int or None
        Processes for the syntheses (``prediction``; None: :func:`ambdesign.runtime.default_workers`).
    flexible_hz : float or None
        The first flexible mode (Hz) the family's W_u corners are fractions of; None: the lowest
        of ``plants`` (:func:`first_flexible_hz`).
    required_db : float or None
        ``invert.dobc.required_db``: when the best passing setting of :func:`family` predicts less
        (or none passes), the rule searches :func:`extended_family` with the same checks and takes
        the larger-predicted of the two tiers' choices (tier 1 kept on a tie); None: tier 1 only.
        Where tier 1 meets it nothing changes (the bench: 20.87 dB, the variant: 20.3 dB).
    L0 : (n, p) array or None
        The LQGi's observer gain (the residual map E_0 of eq. 4.6/4.7 for the record's
        :func:`ambdesign.invert.dobc.noise_limit_db`, and the extended family's noise path).

    Returns
    -------
    WeightChoice
    """
    model = plants["model"]
    f1 = first_flexible_hz(list(plants.values()), dt) if flexible_hz is None else float(flexible_hz)
    unc = uncertainty_set(model, frd[0], frd[1], dt)
    sets = {"uncertainty": (model, loop_on_grid(model, K, unc), unc)}  # the same for every candidate
    if "model_at_speed" in plants:
        ms = plants["model_at_speed"]
        unc_s = uncertainty_set(model, frd[0], frd[1], dt, around=ms)  # the same grid, the bound around ms
        sets["uncertainty_at_speed"] = (ms, loop_on_grid(ms, K, unc_s), unc_s)
    top_hz = db.first_flexible_hz(model[0], dt)  # the broadband shelf's top: the model's first flexible mode
    limits = {}
    for name, (P, loop, u) in sets.items():
        lqgi_sg, _ = small_gain_index(P, K, None, alphas, u, loop)
        limits[name] = (lqgi_sg, 1.0 if lqgi_sg < 1 else lqgi_sg)
    lqgi_sg = limits["uncertainty"][0]
    robust_rule, on_frd = robust_rules(limits)
    frd_loop = None
    if on_frd:  # the LQGi alone fails the additive set around the model: the measured FRD decides instead
        frd_loop = frd_increment_loop(K, frd[0], frd[1], dt, model)
        limits["uncertainty"] = (lqgi_sg, np.inf)  # recorded, no longer a gate
    select = spec.auto_select
    out = WeightChoice("largest_predicted_passing" if select == "prediction" else "strongest_passing", f1, robust_rule,
                       lqgi_sg, [], resonances=unc.resonances)
    out.lqgi_small_gain_at_speed = limits.get("uncertainty_at_speed", (float("nan"),))[0]
    if "model_at_speed" in plants:
        out.speed_error = speed_error_at_tones(model, plants["model_at_speed"], spec.tones_hz, dt)
        log("dobc weights: model at speed vs model, sigma_max((P_speed - P) P^-1) at the tones: "
            + ", ".join(f"{f:g} Hz {v:.3f}" for f, v in out.speed_error.items()))
    memo: dict = {}
    ctx = _Search(spec, plants, K, dt, design, alphas, unc, sets, limits, frd_loop, top_hz, memo, log, workers,
                  model_loop_radius=None if np.any(model[3]) else db.lqgi_loop_radius(model, K))
    ctx.run(out, _family_below_nyquist(spec, f1, dt))
    n_tier1 = len(out.trials)
    out.required_db = float("nan") if required_db is None else float(required_db)
    if required_db is None or (out.chosen is not None and out.chosen_trial.predicted_db >= required_db):
        return _standstill_fallback(out, ctx, n_tier1, required_db)
    ext = extended_family(spec, plants, dt)
    if not ext:  # broadband, the bank, or auto_wu_bumps []: nothing more to search
        return _standstill_fallback(out, ctx, n_tier1, required_db)
    if L0 is not None:  # why the residual-noise family could not reach it, where that is the cause (zoo-s0-004)
        E0 = ct.ss(model[0] - L0 @ model[2], model[1], model[2], np.zeros((model[2].shape[0], model[1].shape[1])), dt)
        out.noise_limit_db = {float(f): float(v) for f, v in zip(spec.tones_hz, db.noise_limit_db(E0, spec.rho,
                                                                                                   spec.tones_hz, dt))}
    log(f"dobc weights: the best passing setting of the family predicts "
        + (f"{out.chosen_trial.predicted_db:.1f} dB" if out.chosen is not None else "nothing (every setting refused)")
        + f", below the {required_db:g} dB it is designed for (required_db): the extended family ({len(ext)} settings, the noise through "
        "the observer and W_u raised at the flexible modes)")
    second = WeightChoice(out.rule, f1, out.robust_rule, out.lqgi_small_gain, [])
    ctx.run(second, ext)
    out.tiers_searched = 2
    out.trials.extend(second.trials)
    if second.chosen is not None and (out.chosen is None
                                      or second.chosen_trial.predicted_db > out.chosen_trial.predicted_db):
        out.chosen, out.design, out.weights, out.chosen_trial = (second.chosen, second.design, second.weights,
                                                                 second.chosen_trial)
    return _standstill_fallback(out, ctx, n_tier1, required_db)


#: The checks of :func:`_check` that look at the spinning plant (the model identified at speed): a
#: candidate refused by one of them alone may still pass every check at standstill.
AT_SPEED_CHECKS = ("model_at_speed", "uncertainty_at_speed")


def _standstill_fallback(out: "WeightChoice", ctx: "_Search", n_tier1: int, required_db) -> "WeightChoice":
    """The standstill entry of the speed schedule (rule ``identified_speeds``, issue 14,
    zoo-s0-000/005): when no candidate passes the checks at every identified speed (the model at
    standstill and the model identified at speed), choose among those whose only refusal was at
    speed (:data:`AT_SPEED_CHECKS`) the one the rule of :func:`choose` takes on the standstill
    checks alone (the frozen-alpha gate on the model, then the FRD-residual set around it or,
    where the LQGi alone fails that set, the FRD increment index), and mark the choice
    ``standstill_only``: the filter is valid at standstill, and the stage declares the DOBC
    unavailable above it.  No check is dropped at a speed the filter is declared valid at: the
    at-speed refusals stay in the record, and they are why the DOBC stops at standstill.  The same
    two tiers: tier 1's standstill choice unless it predicts less than ``required_db`` and tier
    2's (searched only then) predicts more.  Also where the choice valid at every identified
    speed predicts less than ``required_db`` (the reduction the dobc scenarios, at standstill,
    ask) and a standstill choice meets it (zoo-s0-005: 17.48 dB valid at 460 Hz, 23.4 dB at
    standstill, the stronger settings refused only on the set around the model at speed): the
    standstill choice, the DOBC then unavailable above standstill (one filter per artefact: a
    schedule holding both is the next step).  Not a thesis equation (a gain-scheduling rule around
    eqs. 4.6/4.7 and 4.17).  Unchanged when a candidate passes every check or when the rig
    recorded no model at speed."""
    if "model_at_speed" not in ctx.plants:
        return out
    weak = out.chosen is not None and required_db is not None and out.chosen_trial.predicted_db < required_db
    if out.chosen is not None and not weak:
        return out
    out.at_speed_refusal = out.refusal_summary()
    standstill = {"model": ctx.plants["model"]}
    sets = {"uncertainty": ctx.sets["uncertainty"]}
    limits = {"uncertainty": ctx.limits["uncertainty"]}
    best = []
    for trials in (out.trials[:n_tier1], out.trials[n_tier1:]):
        found = None
        for i in sorted(range(len(trials)), key=lambda i: (-trials[i].predicted_db, i)):
            t = trials[i]
            if t.check not in AT_SPEED_CHECKS:
                continue  # refused at standstill (or its synthesis failed): refused whatever the speed
            dd, weights = ctx.built[t.candidate]
            if t.check == "uncertainty_at_speed":  # every standstill check ran, and passed, in the search
                trial = _standstill_trial(t)
            else:
                trial = _check(t.candidate, dd, t.predicted_db, standstill, ctx.K, ctx.alphas, ctx.unc, sets, limits,
                               ctx.frd_loop, ctx.model_loop_radius)
            ctx.log(f"dobc weights, standstill: {t.candidate.label()} (predicted {t.predicted_db:.1f} dB) "
                    + ("passes" if trial.passed else f"refused: {trial.reason}"))
            if trial.passed:
                found = (trial, dd, weights)
                break
        best.append(found)
        if found is not None and (required_db is None or found[0].predicted_db >= required_db):
            break
    cands = [b for b in best if b is not None]
    if weak:  # the choice valid at every identified speed is kept unless standstill alone meets required_db
        cands = [b for b in cands if b[0].predicted_db >= required_db]
    if not cands:
        return out
    if weak:
        ctx.log(f"dobc weights: the setting valid at every identified speed predicts {out.chosen_trial.predicted_db:.1f} dB, "
                f"below required_db {required_db:g}; at standstill a setting meets it")
        out.valid_at_speed_db = float(out.chosen_trial.predicted_db)
    trial, dd, weights = max(cands, key=lambda b: b[0].predicted_db)  # max keeps the first (tier 1) on a tie
    out.chosen, out.design, out.weights, out.chosen_trial = trial.candidate, dd, weights, trial
    out.standstill_only = True
    ctx.log(f"dobc weights: at standstill: {trial.candidate.label()} (predicted {trial.predicted_db:.1f} dB), "
            "valid at standstill only" + ("" if weak else " (no setting passes at the identified speed)"))
    return out


def _standstill_trial(t: Trial) -> Trial:
    """The standstill checks' verdict on a candidate the search refused on the set around the model
    at speed (the last check): it had passed the frozen-alpha gate on the model, the FRD increment
    test (where it applies) and the set around the model, whose numbers are those :func:`_check`
    gives on the standstill plants alone (the same calls on the same design; issue 19: not computed twice)."""
    return Trial(t.candidate, "", float("nan"), "passed", rho={"model": t.rho["model"]}, small_gain=t.small_gain,
                 predicted_db=t.predicted_db, small_gain_by={"uncertainty": t.small_gain_by["uncertainty"]},
                 frd_increment=t.frd_increment)


@dataclass
class _Search:
    """What :func:`choose` searches a family with (the same sets, limits and loops for every tier)."""

    spec: object
    plants: dict
    K: object
    dt: float
    design: Callable
    alphas: list
    unc: UncertaintySet
    sets: dict
    limits: dict
    frd_loop: object
    top_hz: float
    memo: dict
    log: Callable
    workers: int | None
    built: dict = field(default_factory=dict)  # candidate -> (its design, its weights), for :func:`_standstill_fallback`
    model_loop_radius: float | None = None  # :func:`ambdesign.invert.dobc.lqgi_loop_radius` on the model (None: its D is not 0)

    def run(self, out: "WeightChoice", fam: list) -> None:
        """Search ``fam`` into ``out`` by the rule of :func:`choose` (``auto_select``)."""
        from ..runtime import run_independent

        spec, model, K, dt, log, workers = self.spec, self.plants["model"], self.K, self.dt, self.log, self.workers
        args = (self.plants, K, self.alphas, self.unc, self.sets, self.limits, self.frd_loop, self.model_loop_radius)
        weights_of = [candidate_weights(spec, c, dt, self.top_hz, self.memo) for c in fam]
        if spec.auto_select == "prediction":
            f_hz = prediction_grid(spec)
            made = run_independent([(_synthesise_predicted, (self.design, W, Wu, c.noise, model, K, f_hz))
                                    for c, (W, Wu, _) in zip(fam, weights_of)], workers)
            built, pred = [(dd, err) for dd, err, _ in made], [p for *_, p in made]
            self.built.update({c: (dd, w) for c, (dd, _), w in zip(fam, built, weights_of) if dd is not None})
            for i, (dd, err) in enumerate(built):  # a failed synthesis is refused whatever its place
                if dd is None:
                    _refuse_synthesis(out, fam[i], err, log)
            order = sorted((i for i in range(len(fam)) if built[i][0] is not None), key=lambda i: (-pred[i], i))
            # the checks in the order up to the first that passes, as one after the other (:func:`checks_in_order`)
            trials = checks_in_order([(fam[i], built[i][0], float(pred[i])) for i in order], args, workers)
            for i, trial in zip(order, trials):
                if _record(out, trial, built[i][0], weights_of[i], log):
                    return
            return
        for i in range(len(fam)):  # auto_select peak: synthesised here, in the family's order
            dd, err = _synthesise(self.design, *weights_of[i][:2], fam[i].noise)
            if dd is None:
                _refuse_synthesis(out, fam[i], err, log)
                continue
            self.built[fam[i]] = (dd, weights_of[i])
            trial = _check(fam[i], dd, predicted_reduction_db(spec, dd, model, K, dt), *args)
            if _record(out, trial, dd, weights_of[i], log):
                return


#: The lowest place (in the prediction's order) of a candidate found passing by any worker of
#: :func:`checks_in_order` so far: a shared integer, made before the workers fork and inherited by
#: them (Dask's local schedulers cannot stop a running task; a shared index is how a find-first
#: search stops the others).  A one-element list, its entry None outside a search (the module's
#: binding never changes: tests/q0_cache.py watches rebound module globals).
_FIRST_PASS: list = [None]


def checks_in_order(items: list, args: tuple, workers: int | None = None, check: Callable | None = None) -> list:
    """The trials of :func:`_check` (or ``check``) on ``items`` ((candidate, design, prediction)
    each) in their order, up to and including the first that passes (all of them when none does):
    the record one after the other gives.

    On ``workers`` processes (:func:`ambdesign.runtime.run_independent`, one task each) worker j
    checks the items j, j + n, j + 2 n, ... in order and skips those placed after the first pass
    any worker has found (:data:`_FIRST_PASS`); every item placed before the first passing one is
    checked, since no pass below it is ever found.  Why one task per worker, not one per item
    (issue 19): each task forks the workers and pickles the checks' sets and loops (1.4 MB on the
    variant), 0.07 s against the 0.12-0.18 s a check takes, and the variant's 162 checks went in 81
    rounds; now in one.  A worker stops at its next item once a pass placed before it is found, so
    the checks beyond the first pass are those the other workers had started or reach before they
    read it (a refusal ends at its first failing check, a pass runs them all: a stride can be
    several refusals ahead).  Where the workers cannot fork (:func:`ambdesign.runtime.can_fork`:
    a dask.distributed worker of the zoo) one stride in this process, as one after the other.
    Scheduling only: every check is the same call on the same data."""
    import multiprocessing

    from ..runtime import can_fork, default_workers, run_independent

    check = _check if check is None else check
    # one stride where the tasks would run one after the other in this process (run_independent): strides in
    # turn would check each stride up to its own pass
    n = max(1, min(default_workers() if workers is None else workers, len(items))) if can_fork() else 1
    if n == 1:
        out = []
        for c, dd, pred in items:
            out.append(check(c, dd, pred, *args))
            if out[-1].passed:
                break
        return out
    outer = _FIRST_PASS[0]  # restored at the end: a search inside a check keeps the caller's index
    _FIRST_PASS[0] = multiprocessing.get_context("fork").Value("q", len(items))
    try:
        runs = [[(k,) + tuple(items[k]) for k in range(j, len(items), n)] for j in range(n)]
        got: dict = {}
        for part in run_independent([(_check_stride, (run, check) + tuple(args)) for run in runs], n):
            got.update(part)
    finally:
        _FIRST_PASS[0] = outer
    out = []
    for k in range(len(items)):
        if isinstance(got[k], _Raised):  # raised where one after the other would have raised: raise it here
            raise got[k].exc
        out.append(got[k])
        if got[k].passed:
            break
    return out


@dataclass
class _Raised:
    """An exception a check raised on a worker (:func:`_check_stride`), kept as its result: raised by
    :func:`checks_in_order` only where one after the other reaches it (placed at or before the first
    pass), not when a stride ran past the first pass."""

    exc: BaseException


def _check_stride(run: list, check: Callable, *args) -> dict:
    """``check`` on each (place, candidate, design, prediction) of ``run`` (increasing places) up to
    its first pass, skipping those placed after :data:`_FIRST_PASS`: {place: trial, or the
    :class:`_Raised` exception of its check}."""
    got, first = {}, _FIRST_PASS[0]
    for k, c, dd, pred in run:
        if k > first.value:
            break
        try:
            got[k] = check(c, dd, pred, *args)
        except Exception as exc:  # noqa: BLE001 - kept for checks_in_order to raise where the serial loop would
            got[k] = _Raised(exc)
            continue
        if got[k].passed:
            with first.get_lock():
                first.value = min(first.value, k)
            break
    return got


#: :func:`_check` takes the frozen-alpha radius on the model from the loop's structure
#: (:func:`ambdesign.invert.dobc.q0_model_radius`) where it is below 1 by more than this; nearer 1
#: the assembled loop's eigenvalues decide, as before (the two differ by rounding, 1e-14).
MODEL_RADIUS_MARGIN = 1e-6


def _check(c: Candidate, dd, pred: float, plants: dict, K, alphas, unc: UncertaintySet, sets: dict,
           limits: dict, frd_loop: "FRDLoop | None" = None, model_loop_radius: float | None = None) -> Trial:
    """The checks of :func:`choose` on one synthesised candidate, in order, up to the first that
    refuses it: the frozen-alpha radius on the model (``model_loop_radius``, the LQGi loop's own
    radius on the model when given: for a q0 DOBC from the loop's structure,
    :func:`ambdesign.invert.dobc.q0_model_radius`) and the model at speed, the FRD increment
    index (:func:`frd_increment_index`, when ``frd_loop`` is given: the LQGi alone fails the set
    around the model), then the small-gain index on each uncertainty set of ``sets`` (name -> (the
    plant it is around, its loop on the grid, its :class:`UncertaintySet`); every set on ``unc``'s
    grid) against its limit of ``limits``."""
    trial = Trial(c, "", float("nan"), "passed", predicted_db=pred)
    est = dd.estimator()  # once for the model and the model at speed
    for name in ("model", "model_at_speed"):
        if name not in plants:
            continue
        if name == "model" and model_loop_radius is not None:  # q0 on its own model: alpha changes no eigenvalue
            rho = db.q0_model_radius(plants[name], dd, model_loop_radius)
            if rho is not None and rho < 1 - MODEL_RADIUS_MARGIN:
                trial.rho[name] = rho
                continue
        # the radius and, for a refusal, its alpha and pole from one eigenvalue solve (:func:`ambdesign.invert.dobc.worst_frozen`)
        rho, a, pole_hz = db.worst_frozen(plants[name], K, dd, alphas, est)
        trial.rho[name] = rho
        if rho >= 1:
            trial.check, trial.value, trial.pole_hz = name, rho, pole_hz
            trial.alpha = tuple(float(x) for x in a)
            trial.reason = f"frozen-alpha loop unstable on the {name.replace('_', ' ')} (spectral radius {rho:.6f})"
            break
    if trial.passed and frd_loop is not None:
        inc, at = frd_increment_index(K, dd, alphas, frd_loop)
        trial.frd_increment = inc
        if inc >= 1:
            trial.check, trial.value = "frd_increment", inc
            trial.reason = (f"FRD increment index {inc:.3f} at {at:.0f} Hz >= 1 on the sweep FRD (the DOBC may "
                            "destabilise the LQGi loop of the swept plant)")
    H = estimator_response(dd, unc.f_hz, K.dt) if trial.passed else None  # once for both sets (the same grid)
    for name, (P, loop, u) in sets.items():
        if not trial.passed:
            break
        lim = limits[name][1]
        # the index and, where the LQGi alone fails the set, the verdict by frequency from one stack
        sg, at, *by_f = robust_indices(P, K, dd, alphas, u, loop, H, by_frequency=1.0 < lim < np.inf)
        trial.small_gain_by[name] = sg
        if name == "uncertainty":
            trial.small_gain = sg
        where = " around the model at speed" if name == "uncertainty_at_speed" else ""
        if lim == 1.0 and sg >= 1.0:  # the LQGi alone passes the set: the small-gain theorem's bound
            trial.check, trial.value = name, sg
            trial.reason = f"small-gain index {sg:.3f} at {at:.0f} Hz >= {lim:.3f} on the FRD-residual uncertainty set{where}"
        elif by_f:  # the LQGi alone fails it: no worse than the LQGi, frequency by frequency
            worse, value, f_at = by_f
            if worse:
                trial.check, trial.value = name, value
                trial.reason = (f"small-gain index {value:.3f} at {f_at:.0f} Hz on the FRD-residual uncertainty set{where} "
                                "above the LQGi's own there (or above 1 where the LQGi's is below 1)")
    return trial


def _record(out: "WeightChoice", trial: Trial, dd, weights, log) -> bool:
    """Append ``trial`` to the record and log it; when it passed, make it the choice (True)."""
    out.trials.append(trial)
    where = (f" at alpha {list(trial.alpha)}, its largest pole at {trial.pole_hz:.1f} Hz"
             if trial.alpha is not None else "")
    log(f"dobc weights: {trial.candidate.label()} (predicted {trial.predicted_db:.1f} dB) "
        + ("chosen" if trial.passed else f"refused: {trial.reason}{where}"))
    if trial.passed:
        out.chosen, out.design, out.weights, out.chosen_trial = trial.candidate, dd, weights, trial
    return trial.passed


def _family_below_nyquist(spec, f1_hz: float, dt: float) -> list[Candidate]:
    nyq = 0.5 / dt
    return [c for c in family(spec, f1_hz) if c.fu_hz is None or c.fu_hz < nyq]
