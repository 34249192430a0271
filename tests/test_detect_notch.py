"""The speed-tracking notch of the residual evaluation (ambdesign/detect/notch.py) against
independent references: Glover's closed form of the adaptive canceller (scipy.signal.lfilter of
the LTI notch), a synchronous tone removed on the design model's residual transfer at Omega, a
fault at another tone passed; and the healthy scenario's alarm-event count on constructed records."""

import numpy as np
import pytest
from scipy import signal

from ambdesign.detect.notch import notch_mu, notch_response, synchronous_notch
from ambdesign.verify.detect_scenarios import alarm_events, spinning_start_s

DT = 1e-4


def test_constant_speed_equals_the_lti_notch():
    """At constant speed the LMS canceller is exactly the LTI notch of the closed form
    (independent: scipy's lfilter of that transfer function on the same input)."""
    rng = np.random.default_rng(0)
    n, f, B = 20000, 137.0, 10.0
    x = rng.standard_normal((n, 1))
    angle = 2 * np.pi * f * np.arange(n) * DT
    e = synchronous_notch(x, angle, np.full(n, f), [1], B, DT)[:, 0]
    mu, w = notch_mu(B, DT), 2 * np.pi * f * DT
    ref = signal.lfilter([1, -2 * np.cos(w), 1], [1, -2 * (1 - mu) * np.cos(w), 1 - 2 * mu], x[:, 0])
    # the canceller starts at rest with zero weights and reads sin/cos(theta): the same LTI system from its own zero
    # state up to a start-up transient of the initial phase; after 5 time constants both agree to 1e-9
    k = int(5 / (np.pi * B * DT))
    assert np.max(np.abs(e[k:] - ref[k:])) < 1e-6 * np.max(np.abs(ref))


def test_removes_a_synchronous_input_on_the_model_residual_and_passes_another_tone():
    """A synchronous input tone through a residual transfer (a resonant second-order section,
    standing in for r/f at Omega) is removed; a fault tone 40 Hz away keeps its amplitude within
    the closed form |E/R| (-0.03 dB), so it is still detected."""
    n, f, ff, B = 60000, 500.0, 460.0, 10.0
    t = np.arange(n) * DT
    angle = 2 * np.pi * f * t
    b, a = signal.butter(2, [300 * 2 * DT, 700 * 2 * DT], btype="band")
    sync = signal.lfilter(b, a, 0.3 * np.sin(2 * np.pi * f * t + 0.4))
    fault = signal.lfilter(b, a, 0.05 * np.sin(2 * np.pi * ff * t) * (t >= 3.0))
    e = synchronous_notch((sync + fault)[:, None], angle, np.full(n, f), [1, 2], B, DT)[:, 0]
    late = slice(int(1.0 / DT), int(3.0 / DT))
    assert np.sqrt(np.mean(e[late] ** 2)) < 1e-4 * np.sqrt(np.mean(sync[late] ** 2))
    tail = slice(int(4.0 / DT), n)
    gain = np.sqrt(np.mean(e[tail] ** 2)) / np.sqrt(np.mean(fault[tail] ** 2))
    expect = abs(notch_response(ff, f, B, DT)) * abs(notch_response(ff, 2 * f, B, DT))
    assert gain == pytest.approx(expect, rel=2e-3)
    assert expect > 0.99


def test_tracks_a_speed_ramp_along_the_measured_angle():
    """Under a 100 Hz/s ramp the synchronous line of constant amplitude is removed to 1 % of it
    once the canceller has converged (the reference is the measured angle, not a frequency)."""
    n = 50000
    speed = np.linspace(100.0, 150.0, n)
    angle = 2 * np.pi * np.concatenate([[0.0], np.cumsum(speed[:-1])]) * DT
    x = np.sin(angle + 1.0)[:, None]
    e = synchronous_notch(x, angle, speed, [1], 10.0, DT)[:, 0]
    assert np.max(np.abs(e[int(0.5 / DT):])) < 1e-2


def test_off_at_standstill_and_dc_tracker():
    """At speed 0 the residual passes unchanged (standstill results do not depend on the notch);
    spinning, the DC tracker removes a constant offset with its first-order corner."""
    n = 30000
    x = np.full((n, 1), 2.0)
    assert np.array_equal(synchronous_notch(x, np.zeros(n), np.zeros(n), [1, 2], 10.0, DT, 0.5), x)
    f = 200.0
    angle = 2 * np.pi * f * np.arange(n) * DT
    e = synchronous_notch(x, angle, np.full(n, f), [1, 2], 10.0, DT, 0.5)[:, 0]
    assert abs(e[-1]) < 2.0 * 1e-3


def test_alarm_events_on_constructed_records():
    """Rising edges of the fired record: two bursts are two events, a record starting in alarm
    counts one, none is zero."""
    assert alarm_events(np.array([0, 1, 1, 0, 0, 1, 0], bool)) == 2
    assert alarm_events(np.array([1, 1, 0, 1], bool)) == 2
    assert alarm_events(np.zeros(10, bool)) == 0
    assert alarm_events(np.ones(5, bool)) == 1


