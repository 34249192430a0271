"""Decision logic of eq. 4.21 on synthetic residuals."""

import control as ct
import numpy as np

from ambdesign.detect.decision import decide, moving_average, threshold, weighted_norm


def test_moving_average_against_convolution():
    rng = np.random.default_rng(0)
    x = rng.standard_normal(200)
    for k in (1, 5, 32):
        y = ct.forced_response(moving_average(k, 1.0), np.arange(200), x).outputs
        np.testing.assert_allclose(np.ravel(y), np.convolve(x, np.ones(k) / k)[:200], atol=1e-12)
        assert abs(ct.dcgain(moving_average(k, 1.0)) - 1.0) < 1e-12


def test_threshold_no_false_alarm_and_detection_delay():
    rng = np.random.default_rng(1)
    N, onset = 3000, 2000
    noise = 0.05 * rng.standard_normal((N, 4))
    fault = np.zeros((N, 4))
    fault[onset:, 1] = 0.5 * np.sin(2 * np.pi * 0.01 * np.arange(N - onset)) + 0.5
    R = np.diag([1.0, 2.0, 1.0, 1.0])
    eps = threshold(noise[:onset], 1.5, R)
    beta_healthy = decide(noise[:onset], eps, R)
    assert beta_healthy.sum() == 0  # the record the threshold came from raises nothing
    beta = decide(noise + fault, eps, R)
    first = int(np.argmax(beta[onset:] > 0))
    assert beta[onset:].mean() > 0.5 and first < 20
    alpha = np.ravel(ct.forced_response(moving_average(50, 1.0), np.arange(N), beta).outputs)
    assert alpha[:onset].max() == 0 and 0 <= alpha.min() and alpha.max() <= 1 + 1e-12
    # the activation ramps rather than jumps: at most 1/k per sample
    assert np.max(np.abs(np.diff(alpha))) <= 1 / 50 + 1e-12
    np.testing.assert_allclose(weighted_norm(np.array([[3.0, 4.0]])), [5.0])
