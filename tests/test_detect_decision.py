"""Decision logic of eq. 4.21 on synthetic residuals."""

import control as ct
import numpy as np
import pytest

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


# ---------------------------------------------------------------- false-alarm-rate thresholds ----
def _healthy_norms(rng, n, W=50, k=20):
    """The windowed norm (closedloop.decisions, window W) of a 2-channel residual of
    low-pass-filtered Gaussian noise: i.i.d. Gaussian records through a known filter."""
    from scipy import signal

    from ambdesign.detect.closedloop import decisions

    e = rng.standard_normal((n + 2000, 2))
    r = signal.lfilter([0.1], [1.0, -0.9], e, axis=0)[2000:]
    return decisions(r, [2], np.array([np.inf]), k, 1e-4, W)[0][:, 0]


def test_false_alarm_rate_threshold_against_brute_force():
    """Fit on 2000 blocks for 1e-3 exceedances per block, then count the blocks of 40000 fresh
    records whose maximum reaches eps: about 40, not 4 or 400; and the rate per hour is the
    per-block probability times the blocks per hour."""
    from ambdesign.detect.decision import block_maxima, gumbel_threshold

    rng = np.random.default_rng(5)
    B, dt, p = 70, 1e-4, 1e-3
    per_hour = 3600 / (B * dt)
    g = gumbel_threshold(_healthy_norms(rng, 2000 * B), B, dt, p * per_hour)
    assert g.blocks_per_hour == pytest.approx(per_hour) and g.p_block == pytest.approx(p) and g.n_blocks == 2000
    assert g.rate_per_hour(g.eps) == pytest.approx(p * per_hour, rel=1e-9)
    m = block_maxima(_healthy_norms(rng, 40000 * B), B)
    hits = int(np.sum(m >= g.eps))
    assert 20 <= hits <= 80, hits
    # a bench-sized record (50 blocks) at 1e-2 per block: the count stays within a factor 3
    g50 = gumbel_threshold(_healthy_norms(rng, 50 * B), B, dt, 1e-2 * per_hour)
    assert 0.3e-2 <= np.mean(m >= g50.eps) <= 3e-2
    # fewer alarms asked for: a higher threshold; too few blocks: refused
    assert gumbel_threshold(_healthy_norms(rng, 2000 * B), B, dt, 1e-6 * per_hour).eps > g.eps
    with pytest.raises(ValueError, match="at least 10"):
        gumbel_threshold(np.ones(9 * B), B, dt, 1.0)


def test_block_maxima_brute_force():
    from ambdesign.detect.decision import block_maxima

    x = np.random.default_rng(0).standard_normal(1003)
    np.testing.assert_array_equal(block_maxima(x, 10), [max(x[i:i + 10]) for i in range(0, 1000, 10)])


# ---------------------------------------------------------------- the confidence bound -----------
def test_gumbel_quantile_variance_is_kimballs_closed_form():
    """The delta-method variance of the ML Gumbel quantile against Kimball's published closed form
    sigma^2 (1.1087 + 0.5140 y + 0.6079 y^2) / n (Gumbel 1958, sec. 6.2.3)."""
    from ambdesign.detect.decision import gumbel_quantile_variance

    for s, y, n in [(1.0, 0.0, 1), (0.3, 4.6, 100), (2.0, 17.5, 280)]:
        ref = s**2 * (1.1087 + 0.5140 * y + 0.6079 * y**2) / n
        assert gumbel_quantile_variance(s, y, n) == pytest.approx(ref, rel=2e-4)  # the published constants: 4 digits


def test_upper_bound_covers_the_true_quantile_at_its_confidence():
    """Brute force: 400 records of 100 maxima of a known Gumbel law; the one-sided 0.9 bound of
    the quantile at p = 1e-4 lies above the true quantile in about 90 % of them (binomial 3
    sigma: 0.855..0.945), the ML point in about half, and the bound is always above the point."""
    from scipy import stats

    from ambdesign.detect.decision import gumbel_threshold

    rng = np.random.default_rng(11)
    loc, scale, p, n = 10.0, 1.0, 1e-4, 100
    z_true = stats.gumbel_r.isf(p, loc, scale)
    per_hour = 3600.0  # block 1, dt 1 s: 3600 blocks per hour
    cover = point = 0
    for _ in range(400):
        x = stats.gumbel_r.rvs(loc, scale, size=n, random_state=rng)
        g = gumbel_threshold(np.sqrt(x), 1, 1.0, p * per_hour, confidence=0.9)
        assert g.eps > g.eps_ml and g.confidence == 0.9 and g.n_blocks == n
        cover += g.eps**2 >= z_true
        point += g.eps_ml**2 >= z_true
    assert 0.855 <= cover / 400 <= 0.945, cover
    assert 0.35 <= point / 400 <= 0.65, point


def test_false_alarm_bound_against_brute_force_count_on_an_ar_record():
    """A bench-like record (300 blocks of a windowed AR(1) residual) at 1e-3 per block and 0.95
    confidence: on 40000 fresh blocks the counted exceedances stay below the target's 40 (the
    bound is conservative) but not absurdly (at least 1: the threshold is not a 'never'); the
    ML rate the fit states for the bound is below the target."""
    from ambdesign.detect.decision import block_maxima, gumbel_threshold

    rng = np.random.default_rng(7)
    B, dt, p = 70, 1e-4, 1e-3
    per_hour = 3600 / (B * dt)
    g = gumbel_threshold(_healthy_norms(rng, 300 * B), B, dt, p * per_hour, confidence=0.95)
    m = block_maxima(_healthy_norms(rng, 40000 * B), B)
    hits = int(np.sum(m >= g.eps))
    assert 1 <= hits <= 40, hits
    assert g.rate_per_hour(g.eps) < p * per_hour and g.eps > g.eps_ml
    # neighbouring maxima share the windowed norm's memory: the fit counts fewer, independent ones
    assert 0.0 <= g.ks_pvalue <= 1.0 and 0.0 < g.lag1_corr < 0.6
    assert g.n_effective == pytest.approx(300 * (1 - g.lag1_corr) / (1 + g.lag1_corr))


def test_record_too_short_names_the_length_needed():
    from ambdesign.detect.decision import RecordTooShort, gumbel_threshold

    B, dt = 350, 1e-4
    with pytest.raises(RecordTooShort, match=r"give 51 blocks of 350; the Gumbel fit needs at least 100 \(3.5 s"):
        gumbel_threshold(np.random.default_rng(0).random(51 * B + 10), B, dt, 1e-2, 0.95, min_blocks=100)
    assert issubclass(RecordTooShort, ValueError)
