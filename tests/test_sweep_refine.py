"""The adaptive stepped-sine sweep (issue 14, zoo s0-011): the refinement rule on measured FRDs
(:func:`ambdesign.bench.experiments.refine_targets`, :func:`refine_sweep`), the refined points'
windows, the sweep noise that keeps noisy elements out of the rule, and identify's medians over the
log-spaced points only."""

import numpy as np
import pytest

from ambdesign.bench import experiments as ex
from ambdesign.identify import validate as val
from ambdesign.recipe import SweepSpec

DT = 1e-4
ZETA = 0.005


def _mode(f, fn, zeta=ZETA):
    """Second-order mode 1 / (1 - (f/fn)^2 + 2j zeta f/fn) on each diagonal element, a small
    cross-coupling, as an (F, 4, 4) FRD."""
    h = 1.0 / (1.0 - (f / fn) ** 2 + 2j * zeta * f / fn)
    return h[:, None, None] * np.eye(4) + 0.01 * (1 - np.eye(4))


def _measured(fn):
    """A run_pass for refine_sweep that 'measures' the closed form: U = I, Y = P at the grid."""
    def run_pass(grid):
        P = _mode(grid.f_hz, fn)
        return [(np.tile(np.eye(4)[j], (len(grid.f_hz), 1)).astype(complex), P[:, :, j]) for j in range(4)]
    return run_pass


def _log_pass(spec, fn):
    grid = ex.SweepGrid.log_spaced(spec, DT)
    cols = _measured(fn)(grid)
    return grid, ex.sweep_frd(spec, DT, cols, grid.f_hz)


def test_refinement_resolves_a_mode_between_two_log_spaced_points():
    """A 0.005-damped mode at the log-midpoint of two log-spaced points (5.9 % apart, the mode
    12 Hz wide at 1.2 kHz): the log-spaced sweep misses its peak by more than 10 dB; the refined
    sweep adds points inside that interval, stops where no neighbours differ by more than the
    thresholds, and its peak is within -20 log10 cos(refine_deg / 2) (0.69 dB) of the closed form
    1 / (2 zeta sqrt(1 - zeta^2))."""
    spec = SweepSpec(refine=True, refine_levels=8, refine_max_points=200)
    f0 = ex.sweep_frequencies(spec, DT)[0]
    k = int(np.searchsorted(f0, 1200.0))
    fn = float(np.sqrt(f0[k] * f0[k + 1]))
    grid, (f, P, U, Y) = _log_pass(spec, fn)
    peak = 1.0 / (2 * ZETA * np.sqrt(1 - ZETA ** 2))
    miss0 = 20 * np.log10(peak / np.abs(P[:, 0, 0]).max())
    assert miss0 > 10.0  # what the log-spaced sweep alone sees
    fr, Pr, _, _, added = ex.refine_sweep(_measured(fn), spec, DT, grid, U, Y)
    inside = (added.f_hz > f0[k]) & (added.f_hz < f0[k + 1])
    assert inside.sum() >= 4 and np.all(np.diff(fr) > 0)
    assert added.levels_run < spec.refine_levels  # it stopped by the rule, not by the level cap
    assert len(ex.refine_targets(fr, Pr, spec, 100)) == 0  # converged: no interval left to bisect
    miss = 20 * np.log10(peak / np.abs(Pr[:, 0, 0]).max())
    assert 0.0 <= miss <= -20 * np.log10(np.cos(np.radians(spec.refine_deg) / 2))
    # the measured points are the closed form at their frequencies, the log-spaced ones unchanged
    np.testing.assert_allclose(Pr, _mode(fr, fn), rtol=1e-12)
    assert np.array_equal(fr[~np.isin(fr, added.f_hz)], f)


def test_refine_off_keeps_the_log_spaced_sweep():
    spec = SweepSpec(refine=False)
    f0 = ex.sweep_frequencies(spec, DT)[0]
    grid, (f, P, U, Y) = _log_pass(spec, 1234.0)
    fr, Pr, Ur, Yr, added = ex.refine_sweep(_measured(1234.0), spec, DT, grid, U, Y)
    assert np.array_equal(fr, f0) and np.array_equal(Pr, P) and len(added.f_hz) == 0 and added.levels_run == 0


