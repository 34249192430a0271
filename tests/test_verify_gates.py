"""Issue 18: verify gates that bite.  Each changed gate fails on a constructed bad case and passes
on a good one; the numbers come from the scenario's own definitions, not from a bench run."""

import numpy as np

from ambdesign import recipe as rc
from ambdesign.verify.detect_scenarios import direct_comparison


def _fault(**kw):
    return rc.FaultScenario(name="f", gtdf_better_than_direct=True, **kw)


def test_a_diverged_direct_uio_is_no_yardstick():
    # the bench's robust case: GTDF 0.02, direct UIO 212 (it diverged); the old gate gave 1e-4 < 1
    gates, m = direct_comparison(_fault(), 0.02, 212.0, True)
    assert "gtdf_over_direct_nrmse" not in gates
    assert m["direct_uio_diverged"] == 1.0 and m["gtdf_over_direct_nrmse"] is None
    # NaN (a non-finite estimate) is diverged too
    assert direct_comparison(_fault(), 0.02, np.nan, True)[1]["direct_uio_diverged"] == 1.0


def test_a_converged_direct_uio_that_beats_the_gtdf_fails_the_comparison():
    gates, m = direct_comparison(_fault(), 0.02, 0.01, True)
    assert m["direct_uio_diverged"] == 0.0 and not gates["gtdf_over_direct_nrmse"].passed
    gates, _ = direct_comparison(_fault(), 0.02, 0.5, True)
    assert gates["gtdf_over_direct_nrmse"].passed and np.isclose(gates["gtdf_over_direct_nrmse"].value, 0.04)


def test_divergence_limit_is_the_recipe_key_and_absence_is_not_divergence():
    # 0.9 converged at the default limit 1, diverged at 0.5
    assert "gtdf_over_direct_nrmse" in direct_comparison(_fault(), 0.02, 0.9, True)[0]
    assert direct_comparison(_fault(direct_uio_diverged_nrmse=0.5), 0.02, 0.9, True)[1]["direct_uio_diverged"] == 1.0
    gates, m = direct_comparison(_fault(), 0.02, np.inf, False)
    assert gates == {} and m["direct_uio_diverged"] is None


def _spin(**kw):
    return rc.SpinScenario(name="s", **kw)


def test_the_iafc_is_compared_with_the_normalised_gafc_only():
    from ambdesign.verify.afc_scenarios import comparison_gafcs, gafc_comparison

    runs = ["lqgi", "gafc_mm", "gafc_fx_normalised", "gafc_mm_normalised", "iafc"]
    assert comparison_gafcs(runs) == ["gafc_fx_normalised", "gafc_mm_normalised"]
    # the old gate passed this: the IAFC 20 dB, a GAFC at the IAFC's gain 0.03 dB; the normalised
    # GAFC reaches 25 dB on the ramp and 58 dB at the hold, so the IAFC loses on both
    m = {"iafc.hold_reduction_db": 50.0, "iafc.ramp_reduction_db": 20.0,
         "gafc_mm.hold_reduction_db": 0.02, "gafc_mm.ramp_reduction_db": 0.03,
         "gafc_mm_normalised.hold_reduction_db": 58.0, "gafc_mm_normalised.ramp_reduction_db": 25.0,
         "gafc_fx_normalised.hold_reduction_db": 31.0, "gafc_fx_normalised.ramp_reduction_db": 5.0}
    g = gafc_comparison(_spin(), m, runs)
    assert not g["iafc_hold_over_best_gafc_db"].passed and np.isclose(g["iafc_hold_over_best_gafc_db"].value, -8.0)
    assert not g["iafc_ramp_over_best_gafc_db"].passed and np.isclose(m["iafc_ramp_over_best_gafc_db"], -5.0)
    m["iafc.hold_reduction_db"] = 61.0
    assert gafc_comparison(_spin(), m, runs)["iafc_hold_over_best_gafc_db"].passed
    # only GAFCs at the IAFC's gain: nothing to compare with, no gate; gafc_comparison false: reported only
    assert gafc_comparison(_spin(), m, ["gafc_mm", "iafc"]) == {}
    assert gafc_comparison(_spin(gafc_comparison=False), m, runs) == {} and "iafc_hold_over_best_gafc_db" in m
