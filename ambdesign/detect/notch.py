"""Speed-tracking notch of the residual evaluation: the synchronous (1x, 2x ...) part of each
residual removed before the norm of eq. 4.21, along the measured encoder angle.

Why the residual needs it.  The unbalance of a spinning rotor is a synchronous force at the
bearings: an input-channel disturbance, which the GTDF bank is built to flag (on the bench, with
the LQGi alone, the residual norms reach 2.2-4.8 times the thresholds at 50 and 500 Hz); the
sensor runout is a synchronous output disturbance.  The residual generator is an open-loop
quantity (r = M(z)(y - P(z) u) on a consistent model), so no controller changes what the
unbalance writes into it: an IAFC running (thesis ch. 6) moves the synchronous content from u
into y or back, but the residual of the true plant input still reads the unbalance force, and
feeding the bank only the feedback part of u (u minus the AFC's injection) adds the injection as
a second unmodelled synchronous input rather than cancelling the first (closed form in
``tests/test_detect_notch.py``).  The rotation speed and angle are rig-visible (the encoder the
AFC reads), so the residual is evaluated with the synchronous lines removed.

The filter.  Per harmonic h and residual component, the adaptive noise canceller with the
encoder's reference (Glover 1977; the IAFC's law 6.17 with no plant, d = 0):

    e(t)     = r(t) - sum_h [a_h(t) sin(h theta(t)) + b_h(t) cos(h theta(t))]
    a_h(t+1) = a_h(t) + 2 mu e(t) sin(h theta(t)),   b_h(t+1) = b_h(t) + 2 mu e(t) cos(h theta(t))

At a constant speed with one harmonic it is exactly the LTI notch

    E(z) / R(z) = (z^2 - 2 cos(w) z + 1) / (z^2 - 2 (1 - mu) cos(w) z + 1 - 2 mu),  w = 2 pi h f dt,

with a zero pair on the unit circle at w (a steady synchronous tone is removed exactly) and a pole
pair at radius sqrt(1 - 2 mu): the -3 dB bandwidth is mu / (pi dt) Hz, so mu = pi B dt for the
recipe's bandwidth B (``detect.decision.notch_bandwidth_hz``).  Under a speed ramp the reference
follows the measured angle, so the notch tracks the speed; the amplitude is followed with the
time constant 1 / (pi B).  At standstill (speed 0) the canceller is off: the residual passes
unchanged and its weights are held at zero, so every standstill result (the fault scenarios, the
standstill healthy run, the thresholds' calibration record) is the same with and without it.

The DC tracker.  Spinning, the operating point of the residual moves: at standstill the LQGi
holds the *measured* position at 0, so the rotor sits off-centre by the runout at the stop angle
and the calibrated u_0 holds it there; spinning, the runout averages out and the rotor
re-centres (bench, 500 Hz: u2 moves by 0.0094 V, residual 2 by 1.45 thresholds).  The same
canceller with h = 0 (``notch_dc_bandwidth_hz`` f_c, a first-order high-pass) follows it while
the rotor spins.

What it costs, by design.  A fault at exactly a notched harmonic of the rotation frequency
(within about +-B/2 of h f) is not detected: it is indistinguishable from the unbalance.  A
constant (bias) fault while spinning is flagged at its onset and then forgotten by the DC
tracker in about 1 / (2 pi f_c).  Faults at other tones reach the decision through
|E/R| = 1 - O((B / 2 delta)^2) for a tone delta Hz from the line (-0.1 dB at 10 B from it).

What it does not fix (measured on the bench, LQGi alone, 3.5 x max thresholds): the spin-up from
rest.  In the first rotations the runout changes from its standstill value at frequencies below
the notch's bandwidth, where no notch can tell it from DC; the residual reaches 4.5 thresholds
in the first 0.3 s of a 100 Hz/s ramp.  On 167 Hz/s ramps, once past the first 0.5 s, the
notched residual stays below 0.7 thresholds.  A spin-up needs the runout itself removed from y (a slow-roll runout map
on the encoder angle), which this module does not do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np


def notch_mu(bandwidth_hz: float, dt: float) -> float:
    """The canceller's step mu = pi B dt for a -3 dB bandwidth of B Hz (module docstring)."""
    mu = float(np.pi * bandwidth_hz * dt)
    if not 0.0 < mu < 0.25:
        raise ValueError(f"a notch bandwidth of {bandwidth_hz:g} Hz at dt = {dt:g} s gives mu = {mu:g}, outside (0, 0.25)")
    return mu