def test_smooth_response_is_not_refined_and_the_budget_holds():
    """A 1/f^2 response (1 dB per 5.9 % step, no phase change) adds nothing on 100 log-spaced
    points; a mode with a budget of 3 adds 3 points, the largest changes first (inside the mode's
    interval).  (The snapped grid's merged points at 80-120 Hz, 20 Hz apart, step 3.9 dB on 1/f^2:
    those two intervals are refined.)"""
    spec = SweepSpec()
    smooth = lambda f: (1e4 / f ** 2)[:, None, None] * np.eye(4).astype(complex)  # noqa: E731
    f = np.geomspace(spec.f_min_hz, spec.f_max_hz, spec.n_freq)
    assert len(ex.refine_targets(f, smooth(f), spec, 100)) == 0
    f = ex.sweep_frequencies(spec, DT)[0]
    assert np.all((ex.refine_targets(f, smooth(f), spec, 100) > 80) & (ex.refine_targets(f, smooth(f), spec, 100) < 120))
    k = int(np.searchsorted(f, 1200.0))
    fn = float(np.sqrt(f[k] * f[k + 1]))
    t = ex.refine_targets(f, _mode(f, fn), spec, 3)
    assert len(t) == 3 and np.any((t > f[k]) & (t < f[k + 1]))


def test_an_element_within_its_noise_does_not_count():
    """The rear diagonal jumps 10 dB between neighbours but is within its noise (10 % or more of
    its magnitude): no target; with the noise ignored it is one."""
    spec = SweepSpec()
    f = np.array([1000.0, 1060.0, 1120.0])
    P = np.tile(np.eye(4, dtype=complex), (3, 1, 1))
    P[1, 3, 3] = 10 ** (10 / 20)
    noise = np.full((3, 4), 0.01)
    noise[:, 3] = 0.2
    assert len(ex.refine_targets(f, P, spec, 10)) == 2
    assert len(ex.refine_targets(f, P, spec, 10, noise)) == 0


def test_sweep_noise_is_the_one_bin_dft_noise_through_u_inverse():
    """Monte Carlo: white noise sigma on y, one-bin DFT (2/N) sum y e^{-jwt}, P = Y U^-1: the rms
    of P_ii's error against 2 sigma / sqrt(N) ||U^-1[:, i]||."""
    rng = np.random.default_rng(0)
    N, sigma, fk = 400, 0.05, 25.0 / 400 / DT
    U = np.array([[0.3, 0.05, 0, 0], [0.02, 0.25, 0, 0], [0, 0, 0.3, 0.1], [0, 0, 0.0, 0.2]], complex)
    ph = np.exp(-2j * np.pi * fk * np.arange(N) * DT)
    errs = []
    for _ in range(2000):
        dY = 2.0 / N * (ph @ (sigma * rng.standard_normal((N, 16)))).reshape(4, 4)
        errs.append(np.diag(dY @ np.linalg.inv(U)))
    rms = np.sqrt(np.mean(np.abs(np.array(errs)) ** 2, axis=0))
    np.testing.assert_allclose(ex.sweep_noise(U[None], np.array([N]), sigma)[0], rms, rtol=0.06)


