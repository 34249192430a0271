"""Model quality figures of ch. 2.1: closed-loop simulation fit on a validation record, FRD error
against the sine sweep, and pole bookkeeping."""

from __future__ import annotations

import control as ct
import numpy as np

from ..lti import freqresp
from ..sim.engine import Diagram


def closed_loop_fit(model, K: ct.StateSpace, excitation: np.ndarray, y_meas: np.ndarray, dt: float) -> np.ndarray:
    """Fit (percent, per output) of the model simulated in closed loop with the initial
    controller K (u = K(-y) + excitation) against the measured y:
    100 (1 - ||y - y_hat|| / ||y - mean(y)||), means removed (the measured record carries the
    gravity/runout offsets the linear model does not)."""
    n = len(excitation)
    d = Diagram(dt)
    d.exogenous("exc", excitation)
    d.constant("zero", np.zeros(4))
    d.lti("P", model, ["u"], ["y"])
    d.gain("e", np.hstack([np.eye(4), -np.eye(4)]), ["zero", "y"], ["e"])
    d.lti("K", K, ["e"], ["v"])
    d.gain("sum", np.hstack([np.eye(4), np.eye(4)]), ["v", "exc"], ["u"])
    yh = d.run(n, log=["y"])["y"]
    ym = y_meas - y_meas.mean(axis=0)
    yh = yh - yh.mean(axis=0)
    return 100.0 * (1.0 - np.linalg.norm(ym - yh, axis=0) / np.linalg.norm(ym, axis=0))


def _band_median(e: np.ndarray, sel: np.ndarray, log_spaced) -> float:
    """The median of the per-element errors ``e`` (F_band, 4, 4) over the band's log-spaced points
    (``log_spaced`` (F,) bool over the whole sweep, None: all points)."""
    return float(np.median(e if log_spaced is None else e[np.asarray(log_spaced, bool)[sel]]))


def frd_error_db(model, f_hz: np.ndarray, P_meas: np.ndarray, dt: float, band=(10.0, 2500.0),
                 log_spaced: np.ndarray | None = None) -> tuple[float, float, np.ndarray]:
    """Per-element |20 log10 |P_model / P_meas|| inside the band: (median, max, all).

    The median is over the log-spaced pass's points (``log_spaced`` (F,) bool; None: all): the
    points the adaptive sweep adds crowd around lightly damped modes (zoo s0-011: 15 of them
    within 1159-1299 Hz against 4 log-spaced points), where a model is furthest from the sweep, so
    a median over every point would rise with the refinement (s0-011's model: 0.050 -> 0.078 dB)
    and no longer be the typical error over log frequency the order rule's tolerances are stated
    in; the max is over every point (that is what the refinement is for)."""
    med, mx, e, _ = frd_errors(model, f_hz, P_meas, dt, band, log_spaced)
    return med, mx, e


def frd_errors(model, f_hz: np.ndarray, P_meas: np.ndarray, dt: float, band=(10.0, 2500.0),
               log_spaced: np.ndarray | None = None):
    """:func:`frd_error_db`'s (median, max, all) and :func:`frd_relative_error`'s per-frequency
    errors from one frequency response of the model (the median over the ``log_spaced`` points)."""
    sel = (f_hz >= band[0]) & (f_hz <= band[1])
    Pm = freqresp(model, f_hz[sel], dt)
    e = np.abs(20 * np.log10(np.abs(Pm) / np.abs(P_meas[sel])))
    rel = np.linalg.norm(Pm - P_meas[sel], axis=(1, 2)) / np.linalg.norm(P_meas[sel], axis=(1, 2))
    return _band_median(e, sel, log_spaced), float(np.max(e)), e, rel


def frd_relative_error(model, f_hz: np.ndarray, P_meas: np.ndarray, dt: float, band=(10.0, 2500.0)) -> np.ndarray:
    """Relative matrix error ||P_model(f) - P_meas(f)||_F / ||P_meas(f)||_F at each sweep
    frequency inside the band (complex: magnitude and phase; one number per frequency, so an
    element's anti-resonance does not dominate it as it does the per-element dB error)."""
    return frd_errors(model, f_hz, P_meas, dt, band)[3]


def unstable_poles_hz(A: np.ndarray, dt: float) -> np.ndarray:
    """Unstable poles as continuous-time |s| / 2 pi (Hz), sorted."""
    z = np.linalg.eigvals(A)
    z = z[np.abs(z) > 1.0]
    return np.sort(np.abs(np.log(z.astype(complex)) / dt) / (2 * np.pi))


def flexible_modes_hz(A: np.ndarray, dt: float, f_min: float = 300.0, zeta_max: float = 0.05) -> np.ndarray:
    z = np.linalg.eigvals(A)
    z = z[np.abs(z) > 1e-9]
    s = np.log(z.astype(complex)) / dt
    f = np.abs(s) / (2 * np.pi)
    zeta = -s.real / np.abs(s)
    return np.sort(f[(s.imag > 0) & (zeta < zeta_max) & (f > f_min)])


def pole_error_percent(est: np.ndarray, true: np.ndarray) -> float:
    """Worst relative error (percent) after pairing each true pole with its nearest estimate;
    100 when the counts differ, 0 when neither has one (a stable plant and a stable model agree)."""
    if len(est) != len(true):
        return 100.0
    if len(true) == 0:
        return 0.0
    est = np.sort(est)
    true = np.sort(true)
    return float(100.0 * np.max(np.abs(est - true) / true))
