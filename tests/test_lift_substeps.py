"""The lift scenarios integrate the rotor resting on its touchdown bearings with enough substeps
(issue 14, zoo-s0-022): :func:`ambdesign.verify.scenarios.lift_substeps`.

The resting rotor is a stiff contact; at the plant's 4 substeps per sample the explicit sub-steps
do not resolve it and the simulated rotor hops on its bearings with no controller at all (the
bench spindle here: free of the contact for about a third of the samples after the first 20 ms);
at the lift scenarios' 16 it rests in the contact, as the contact record already integrates it
(``experiment.contact.substeps``)."""

import control as ct
import numpy as np
import pytest

from ambdesign.bench import experiments as ex
from ambdesign.bench import truth
from ambdesign.bench.spindle import build_spindle
from ambdesign.recipe import LevitateScenario, LiftoffLQGiScenario, load_recipe
from ambdesign.verify import scenarios as vs

DT = 1e-4


@pytest.fixture(scope="module")
def spindle():
    return build_spindle(load_recipe("recipes/ambs.yaml").plant)


def _free_samples(sp, substeps: int) -> int:
    """Samples after the first 20 ms of 100 ms, with no controller (u = 0, the bias on), in which
    the rotor left its touchdown bearings."""
    x0 = truth.initial_state(sp, -sp.clearance_m)
    rec = ex.truth_loop(sp, ct.ss([], [], [], np.zeros((4, 4)), DT), DT, substeps, 1000, x0={"plant": x0})
    return int((rec.gap[200:] < sp.clearance_m * 1e6).any(axis=1).sum())


def test_the_resting_rotor_chatters_at_the_plants_substeps_and_rests_at_the_lifts(spindle):
    n = vs.lift_substeps(4, LevitateScenario())
    assert n == 16 == vs.lift_substeps(4, LiftoffLQGiScenario())
    assert _free_samples(spindle, 4) > 100  # numerical chatter: the rotor hops with no force driving it
    assert _free_samples(spindle, n) == 0


def test_the_lift_scenarios_run_with_the_scenarios_substeps(spindle):
    """levitate and liftoff_lqgi called with the plant's 4 substeps give what they give at 16
    (the scenario's), and not what 4 gives (a scenario asking 1)."""
    K = ct.ss([], [], [], -1e-3 * np.eye(4), DT)  # any controller: the rule is the integration's
    short = dict(lift_s=0.005, seed=3)
    lev = dict(short, hold_s=0.005)
    tail = (0.0, 10.0)  # no sensor noise, the command limit

    def lift(kind, sc_substeps, substeps):
        if kind == "levitate":
            return vs.levitate(LevitateScenario(substeps=sc_substeps, **lev), spindle, K, DT, substeps, *tail).series["y"]
        sc = LiftoffLQGiScenario(substeps=sc_substeps, settle_s=0.002, hold_s=0.005, **short)
        return vs.liftoff_lqgi(sc, spindle, K, K, 0.002, DT, substeps, *tail).series["y"]

    for kind in ("levitate", "liftoff_lqgi"):
        at16 = lift(kind, 1, 16)
        assert np.array_equal(lift(kind, 16, 4), at16)
        assert not np.array_equal(lift(kind, 1, 4), at16)