def test_spinning_start_arming():
    """Six DC-tracker time constants for a run starting at speed, none at standstill or on a ramp."""
    from ambdesign.recipe import DecisionSpec, HealthyScenario

    dec = DecisionSpec(notch_dc_bandwidth_hz=0.5)  # as designed (detect.h5's corner; auto is resolved by detect)
    assert spinning_start_s(HealthyScenario(speed_hz=500.0), dec) == pytest.approx(6 / (2 * np.pi * 0.5))
    with pytest.raises(ValueError, match="resolve notch_dc_bandwidth_hz auto"):
        spinning_start_s(HealthyScenario(speed_hz=500.0), DecisionSpec())
    assert spinning_start_s(HealthyScenario(), dec) == 0.0
    assert spinning_start_s(HealthyScenario(speed_hz=500.0, profile="ramp", duration_s=20.0), dec) == 0.0


def test_option_a_feedback_part_is_not_consistent_closed_form():
    """Why the bank is not fed u minus the AFC's injection (option (a), module docstring of
    ambdesign.detect.notch), in closed form at the line Omega on a random stable plant with an
    observer residual r = y - C x_hat (R_u + R_y P = 0: the residual is consistent):

    - with the true plant input the residual of an input disturbance d is R_y P d whatever the
      controller K does (two controllers, the same residual);
    - an AFC minimising u (the bench's objective) drives the total u at Omega to 0, its injection
      is u_afc = K P d; the residual of u - u_afc is R_y P (I + K P) d, not 0 (and larger);
    - only an AFC that cancels d itself at the input (u_afc = -d) would make it 0."""
    import control as ct

    rng = np.random.default_rng(3)
    n, m = 6, 2
    P = ct.drss(n, m, m, strictly_proper=True)
    while np.max(np.abs(np.linalg.eigvals(P.A))) > 0.95:
        P = ct.drss(n, m, m, strictly_proper=True)
    P = ct.ss(P.A, P.B, P.C, 0 * P.D, 1e-4)
    L = ct.dlqe(P.A, np.eye(n), P.C, np.eye(n), np.eye(m))[0]  # a predictor gain: A - L C stable
    Ao = P.A - L @ P.C
    z = np.exp(2j * np.pi * 50.0 * 1e-4)
    Xo = np.linalg.inv(z * np.eye(n) - Ao)
    Ru, Ry = -P.C @ Xo @ P.B, np.eye(m) - P.C @ Xo @ L
    Pz = P.C @ np.linalg.inv(z * np.eye(n) - P.A) @ P.B
    assert np.max(np.abs(Ru + Ry @ Pz)) < 1e-9 * np.max(np.abs(Ry @ Pz))
    d = np.array([1.0, 0.5j])
    r_lqgi = Ry @ Pz @ d
    for K in (0.3 * rng.standard_normal((m, m)), 0.1 * rng.standard_normal((m, m))):
        S = np.linalg.inv(np.eye(m) + K @ Pz)  # u = -K y, y = P (u + d)
        u = -K @ Pz @ S @ d
        y = Pz @ (u + d)
        assert np.allclose(Ru @ u + Ry @ y, r_lqgi, rtol=1e-9, atol=1e-12)
        u_afc = K @ Pz @ d  # the objective-u AFC: u_total = u_fb + u_afc = 0 at Omega, so y = P d, u_fb = -K P d
        r_fb = Ru @ (0 - u_afc) + Ry @ (Pz @ d)
        assert np.allclose(r_fb, Ry @ Pz @ (np.eye(m) + K @ Pz) @ d, rtol=1e-9)
        assert np.linalg.norm(r_fb) > 1e-3 * np.linalg.norm(r_lqgi)
    # an AFC cancelling the disturbance at the input (u_afc = -d): y = 0 and u_fb = 0 at Omega, u_total = -d; the
    # true input gives the same residual again, the feedback part (u_total - u_afc = 0) gives 0
    u_afc = -d
    assert np.allclose(Ru @ u_afc + Ry @ np.zeros(m), r_lqgi, rtol=1e-9)
    assert np.allclose(Ru @ (u_afc - u_afc) + Ry @ np.zeros(m), 0.0)


def test_notch_bandwidth_is_the_stated_one():
    """|E/R| of the closed form is -3 dB at the line +- B/2 (mu = pi B dt) and 0 at the line."""
    f, B = 300.0, 10.0
    assert abs(notch_response(f, f, B, DT)) < 1e-9
    for side in (-1, 1):
        assert abs(notch_response(f + side * B / 2, f, B, DT)) == pytest.approx(1 / np.sqrt(2), abs=0.01)


def test_spinning_scenarios_refused_where_nothing_spins():
    """A healthy run at speed on a linear plant file, a fault at speed on the identified model, a
    ramp that does not fit its duration: refused (the file and the model have no rotation)."""
    from ambdesign import recipe as rc
    from ambdesign.verify.detect_scenarios import healthy

    class Bank:
        dec = rc.DecisionSpec(seed=21)

    P = (np.zeros((1, 1)), np.zeros((1, 4)), np.zeros((4, 1)), np.zeros((4, 4)))
    with pytest.raises(ValueError, match="no rotation"):
        healthy(rc.HealthyScenario(seed=32, speed_hz=500.0), Bank(), P, None, 1e-4, 1, 0.0, None)
    with pytest.raises(ValueError, match="plant: truth"):
        rc.FaultScenario(plant="model", speed_hz=500.0)
    with pytest.raises(ValueError, match="below duration_s"):
        rc.HealthyScenario(speed_hz=500.0, profile="ramp", ramp_s=5.0, duration_s=10.0)