def notch_response(f_hz: np.ndarray, line_hz: float, bandwidth_hz: float, dt: float) -> np.ndarray:
    """E/R of the single-harmonic notch at a constant line ``line_hz``, at ``f_hz`` (the closed
    form of the module docstring)."""
    mu = notch_mu(bandwidth_hz, dt)
    w = 2 * np.pi * line_hz * dt
    z = np.exp(2j * np.pi * np.asarray(f_hz, float) * dt)
    return (z**2 - 2 * np.cos(w) * z + 1) / (z**2 - 2 * (1 - mu) * np.cos(w) * z + 1 - 2 * mu)


@numba.njit(cache=True)
def _cancel(r, s, c, active, mu):  # pragma: no cover - compiled
    n, m = r.shape
    k = s.shape[1]
    e = np.empty_like(r)
    a = np.zeros((k, m))
    b = np.zeros((k, m))
    for t in range(n):
        if not active[t]:
            for j in range(m):
                e[t, j] = r[t, j]
            a[:, :] = 0.0
            b[:, :] = 0.0
            continue
        for j in range(m):
            est = 0.0
            for h in range(k):
                est += a[h, j] * s[t, h] + b[h, j] * c[t, h]
            e[t, j] = r[t, j] - est
        for j in range(m):
            g = 2.0 * e[t, j]
            for h in range(k):
                a[h, j] += g * mu[h] * s[t, h]
                b[h, j] += g * mu[h] * c[t, h]
    return e


def canceller_lines(harmonics, bandwidth_hz: float, dt: float, dc_bandwidth_hz: float = 0.0):
    """(harmonics h, steps mu) of the canceller of :func:`synchronous_notch`: the DC tracker
    (h = 0, mu_0 = pi f_c dt) first when ``dc_bandwidth_hz`` f_c > 0, then each harmonic with
    mu = pi B dt (:func:`notch_mu`).  The deployed C bank takes the same lines
    (:func:`ambdesign.deploy.spec.notch_params`)."""
    h = [float(x) for x in harmonics]
    mu = [notch_mu(bandwidth_hz, dt)] * len(h)
    if dc_bandwidth_hz > 0:
        h, mu = [0.0] + h, [notch_mu(dc_bandwidth_hz, dt)] + mu
    return h, mu


def synchronous_notch(r: np.ndarray, angle: np.ndarray, speed_hz: np.ndarray, harmonics, bandwidth_hz: float,
                      dt: float, dc_bandwidth_hz: float = 0.0, on_from: int = 0) -> np.ndarray:
    """The residual ``r`` (n, m) with its synchronous lines removed (module docstring).

    Parameters
    ----------
    r : ndarray, shape (n, m)
        Residual components, one row per sample.
    angle : ndarray, shape (n,)
        Encoder angle theta (rad).
    speed_hz : ndarray, shape (n,)
        Measured speed (Hz); the canceller runs where it is above 0 (at standstill the residual
        passes unchanged and the weights are held at zero).
    harmonics : sequence of int
        The notched harmonics h of the rotation (1: synchronous; 2: twice the speed).
    bandwidth_hz : float
        -3 dB bandwidth B of each notch (Hz); mu = pi B dt.
    dt : float
        Sample time (s).
    dc_bandwidth_hz : float
        Corner f_c of the DC tracker that runs with the notches (0: none): the harmonic h = 0 of
        the same canceller, b(t+1) = b(t) + 2 mu_0 e(t), a first-order high-pass with its corner at
        f_c (mu_0 = pi f_c dt).  It follows the operating point, which moves when the rotor spins
        (:class:`ambdesign.recipe.DecisionSpec`, ``notch_dc_bandwidth_hz``).
    on_from : int
        First sample the canceller adapts (the decision's arming time): before it the residual
        passes unchanged, so the bank's own start-up transient (its filters start from zero
        state) is not learnt as a DC or synchronous part and released slowly afterwards.

    Returns
    -------
    ndarray, shape (n, m)
        e(t), the canceller's error: the residual without its synchronous lines.
    """
    r = np.ascontiguousarray(np.atleast_2d(np.asarray(r, float)).reshape(len(r), -1))
    h, mu = canceller_lines(harmonics, bandwidth_hz, dt, dc_bandwidth_hz)
    if len(h) == 0:
        return r.copy()
    ph = np.asarray(angle, float)[:, None] * np.asarray(h)[None, :]
    active = np.asarray(speed_hz, float) > 0.0
    active[: int(on_from)] = False
    mu = np.asarray(mu)
    return _cancel(r, np.ascontiguousarray(np.sin(ph)), np.ascontiguousarray(np.cos(ph)), active, mu)


