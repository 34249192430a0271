"""The IAFC design of the ``afc`` stage (thesis ch. 5.5-5.7, 6.2-6.3): the delay d and gain mu from
the closed-loop dominant pole over the speed range, the checks of the chosen design over and below
the range, the GAFC at the same gain, and the chirp analysis of ch. 5.7.

Every function takes the loops as python-control state spaces with the sample time dt (s):
G (r -> u or y, 4 x 4, the closed loop of the identified model) and G F_R per delay (the product
with the inversion filter of ``invert.h5``), speeds in Hz; tones are harmonics of the speed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np

from ..lti import freqresp, freqresp_schur
from ..numerics import spectral_radius
from . import chirp
from .analysis import (AFCChoice, choose_delay_and_gain, choose_gain, corollary4_margin, corollary5_phase_deg,
                       dominant_afc_pole, dominant_poles_by_speed, gafc_lti, gain_limits_at_speed, iafc_matrices,
                       law_poles_by_speed, loop_unstable_at_speed, run_parallel,
                       theorem3_margin_by_speed)
from .theory import dominant_pole, mu_max_closed, mu_opt_closed, p_opt_closed

#: Points of the geometric grid below the design range (the last, speed_min itself, dropped).
N_BELOW_RANGE = 12
#: Lowest speed checked below the range (Hz).
BELOW_RANGE_FROM_HZ = 0.5
#: Points of the Corollary 4/5 frequency grid, speed_min .. 2 speed_max.
N_COROLLARY = 200


@dataclass
class IAFCDesign:
    """The chosen IAFC (single and double tone) and its gain limits over the range.

    Attributes
    ----------
    speeds_hz : (S,) array
        The design range.
    single, double : AFCChoice
        Single tone (every delay tried) and double tone (spin and twice spin, at the chosen d).
    d, d1 : int
        Chosen delay and the phase advance d1 = min(advance_samples, d) (d2 = d - d1).
    mu_bar_w, mu_opt_w, p_opt_w : (S,) arrays
        mu_bar(w), mu_o(w) and p(mu_o(w)) with the actual E (Figs. 6.6, 6.7; mu_bar nan where
        the grid found no limit).
    """

    speeds_hz: np.ndarray
    single: AFCChoice
    double: AFCChoice
    d: int
    d1: int
    mu_bar_w: np.ndarray
    mu_opt_w: np.ndarray
    p_opt_w: np.ndarray
    #: the results of :func:`design_iafc`'s ``also`` tasks, in their order
    also: list = field(default_factory=list)

    @property
    def mu_bar(self) -> float:
        """The numerical stability limit mu_bar of the chosen delay over the range."""
        return float({row[0]: row[3] for row in self.single.table}[self.d])

    def log_line(self) -> str:
        d, mb, mo, po = self.d, self.mu_bar_w, self.mu_opt_w, self.p_opt_w
        return (f"afc: over the range, d = {d}: mu_bar(w) {np.nanmin(mb):.4g}-{np.nanmax(mb):.4g} (theory {mu_max_closed(d, 1):.4g}), "
                f"mu_o(w) {mo.min():.4g}-{mo.max():.4g} (theory {mu_opt_closed(d, 1):.4g}), "
                f"p_o(w) {po.min():.5f}-{po.max():.5f} (theory {p_opt_closed(d):.5f})")


def design_iafc(GF_by_d: dict, speed_min_hz: float, speed_max_hz: float, n_speeds: int, dt: float, *,
                gain_margin: float, advance_samples: int, log=None, at_speed: tuple | None = None,
                also=None) -> IAFCDesign:
    """d and mu of the IAFC (6.17-6.19) from the dominant pole of det(I - G F_R K_IAFC) = 0 over
    ``n_speeds`` speeds from ``speed_min_hz`` to ``speed_max_hz`` (Corollary 4 with the actual E),
    mu <= mu_bar / ``gain_margin``; see :func:`ambdesign.afc.analysis.choose_delay_and_gain`.

    Parameters
    ----------
    GF_by_d : dict
        d -> G F_R (4 x 4 StateSpace, sample time dt).
    advance_samples : int
        The phase advance d1 requested (samples).
    at_speed : (dict, float), optional
        (d -> G_v F_R, v): the loop with the model identified at the speed v (Hz).  A gain that
        leaves any of its closed-loop poles at v outside the unit circle counts as unstable
        (:func:`ambdesign.afc.analysis.loop_unstable_at_speed`): the standstill model has no
        gyroscopics, and a mode the spin moves can be driven out by the AFC while every AFC pole
        stays inside.
    also : callable, optional
        ``also(single)`` of the single-tone :class:`~ambdesign.afc.analysis.AFCChoice` (its d and mu):
        further zero-argument tasks that need only the chosen d and mu (the stage's checks, comparison
        laws and chirp analysis), run in the same parallel batch as the double tone and the gain limits
        (one batch keeps both threads busy to its end; issue 19); their results in ``IAFCDesign.also``.

    Returns
    -------
    IAFCDesign

    Raises
    ------
    ValueError
        When no delay admits a stable gain with the margin (the stage's safety gate).
    """
    speeds = np.linspace(speed_min_hz, speed_max_hz, n_speeds)
    g1, g2 = ((None, None) if at_speed is None else
              (loop_unstable_at_speed(at_speed[0], at_speed[1], dt, [1]), loop_unstable_at_speed(at_speed[0], at_speed[1], dt, [1, 2])))
    single = choose_delay_and_gain(GF_by_d, speeds, [1], dt, gain_margin=gain_margin, log=log, guard=g1)
    d = single.d
    lines = []  # the double tone's log line, written after both parts are done
    # the double tone, the caller's further tasks and the gain limits at each speed are independent: one task each,
    # dispatched in this order (the longest first)
    extra = [] if also is None else list(also(single))
    double, *rest = run_parallel([
        lambda: choose_delay_and_gain({d: GF_by_d[d]}, speeds, [1, 2], dt, gain_margin=gain_margin, log=lines.append,
                                      guard=g2)] + extra
        + [(lambda s=s: gain_limits_at_speed(GF_by_d[d], s, [1], d, dt, single.mu)) for s in speeds])
    done, limits = rest[:len(extra)], rest[len(extra):]
    mb, mo, po = (np.array([row[k] for row in limits]) for k in range(3))
    for line in lines if log else ():
        log(line)
    return IAFCDesign(speeds, single, double, d, min(advance_samples, d), mb, mo, po, done)


def gafc_pole_sweep(G: ct.StateSpace, mu: float, speeds_hz, dt: float) -> np.ndarray:
    """Largest closed-loop pole |p| of the GAFC (6.13-6.15) with gain mu in the loop with G (no
    F_R), G_k = G(e^{j w}) at each speed (single tone): (S,) array."""
    return np.array([spectral_radius(ct.feedback(G, gafc_lti(mu, [2 * np.pi * s * dt], [freqresp(G, [s], dt)[0]], dt),
                                                 sign=1).A) for s in np.atleast_1d(speeds_hz)])


@dataclass
class ComparisonLaws:
    """The comparison laws of ch. 6.2 over the design range, predicted with Theorem 3's loop
    (det(I - F_L G K) = 0 with K of (6.9), exact; the Figs. 6.10/6.11 "Bottom: GAFC" curves).

    Attributes
    ----------
    gafc, gafc_double : AFCChoice or None
        The GAFC (Gamma Phi = G_hat^H F_L^H: the matrix-multiplication (6.14), filtered-X (6.16) and
        regressor (6.13) forms alike) at its own fixed gain, chosen as the IAFC's is (the worst
        dominant pole over the range, mu <= mu_bar / gain_margin), single and double tone; None
        where no gain is stable with the margin.
    mu_ref : float
        The grid scale of that search: the IAFC's mu over the largest sigma_max(F_L G_k)^2 of the range.
    theorem3_gafc, theorem3_pseudo_gradient : (S,) arrays
        min Re lambda(F_L G_k Gamma_k Phi_k) (5.25) at each speed (positive: a small gain is stable).
    p_pseudo_gradient : (S,) array
        The pseudo-gradient's (6.12) dominant pole at the IAFC's mu.
    """

    gafc: AFCChoice | None
    gafc_double: AFCChoice | None
    mu_ref: float
    theorem3_gafc: np.ndarray
    theorem3_pseudo_gradient: np.ndarray
    p_pseudo_gradient: np.ndarray

    def log_lines(self) -> list[str]:
        def one(c, what):
            return (f"afc: GAFC ({what}) at its own gain: none stable with the margin" if c is None else
                    f"afc: GAFC ({what}) at its own gain mu {c.mu:.4g} (mu_bar {c.table[0][3]:.4g}): worst dominant pole "
                    f"{c.p_worst:.6f}, best {c.p_by_speed.min():.6f} over the range")
        return [one(self.gafc, "single tone"), one(self.gafc_double, "double tone"),
                f"afc: Theorem 3 (5.25) min Re lambda(G_k Gamma_k Phi_k) over the range: GAFC {self.theorem3_gafc.min():.3g}, "
                f"pseudo-gradient {self.theorem3_pseudo_gradient.min():.3g} "
                f"({'holds' if self.theorem3_pseudo_gradient.min() > 0 else 'violated'}: pseudo-gradient dominant pole "
                f"{self.p_pseudo_gradient.max():.7f} at the IAFC's mu)"]


def comparison_laws(G: ct.StateSpace, des: IAFCDesign, dt: float, *, gain_margin: float,
                    F_L: ct.StateSpace | None = None) -> ComparisonLaws:
    """The GAFC and the pseudo-gradient over the IAFC's design range with the design model G
    (r -> u or y; Remark 4's weighting ``F_L``, None: I_n): see :class:`ComparisonLaws`.  Its
    independent parts (:func:`comparison_law_tasks`) run in parallel (:func:`run_parallel`)."""
    tasks, assemble = comparison_law_tasks(G, des.single.mu, des.speeds_hz, dt, gain_margin=gain_margin, F_L=F_L)
    return assemble(run_parallel(tasks))


def comparison_law_tasks(G: ct.StateSpace, mu: float, speeds_hz, dt: float, *, gain_margin: float,
                         F_L: ct.StateSpace | None = None) -> tuple[list, object]:
    """:func:`comparison_laws` as (tasks, assemble): five independent zero-argument tasks (the GAFC's gain,
    single and double tone, the longest first; Theorem 3's margins; the pseudo-gradient at the IAFC's
    ``mu``) and ``assemble(results)`` -> :class:`ComparisonLaws`, for a caller that runs them in a batch
    of its own (:func:`design_iafc`'s ``also``)."""
    speeds = np.asarray(speeds_hz, float)
    Gw = G if F_L is None else F_L * G
    smax = max(float(np.linalg.svd(H, compute_uv=False)[0]) for H in freqresp(Gw, speeds, dt))
    mu_ref = mu / smax ** 2

    def gain(harm):
        try:
            return choose_gain(G, "gafc", speeds, harm, dt, gain_margin=gain_margin, mu_ref=mu_ref, F_L=F_L)
        except ValueError:
            return None

    tasks = [lambda: gain([1]), lambda: gain([1, 2]),
             lambda: theorem3_margin_by_speed(G, "gafc", speeds, dt, F_L=F_L),
             lambda: theorem3_margin_by_speed(G, "pseudo_gradient", speeds, dt, F_L=F_L),
             lambda: law_poles_by_speed(G, "pseudo_gradient", mu, speeds, dt, F_L=F_L)]

    def assemble(results):
        g1, g2, t_g, t_p, p_p = results
        return ComparisonLaws(g1, g2, mu_ref, t_g, t_p, p_p)

    return tasks, assemble


@dataclass
class RangeChecks:
    """The chosen design beyond its own criterion.

    Attributes
    ----------
    low_hz, p_low : (L,) arrays
        Speeds below the range and the dominant pole there.
    engage_hz : float
        0 when the AFC is stable below the range, else speed_min (the AFC engages only above it).
    p_gafc : (S,) array
        The GAFC's largest loop pole at the IAFC's gain over the range.
    p_max_speed : float
        The dominant pole at the top speed.
    corollary4 : (N_COROLLARY,) array
        Corollary 4 (5.40) margin over speed_min .. 2 speed_max (positive: holds).
    corollary5_deg : float
        Largest |phase| of the diagonal of G F_R z^d there (Corollary 5, 5.60).
    """

    low_hz: np.ndarray
    p_low: np.ndarray
    engage_hz: float
    p_gafc: np.ndarray
    p_max_speed: float
    corollary4: np.ndarray
    corollary5_deg: float

    def log_lines(self, mu: float, speeds_hz) -> list[str]:
        bad = np.nonzero(self.p_low >= 1.0)[0]
        speeds = np.asarray(speeds_hz)
        return [f"afc: below the range, {self.low_hz[0]:g}-{self.low_hz[-1]:.3g} Hz: largest dominant pole {self.p_low.max():.5f}"
                + ("" if bad.size == 0 else f", unstable up to {self.low_hz[bad[-1]]:.3g} Hz: the AFC engages only above "
                   f"{self.engage_hz:g} Hz (measured speed)"),
                f"afc: GAFC at the same mu {mu:.4g}: largest closed-loop pole {self.p_gafc.max():.7f} over the range"
                + ("" if self.p_gafc.max() < 1 else
                   f" (unstable at {', '.join(f'{s:.0f}' for s in speeds[self.p_gafc >= 1])} Hz)")]


def range_checks(G: ct.StateSpace, F_R: ct.StateSpace, GF: ct.StateSpace, des: IAFCDesign, dt: float) -> RangeChecks:
    """Below the range (where the AFC may engage: configuration 2 cannot work near DC, G_ur2(1) = 0,
    so G F_R z^d -> M -> 0 with M's phase -> 90 deg), the GAFC at the same gain (as the thesis
    compares them, Figs. 6.15-6.19), the top speed, and Corollaries 4 and 5 up to twice the top
    speed, for the chosen d (``GF`` = G F_R of that d); the parts of :func:`range_check_tasks` one
    after the other."""
    tasks, assemble = range_check_tasks(G, F_R, GF, des.single.mu, des.d, des.speeds_hz, dt)
    return assemble([t() for t in tasks])


def range_check_tasks(G: ct.StateSpace, F_R: ct.StateSpace, GF: ct.StateSpace, mu: float, d: int, speeds_hz,
                      dt: float) -> tuple[list, object]:
    """:func:`range_checks` of the gain ``mu`` and delay ``d`` over ``speeds_hz`` as (tasks, assemble):
    independent zero-argument tasks and ``assemble(results)`` -> :class:`RangeChecks`."""
    speeds = np.asarray(speeds_hz, float)
    vmin, vmax = float(speeds[0]), float(speeds[-1])
    low = np.geomspace(BELOW_RANGE_FROM_HZ, vmin, N_BELOW_RANGE)[:-1]
    fc = np.linspace(vmin, 2 * vmax, N_COROLLARY)
    tasks = [lambda: gafc_pole_sweep(G, mu, speeds, dt),
             lambda: dominant_poles_by_speed(GF, mu, low, d, dt),
             lambda: float(dominant_poles_by_speed(GF, mu, [vmax], d, dt)[0]),
             lambda: corollary4_margin(G, F_R, d, fc, dt),
             lambda: float(np.abs(corollary5_phase_deg(G, F_R, d, fc, dt)).max())]

    def assemble(results):
        p_gafc, p_low, p_top, c4, c5 = results
        engage = 0.0 if not np.any(p_low >= 1.0) else vmin
        return RangeChecks(low, p_low, engage, p_gafc, p_top, c4, c5)

    return tasks, assemble


def pole_at_speed(Gv: ct.StateSpace, F_R: ct.StateSpace, mu: float, d: int, speed_hz: float, dt: float) -> float:
    """The dominant IAFC pole at one speed with the loop ``Gv`` (e.g. the model identified at
    that speed) and F_R: the convergence prediction a spinning record gives."""
    return float(dominant_poles_by_speed(Gv * F_R, mu, [speed_hz], d, dt)[0])


@dataclass
class ChirpAnalysis:
    """Ch. 5.7 for the chosen d and mu on the ramp 0 -> speed_max (see :func:`chirp_analysis`).

    ``speed_hz``, ``e_printed``, ``e_exact`` are the simulated ramps (n samples); ``rates`` maps
    a speed (Hz) to the printed law's measured free-response rate; ``p_model`` / ``p_ideal`` the
    printed law's frozen-time dominant pole over the design speeds with the actual E / with E = 0.
    """

    eta: float
    period_samples: float
    p_min: float
    p_max: float
    speed_limit_hz: float
    speed_limit_model_hz: float
    p_model: np.ndarray
    p_ideal: np.ndarray
    speed_hz: np.ndarray
    e_printed: np.ndarray
    e_exact: np.ndarray
    rates: dict
    divergence_hz: float
    exact_residual_end: float

    def log_line(self, vmax: float, ramp_s: float) -> str:
        return (f"afc: chirp 0-{vmax:g} Hz in {ramp_s:g} s (eta {self.eta:.3g} rad/sample^2, T = pi/eta = {np.pi / self.eta:.3g} "
                f"samples): Theorem 5 (5.65) predicts loop poles in [{self.p_min:.9f}, {self.p_max:.9f}]; the printed law "
                "(5.61) measured " + ", ".join(f"{r:.4f} at {f:g} Hz" for f, r in self.rates.items())
                + f"; frozen-stable up to {self.speed_limit_hz:.0f} Hz (E = 0), {self.speed_limit_model_hz:.0f} Hz (actual E); "
                "the encoder-phase law this stage designs has no such limit")


def chirp_analysis(GF: ct.StateSpace, mu: float, d: int, speeds_hz, vmax: float, ramp_s: float, dt: float) -> ChirpAnalysis:
    """Theorem 5's LTI approximation (5.65) on the ramp 0 -> vmax in ramp_s predicts loop poles
    within (1 -/+ mu)^(1/T) of the circle, T = pi / eta; the printed regressor (5.61) leads the
    phase by w d / 2 only, so its frozen-time pole (with the actual E: the IAFC of (6.19) with
    advance d / 2) is compared with the law the stage designs (advance d from the encoder angle),
    and the printed law is simulated on the ramp (E = 0, :func:`ambdesign.afc.chirp.simulate`).

    Parameters
    ----------
    GF : StateSpace
        G F_R of the chosen d.
    mu : float
        The chosen gain.
    d : int
        The chosen delay (samples).
    speeds_hz : (S,) array
        The design range (Hz).
    vmax, ramp_s : float
        Top speed of the ramp (Hz) and its duration (s).
    """
    speeds = np.asarray(speeds_hz, float)
    n = int(round(ramp_s / dt))
    eta = 2 * np.pi * vmax * dt / (2 * n)  # w(t) = 2 eta t reaches w_max at the end of the ramp
    lo, hi = chirp.theorem5_rate_bounds(mu, eta, d)
    p_model = dominant_poles_by_speed(GF, mu, speeds, d / 2, dt)
    p_ideal = np.array([chirp.frozen_pole(mu, d, th) for th in chirp.printed_phase_error(2 * np.pi * speeds * dt, d)])
    bad = np.nonzero(p_model >= 1.0)[0]
    e_printed, _ = chirp.simulate(mu, d, eta, n, law="printed")
    e_exact, _ = chirp.simulate(mu, d, eta, n, law="exact")
    k = np.arange(n)
    rates = {f: chirp.homogeneous_rate(mu, d, eta, int(f / vmax * n), 600) for f in (0.1 * vmax, 0.4 * vmax, 0.7 * vmax)}
    over = np.abs(e_printed[d + 1:]) > 1.0  # where the printed law's |e| first exceeds the disturbance
    return ChirpAnalysis(eta=eta, period_samples=np.pi / eta * (1 if d % 2 == 0 else 2),  # Theorem 5 (a)
                         p_min=lo, p_max=hi, speed_limit_hz=chirp.frozen_speed_limit(mu, d, dt, vmax),
                         speed_limit_model_hz=float(vmax if bad.size == 0 else speeds[max(bad[0] - 1, 0)]),
                         p_model=p_model, p_ideal=p_ideal, speed_hz=k / n * vmax, e_printed=e_printed, e_exact=e_exact,
                         rates=rates, divergence_hz=float(k[d + 1:][over][0] / n * vmax) if np.any(over) else np.nan,
                         exact_residual_end=float(np.abs(e_exact[-200:]).max()))


@dataclass
class ConvergenceCurves:
    """The data of the stage's convergence figures (Figs. 5.5, 6.4, 6.5, 6.10, 6.13, 6.14).

    Attributes
    ----------
    by_delay : list of (d, mu, (S,) array)
        The dominant pole over the range for each delay with a stable gain, at that gain.
    mus : (30,) array
        Gains around the chosen one; ``locus`` maps a speed (Hz) to the dominant pole over them
        at the chosen d, ``locus_ideal`` is Theorem 4's (E = 0).
    f_hz : (400,) array; diagonal : dict
        d -> (400, 4) complex diagonal of G F_R z^d (ideally 1).
    """

    by_delay: list
    mus: np.ndarray
    locus: dict
    locus_ideal: np.ndarray
    f_hz: np.ndarray
    diagonal: dict


def convergence_curves(GF_by_d: dict, des: IAFCDesign, dt: float) -> ConvergenceCurves:
    """Dominant-pole curves per delay, the gain locus at three speeds and the diagonal of
    G F_R z^d over frequency, for the figures: the tasks of :func:`convergence_curve_tasks`,
    run in parallel (:func:`run_parallel`)."""
    tasks, assemble = convergence_curve_tasks(GF_by_d, des.single, dt)
    return assemble(run_parallel(tasks))


def convergence_curve_tasks(GF_by_d: dict, single: AFCChoice, dt: float) -> tuple[list, object]:
    """:func:`convergence_curves` of the single-tone choice ``single`` (its d, mu, speeds and the
    table of every delay) as (tasks, assemble): independent zero-argument tasks, one per curve (a
    delay's curve at its chosen gain the search did not keep, the gain locus at each of three speeds,
    the diagonal of each delay's G F_R z^d), and ``assemble(results)`` -> :class:`ConvergenceCurves`,
    for a caller that runs them in a batch of its own (:func:`design_iafc`'s ``also``; issue 19: the
    figures' numerics in the design's batch, the figure process only draws)."""
    speeds, mu, d = single.speeds_hz, single.mu, single.d
    rows = [(dd, next(x for x in single.table if x[0] == dd)[1]) for dd in sorted(GF_by_d)]
    rows = [(dd, m) for dd, m in rows if np.isfinite(m)]
    mus = np.geomspace(mu / 10, mu * 8, 30)
    at = (speeds[0], speeds[len(speeds) // 2], speeds[-1])
    # a delay's curve at its chosen gain is the one the search computed (single.p_by_delay: the same loop, gain and
    # speeds, so the same values)
    known = single.p_by_delay
    todo = [(dd, m) for dd, m in rows if dd not in known]
    f = np.geomspace(1.0, 0.5 / dt * 0.99, 400)
    # the figure's curves: one Schur form per loop and a triangular solve per frequency (freqresp_schur, O(n^2) per
    # point; issue 19) instead of an LU per frequency; the same values to about 1e-12, far below what a plot shows
    delays = sorted(GF_by_d)
    tasks = ([(lambda dd=dd, m=m: dominant_poles_by_speed(GF_by_d[dd], m, speeds, dd, dt)) for dd, m in todo]
             + [(lambda s=s: [dominant_afc_pole(GF_by_d[d], iafc_matrices(m, [2 * np.pi * s * dt], d, 4)) for m in mus])
                for s in at]
             + [(lambda dd=dd: np.einsum("fii->fi", freqresp_schur(GF_by_d[dd], f, dt)
                                         * np.exp(2j * np.pi * f * dd * dt)[:, None, None])) for dd in delays])

    def assemble(results):
        for r in results:  # a curve that failed fails the figures, here, not the design's batch (_figure_only)
            if isinstance(r, Exception):
                raise r
        computed = dict(zip([dd for dd, _ in todo], results[:len(todo)]))
        by_delay = [(dd, m, known[dd] if dd in known else computed[dd]) for dd, m in rows]
        locus = dict(zip(at, results[len(todo):len(todo) + len(at)]))
        diagonal = dict(zip(delays, results[len(todo) + len(at):]))
        return ConvergenceCurves(by_delay, mus, locus, np.array([dominant_pole(m, d, 1) for m in mus]), f, diagonal)

    return [_figure_only(t) for t in tasks], assemble


def _figure_only(task):
    """``task`` whose exception is returned, not raised (no curve is an exception): the curves run in
    :func:`design_iafc`'s batch, where an exception would refuse the design (the stage's GateError); a
    figure's failure must not."""
    def run():
        try:
            return task()
        except Exception as exc:  # noqa: BLE001 (re-raised by assemble, on the figures' side)
            return exc
    return run


# ------------------------------------------------------------- the prediction from the sweep FRD ------------
def frd_closed_loop(P: np.ndarray, K_f, configuration: int, objective: str, f_hz: np.ndarray | None = None) -> np.ndarray:
    """The loop the AFC drives (G_ur1/G_yr1 or G_ur2/G_yr2) at each sweep frequency, from the
    plant's FRD and the known LQGi, by exact algebra (eqs. 6.3, 6.4 with the measured plant).

    With u = K_e (-y) + K_r r1 (+ r2 at the plant input) and y = P u:
    G_ur1 = (I + K_e P)^-1 K_r, G_yr1 = P G_ur1, G_ur2 = (I + K_e P)^-1 (u = u_K + r2), G_yr2 = P G_ur2.

    Parameters
    ----------
    P : (F, n, n) complex array
        The plant u (V) -> y (um) at the sweep frequencies.
    K_f : (F, n, 2 n) complex array, or StateSpace
        The LQGi [e, r1] -> u (``afc.h5``'s ``lqgi_r1``) at the same frequencies, or the LQGi
        itself, evaluated at ``f_hz``.
    configuration : {1, 2}
    objective : {"u", "y"}
    f_hz : (F,) array, optional
        The sweep frequencies (Hz); needed when ``K_f`` is a StateSpace.

    Returns
    -------
    (F, n, n) complex array
    """
    P = np.asarray(P, complex)
    n = P.shape[-1]
    if isinstance(K_f, ct.StateSpace):
        K_f = freqresp(K_f, np.asarray(f_hz, float), K_f.dt)
    Ke, Kr = K_f[:, :, :n], K_f[:, :, n:]
    S = np.linalg.inv(np.eye(n)[None] + Ke @ P)  # (I + K_e P)^-1
    Gu = S @ Kr if configuration == 1 else S
    return Gu if objective == "u" else P @ Gu


#: The poles of the correction's basis 1, 1/z, 1/(z - a), 1/(z + a) (:func:`_tone_correction`): distinct, so
#: the loop stays diagonalisable (no Jordan chain: the AFC-state participation of
#: :func:`ambdesign.afc.analysis.afc_poles` needs the eigenvectors).
CORRECTION_POLE = 0.5


def _tone_correction(X: np.ndarray, dX: np.ndarray, w: float, dt: float) -> ct.StateSpace:
    """The real filter C(z) = A0 + A1 / z + A2 / (z - a) + A3 / (z + a), a = CORRECTION_POLE, with
    C(e^{jw}) = X and dC(e^{jw})/dw = dX (n x n complex; w in rad/sample): the FRD's relative
    correction of the model's loop at the tone, in value and slope.  Real coefficients make
    C(e^{-jw}) = conj(X), the value the real sine's second tone -w sees.  X = I, dX = 0 gives C = I.

    Four real unknowns per entry against the real and imaginary parts of the two conditions: one
    4 x 4 real solve shared by the entries.  Realised with three states per channel (poles 0, a, -a)."""
    a = CORRECTION_POLE
    z = np.exp(1j * w)
    b = np.array([1.0, 1 / z, 1 / (z - a), 1 / (z + a)])  # basis at the tone
    db = 1j * z * np.array([0.0, -1 / z ** 2, -1 / (z - a) ** 2, -1 / (z + a) ** 2])  # d/dw
    M = np.vstack([b.real, b.imag, db.real, db.imag])
    X, dX = np.asarray(X, complex), np.asarray(dX, complex)
    rhs = np.stack([X.real, X.imag, dX.real, dX.imag]).reshape(4, -1)
    A0, A1, A2, A3 = np.linalg.solve(M, rhs).reshape((4,) + X.shape)
    n = X.shape[0]
    I = np.eye(n)
    Ac = np.kron(np.diag([0.0, a, -a]), I)
    Bc = np.vstack([I, I, I])
    return ct.ss(Ac, Bc, np.hstack([A1, A2, A3]), A0, dt)


def frd_mismatch_at(G: ct.StateSpace, frd_hz: np.ndarray, G_frd: np.ndarray, speed_hz: float,
                    dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(X, dX/dw): the loop's relative mismatch X = G(e^{jw})^-1 G_frd(w) at the speed and its slope
    per rad/sample, from the quadratic (Lagrange) interpolant of X through the three sweep points
    nearest the speed (the FRD's slope is needed: the pole sits off the unit circle, where the
    loop's value moves with its derivative).  X, not G_frd, is interpolated: G_frd's phase turns by
    the loop's delay between sweep points, X is near I where the model is good.

    Raises
    ------
    ValueError
        When the speed is outside the sweep's range (no extrapolation) or the sweep has fewer than
        three points.
    """
    f = np.asarray(frd_hz, float)
    if np.any(np.diff(f) <= 0):
        raise ValueError("the sweep FRD's frequencies must increase strictly")
    if len(f) < 3 or not f[0] <= speed_hz <= f[-1]:
        raise ValueError(f"speed {speed_hz:g} Hz outside the sweep FRD's range {f[0]:g}-{f[-1]:g} Hz "
                         "(or fewer than 3 sweep points): no FRD-based prediction there")
    k = int(np.argsort(np.abs(f - speed_hz))[0])
    k = min(max(k, 1), len(f) - 2)
    idx = [k - 1, k, k + 1]
    Gm = freqresp(G, f[idx], dt)
    Xs = [np.linalg.solve(Gm[i], np.asarray(G_frd[j], complex)) for i, j in enumerate(idx)]
    x = f[idx]
    X = sum(Xs[i] * np.prod([(speed_hz - x[j]) / (x[i] - x[j]) for j in range(3) if j != i]) for i in range(3))
    dXdf = sum(Xs[i] * sum(np.prod([(speed_hz - x[m]) / (x[i] - x[m]) for m in range(3) if m not in (i, j)])
                           / (x[i] - x[j]) for j in range(3) if j != i) for i in range(3))
    return X, dXdf / (2 * np.pi * dt)


def frd_pole_at_speed(G: ct.StateSpace, F_R: ct.StateSpace, mu: float, d: int, speed_hz: float, dt: float,
                      frd_hz: np.ndarray, G_frd: np.ndarray, H: ct.StateSpace | None = None) -> float:
    """The dominant IAFC pole at one speed with the loop's value and slope at the tone taken from
    the sweep FRD.

    The model path (:func:`pole_at_speed`) solves det(I - G F_R K_IAFC) = 0 (6.19, Corollary 4 with
    the actual E) exactly with the design model G.  Here the same equation is solved with the loop
    G C F_R, C of :func:`_tone_correction` with C = X and dC/dw = dX/dw at the tone w = 2 pi speed dt,
    X = G^-1 G_frd (:func:`frd_mismatch_at`): the loop has the FRD's value and slope at the tone,
    (G C F_R)(e^{jw}) = G_frd F_R.  Where the FRD equals the model, C = I and the two predictions are
    the same.

    Parameters
    ----------
    G : StateSpace
        The design model's loop r -> u (or y), n x n (``afc.h5``'s G_ur).
    F_R : StateSpace
        The chosen inversion filter.
    mu, d : float, int
        The IAFC's gain and delay (phase advance d).
    frd_hz : (F,) array, increasing; G_frd : (F, n, n) complex array
        The loop from the sweep (:func:`frd_closed_loop`).
    H : StateSpace, optional
        The IAFC's DC blocker (:func:`ambdesign.afc.sim.dc_block`, scalar times I_n): the loop
        that runs is H G C F_R.

    Raises
    ------
    ValueError
        When the speed is outside the sweep's range (no extrapolation).
    """
    return float(dominant_poles_by_speed(frd_loop_at_speed(G, F_R, speed_hz, dt, frd_hz, G_frd, H), mu, [speed_hz],
                                         d, dt)[0])


def frd_loop_at_speed(G: ct.StateSpace, F_R: ct.StateSpace, speed_hz: float, dt: float, frd_hz: np.ndarray,
                      G_frd: np.ndarray, H: ct.StateSpace | None = None) -> ct.StateSpace:
    """The loop (H) G C F_R of :func:`frd_pole_at_speed`: the design model's loop with the sweep FRD's
    value and slope at the tone (C of :func:`_tone_correction`).  Arguments as there."""
    X, dX = frd_mismatch_at(G, frd_hz, G_frd, speed_hz, dt)
    loop = G * _tone_correction(X, dX, 2 * np.pi * speed_hz * dt, dt) * F_R
    return loop if H is None else H * loop
