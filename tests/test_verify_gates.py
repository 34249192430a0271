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


def test_overshoot_is_the_excursion_past_the_centre_in_the_lift_direction():
    from ambdesign.verify.scenarios import _overshoot_gate, overshoot

    y0 = np.array([-150.0, -140.0, 100.0, -10.0])  # resting readings: the lift drives each to 0
    t = np.linspace(0, 1, 200)[:, None]
    y = y0[None, :] * (1 - t)  # monotone approach: no overshoot
    assert overshoot(y, y0, 0) == 0.0
    y[150, 0] = 30.0   # channel 1 (rest at -150) crosses the centre by 30 um
    y[160, 2] = -12.0  # channel 3 (rest at +100) crosses by 12 um
    y[170, 1] = -160.0  # back towards the rest side: no overshoot
    assert overshoot(y, y0, 0) == 30.0
    g = _overshoot_gate(y, y0, 0, 0.1)  # limit: 10 % of the 150 um travel
    assert g.limit == 15.0 and not g.passed
    assert _overshoot_gate(y, y0, 0, 0.25).passed
    assert overshoot(y, y0, len(y)) == np.inf  # never lifted


def test_step_peak_prediction_against_a_brute_force_loop_and_the_factor_gate():
    import control as ct

    from ambdesign.verify.scenarios import peak_factor_gate, predicted_step_peak

    dt = 1e-4
    # a lightly damped second-order plant per channel (discrete), a PD-like static controller
    Ad = np.array([[1.0, dt], [-2000.0 * dt, 1.0 - 5.0 * dt]])
    Bd = np.array([[0.0], [dt * 100.0]])
    A = np.kron(np.eye(4), Ad)
    B = np.kron(np.eye(4), Bd)
    C = np.kron(np.eye(4), np.array([[1.0, 0.0]]))
    D = np.zeros((4, 4))
    K = ct.ss([], [], [], 2.0 * np.eye(4), dt)
    n = 4000
    x = np.zeros(8)
    ypk = 0.0
    for _ in range(n):  # brute force: u = K(-y) + d, d = F / k on channel 2
        y = C @ x
        ypk = max(ypk, np.abs(y).max())
        u = -2.0 * y
        u[1] += 30.0 / 1.5
        x = A @ x + B @ u
    pred = predicted_step_peak((A, B, C, D), K, 2, 30.0, 1.5, n)
    assert np.isclose(pred, ypk, rtol=1e-9)
    # within 1.25 either way passes, twice (or half) the predicted peak fails
    assert peak_factor_gate(1.1 * pred, pred, 1.25).passed and peak_factor_gate(0.85 * pred, pred, 1.25).passed
    assert not peak_factor_gate(2.0 * pred, pred, 1.25).passed
    assert not peak_factor_gate(0.5 * pred, pred, 1.25).passed


def test_handover_and_ramp_gates_are_set_on_the_bench_recipe():
    r = rc.load_recipe("recipes/ambs.yaml")
    sc = {s.name: s for s in r.verify.scenarios}
    assert sc["liftoff_lqgi"].handover_transient_max_fraction == 0.025 and sc["liftoff_lqgi"].overshoot_fraction == 0.1
    assert sc["spin_250hz_tones"].ramp_reduction_min_db == 10.0
    assert sc["step_force"].peak_factor_max == 1.25


def test_handover_transient_measures_the_bump_from_the_handover_start():
    from ambdesign.verify.scenarios import handover_transient

    y = np.full((1000, 4), 0.3)
    y[:100] = 50.0  # before the hand-over: not counted
    y[400, 3] = 0.3 + 7.0  # a 7 um bump in the window fails a 5 um gate
    y[900, 0] = 100.0  # after the window: not counted
    assert np.isclose(handover_transient(y, 200, 500), 7.0)
    y[400, 3] = 0.3 - 2.0
    assert np.isclose(handover_transient(y, 200, 500), 2.0)


def test_dobc_detectors_before_onset_and_the_undisturbed_gate_only_where_a_channel_is_undisturbed():
    from ambdesign.verify.dobc_scenarios import alarms_before_onset

    alpha = np.zeros((1000, 4))
    alpha[:50, 2] = 1.0  # start-up transient before arming: ignored
    assert alarms_before_onset(alpha, 100, 500, 0.5) == 0
    alpha[300:320, 3] = 0.6  # a detector switching the DOBC on before any disturbance
    assert alarms_before_onset(alpha, 100, 500, 0.5) == 20
    alpha[600:, :] = 1.0  # after the onset: not this gate's business
    assert alarms_before_onset(alpha, 100, 500, 0.5) == 20


def test_healthy_counts_alarm_events_and_refuses_the_calibration_seed():
    import pytest

    from ambdesign.verify.detect_scenarios import alarm_events, healthy

    f = np.zeros(100, bool)
    assert alarm_events(f) == 0
    f[10:20] = True
    f[50] = True
    assert alarm_events(f) == 2
    f[0] = True
    assert alarm_events(f) == 3

    class Bank:  # only the decision spec is read before the refusal
        dec = rc.DecisionSpec(seed=21)

    with pytest.raises(ValueError, match="calibrated on"):
        healthy(rc.HealthyScenario(seed=21), Bank(), None, None, 1e-4, 1, 0.0, None)


def test_the_liftoff_gates_are_reported_only_unless_the_recipe_sets_them():
    # the bench variant hands over with a 141 um transient: its recipe keeps the defaults (reported only)
    sc = rc.LiftoffLQGiScenario()
    assert sc.overshoot_fraction is None and sc.handover_transient_max_fraction is None
    assert rc.LevitateScenario().overshoot_fraction == 0.1


def test_no_ratio_to_a_predicted_transient_of_nothing():
    """Issue 14 (zoo-s0-005): when the LQGi lifts and hands over to itself the stabilise stage predicts
    1.2e-13 um (rounding) and verify measures the noise's 0.32 um; their ratio (2.6e12) is no figure."""
    from ambdesign.verify.scenarios import PREDICTED_FLOOR_UM, vs_predicted

    assert vs_predicted(0.3174, 1.2e-13) is None and vs_predicted(0.3174, 0.0) is None
    assert vs_predicted(0.3174, None) is None and vs_predicted(0.3174, float("nan")) is None
    assert vs_predicted(2.0, 2.5) == 0.8 and vs_predicted(1.0, 2 * PREDICTED_FLOOR_UM) == 5e5
