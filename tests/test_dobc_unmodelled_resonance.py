"""The FRD-residual uncertainty set at a mode the model lacks (issue 14, zoo-s0-016): rule
``modal_fit`` of :func:`ambdesign.invert.weights.unmodelled_resonances`.

The fixture: the four-channel test plant with its flexible mode at 1000 Hz (zeta 0.01, half-power
band 990-1010 Hz, between the sweep points at 945 and 1016 Hz) as the swept plant, and as the
model the same plant with that mode moved to 4 kHz, above the sweep: the model lacks the mode the
sweep shows, as zoo-s0-016's identified model lacks its 1088 Hz bending mode.  The residual
interpolated between the two sweep points (absolute or relative to the model's gain, which has no
peak there) stays at the sweep points' values, far below the mode's peak; the fitted mode bounds it."""

import numpy as np

from ambdesign.invert import weights as wt
from ambdesign.lti import freqresp

from dobc_plant import DT
from dobc_plant import plant

F_SWEEP = np.geomspace(10.0, 3000.0, 80)


def _case():
    model, swept = plant(f_flex=4000.0), plant()
    return model, swept, wt.uncertainty_set(model, F_SWEEP, freqresp(swept, F_SWEEP, DT), DT)


def test_a_mode_the_model_lacks_between_two_sweep_points_is_fitted_and_bounds_the_set():
    model, swept, unc = _case()
    assert not np.any((F_SWEEP > 985) & (F_SWEEP < 1015))  # the mode's half-power band between two sweep points
    (m,) = [r for r in unc.resonances if 900 < r.f_hz < 1100]
    assert m.bracket_hz[0] < 1000.0 < m.bracket_hz[1]
    assert abs(m.f_hz - 1000.0) < 1.0 and abs(m.zeta - 0.01) < 0.001  # the swept plant's own mode
    # the bound against the true residual across the bracket, on a fine grid (the check's grid holds the fitted peak)
    f = np.linspace(*m.bracket_hz, 2001)
    true = wt.sigma_max(freqresp(swept, f, DT) - freqresp(model, f, DT))
    bound = np.exp(np.interp(np.log(f), np.log(unc.f_hz), np.log(unc.bound)))
    k = int(np.argmax(true))
    assert bound[k] >= 0.95 * true[k]
    assert np.max(unc.bound[(unc.f_hz > m.bracket_hz[0]) & (unc.f_hz < m.bracket_hz[1])]) >= 0.95 * true[k]
    # the interpolations alone (the set before the rule) stay at the sweep points' residual, a fraction of the peak
    pm = wt.sigma_max(freqresp(model, F_SWEEP, DT))
    absolute = np.exp(np.interp(np.log(f[k]), np.log(F_SWEEP), np.log(unc.residual)))
    relative = (np.exp(np.interp(np.log(f[k]), np.log(F_SWEEP), np.log(unc.residual / pm)))
                * wt.sigma_max(freqresp(model, f[[k]], DT))[0])
    assert max(absolute, relative) < 0.5 * true[k]  # 8.1 against 19.2: the sweep points sit on the flanks


def test_a_smooth_residual_has_no_resonance_and_leaves_the_set_as_before():
    """A swept plant 1.5 times a model with no mode in the sweep: the residual has no bump, no
    fit is kept, and the grid and bound are the interpolation's alone."""
    model = plant(f_flex=4000.0)
    frd = freqresp(plant(f_flex=4000.0, gain=1.5), F_SWEEP, DT)
    unc = wt.uncertainty_set(model, F_SWEEP, frd, DT)
    assert unc.resonances == ()
    assert len(unc.f_hz) == len(np.unique(np.concatenate([np.geomspace(10.0, 0.5 / DT * 0.999, 1200), F_SWEEP])))


def test_the_choice_records_the_rule_only_where_it_raised_the_set():
    _, _, unc = _case()
    base = wt.WeightChoice("largest_predicted_passing", 1000.0, "small_gain", 0.5, [])
    assert not any("resonance" in k for k in base.metrics())
    rec = wt.WeightChoice("largest_predicted_passing", 1000.0, "small_gain", 0.5, [], resonances=unc.resonances).metrics()
    assert rec["dobc_weights_uncertainty_resonance_rule"] == wt.RESONANCE_RULE
    assert any(abs(f - 1000.0) < 1.0 for f in rec["dobc_weights_uncertainty_resonance_hz"])
    assert len(rec["dobc_weights_uncertainty_resonance_zeta"]) == len(rec["dobc_weights_uncertainty_resonance_misfit"])


def test_a_mode_the_model_has_leaves_the_set_as_before():
    """The residual's bump at a mode the model has (a swept plant 1.5 times the model, the bump
    at its 1000 Hz mode) is the relative reading's (tests/test_dobc_uncertainty_interpolation.py),
    not an unmodelled resonance: no fit is kept, the grid is the interpolation's alone."""
    model = plant()
    frd = freqresp(plant(gain=1.5), F_SWEEP, DT)
    D = frd - freqresp(model, F_SWEEP, DT)
    assert wt.unmodelled_resonances(F_SWEEP, D, DT, model) == []
    unc = wt.uncertainty_set(model, F_SWEEP, frd, DT)
    assert unc.resonances == ()
    assert len(unc.f_hz) == len(np.unique(np.concatenate([np.geomspace(10.0, 0.5 / DT * 0.999, 1200), F_SWEEP])))