@pytest.mark.parametrize("f_target", [83.3, 1237.4, 1241.9, 2999.0])
def test_snapped_window_is_the_nearest_integer_cycle_frequency(f_target):
    """Brute force over every window from the minimum (measure_s, 4 periods) to a quarter longer."""
    spec = SweepSpec()
    f, n = ex.snapped_window(f_target, spec, DT)
    n0 = int(max(round(spec.measure_s / DT), np.ceil(4.0 / (f_target * DT))))
    best = min((abs(max(1, round(f_target * m * DT)) / (m * DT) - f_target), m) for m in range(n0, n0 + n0 // 4 + 1))
    assert n0 <= n <= n0 + n0 // 4 and abs(f - f_target) == pytest.approx(best[0], abs=1e-9)
    cycles = f * n * DT
    assert abs(cycles - round(cycles)) < 1e-9 and abs(f - f_target) < 0.5 / (n0 * DT) / 4


def test_identify_median_is_over_the_log_spaced_points():
    """Points crowded at a mode where the model is off raise a plain median; the median over the
    log-spaced points is that of those points alone (brute force), the max over every point."""
    f_log = np.geomspace(100.0, 2000.0, 30)
    f_add = np.linspace(1200.0, 1260.0, 40)
    f = np.sort(np.concatenate([f_log, f_add]))
    log_spaced = np.isin(f, f_log)
    P = np.tile(np.eye(4, dtype=complex) + 0.1, (len(f), 1, 1))
    model = (np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((4, 0)), np.eye(4) + 0.1)  # a static model: P_model = P
    off = (f >= 1200.0) & (f <= 1260.0)
    P[off] *= 2.0  # 6 dB off at the mode
    P[~off] *= 10 ** (np.linspace(0.0, 1.0, (~off).sum()) / 20)[:, None, None]  # 0-1 dB elsewhere
    med, mx, e = val.frd_error_db(model, f, P, DT, (10.0, 2500.0), log_spaced)
    e_all = np.abs(20 * np.log10(np.abs(np.eye(4) + 0.1) / np.abs(P)))
    assert med == pytest.approx(np.median(e_all[log_spaced]), rel=1e-12)
    assert mx == pytest.approx(e_all.max(), rel=1e-12) and mx > 6.0
    plain = val.frd_error_db(model, f, P, DT, (10.0, 2500.0))[0]
    assert plain > 2 * med  # the bias the mask removes
    assert val.frd_error_db(model, f_log, P[log_spaced], DT)[0] == med  # the same as the log-spaced sweep alone


def test_the_extension_goes_on_at_the_grid_ratio_to_nyquist_less_one_bin():
    """``extend: nyquist`` (the default) keeps the log grid below f_max_hz bit for bit and goes on at
    its ratio to the last step below 1/(2 dt) - 1/measure_s (the bench's grid: 3180 ... 4760 Hz at
    10 kHz, 8 points, each window an integer number of periods); ``extend: None`` stops at f_max_hz."""
    spec = SweepSpec()
    base, nb = ex.sweep_frequencies(spec.model_copy(update={"extend": None}), DT)
    f, n = ex.sweep_frequencies(spec, DT)
    assert np.array_equal(f[:len(base)], base) and np.array_equal(n[:len(base)], nb)
    ext = f[len(base):]
    ratio = (spec.f_max_hz / spec.f_min_hz) ** (1 / (spec.n_freq - 1))
    top = 0.5 / DT - 1 / spec.measure_s
    assert len(ext) == int(np.log(top / spec.f_max_hz) / np.log(ratio)) == 8
    raw = spec.f_max_hz * ratio ** np.arange(1, 9)
    assert np.all(np.abs(ext - raw) <= 0.5 / (n[len(base):] * DT))  # snapped to the window's 1/(n dt) grid
    assert ext[-1] < top and spec.f_max_hz * ratio ** 9 > top
    cycles = ext * n[len(base):] * DT
    assert np.allclose(cycles, np.round(cycles), atol=1e-9)


def test_an_extension_point_within_its_noise_is_dropped():
    """Of the extension's points, those with a diagonal element whose noise (2 sigma / sqrt(N)
    through U^-1) is not below its magnitude are dropped; the points up to f_max_hz are kept
    whatever their noise."""
    spec = SweepSpec(f_min_hz=10.0, f_max_hz=3000.0, n_freq=100)
    grid = ex.SweepGrid.log_spaced(spec, DT)
    F = len(grid.f_hz)
    ext = grid.f_hz > spec.f_max_hz
    U = np.tile(0.3 * np.eye(4, dtype=complex), (F, 1, 1))
    Y = 0.3 * np.tile(np.eye(4, dtype=complex), (F, 1, 1))  # |P_ii| = 1 um/V, 67 times its noise
    sigma = 0.05
    noise = ex.sweep_noise(U, grid.n_win, sigma)[:, 0]  # 2 sigma / sqrt(N) / 0.3
    low = np.flatnonzero(ext)[[1, 4]]
    Y[low, 2, 2] = 0.3 * 0.9 * noise[low]  # rear diagonal at 0.9 times its noise: dropped
    Y[np.flatnonzero(ext)[2], 1, 1] = 0.3 * 1.1 * noise[np.flatnonzero(ext)[2]]  # 1.1 times: kept
    Y[:5, 3, 3] = 0.0  # within its noise below f_max_hz: kept
    keep, (kept, dropped) = ex.extension_above_noise(spec, grid, U, Y, sigma)
    assert dropped == 2 and kept == int(ext.sum()) - 2
    assert np.array_equal(np.flatnonzero(~keep), low)
