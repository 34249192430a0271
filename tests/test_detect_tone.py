"""The smallest tone the decision flags (ambdesign.detect.robust.tone_window_factor, the floor's
``target_tone_min_per_v`` and the metric ``threshold_detectable_tone_v``; issue 14, zoo-s0-005's
channel-1 detector at 80 Hz): the decision reads the windowed RMS norm of eq. 4.21, so a tone whose
residual peak reaches eps_i is not flagged.  References: the windowed norm of the decision itself
(:func:`ambdesign.detect.closedloop.decisions`) on sampled sinusoids of every phase, and a
python-control simulation of a tone through the closed loop."""

from types import SimpleNamespace

import control as ct
import numpy as np
import pytest

from ambdesign.detect import bank as bk
from ambdesign.detect import report as rp
from ambdesign.detect import robust
from ambdesign.detect.closedloop import decisions
from ambdesign.lti import freqresp
from test_detect_robust import DT, M, _closed_loop_f_to_r, loop  # noqa: F401 (the fixture)


def _windowed_rms(r, W, dt):
    """The decision's windowed norm of a scalar record r (N,)."""
    norms, _, _ = decisions(np.asarray(r, float)[:, None], [1], np.array([np.inf]), 1, dt, W)
    return norms[:, 0]


@pytest.mark.parametrize("f_hz,W", [(10.0, 250), (20.0, 250), (37.3, 250), (80.0, 250), (100.0, 250), (55.0, 40),
                                    (10.0, 1), (123.4, 7)])
def test_the_factor_is_the_least_windowed_rms_of_a_unit_tone(f_hz, W):
    dt = 1e-4
    c = float(robust.tone_window_factor([f_hz], W, dt)[0])
    k = np.arange(W + 3000)
    # every phase of the tone (64 of them) and 3000 samples each: the least windowed RMS over both
    least = min(_windowed_rms(np.sin(2 * np.pi * f_hz * dt * k + ph), W, dt)[W:].min()
                for ph in np.linspace(0.0, np.pi, 64, endpoint=False))
    assert least >= c - 1e-12  # a bound: no phase and no sample below it
    assert least <= c * (1 + 1e-6) + 1e-12  # and reached (measured |least / c - 1| <= 5e-9 over these cases)
    if W == 1:
        assert c == 0.0  # the instantaneous norm of a scalar tone passes through zero


def test_whole_half_periods_give_one_over_root_two():
    # W holds whole half-periods of the tone: the windowed mean square is exactly a^2 / 2
    dt = 1e-4
    assert robust.tone_window_factor([20.0, 40.0, 80.0, 100.0], 250, dt) == pytest.approx(np.full(4, 2 ** -0.5), abs=1e-12)
    c = robust.tone_window_factor([1.0, 5.0, 10.0], 250, dt)
    assert np.all(np.diff(c) > 0) and c[0] < 0.05  # towards 0 at low frequency: the window sees a slice of a period


def test_the_floor_records_the_tone_target(loop):
    P, K, _, bank = loop
    f = np.geomspace(1.0, 400.0, 30)
    Pf = freqresp(P, f, DT)
    fl = robust.model_error_floor(bank, K, f, Pf, (5.0, 100.0), 0.3, norm_window=20)
    sel = (f >= 5.0) & (f <= 100.0)
    L = robust.fault_leak(bank, Pf[sel], freqresp(K, f[sel], DT), f[sel])
    c = robust.tone_window_factor(f[sel], 20, DT)
    for i in range(M):
        assert fl.target_tone_min_per_v[i] == pytest.approx(min(L[k, i, i] * c[k] for k in range(sel.sum())), rel=1e-12)
    # without the window: not computed, and the stage writes no tone metric
    fl0 = robust.model_error_floor(bank, K, f, Pf, (5.0, 100.0), 0.3)
    assert np.isnan(fl0.target_tone_min_per_v).all()
    th = rp.Thresholds(np.full(M, 0.01), np.full(M, 0.001), np.zeros(M), [2] * M, healthy_max=np.full(M, 0.005),
                       fits=[None] * M, rate_per_hour=np.full(M, np.nan))
    assert "threshold_detectable_tone_v" not in rp.with_model_error_floor(th, fl0).floor_metrics()
    m = rp.with_model_error_floor(th, fl).floor_metrics()
    eps = np.maximum(0.01, fl.eps)
    assert m["threshold_detectable_tone_v"] == pytest.approx(eps / fl.target_tone_min_per_v, rel=1e-12)
    assert m["threshold_detectable_fault_v"] == pytest.approx(eps / fl.target_min_per_v, rel=1e-12)


def test_a_tone_at_the_detectable_size_is_flagged_at_every_sample(loop):
    # brute force on a scalar residual (rank one, where the factor is exact): a tone on channel i at the
    # band frequency that sets the figure, simulated through the closed loop (python-control), its
    # residual read by the decision's windowed norm: its least over the steady samples and the phases
    # is the figure's target (the tone of the detectable size is flagged at every sample, and just so)
    P, K, gens, bank0 = loop
    gens1 = [g[0, :] for g in gens]
    bank = SimpleNamespace(**{**vars(bank0), "residual_generator": lambda i: gens1[i]})
    W, i = 20, 1
    f = np.geomspace(5.0, 100.0, 12)
    fl = robust.model_error_floor(bank, K, f, freqresp(P, f, DT), (5.0, 100.0), 0.3, norm_window=W)
    eps = 1.0
    a_tone = eps / fl.target_tone_min_per_v[i]
    L = robust.fault_leak(bank, freqresp(P, f, DT), freqresp(K, f, DT), f)
    f0 = f[np.argmin(L[:, i, i] * robust.tone_window_factor(f, W, DT))]
    T = _closed_loop_f_to_r(P, K, gens1[i])
    n = 3000
    t = np.arange(n) * DT
    lows = []
    for ph in np.linspace(0.0, np.pi, 32, endpoint=False):
        u = np.zeros((M, n))
        u[i] = np.sin(2 * np.pi * f0 * t + ph)
        r = ct.forced_response(T, T=t, U=u).outputs[0]
        lows.append(_windowed_rms(r, W, DT)[n // 2:].min())
    least = min(lows)  # per volt
    target = eps / a_tone  # fl.target_tone_min_per_v[i]: the least windowed RMS per volt the factor predicts
    # measured least / target = 1.0000248 here (1.000015-1.000045 in review): the 32 phases miss the least by so much
    assert least >= target * (1 - 1e-9)  # a tone of the detectable size is flagged at every sample and phase
    assert least <= target * (1 + 1e-3)  # and the figure is reached: a tone 0.1 % smaller is not
