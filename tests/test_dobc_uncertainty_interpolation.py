"""The FRD-residual uncertainty set between the sweep's frequencies (issue 14, zoo-s0-001):
:func:`ambdesign.invert.weights.uncertainty_set` takes the larger of the interpolated residual and
the interpolated relative residual times the gain of the plant the set is around, so a lightly
damped mode between two sweep points carries an error bound that scales with its peak.

The fixture: the four-channel test plant (a 60 Hz mode and a flexible mode at 1000 Hz, zeta 0.01,
between the sweep points at 945 and 1016 Hz) and a swept plant 1.5 times it, so the true residual
is 0.5 sigma_max(P) at every frequency (a closed form)."""

import numpy as np

from ambdesign.invert import weights as wt
from ambdesign.lti import freqresp

from dobc_plant import DT
from dobc_plant import plant

F_SWEEP = np.geomspace(10.0, 3000.0, 80)


def _sigma(P):
    return np.linalg.svd(P, compute_uv=False)[..., 0]


def test_the_bound_covers_a_relative_error_at_a_mode_between_sweep_points():
    model = plant()
    unc = wt.uncertainty_set(model, F_SWEEP, freqresp(plant(gain=1.5), F_SWEEP, DT), DT)
    inside = unc.f_hz <= F_SWEEP.max()
    true = 0.5 * _sigma(freqresp(model, unc.f_hz[inside], DT))  # sigma_max(1.5 P - P)
    assert np.all(unc.bound[inside] >= true * (1 - 1e-9))
    # the residual interpolated alone (the set before the rule) misses the mode's peak by its magnification
    absolute = np.exp(np.interp(np.log(unc.f_hz), np.log(F_SWEEP), np.log(unc.residual)))
    k = int(np.argmin(np.abs(unc.f_hz - 1000.0)))
    assert not np.any((F_SWEEP > 985) & (F_SWEEP < 1015))  # the mode (half-power band 990-1010 Hz) between two sweep points
    true_k = 0.5 * _sigma(freqresp(model, unc.f_hz[[k]], DT))[0]
    assert absolute[k] < 0.5 * true_k <= 0.5 * unc.bound[k] * (1 + 1e-9)  # 4.16 against the true 9.40
    assert unc.bound[k] == np.max(unc.bound[inside & (unc.f_hz > 300)])  # the bound's peak is the mode's


def test_the_set_around_the_model_at_speed_follows_its_moved_mode():
    model, at_speed = plant(), plant(f_flex=900.0)
    frd = freqresp(plant(gain=1.5), F_SWEEP, DT)
    unc = wt.uncertainty_set(model, F_SWEEP, frd, DT, around=at_speed)
    sel = (unc.f_hz > 300) & (unc.f_hz <= F_SWEEP.max())
    assert abs(unc.f_hz[sel][np.argmax(unc.bound[sel])] - 900.0) < 5.0
    k = int(np.argmin(np.abs(unc.f_hz - 900.0)))
    assert unc.bound[k] >= 0.5 * _sigma(freqresp(at_speed, unc.f_hz[[k]], DT))[0] * (1 - 1e-9)
    # at the sweep's own frequencies around the model the bound is the residual itself
    on = np.isin(unc.f_hz, F_SWEEP)
    base = wt.uncertainty_set(model, F_SWEEP, frd, DT)
    assert np.allclose(base.bound[np.isin(base.f_hz, F_SWEEP)], base.residual, rtol=1e-9)
    assert np.all(unc.bound[on] >= base.residual * (1 - 1e-9))


def test_above_the_sweep_the_bound_is_the_last_residual_not_the_relative_one():
    """Beyond the sweep's top frequency nothing was measured: the bound holds the last measured
    residual (the interpolation's end value) and does not scale with the model's gain there
    (the relative reading applies between sweep points only): here a flexible mode at 4 kHz,
    above the sweep's 3 kHz, where the relative reading would rise with the mode's peak."""
    model = plant(f_flex=4000.0)
    unc = wt.uncertainty_set(model, F_SWEEP, freqresp(plant(gain=1.5, f_flex=4000.0), F_SWEEP, DT), DT)
    above = unc.f_hz > F_SWEEP.max()
    assert above.sum() > 10
    assert np.allclose(unc.bound[above], unc.residual[-1], rtol=1e-12)
    relative = (unc.residual[-1] / _sigma(freqresp(model, F_SWEEP[-1:], DT))[0]) * _sigma(freqresp(model, unc.f_hz[above], DT))
    assert np.max(relative) > 3 * unc.residual[-1]  # the relative reading would be far above it at the mode
