"""detect's decision defaults by rules on rig-visible data (issue 14): the notch bandwidth solved
with the thresholds (ambdesign.detect.report.resolve_notch) and the arming time from the bank's
start-up transient (resolve_arm, decision.arm_samples), each against an independent computation:
a root finder on the fixed point and the canceller itself on a ramp; the free response C A^k x(t0)
of a state-space simulation and the closed form of a first-order filter."""

from types import SimpleNamespace

import control as ct
import numpy as np
import pytest
from scipy import optimize, signal

from ambdesign.detect import decision as dn
from ambdesign.detect import notch
from ambdesign.detect import report as rp
from ambdesign.recipe import DecisionSpec

from test_notch_rule import DSLOPE, DT, H, SLOPE, _ramp_error, _record, _windowed_rms


# ---------------------------------------------------------------- the notch bandwidth -------------
def _records(speeds=(0.0, 100.0, 200.0, 300.0)):
    """HealthyRecords at each speed: the synthetic lines and DC part of test_notch_rule (two
    residuals of one component each); standstill: zeros."""
    out = []
    for s in speeds:
        if s == 0:
            out.append(rp.HealthyRecord(np.zeros((20000, 2)), None, None, 0.0, np.zeros(4)))
        else:
            r, th = _record(s)
            out.append(rp.HealthyRecord(r, th, np.full(len(th), s), s, np.zeros(4)))
    return out


def _dec(**kw):
    return DecisionSpec(**{"arm_s": 0.0, **kw})


def test_the_rule_and_the_thresholds_meet_at_their_fixed_point():
    """eps(B) falling with B (a wider notch removes more noise), as a threshold rule gives it: the
    B resolve_notch returns is the root of B = rule(eps(B)) (brentq, independently) to the
    iteration's 1 %, and its first step is the rule on the standstill record's eps."""
    e0, alpha = np.array([0.2, 0.1]), 100.0

    def eps_of(dec, recs):
        B = dec.notch_bandwidth_hz
        return e0 * (1.0 + (2.0 / B if any(r.speed_hz > 0 for r in recs) else 0.0))

    recs = _records()
    ch = rp.resolve_notch(recs, _dec(), DT, alpha, eps_of)
    lines = [notch.line_amplitudes(r.r, r.angle, H) for r in recs[1:]]

    def rule(B):
        e = eps_of(SimpleNamespace(notch_bandwidth_hz=B), recs)
        return notch.bandwidth_rule([100.0, 200.0, 300.0], [x[0] for x in lines], [x[1] for x in lines], e, alpha, DT,
                                    0.25).bandwidth_hz

    root = optimize.brentq(lambda B: rule(B) - B, 1.0, 100.0, xtol=1e-10)
    assert ch.rule == "speed_ramp_tracking" and ch.bandwidth_hz == pytest.approx(root, rel=0.01)
    assert ch.trace[0] == pytest.approx(notch.bandwidth_rule(
        [100.0, 200.0, 300.0], [x[0] for x in lines], [x[1] for x in lines], e0, alpha, DT, 0.25).bandwidth_hz, rel=1e-12)
    assert len(ch.trace) > 2  # the fixed point moved B: without the iteration the first step would stand
    assert ch.trace[0] > root * 1.05