#: Time constants of the DC tracker a record started on a spinning rotor waits before the decision
#: reads it (:func:`dc_settling_s`).
DC_SETTLING_TIME_CONSTANTS = 6.0


def dc_settling_s(dec) -> float:
    """Six time constants of the DC tracker, 6 / (2 pi f_c) (s; 1.91 s at 0.5 Hz; 0 without one):
    a record that starts the bank and the tracker from zero state on a spinning rotor (a rig runs
    them from the levitation on) is read by the decision only after it, when e^-6 (0.25 %) of the
    start-up offset is left.  The thresholds' calibration records at speed and verify's
    constant-speed healthy and fault runs read alike.  Three time constants (5 % left) were
    enough against thresholds of 3.5 times the healthy maximum, not against the false-alarm
    rule's: bench, LQGi alone, 500 Hz, residual 2 at 1.15 of its false-alarm threshold 0.95 s
    after arming, 0.97 at 1.5 s, at most 0.79 from 1.8 s on (and 0.72 over the next 58 s)."""
    fc = dec.notch_dc_bandwidth_hz
    if fc == "auto":
        raise ValueError("the decision reads the residual with the DC tracker's corner the detect stage chose: resolve "
                         "notch_dc_bandwidth_hz auto first (ambdesign.detect.report.resolve_notch, or as_designed from detect.h5)")
    return DC_SETTLING_TIME_CONSTANTS / (2 * np.pi * fc) if fc > 0 else 0.0


def evaluate(r: np.ndarray, angle: np.ndarray | None, speed_hz: np.ndarray | None, dec, dt: float) -> np.ndarray:
    """The residual as the decision reads it: :func:`synchronous_notch` with the recipe's
    ``detect.decision`` notches (``notch_harmonics``, ``notch_bandwidth_hz``,
    ``notch_dc_bandwidth_hz``); ``r`` itself at standstill (``speed_hz`` None or below the
    notches' speed everywhere), so standstill results do not depend on the notches."""
    if speed_hz is None or not np.any(np.asarray(speed_hz) > 0.0):
        return r
    for key in ("notch_bandwidth_hz", "notch_dc_bandwidth_hz"):
        if getattr(dec, key) == "auto":
            raise ValueError(f"the decision reads the residual with the canceller the detect stage chose: resolve {key} "
                             "auto first (ambdesign.detect.report.resolve_notch, or as_designed from detect.h5)")
    return synchronous_notch(r, angle, speed_hz, dec.notch_harmonics, dec.notch_bandwidth_hz, dt,
                             dec.notch_dc_bandwidth_hz)


# ------------------------------------------------------------------ the bandwidths by a rule ---------
#: Name of :func:`bandwidth_rule` in an artefact's metrics (``notch_bandwidth_rule``).
BANDWIDTH_RULE = "speed_ramp_tracking"


