"""The PRBS amplitude by the records' own excursion (issue 14, zoo-s1-002 and -003 whose PRBS records
touched down at the recipe's 0.3 V): the closed-form rule against a linear closed loop simulated by
python-control, and the plant stage's experiments at both sides of the rule on the bench spindle."""

import control as ct
import numpy as np
import pytest

from ambdesign.bench import experiments as ex
from ambdesign.recipe import PRBSSpec


def test_radial_peak_reads_each_sensor_plane():
    y = np.zeros((5, 4))
    y[2, :2] = [3.0, 4.0]  # front plane: 5 um
    y[4, 2:] = [-6.0, 0.0]  # rear plane: 6 um
    assert ex.sensor_radial_peak_um(y) == 6.0
    y[1, 1] = -7.0
    assert ex.sensor_radial_peak_um(y) == 7.0


def test_rule_scales_a_linear_loop_to_the_fraction():
    """A stable linear closed loop (python-control) driven by the recipe's PRBS: its response scales with the
    amplitude, so the rule's amplitude puts the peak radial reading at kappa c exactly; below kappa c (and
    without a clearance) the recipe's amplitude stands."""
    dt, n = 1e-4, 4000
    spec = PRBSSpec(amplitude_v=0.3, excursion_fraction=0.5)
    G = ct.c2d(ct.ss(ct.tf([2e4 * (2 * np.pi * 80) ** 2], [1, 2 * 0.3 * 2 * np.pi * 80, (2 * np.pi * 80) ** 2])), dt)

    def run(a):
        u = ex.prbs(n, spec.model_copy(update={"amplitude_v": a}), seed=3)
        y = np.column_stack([ct.forced_response(G, U=u[:, j]).outputs for j in range(4)])
        return ex.sensor_radial_peak_um(y)

    r0 = run(spec.amplitude_v)
    for c in (0.5 * r0, 1.5 * r0):  # a clearance the records exceed the fraction of, and one they do not
        rule, a = ex.prbs_amplitude(r0, spec, c)
        if r0 > 0.5 * c:
            assert rule == "excursion_fraction" and a < spec.amplitude_v
            assert run(a) == pytest.approx(0.5 * c, rel=1e-9)  # a linear loop: exact but for rounding
        else:
            assert (rule, a) == ("recipe", 0.3)
    assert ex.prbs_amplitude(r0, spec, None) == ("recipe", 0.3)


def test_experiments_run_again_at_the_rules_amplitude(spindle):
    """The bench spindle's experiments (short records): at the default fraction the records stand at the recipe's
    amplitude; with a fraction half the records' reading, the PRBS records are run again at the rule's amplitude
    (the excitation's +-a), from each round's own reading, until their peak radial reading is within kappa c (to
    PRBS_AMPLITUDE_RTOL) or the rounds are spent: the part of the reading that does not scale with the amplitude (the levitated offset,
    the noise, the force law's nonlinearity: 0.5 um of 25 here) takes a second round."""
    from ambdesign.bench.initial import initial_controller
    from ambdesign.recipe import ExperimentSpec, SweepSpec

    dt = 1e-4
    sweep = SweepSpec(f_min_hz=50.0, f_max_hz=2000.0, n_freq=4, settle_s=0.005, measure_s=0.01, refine=False)
    spec = ExperimentSpec(prbs=PRBSSpec(duration_s=0.06, settle_s=0.02, validation_duration_s=0.04), sweep=sweep)
    K = initial_controller(spec, dt)
    base = ex.run_experiments(spindle, K, dt, 4, spec, 0.05, workers=1)
    c = spindle.clearance_m * 1e6
    r0 = base.amplitude["prbs_pilot_peak_um"]
    assert base.amplitude["prbs_amplitude_rule"] == "recipe" and base.amplitude["prbs_amplitude_v"] == 0.3
    assert base.amplitude["prbs_peak_um"] == r0 == max(ex.sensor_radial_peak_um(base.records[k].y) for k in ("prbs", "validation"))
    kappa = 0.5 * r0 / c
    low = ex.run_experiments(spindle, K, dt, 4, spec.model_copy(update={"prbs": spec.prbs.model_copy(
        update={"excursion_fraction": kappa})}), 0.05, workers=1)
    a, rounds = low.amplitude["prbs_amplitude_v"], low.amplitude["prbs_amplitude_rounds"]
    assert low.amplitude["prbs_amplitude_rule"] == "excursion_fraction" and 1 <= rounds <= ex.PRBS_AMPLITUDE_ROUNDS
    assert a == pytest.approx(0.15, rel=0.05)  # half the amplitude, but for the part of the reading that does not scale
    assert low.amplitude["prbs_pilot_peak_um"] == r0
    for k in ("prbs", "validation"):
        assert np.abs(low.excitation[k]).max() == pytest.approx(a, rel=1e-12)
    peak = low.amplitude["prbs_peak_um"]
    assert peak == max(ex.sensor_radial_peak_um(low.records[k].y) for k in ("prbs", "validation"))
    assert peak <= (1 + ex.PRBS_AMPLITUDE_RTOL) * kappa * c or rounds == ex.PRBS_AMPLITUDE_ROUNDS
    assert peak == pytest.approx(kappa * c, rel=ex.PRBS_AMPLITUDE_RTOL)
    assert np.array_equal(low.P, base.P)  # the sweep is not the PRBS's: left as it was