def test_the_chosen_bandwidth_keeps_the_ramp_lag_within_the_fraction():
    """Brute force: the canceller itself on a 100 Hz/s ramp of the records' lines at the B the
    rule resolved: once settled the governing residual's windowed lag is the recorded share of its
    threshold (within 3 %), and that share is the recipe's fraction; half the B would double it."""
    eps, alpha = np.array([0.3, 0.15]), 100.0
    ch = rp.resolve_notch(_records(), _dec(), DT, alpha, lambda dec, recs: eps)
    assert ch.trace[-1] == ch.trace[-2]  # eps independent of B: the first step is the fixed point
    share = ch.metrics(eps)["notch_tracking_share"]
    i = ch.choice.governing[0]
    assert share[i] == pytest.approx(0.25, rel=1e-6) and max(share) == share[i]
    B = ch.bandwidth_hz
    e, _ = _ramp_error(B, 0.0, alpha, dc=False, lines=True, t_s=10 / (np.pi * B) + 1.0)
    settled = _windowed_rms(e)[int(10 / (np.pi * B) / DT):]
    assert np.median(settled[:, i]) == pytest.approx(share[i] * eps[i], rel=0.03)
    e2, _ = _ramp_error(B / 2, 0.0, alpha, dc=False, lines=True, t_s=10 / (np.pi * B / 2) + 1.0)
    assert np.median(_windowed_rms(e2)[int(10 / (np.pi * B / 2) / DT):, i]) > 1.9 * 0.25 * eps[i]


def test_a_number_or_no_speed_records_are_not_the_rule():
    recs = _records()
    assert rp.resolve_notch(recs, _dec(notch_bandwidth_hz=7.0), DT, 100.0, None).rule == "recipe"
    ch = rp.resolve_notch(recs[:2], _dec(), DT, 100.0, lambda d, r: np.ones(2))  # one positive speed
    assert (ch.rule, ch.bandwidth_hz) == ("no_speed_records", rp.NOTCH_NO_RECORDS_HZ)
    assert ch.metrics(np.ones(2)) == {"notch_bandwidth_rule": "no_speed_records", "notch_bandwidth_hz": 10.0,
                                      "notch_dc_bandwidth_rule": "settling_floor", "notch_dc_bandwidth_hz": 0.5,
                                      "notch_dc_memory_s": pytest.approx(1 / np.pi)}
    # no notched harmonics: the rule has nothing to track, and says so (not "no speed records")
    assert rp.resolve_notch(recs, _dec(notch_harmonics=[]), DT, 100.0, None).rule == "no_harmonics"


def test_the_dc_corner_is_the_narrowest_that_meets_the_settling_floor_and_the_ramp():
    """notch_dc_bandwidth_hz auto: f_c = max(floor, alpha max_i |d_i'| / (2 pi kappa eps_i)).  Small thresholds make
    the ramp's bound 1.27 Hz, above the 0.5 Hz floor: brute force, the DC tracker on the 100 Hz/s ramp at that f_c
    lags the governing residual's DC part by kappa eps (to 1e-3), and at the floor (the former hand-set corner)
    by 2.5 times as much.  Large thresholds leave the floor; a number is the recipe's."""
    alpha, kappa = 100.0, 0.25
    for eps, rule in ((np.array([0.1, 0.05]), "speed_ramp_tracking"), (np.array([0.3, 0.15]), "settling_floor")):
        ch = rp.resolve_notch(_records(), _dec(), DT, alpha, lambda d, r: eps)
        bound = max(alpha * np.abs(DSLOPE) / (2 * np.pi * kappa * eps))
        # the same closed form evaluated twice (rounding only)
        assert ch.choice.dc_bandwidth_hz == pytest.approx(bound, rel=1e-9)
        assert ch.dc_rule == rule and ch.dc_bandwidth_hz == pytest.approx(max(bound, 0.5), rel=1e-12)
        assert ch.metrics(eps)["notch_dc_memory_s"] == pytest.approx(1 / (2 * np.pi * ch.dc_bandwidth_hz), rel=1e-12)
    eps = np.array([0.1, 0.05])
    ch = rp.resolve_notch(_records(), _dec(), DT, alpha, lambda d, r: eps)
    fc, i = ch.dc_bandwidth_hz, ch.choice.governing[1]
    assert fc == pytest.approx(4 / np.pi, rel=1e-12) and i == 0  # 100 * 2e-3 / (2 pi 0.25 0.1), rounding only

    def lag(f):
        e, _ = _ramp_error(10.0, f, alpha, dc=True, lines=False, t_s=8 / (2 * np.pi * f) + 0.5)
        return np.median(_windowed_rms(e)[int(8 / (2 * np.pi * f) / DT):, i])

    # what is left after 8 time constants of the tracker's start (e^-8 = 3.4e-4 of the lag; measured 3.5e-4)
    assert lag(fc) == pytest.approx(kappa * eps[i], rel=1e-3)
    assert lag(0.5) == pytest.approx(kappa * eps[i] * fc / 0.5, rel=1e-3)
    assert rp.resolve_notch(_records(), _dec(notch_dc_bandwidth_hz=0.3), DT, alpha, lambda d, r: eps).dc_bandwidth_hz == 0.3
    assert rp.dc_corner(_dec(notch_dc_bandwidth_hz=0.3)) == ("recipe", 0.3)


