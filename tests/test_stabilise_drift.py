"""The measured drift of the flexible modes (issue 14: stabilise's mode shift from the model at
speed), against models built with known mode frequencies."""

import numpy as np
import pytest
from scipy.linalg import block_diag, expm

from ambdesign.stabilise.drift import flexible_modes_hz, measured_drift, pair_modes

DT = 1e-4


def modal(freqs_hz, zeta=0.01, extra=()):
    """A discrete model (ZOH, DT) with a lightly damped mode at each frequency, plus real poles."""
    blocks = []
    for f in freqs_hz:
        w = 2 * np.pi * f
        blocks.append(np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]]))
    for p in extra:
        blocks.append(np.array([[p]]))
    Ac = block_diag(*blocks)
    n = Ac.shape[0]
    return expm(Ac * DT), np.ones((n, 1)), np.ones((1, n)), np.zeros((1, 1))


def test_flexible_modes_are_the_lightly_damped_poles_above_the_floor():
    A = modal([150.0, 1000.0, 2000.0], extra=(2 * np.pi * 60.0, -300.0))[0]
    # 150 Hz is below the 300 Hz floor, the real poles are not modes; damped natural frequency
    # |s| equals the undamped one for a second-order pole
    np.testing.assert_allclose(flexible_modes_hz(A, DT), [1000.0, 2000.0], rtol=1e-9)
    heavy = modal([1000.0], zeta=0.2)[0]
    assert flexible_modes_hz(heavy, DT).size == 0


def test_degenerate_pairs_merge():
    np.testing.assert_allclose(pair_modes([1000.0, 1001.0, 2000.0, 2003.0]), [1000.5, 2001.5])
    np.testing.assert_allclose(pair_modes([1000.0, 1100.0]), [1000.0, 1100.0])


def test_drift_is_the_largest_whirl_split_over_the_cells():
    m0 = modal([1000.0, 1000.5, 2000.0, 2001.0])
    ms = modal([920.0, 1090.0, 1850.0, 2170.0])
    d = measured_drift(m0, ms, DT, 500.0, 500.0)
    f0 = np.array([1000.25, 2000.5])
    expect = max(abs(920 - f0[0]) / f0[0], abs(1090 - f0[0]) / f0[0], abs(1850 - f0[1]) / f0[1],
                 abs(2170 - f0[1]) / f0[1])
    assert d.rule == "model_at_speed"
    assert d.fraction == pytest.approx(expect, rel=1e-9)
    np.testing.assert_allclose(d.low_hz, [920.0, 1850.0], rtol=1e-9)
    np.testing.assert_allclose(d.high_hz, [1090.0, 2170.0], rtol=1e-9)
    assert d.metrics()["mode_shift_fraction"] == pytest.approx(expect, rel=1e-9)


def test_a_mode_beyond_the_last_cell_is_not_a_whirl_of_it():
    """An at-speed model of the same order may show a higher mode the standstill one misses:
    2 x 2000 Hz lies outside the last cell (1000..2000 Hz: half-width a factor sqrt(2))."""
    m0 = modal([1000.0, 2000.0])
    ms = modal([960.0, 1040.0, 1950.0, 2060.0, 4000.0])
    d = measured_drift(m0, ms, DT, 500.0, 500.0)
    assert d.fraction == pytest.approx(0.04, rel=1e-9)


def test_drift_scales_to_the_top_speed_and_is_zero_without_modes():
    m0, ms = modal([1000.0]), modal([950.0, 1050.0])
    assert measured_drift(m0, ms, DT, 250.0, 500.0).fraction == pytest.approx(0.10, rel=1e-9)
    assert measured_drift(m0, ms, DT, 500.0, 400.0).fraction == pytest.approx(0.05, rel=1e-9)
    no_modes = measured_drift(modal([100.0]), ms, DT, 500.0, 500.0)
    assert (no_modes.rule, no_modes.fraction) == ("no_flexible_mode", 0.0)


def test_choose_by_the_recipe_setting():
    from ambdesign.errors import DataError
    from ambdesign.stabilise.drift import choose

    m0, ms = modal([1000.0]), modal([950.0, 1050.0])
    assert (choose(0.2, m0, ms, DT, 500.0, 500.0).rule, choose(0.2, m0, ms, DT, 500.0, 500.0).fraction) == ("recipe", 0.2)
    assert choose("auto", m0, ms, DT, 500.0, 500.0).fraction == pytest.approx(0.05, rel=1e-9)
    assert (choose("auto", m0, None, DT, float("nan"), 0.0).rule) == "no_spin"
    with pytest.raises(DataError, match="mode_shift_fraction"):
        choose("auto", m0, None, DT, float("nan"), 500.0)


def test_metrics_of_an_unmatched_mode_are_finite():
    """A standstill mode whose cell holds no at-speed mode (NaN low/high) is counted, not written as
    NaN: the artefact refuses NaN metrics, which refused the whole stabilise write (zoo s0-014)."""
    import numpy as np

    from ambdesign.stabilise.drift import Drift

    d = Drift(0.05, "model_at_speed", 500.0, 1.0, np.array([1100.0, 2000.0]), np.array([1050.0, np.nan]),
              np.array([1150.0, np.nan]))
    m = d.metrics()
    assert m["mode_shift_modes_hz"] == [1100.0] and m["mode_shift_low_hz"] == [1050.0]
    assert m["mode_shift_high_hz"] == [1150.0] and m["mode_shift_unmatched_modes"] == 1
    assert all(np.all(np.isfinite(v)) for v in m.values() if not isinstance(v, str))
