"""The decay run's predicted envelope (verify.afc_scenarios.predicted_curve): a0 p^k for a decaying
prediction, and finite (capped) for a growing one, which overflowed to inf on zoo-s0-005 at 460 Hz
and made verify.h5 unwritable."""
import numpy as np

from ambdesign.verify.afc_scenarios import predicted_curve


def test_decaying_prediction_is_the_power_law():
    k = np.arange(0, 10000, 25)
    np.testing.assert_allclose(predicted_curve(0.03, 0.9726, k), 0.03 * 0.9726 ** k, rtol=1e-12, atol=0)


def test_growing_prediction_is_finite_and_capped():
    k = np.arange(0, 10000, 25)
    with np.errstate(over="ignore"):
        assert not np.all(np.isfinite(0.0334 * 1.567 ** k))  # the old expression
    c = predicted_curve(0.0334, 1.567, k)
    assert np.all(np.isfinite(c))
    free = k * np.log(1.567) < np.log(1e6)  # below the cap: the power law itself
    assert free.sum() >= 2
    np.testing.assert_allclose(c[free], 0.0334 * 1.567 ** k[free], rtol=1e-12)
    np.testing.assert_allclose(c[~free], 0.0334 * 1e6, rtol=1e-12)
    assert np.all(np.diff(c) >= 0)