def test_the_dc_corner_and_the_thresholds_meet_at_their_fixed_point():
    """The thresholds depend on f_c (the records at speed are read after 6 / (2 pi f_c), through the tracker), so
    f_c is solved with them: with eps(f_c) rising as f_c falls, the resolved f_c is the rule's at eps(f_c) itself
    (within the 1 % criterion), not at the first step's eps."""
    alpha = 100.0

    def eps_of(d, recs):
        fc = d.notch_dc_bandwidth_hz
        return np.array([0.1, 0.05]) * (1.0 if fc == "auto" else 1.0 + 0.5 / fc)

    ch = rp.resolve_notch(_records(), _dec(), DT, alpha, eps_of)
    own = max(alpha * np.abs(DSLOPE) / (2 * np.pi * 0.25 * eps_of(_dec(notch_dc_bandwidth_hz=ch.dc_bandwidth_hz), None)))
    # the fixed point stops once a step moves f_c by less than NOTCH_RULE_RTOL: the rule's value at the resolved f_c
    # is within that of it (measured 0.22 %)
    assert ch.dc_rule == "speed_ramp_tracking" and ch.dc_bandwidth_hz == pytest.approx(own, rel=rp.NOTCH_RULE_RTOL)
    assert ch.dc_bandwidth_hz < 0.9 * 4 / np.pi  # the first step's eps (no tracker) would have given 1.27 Hz


def test_a_fixed_point_that_does_not_settle_is_refused_not_taken():
    """eps(B) that sends B back and forth (eps small at a narrow B, large at a wide one) never
    meets the 1 % criterion: the stage refuses (exit 1) and names the key to set, rather than
    taking the last step as if it had converged."""
    from ambdesign.errors import GateError

    def eps_of(dec, recs):
        B = dec.notch_bandwidth_hz
        return np.full(2, 5.0 if B > 10.0 else 0.05) if any(r.speed_hz > 0 for r in recs) else np.full(2, 0.2)

    with pytest.raises(GateError, match="did not converge.*notch_bandwidth_hz"):
        rp.resolve_notch(_records(), _dec(), DT, 100.0, eps_of)


# ---------------------------------------------------------------- the arming time ---------------
def test_arm_samples_is_the_closed_form_of_a_first_order_transient():
    """d(k) = x0 a^k (norm window 1): the transient stays within kappa eps from
    n_t = ceil(ln(kappa eps / x0) / ln a) on; the arming adds the moving average's window."""
    a, x0, eps, kappa, k = 0.99, 3.0, np.array([1.0]), 0.25, 100
    d = x0 * a ** np.arange(5000)
    n_t, n_arm = dn.arm_samples(np.abs(d)[None, :, None], eps, kappa, k)
    assert n_t == int(np.ceil(np.log(kappa * eps[0] / x0) / np.log(a))) and n_arm == n_t + k
    assert dn.arm_samples(np.abs(d)[None, :, None], eps, 0.5, k)[0] < n_t  # a larger share arms sooner
    with pytest.raises(dn.TransientNotSettled):
        dn.arm_samples(np.abs(d[:100])[None, :, None], eps, kappa, k)