def line_amplitudes(r: np.ndarray, angle: np.ndarray, harmonics) -> tuple[np.ndarray, np.ndarray]:
    """The DC part and the synchronous lines of a record at constant speed, by least squares on
    the encoder angle: r(t) ~ d + sum_h Re(g_h exp(j h theta(t))).

    Parameters
    ----------
    r : ndarray, shape (n, m)
        Residual components of a record at one constant speed (rig-visible: the residual generator
        on the recorded u and y).
    angle : ndarray, shape (n,)
        Encoder angle theta (rad).
    harmonics : sequence of int
        The harmonics h of the rotation.

    Returns
    -------
    d : ndarray, shape (m,)
        The DC part of each component.
    g : ndarray, shape (len(harmonics), m), complex
        g_h: the complex amplitude of each component's line at h (the phase referred to the encoder's
        zero, so lines recorded at different speeds can be subtracted).
    """
    r = np.atleast_2d(np.asarray(r, float)).reshape(len(r), -1)
    th = np.asarray(angle, float)
    cols = [np.ones_like(th)]
    for h in harmonics:
        cols += [np.cos(h * th), -np.sin(h * th)]
    X = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(X, r, rcond=None)
    g = coef[1::2] + 1j * coef[2::2]
    return coef[0], g


def ramp_lag_norm(slopes: np.ndarray, ramp_hz_per_s: float, bandwidth_hz: float) -> float:
    """The windowed RMS norm (eq. 4.21's ||r_i|| over a whole number of periods) of the canceller's
    tracking error on a linear speed ramp: each line g_h(Omega) followed with the time constant
    1 / (pi B) (module docstring) lags by alpha dg_h/dOmega / (pi B), a sinusoid of that complex
    amplitude, so the norm is ||alpha g'|| / (sqrt(2) pi B) over all components and harmonics.

    ``slopes`` (k, m) complex: dg_h/dOmega per harmonic and component (per Hz of speed);
    ``ramp_hz_per_s`` alpha."""
    s = np.asarray(slopes)
    return float(abs(ramp_hz_per_s) * np.sqrt(np.sum(np.abs(s) ** 2)) / (np.sqrt(2.0) * np.pi * bandwidth_hz))


def dc_lag_norm(dc_slope: np.ndarray, ramp_hz_per_s: float, dc_bandwidth_hz: float) -> float:
    """The norm of the DC tracker's lag on a linear speed ramp: the first-order high-pass with the
    corner f_c (time constant 1 / (2 pi f_c)) lags a DC part moving at alpha dd/dOmega by
    ||alpha d'|| / (2 pi f_c), a constant vector."""
    return float(abs(ramp_hz_per_s) * np.linalg.norm(np.asarray(dc_slope, float)) / (2 * np.pi * dc_bandwidth_hz))


@dataclass
class BandwidthChoice:
    """Outcome of :func:`bandwidth_rule` (what a stage writes into its metrics)."""

    rule: str
    bandwidth_hz: float  # B of every notched harmonic
    dc_bandwidth_hz: float  # f_c of the DC tracker
    ramp_hz_per_s: float  # alpha
    fraction: float  # kappa: the share of each threshold the tracking error may take
    line_slope: np.ndarray  # (m,) per residual: sqrt(sum_h ||dg_h/dOmega||^2), the steepest segment
    dc_slope: np.ndarray  # (m,) per residual: ||dd/dOmega||, the steepest segment
    governing: tuple[int, int]  # the residual (0-based) that set B, and the one that set f_c
    blind_band_hz: float  # +-B/2 around each notched line: faults there are not detected

    def metrics(self) -> dict:
        return {"notch_bandwidth_rule": self.rule, "notch_bandwidth_hz": self.bandwidth_hz,
                "notch_dc_bandwidth_hz": self.dc_bandwidth_hz, "notch_ramp_hz_per_s": self.ramp_hz_per_s,
                "notch_tracking_fraction": self.fraction, "notch_line_slope_per_hz": self.line_slope.tolist(),
                "notch_dc_slope_per_hz": self.dc_slope.tolist(), "notch_blind_band_hz": self.blind_band_hz}


