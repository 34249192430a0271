"""The detect stage's checks (ambdesign.detect.report and the stage's _gate) on constructed
filters whose error dynamics are known, and the healthy-record thresholds on a linear loop."""

from types import SimpleNamespace

import control as ct
import numpy as np
import pytest

from ambdesign.detect import report as rp
from ambdesign.errors import GateError
from ambdesign.stages import detect as st

DT = 1e-4


def _filter(A, L, C, margin=1.0, index=0):
    return SimpleNamespace(index=index, A=np.asarray(A, float), L=np.asarray(L, float), C=np.asarray(C, float),
                           convergence_margin=margin, gain_form="predictor")


def _est(a):
    return SimpleNamespace(sys=ct.ss(np.array([[a]]), [[1.0]], [[1.0]], [[0.0]], DT))


# A = diag(0.5, 2), C = [0 1]: L = [0, l] places the second error pole at 2 - l
GOOD = _filter(np.diag([0.5, 2.0]), [[0.0], [1.7]], [[0.0, 1.0]])
BAD = _filter(np.diag([0.5, 2.0]), [[0.0], [0.8]], [[0.0, 1.0]], index=1)


def test_filter_radii_are_the_placed_error_poles():
    r = rp.filter_radii(SimpleNamespace(filters=[GOOD, BAD]))
    assert r == pytest.approx([0.5, 1.2], rel=1e-12)


def test_convergence_bound_is_gamma_over_v():
    assert rp.convergence_q_limit(1e-5, 0.7) == pytest.approx(1e-5 / 0.7)


def test_stage_gate_accepts_stable_and_refuses_each_failure():
    st._gate(SimpleNamespace(filters=[GOOD], estimators=[_est(0.99), SimpleNamespace(sys=ct.ss([], [], [], [[1.0]], DT))]))
    with pytest.raises(GateError, match=r"filter 2: A - L C is unstable \(spectral radius 1.200000"):
        st._gate(SimpleNamespace(filters=[GOOD, BAD], estimators=[_est(0.5)]))
    with pytest.raises(GateError, match="filter 1: convergence condition of \\(3.25\\) fails"):
        st._gate(SimpleNamespace(filters=[_filter(GOOD.A, GOOD.L, GOOD.C, margin=-1e-3)], estimators=[_est(0.5)]))
    with pytest.raises(GateError, match="an estimator is unstable"):
        st._gate(SimpleNamespace(filters=[GOOD], estimators=[_est(0.5), _est(1.0)]))


def test_frequency_grid_and_band():
    f = rp.frequency_grid(DT)
    assert len(f) == 500 and f[0] == 0.5 and f[-1] == pytest.approx(0.98 * 0.5 / DT)
    b = rp.in_band(f, 1.0, 100.0)
    assert f[b].min() >= 1.0 and f[b].max() <= 100.0 and not b[0]


def test_thresholds_scale_the_largest_healthy_norm():
    # a bank of one static "residual" r = y on a stable plant: the norm after arming is |y| over
    # the window, and the threshold is the safety factor times its maximum
    dec = SimpleNamespace(healthy_duration_s=0.05, seed=3, arm_s=0.01, window_samples=1, norm_window_samples=1,
                          safety_factor=2.0, threshold_rule="safety_factor", false_alarms_per_hour=1e-2,
                          notch_bandwidth_hz=10.0, notch_dc_bandwidth_hz=0.5)
    I4 = np.eye(4)
    res = ct.ss(np.zeros((0, 0)), np.zeros((0, 8)), np.zeros((4, 0)), np.hstack([0 * I4, I4]), DT)
    est = [SimpleNamespace(U=np.eye(4)[:, [i]]) for i in range(4)]
    bank = SimpleNamespace(dt=DT, estimators=est, residuals=lambda: res)
    plant = (0.5 * I4, I4, I4, np.zeros((4, 4)))
    K = ct.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((4, 0)), 0.1 * I4, DT)
    th = rp.healthy_thresholds(bank, plant, K, 1, 0.2, dec)
    assert th.sizes == [1, 1, 1, 1] and np.all(th.u0 == 0)
    assert np.all(th.eps > 0) and np.all(th.eps >= 2.0 * th.healthy_rms)
    # with window 1 the norm is |r| itself: the threshold is 2 max |y| after arming, y = noise + plant response
    assert np.all(th.eps < 2.0 * 0.2 * 10) and np.all(th.healthy_rms > 0.2 * 0.5)
    assert th.rule == "safety_factor" and th.metrics()["threshold_factor_over_max"] == pytest.approx([2.0] * 4)
    # the false-alarm rule on the same record: eps from the Gumbel fit of the block maxima (blocks of
    # norm window + moving-average window = 2 samples), 1e-2 per hour split over the 4 residuals
    far = rp.healthy_thresholds(bank, plant, K, 1, 0.2, SimpleNamespace(**{**vars(dec), "threshold_rule": "false_alarm_rate"}))
    assert far.rule == "false_alarm_rate" and far.metrics()["threshold_blocks"] == [200, 2]
    np.testing.assert_allclose(far.rate_per_hour, 1e-2 / 4, rtol=1e-9)
    np.testing.assert_allclose(far.healthy_max, th.healthy_max)  # the same healthy record
    assert np.all(far.eps > far.healthy_max)  # 1e-2 per hour is rarer than once in 200 blocks
    # the safety-factor thresholds are rarer still by the same fit (their implied rate is recorded)
    assert np.all(th.rate_per_hour < far.rate_per_hour)
