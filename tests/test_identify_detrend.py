"""The record rule of the identify stage (ambdesign.identify.model.detrend_record, issue 14): the
operating point of a closed-loop record (the command that holds the rotor against gravity, and a
slow drift of it) is removed before the ARX fit.  Checked on a known unstable plant levitated by a
PID with an integrator: the fit of the detrended record recovers the true frequency response
(scipy.signal.freqz of the true transfer function) below the unstable pole, the fit of the raw
record does not, and on a record without an operating point the rule changes nothing measurable."""

import numpy as np
import pytest
from scipy import signal

from ambdesign.identify.arx import fit_arx, realise
from ambdesign.identify.model import detrend_record, remove_synchronous
from ambdesign.lti import freqresp
from ambdesign.recipe import IdentifySpec

DT = 1e-4
F_POLE = 50.0  # Hz, the unstable rigid-body pole of the plant


def _plant():
    """ZOH discretisation of G(s) = k / (s^2 - p^2) (an unstable rigid body), as (num, den) in z^-1."""
    p = 2 * np.pi * F_POLE
    k = p**2  # DC gain -1: 1 V holds 1 um against the negative stiffness
    num, den, _ = signal.cont2discrete(([k], [1.0, 0.0, -p**2]), DT, method="zoh")
    return np.ravel(num)[1:], np.ravel(den)  # num[0] = 0: one sample delay (nk = 1)


def _record(offset_v: float, drift_v_per_s: float, n: int = 20000, seed: int = 0):
    """Closed loop y = G (u - w) + e / A, u = -K y + r: PRBS-like r (chips of 3 samples), a
    constant and a ramp input disturbance w (gravity, and its slow drift) that the PID's
    integrator cancels with a constant (and ramping) command, white equation noise e."""
    b, a = _plant()  # y[t] = -a1 y[t-1] - a2 y[t-2] + b1 v[t-1] + b2 v[t-2] (+ e[t])
    rng = np.random.default_rng(seed)
    r = 0.3 * np.repeat(rng.choice([-1.0, 1.0], n // 3 + 1), 3)[:n]
    e = 1e-4 * rng.standard_normal(n)
    w = offset_v + drift_v_per_s * DT * np.arange(n)
    kp, kd, ki = 3.0, 3.0 / (2 * np.pi * 150.0), 3.0 * 2 * np.pi * 5.0  # PID about 3x the negative stiffness
    y, u = np.zeros(n), np.zeros(n)
    integ, y_prev = w[0], 0.0  # start at the equilibrium command
    for t in range(n):
        if t >= 2:
            v1, v2 = u[t - 1] - w[t - 1], u[t - 2] - w[t - 2]
            y[t] = -a[1] * y[t - 1] - a[2] * y[t - 2] + b[0] * v1 + b[1] * v2 + e[t]
        integ += ki * DT * (-y[t])
        u[t] = kp * (-y[t]) + kd * (-(y[t] - y_prev)) / DT + integ + r[t]
        y_prev = y[t]
    return u[:, None], y[:, None]


def _fit_error(u, y, kind, f_hz):
    """Worst relative error of the ARX(2, 2, 1) fit of the record (detrended by ``kind``) against
    the true response at ``f_hz``."""
    ud, yd = detrend_record(kind, u, y)
    model = realise(fit_arx(ud, yd, 2, 2, 1))
    H = freqresp(model, f_hz, DT)[:, 0, 0]
    b, a = _plant()
    _, G = signal.freqz(np.r_[0.0, b], a, worN=f_hz, fs=1 / DT)
    return float(np.max(np.abs(H - G) / np.abs(G)))


F_LOW = np.geomspace(2.0, 70.0, 30)  # below and around the unstable pole
F_ALL = np.geomspace(2.0, 2000.0, 60)


def test_the_operating_point_bends_the_raw_fit_and_the_rule_removes_it():
    u, y = _record(offset_v=2.0, drift_v_per_s=0.0)
    assert abs(u.mean()) > 1.5  # the command holds the rotor: a constant part 7x the excitation's spread
    assert _fit_error(u, y, "none", F_LOW) > 0.2  # the failure of issue 14: tens of percent below the pole
    for kind in ("constant", "linear"):
        assert _fit_error(u, y, kind, F_LOW) < 0.03
        assert _fit_error(u, y, kind, F_ALL) < 0.03


def test_a_drifting_operating_point_needs_the_linear_rule():
    u, y = _record(offset_v=2.0, drift_v_per_s=1.0, seed=3)
    assert _fit_error(u, y, "constant", F_LOW) > 0.2  # the mean alone leaves the ramp in
    assert _fit_error(u, y, "linear", F_LOW) < 0.03
    assert _fit_error(u, y, "linear", F_ALL) < 0.03


def test_the_rule_does_not_bias_a_record_without_an_operating_point():
    u, y = _record(offset_v=0.0, drift_v_per_s=0.0, seed=1)
    raw, lin = _fit_error(u, y, "none", F_ALL), _fit_error(u, y, "linear", F_ALL)
    assert raw < 0.03 and lin < 0.03 and abs(lin - raw) < 0.002


def test_detrend_record_is_the_least_squares_line_or_mean():
    rng = np.random.default_rng(2)
    n = 1000
    t = np.arange(n)
    x = rng.standard_normal((n, 3))
    s = x + 4.0 + 0.01 * t[:, None]
    lin, = detrend_record("linear", s)
    ref = signal.detrend(s, axis=0, type="linear")
    np.testing.assert_allclose(lin, ref, atol=1e-10)
    const, = detrend_record("constant", s)
    np.testing.assert_allclose(const, s - s.mean(axis=0), atol=1e-12)
    none, = detrend_record("none", s)
    np.testing.assert_array_equal(none, s)
    with pytest.raises(ValueError, match="detrend rule"):
        detrend_record("cubic", s)


def test_remove_synchronous_with_the_linear_rule_also_takes_out_a_ramp():
    n = 4000
    ang = 2 * np.pi * 125.0 * DT * np.arange(n)
    ramp = np.column_stack([0.5 + 1e-3 * np.arange(n)])
    out, = remove_synchronous(ang, ramp + np.sin(ang)[:, None], detrend="linear")
    np.testing.assert_allclose(out, 0, atol=1e-9)
    out, = remove_synchronous(ang, ramp, detrend="constant")  # the constant only: the ramp's slope stays
    assert np.ptp(out) > 3.0


def test_recipe_key_default_and_refusal():
    assert IdentifySpec().detrend == "linear"
    assert IdentifySpec(detrend="none").detrend == "none"
    with pytest.raises(Exception, match="detrend"):
        IdentifySpec(detrend="quadratic")
