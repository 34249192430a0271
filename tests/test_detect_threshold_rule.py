"""The false-alarm threshold rule over the healthy records (ambdesign/detect/report.py), the
estimate lag rule (ambdesign/detect/bank.py, choose_delay) and the stage's user error for a record
too short for the rule."""

from types import SimpleNamespace

import numpy as np
import pytest

from ambdesign.detect import bank as bk
from ambdesign.detect import report as rp
from ambdesign.detect.decision import RecordTooShort, gumbel_threshold

DT = 1e-4


def _dec(**kw):
    d = dict(healthy_duration_s=1.0, seed=21, arm_s=0.0, window_samples=10, norm_window_samples=20,
             safety_factor=3.5, threshold_rule="false_alarm_rate", false_alarms_per_hour=1e-2, threshold_confidence=0.95,
             threshold_min_blocks=100, notch_dc_bandwidth_hz=0.5, notch_bandwidth_hz=10.0)
    d.update(kw)
    return SimpleNamespace(**d)


def _fake_records(monkeypatch, scales):
    """healthy_record replaced by i.i.d. |Gaussian| norms (4 residuals) scaled per speed, read as
    they are (read_norms: the record itself), and the arguments it was called with recorded."""
    calls = []

    def rec(bank, plant, K, substeps, noise, dec, speed, seed, u0=None):
        calls.append((speed, seed, None if u0 is None else tuple(u0)))
        rng = np.random.default_rng(seed)
        n = int(round(dec.healthy_duration_s / DT))
        return rp.HealthyRecord(scales[speed] * np.abs(rng.standard_normal((n, 4))), None, None, speed, np.full(4, 0.1))

    monkeypatch.setattr(rp, "healthy_record", rec)
    monkeypatch.setattr(rp, "read_norms", lambda r, sizes, dec, dt: r.r)
    monkeypatch.setattr(rp, "healthy_speeds", lambda plant, speeds: [0.0] + [float(s) for s in speeds if s > 0])
    return calls


def test_threshold_is_the_largest_over_the_records(monkeypatch):
    """One record per speed (seeds seed + k, u0 of the standstill one passed on); per residual the
    rule's threshold on each record alone, and the largest taken with its speed recorded."""
    scales = {0.0: np.array([1.0, 2.0, 1.0, 1.0]), 500.0: np.array([1.5, 1.0, 1.0, 3.0])}
    calls = _fake_records(monkeypatch, {k: v for k, v in scales.items()})
    bank = SimpleNamespace(dt=DT, estimators=[SimpleNamespace(U=np.ones((4, 1)))] * 4)
    th = rp.healthy_thresholds(bank, "spindle", None, 1, 0.05, _dec(), speeds_hz=[0.0, 500.0])
    assert [c[:2] for c in calls] == [(0.0, 21), (500.0, 22)] and calls[1][2] == (0.1,) * 4
    assert th.speeds_hz == [0.0, 500.0]
    assert th.governing_speed_hz[0] == 500.0 and th.governing_speed_hz[1] == 0.0 and th.governing_speed_hz[3] == 500.0
    np.testing.assert_array_equal(th.eps, th.eps_by_speed.max(axis=0))
    # each entry is gumbel_threshold on that record alone (blocks of norm + moving-average window)
    rng = np.random.default_rng(22)
    h = scales[500.0] * np.abs(rng.standard_normal((10000, 4)))
    g = gumbel_threshold(h[:, 3], 30, DT, 1e-2 / 4, 0.95, 100)
    assert th.eps_by_speed[1, 3] == pytest.approx(g.eps, rel=1e-12)
    m = th.metrics()
    assert m["threshold_rule"] == "false_alarm_rate" and m["threshold_confidence"] == 0.95
    assert m["threshold_record_speeds_hz"] == [0.0, 500.0] and len(m["threshold_by_speed"]) == 8
    assert np.all(np.asarray(m["threshold_ml"]) < th.eps)  # the bound above the ML point
    assert np.all(th.rate_per_hour < 1e-2 / 4)  # the ML fit's rate of the bound: below the target


def test_a_record_too_short_is_refused_by_the_rule_and_reported_by_the_factor(monkeypatch):
    """0.2 s of 30-sample blocks is 66 maxima: the false-alarm rule (100 needed) refuses; the
    safety factor still sets its thresholds and reports no fit (nan)."""
    _fake_records(monkeypatch, {0.0: np.ones(4)})
    bank = SimpleNamespace(dt=DT, estimators=[SimpleNamespace(U=np.ones((4, 1)))] * 4)
    with pytest.raises(RecordTooShort, match="needs at least 100"):
        rp.healthy_thresholds(bank, "spindle", None, 1, 0.05, _dec(healthy_duration_s=0.2))
    th = rp.healthy_thresholds(bank, "spindle", None, 1, 0.05, _dec(healthy_duration_s=0.2, threshold_rule="safety_factor"))
    np.testing.assert_allclose(th.eps, 3.5 * th.healthy_max)
    assert np.all(np.isnan(th.rate_per_hour)) and np.all(np.isnan(th.metrics()["threshold_gumbel_loc_sq"]))


