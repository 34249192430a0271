"""The notch bandwidth and DC-tracker corner by a rule (ambdesign.detect.notch.bandwidth_rule,
issue 14 part 1): the closed-form ramp lags against a brute-force run of the canceller itself on a
speed ramp, and the lines it reads off constant-speed records against the signal that made them."""

import numpy as np
import pytest

from ambdesign.detect import notch

DT = 1e-4
H = [1, 2]


def _signal(omega_hz, theta, d_of, g_of):
    """r(t) = d(Omega) + sum_h Re(g_h(Omega) e^{j h theta}) for m = 2 components."""
    d = d_of(omega_hz)  # (n, m)
    r = d.copy()
    for k, h in enumerate(H):
        r += np.real(g_of(omega_hz)[:, k, :] * np.exp(1j * h * theta)[:, None])
    return r


G0 = np.array([[0.3 + 0.1j, -0.2 + 0.05j], [0.05 - 0.02j, 0.04 + 0.03j]])  # (k, m) at 100 Hz
SLOPE = np.array([[0.02 - 0.03j, 0.01 + 0.004j], [0.006 + 0.002j, -0.004j]])  # per Hz of speed
D0, DSLOPE = np.array([0.2, -0.1]), np.array([2e-3, -6e-4])


def _g(omega):
    return G0[None] + SLOPE[None] * (np.asarray(omega)[:, None, None] - 100.0)


def _d(omega):
    return D0[None] + DSLOPE[None] * (np.asarray(omega)[:, None] - 100.0)


def _record(speed_hz, n=20000, dc=True, lines=True):
    w = np.full(n, float(speed_hz))
    th = 2 * np.pi * speed_hz * DT * np.arange(n)
    return _signal(w, th, _d if dc else (lambda o: np.zeros((len(o), 2))),
                   _g if lines else (lambda o: np.zeros((len(o), 2, 2), complex))), th


def test_line_amplitudes_read_the_record_exactly():
    r, th = _record(173.0)
    d, g = notch.line_amplitudes(r, th, H)
    np.testing.assert_allclose(d, _d([173.0])[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(g, _g([173.0])[0], rtol=0, atol=1e-12)


def _rule(eps, alpha, fraction=0.25):
    speeds = [100.0, 200.0, 300.0]
    recs = [notch.line_amplitudes(*_record(s), H) for s in speeds]
    return notch.bandwidth_rule(speeds, [x[0] for x in recs], [x[1] for x in recs], eps, alpha, DT, fraction)


def _ramp_error(B, fc, alpha, dc, lines, t_s=2.0, w0=100.0):
    n = int(t_s / DT)
    t = DT * np.arange(n)
    omega = w0 + alpha * t
    theta = 2 * np.pi * np.cumsum(omega) * DT
    r = _signal(omega, theta, _d if dc else (lambda o: np.zeros((len(o), 2))),
                _g if lines else (lambda o: np.zeros((len(o), 2, 2), complex)))
    harm = H if lines else []
    e = notch.synchronous_notch(r, theta, omega, harm, B, DT, fc if dc else 0.0)
    return e, omega


def _windowed_rms(e, w=250):
    """eq. 4.21's norm over the last w samples, per component (one component per residual)."""
    return np.sqrt(np.column_stack([np.convolve(e[:, i] ** 2, np.full(w, 1.0 / w))[: len(e)] for i in range(e.shape[1])]))


def test_rule_closed_form():
    alpha, eps = 100.0, np.array([1.0, 0.5])
    ch = _rule(eps, alpha)
    lslope = np.sqrt(np.sum(np.abs(SLOPE) ** 2, axis=0))
    np.testing.assert_allclose(ch.line_slope, lslope, rtol=1e-9)
    np.testing.assert_allclose(ch.dc_slope, np.abs(DSLOPE), rtol=1e-9)
    B = max(alpha * lslope / (np.sqrt(2) * np.pi * 0.25 * eps))
    fc = max(alpha * np.abs(DSLOPE) / (2 * np.pi * 0.25 * eps))
    assert ch.bandwidth_hz == pytest.approx(B, rel=1e-9) and ch.dc_bandwidth_hz == pytest.approx(fc, rel=1e-9)
    assert ch.metrics()["notch_bandwidth_rule"] == "speed_ramp_tracking" and ch.blind_band_hz == ch.bandwidth_hz / 2


def test_line_lag_on_a_ramp_is_the_closed_form_and_the_rule_meets_its_fraction():
    """Brute force: the canceller on a 100 Hz/s ramp with the rule's B; once settled, the windowed
    norm of what it leaves is the closed-form lag (within 3 %), i.e. the fraction of the governing
    threshold; half the bandwidth doubles it, so B is the narrowest that meets the fraction."""
    alpha, eps = 100.0, np.array([1.0, 0.5])
    ch = _rule(eps, alpha)
    for B, factor in ((ch.bandwidth_hz, 1.0), (ch.bandwidth_hz / 2, 2.0)):
        e, _ = _ramp_error(B, 0.0, alpha, dc=False, lines=True, t_s=10 / (np.pi * B) + 1.0)
        settled = _windowed_rms(e)[int(10 / (np.pi * B) / DT):]  # ten time constants in
        assert len(settled) > 5000
        i = ch.governing[0]
        want = notch.ramp_lag_norm(SLOPE[:, i], alpha, B)
        assert want == pytest.approx(factor * ch.fraction * eps[i], rel=1e-9)
        got = np.median(settled[:, i])
        assert got == pytest.approx(want, rel=0.03), (B, got, want)
        assert settled[:, i].max() <= 1.05 * want


def test_dc_lag_on_a_ramp_is_the_closed_form():
    alpha, eps = 100.0, np.array([1.0, 0.5])
    ch = _rule(eps, alpha)
    fc = ch.dc_bandwidth_hz
    tau = 1 / (2 * np.pi * fc)  # 1.25 s here: a 15 s ramp (100 -> 1600 Hz; the DC part only)
    e, _ = _ramp_error(ch.bandwidth_hz, fc, alpha, dc=True, lines=False, t_s=12 * tau)
    settled = e[int(9 * tau / DT):]  # e^-9 of the start-up left
    assert len(settled) > 10000
    for i in range(2):
        want = notch.dc_lag_norm(DSLOPE[i:i + 1], alpha, fc)
        np.testing.assert_allclose(np.abs(settled[:, i]), want, rtol=1e-3)
    i = ch.governing[1]
    assert notch.dc_lag_norm(DSLOPE[i:i + 1], alpha, fc) == pytest.approx(ch.fraction * eps[i], rel=1e-9)


def test_rule_refuses_what_it_cannot_read():
    with pytest.raises(ValueError, match="two or more distinct positive"):
        notch.bandwidth_rule([500.0], np.zeros((1, 2)), np.zeros((1, 2, 2)), [1.0, 1.0], 100.0, DT)
    with pytest.raises(ValueError, match="fraction"):
        notch.bandwidth_rule([100.0, 200.0], np.zeros((2, 2)), np.zeros((2, 2, 2)), [1.0, 1.0], 100.0, DT, 1.5)
    # a ramp so steep that the bandwidth leaves the canceller's stable range
    with pytest.raises(ValueError, match="outside"):
        _rule(np.array([1e-4, 1e-4]), 1e4)