def _bank_and_record(n=40000, seed=4):
    """A two-residual bank (first-order filters, poles 0.995 and 0.98) on a random input record."""
    R = ct.ss(np.diag([0.995, 0.98]), np.array([[1.0, 0.5], [0.2, 1.0]]), np.eye(2), np.zeros((2, 2)), DT)
    u = np.random.default_rng(seed).standard_normal((n, 2)) + 0.3
    from ambdesign.detect.closedloop import apply

    rec = rp.HealthyRecord(apply(R, u), None, None, 0.0, np.zeros(2), u)
    return SimpleNamespace(dt=DT, residuals=lambda: R), R, rec


def test_start_transients_are_the_free_response_of_the_running_state():
    """Independently: the state x(t0) of the bank run through the record (scipy dlsim) and its
    free response C A^k x(t0), windowed as the decision does."""
    _, R, rec = _bank_and_record()
    starts, length, w = [5000, 20000], 3000, 50
    tr = rp.start_transients(R, rec, starts, length, [1, 1], w, DT)
    _, _, x = signal.dlsim((R.A, R.B, R.C, R.D, DT), rec.u)
    for s, t0 in enumerate(starts):
        free = np.array([R.C @ np.linalg.matrix_power(R.A, j) @ x[t0] for j in range(length)])
        ref = np.sqrt(np.column_stack([np.convolve(free[:, i] ** 2, np.full(w, 1.0 / w))[:length] for i in range(2)]))
        np.testing.assert_allclose(tr[s], ref, rtol=1e-8, atol=1e-10)


def test_resolve_arm_on_the_standstill_record():
    """The rule's time against the brute-force free responses at the same starts: the last sample
    above kappa eps plus one, plus the window; a number in the recipe is kept."""
    bank, R, rec = _bank_and_record()
    dec = _dec(arm_s="auto", norm_window_samples=50, window_samples=100)
    eps = np.array([3.0, 1.5])
    ch = rp.resolve_arm([rec], bank, dec, [1, 1], lambda d, recs: eps)
    _, _, x = signal.dlsim((R.A, R.B, R.C, R.D, DT), rec.u)
    length = min(int(round(rp.ARM_SEARCH_S / DT)), len(rec.u) // 2)
    starts = sorted({int(v) for v in np.linspace(length, len(rec.u) - length, rp.ARM_STARTS)})
    last = -1
    for t0 in starts:
        free = np.array([R.C @ np.linalg.matrix_power(R.A, j) @ x[t0] for j in range(length)])
        wn = np.sqrt(np.column_stack([np.convolve(free[:, i] ** 2, np.full(50, 1 / 50))[:length] for i in range(2)]))
        over = np.flatnonzero((wn > 0.25 * eps).any(axis=1))
        last = max(last, int(over[-1]) if over.size else -1)
    assert last > 0  # the transient is not negligible here: the test reads a real decay
    assert ch.rule == "start_transient" and ch.transient_s == pytest.approx((last + 1) * DT, abs=1e-12)
    assert ch.arm_s == pytest.approx((last + 1 + 100) * DT, abs=1e-12)
    assert ch.metrics()["decision_arm_rule"] == "start_transient" and max(ch.peak) > 0.25
    assert rp.resolve_arm([rec], bank, _dec(arm_s=0.2), [1, 1], None).arm_s == 0.2


def test_as_designed_takes_detect_h5s_values():
    dec = DecisionSpec()
    art = SimpleNamespace(notch_bandwidth_hz=12.4, arm_s=0.037,
                          notch_settings=lambda: {"notch_harmonics": [1, 2], "notch_bandwidth_hz": 12.4,
                                                  "notch_dc_bandwidth_hz": 0.5})
    d = dn.as_designed(dec, art)
    assert (d.notch_bandwidth_hz, d.arm_s, dec.notch_bandwidth_hz, dec.arm_s) == (12.4, 0.037, "auto", "auto")
    assert dn.as_designed(dec, SimpleNamespace()) is dec
    with pytest.raises(ValueError, match="resolve notch_bandwidth_hz auto"):
        notch.evaluate(np.zeros((10, 2)), np.zeros(10), np.ones(10), dec, DT)