def test_healthy_speeds_standstill_for_a_linear_plant():
    assert rp.healthy_speeds((1, 2, 3, 4), [0.0, 100.0]) == [0.0]


def test_stage_turns_a_short_record_into_a_user_error(monkeypatch):
    from ambdesign.errors import RecipeError
    from ambdesign.stages import detect as st

    def short(*a, **k):
        raise RecordTooShort("1000 healthy samples give 2 blocks of 350; the Gumbel fit needs at least 100 (3.5 s ...)")

    monkeypatch.setattr(rp, "report_and_thresholds", short)
    dec = SimpleNamespace(healthy_duration_s=0.1, notch_ramp_hz_per_s=100.0)
    ctx = SimpleNamespace(recipe=SimpleNamespace(detect=SimpleNamespace(band_hz=(1, 100), decision=dec),
                                                 plant=SimpleNamespace(speeds_hz=[0.0])), recipe_path="r.yaml")
    inp = SimpleNamespace(model=None, K=None, truths={})
    with pytest.raises(RecipeError, match=r"r.yaml: detect.decision.healthy_duration_s = 0.1 s is too short"):
        st._report_and_thresholds(ctx, None, inp, None, 1, 0.05)


# ---------------------------------------------------------------- the estimate lag rule ----------
def _fake_estimators(monkeypatch, h2):
    """Filter i's H2 error at lag d is h2(d, i): through the closed-form smoother's error curve
    (what the rule reads at each lag it tries) and through the estimators built at the chosen lag.
    Returns (lags read off the curve, in order; lags at which estimators were built)."""
    from ambdesign.detect import estimator as es

    read, built = [], []

    class Curve:
        def __init__(self, i):
            self.i = i

        def error(self, lag):
            if self.i == 0:
                read.append(lag)
            return h2(lag, self.i)

    count = iter(range(10 ** 6))
    monkeypatch.setattr(es, "filter_smoother", lambda f, dt, lags, **kw: Curve(next(count)))
    monkeypatch.setattr(bk, "choose_kind", lambda f, kind, lag: ("h2", "test"))

    def at(filters, dt, e, d, smoothers=None):
        built.append(d)
        return [SimpleNamespace(h2_error=h2(d, i)) for i in range(len(filters))]

    monkeypatch.setattr(bk, "estimators_at", at)
    return read, built


def _e(**kw):
    return SimpleNamespace(bandwidth_hz=100.0, nuisance_ratio=1.0, noise_weight_um=0.5, fault_rms_v=0.1,
                           kind="h2", **kw)


def test_delay_doubles_until_the_h2_error_converges(monkeypatch):
    """h2(d) = 0.25 + 0.4 exp(-d / 10) (+ a second filter slower to converge): the gain of doubling
    is 18 % at 20 and 2.9 % at 40 for the first, and the worst filter decides."""
    read, built = _fake_estimators(monkeypatch, lambda d, i: 0.25 + 0.4 * np.exp(-d / (10.0 if i == 0 else 20.0)))
    e = _e(delay_samples=20, delay_rule="converged", delay_tolerance=0.05)
    d, ests, trace = bk.choose_delay([None, None], DT, e)
    worst = lambda d: max((0.25 + 0.4 * np.exp(-d / s)) / (0.25 + 0.4 * np.exp(-2 * d / s)) - 1 for s in (10.0, 20.0))
    assert d == 80 and read == [20, 40, 80, 160] and built == [80]  # estimators only at the chosen lag
    np.testing.assert_allclose([t[1] for t in trace], [worst(20), worst(40), worst(80)])
    assert worst(40) > 0.05 >= worst(80)
    assert [x.h2_error for x in ests] == pytest.approx([0.25 + 0.4 * np.exp(-8.0), 0.25 + 0.4 * np.exp(-4.0)])


def test_delay_fixed_rule_and_the_cap(monkeypatch):
    read, built = _fake_estimators(monkeypatch, lambda d, i: 1.0 + 1.0 / max(d, 1) ** 0.01 * 100)
    d, _, trace = bk.choose_delay([None], DT, _e(delay_samples=20, delay_rule="fixed", delay_tolerance=0.05))
    assert d == 20 and trace == [] and built == [20] and read == []
    # never converging: stops at the largest doubling within MAX_DELAY (20 -> 320; 640 > 400)
    built.clear()
    d, _, trace = bk.choose_delay([None], DT, _e(delay_samples=20, delay_rule="converged", delay_tolerance=1e-9))
    assert d == 320 and read == [20, 40, 80, 160, 320] and built == [320] and len(trace) == 4