def _steepest(speeds: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Per component (last axis, after summing squares over the others), the largest
    ||Delta value|| / Delta speed over consecutive recorded speeds."""
    order = np.argsort(speeds)
    s, v = speeds[order], values[order]
    dv = np.diff(v, axis=0) / np.diff(s).reshape((-1,) + (1,) * (v.ndim - 1))
    per = np.sqrt(np.sum(np.abs(dv) ** 2, axis=tuple(range(1, dv.ndim - 1)))) if dv.ndim > 2 else np.abs(dv)
    return per.max(axis=0)


def bandwidth_rule(speeds_hz, dc, lines, eps, ramp_hz_per_s: float, dt: float, fraction: float = 0.25,
                   min_hz: float = 0.0) -> BandwidthChoice:
    """The notch bandwidth B and the DC tracker's corner f_c from rig-visible data: the narrowest
    ones whose tracking error on the spindle's speed ramp stays within ``fraction`` of every
    threshold (rule ``speed_ramp_tracking``).

    The synchronous lines g_h(Omega) and the DC part d(Omega) of each residual are measured on the
    healthy records at the recorded constant speeds (:func:`line_amplitudes`; the residual is an
    open-loop quantity, so the records' controller does not matter).  Between two recorded speeds
    the rule takes them linear in Omega; on a ramp alpha the canceller lags by
    :func:`ramp_lag_norm` and the DC tracker by :func:`dc_lag_norm`.  So

        B   = alpha max_i sqrt(sum_h ||g_h,i'||^2) / (sqrt(2) pi kappa eps_i),
        f_c = alpha max_i ||d_i'|| / (2 pi kappa eps_i),

    each at least ``min_hz`` (a floor, e.g. the speed record's line width when the reference is not
    the encoder), with g' and d' the steepest segment between recorded speeds.  The narrowest
    bandwidth blinds the least: a fault within B/2 of a notched line is not detected.

    Parameters
    ----------
    speeds_hz : sequence of float, length p >= 2
        The positive recorded speeds (Hz).
    dc : array_like, shape (p, m)
        The DC part of each residual component at each speed (:func:`line_amplitudes`).
    lines : array_like, shape (p, k, m), complex
        The lines g_h at each speed.
    eps : array_like, length n_res, or (m,)
        The thresholds eps_i; with ``m`` components grouped into residuals by equal size
        (m / n_res each), as the bank's rank-one projectors give one component per residual.
    ramp_hz_per_s : float
        alpha: the speed ramp the spindle runs (e.g. afc.speed_max_hz / afc.chirp_ramp_s).
    dt : float
        Sample time (s): B and f_c stay below the canceller's stability limit (:func:`notch_mu`).
    fraction : float
        kappa in (0, 1): the share of the threshold the tracking error may take (the rest is the
        noise the false-alarm rule calibrated).
    min_hz : float
        Floor on B and f_c (Hz).

    Returns
    -------
    BandwidthChoice
    """
    s = np.asarray(speeds_hz, float)
    if s.size < 2 or np.any(s <= 0) or len(set(s.tolist())) != s.size:
        raise ValueError(f"the notch bandwidth rule needs two or more distinct positive recorded speeds, got {s.tolist()}")
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"the tracking fraction must lie in (0, 1), got {fraction:g}")
    dc, lines = np.asarray(dc, float), np.asarray(lines, complex)
    eps = np.asarray(eps, float)
    m = dc.shape[1]
    if m % eps.size:
        raise ValueError(f"{m} residual components do not split into {eps.size} residuals")
    per = m // eps.size
    lslope = _steepest(s, lines)  # (m,)
    dslope = _steepest(s, dc)
    lres = np.sqrt(np.add.reduceat(lslope**2, np.arange(0, m, per)))
    dres = np.sqrt(np.add.reduceat(dslope**2, np.arange(0, m, per)))
    b = abs(ramp_hz_per_s) * lres / (np.sqrt(2.0) * np.pi * fraction * eps)
    f = abs(ramp_hz_per_s) * dres / (2 * np.pi * fraction * eps)
    B, fc = max(float(b.max()), min_hz), max(float(f.max()), min_hz)
    notch_mu(B, dt)  # within the canceller's stability range, else ValueError
    if fc > 0:
        notch_mu(fc, dt)
    return BandwidthChoice(BANDWIDTH_RULE, B, fc, float(ramp_hz_per_s), float(fraction), lres, dres,
                           (int(b.argmax()), int(f.argmax())), B / 2)
