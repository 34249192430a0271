"""The DOBC's speed schedule (issue 14, rule ``identified_speeds``): where no weight setting passes
the checks on the model identified at speed, the rule takes the standstill checks' choice and the
stage declares the DOBC valid at standstill only (:func:`ambdesign.invert.weights._standstill_fallback`,
:func:`ambdesign.stages.invert._in_schedule`); verify's dobc scenarios take the filter for their
speed (:class:`ambdesign.verify.dobc_scenarios.DOBCSchedule`).

The test plant of ``tests/dobc_plant.py`` with its flexible mode moved from 1000 Hz to 300 Hz at
speed: every candidate of the sub-family is unstable there for some frozen alpha (brute force:
closed-loop eigenvalues), and the FRD of a plant 1.5 times the model refuses some of them at
standstill on the uncertainty set, so the fallback must pass over those."""

import numpy as np
import pytest

from ambdesign.invert import dobc as db
from ambdesign.invert import weights as wt
from ambdesign.recipe import DOBCSpec
from ambdesign.stages import invert as stage
from ambdesign.verify.dobc_scenarios import DOBCSchedule
from ambdesign.verify.registry import DesignUnavailable

from dobc_plant import DT, problem

SPEC = DOBCSpec(weights="auto", auto_select="prediction", auto_peaks=[640.0, 10.0], auto_wu_orders=[1, 2],
                auto_fu_fractions=[0.0625])
F1 = 1000.0  # the family's corners from the standstill model's flexible mode in both calls (the same candidates)


@pytest.fixture(scope="module")
def pb():
    return problem(SPEC, f_speed=300.0, gain=1.5)


def _choose(pb, plants):
    return wt.choose(SPEC, plants, pb["K"], pb["frd"], DT, pb["design"], pb["alphas"], workers=1, flexible_hz=F1)


def _radius(P, K, dd, alphas):
    return max(np.abs(db.closed_loop_poles(P, K, dd, a)).max() for a in alphas)


def test_standstill_choice_when_no_setting_passes_at_speed(pb):
    """Every candidate is refused at speed (and unstable there by brute force); the fallback's
    choice is the one the rule makes with no model at speed at all (the standstill checks alone,
    a separate search), it passes the standstill checks by brute force, and the record keeps the
    at-speed refusals and says standstill only."""
    both = _choose(pb, pb["plants"])
    alone = _choose(pb, {"model": pb["model"]})
    assert both.standstill_only and not alone.standstill_only
    assert alone.chosen is not None and both.chosen == alone.chosen
    # the same setting synthesised on the same model by the same code: the same number (measured bit for bit)
    assert both.chosen_trial.predicted_db == alone.chosen_trial.predicted_db
    fam = wt.family(SPEC, F1)
    assert len(both.trials) == len(fam)
    assert all(t.check in wt.AT_SPEED_CHECKS for t in both.trials)
    for t in both.trials:  # brute force: unstable on the model at speed for some frozen alpha
        W, Wu, _ = wt.candidate_weights(SPEC, t.candidate, DT, F1)
        assert _radius(pb["at_speed"], pb["K"], pb["design"](W, Wu), pb["alphas"]) >= 1, t.candidate
    # the chosen filter passes at standstill (eigenvalues, the small-gain index of the FRD-residual set)
    unc = wt.uncertainty_set(pb["model"], *pb["frd"], DT)
    assert _radius(pb["model"], pb["K"], both.design, pb["alphas"]) < 1
    assert wt.small_gain_index(pb["model"], pb["K"], both.design, pb["alphas"], unc)[0] < 1
    # not trivially the best-predicted candidate: one predicting more fails the standstill set
    refused_here = [t for t in alone.trials if not t.passed]
    assert refused_here and all(t.predicted_db >= both.chosen_trial.predicted_db for t in refused_here)
    m = both.metrics()
    assert m["dobc_weights_standstill_only"] == 1 and "model at speed" in m["dobc_weights_at_speed_refusal"]
    assert "dobc_weights_standstill_only" not in alone.metrics()
    assert all(np.isfinite(v) for v in m.values() if isinstance(v, float)), m  # invert.h5 refuses NaN metrics


def test_no_fallback_when_a_setting_passes_at_speed():
    """With the model at speed close to the model (flexible mode at 1000 Hz, as at standstill) the
    rule is unchanged: a choice valid at every identified speed, no standstill flag."""
    pb = problem(SPEC, f_speed=1000.0, gain=1.02)
    ch = _choose(pb, pb["plants"])
    assert ch.chosen is not None and not ch.standstill_only and "dobc_weights_standstill_only" not in ch.metrics()


def test_schedule_keeps_the_plants_up_to_the_valid_speed():
    plants = {k: k for k in ("model", "model_at_speed", "truth_0hz", "truth_755hz")}
    speeds = {"model": 0.0, "model_at_speed": 755.0, "truth_0hz": 0.0, "truth_755hz": 755.0}
    assert stage._in_schedule(plants, speeds, 0.0) == {"model": "model", "truth_0hz": "truth_0hz"}
    assert stage._in_schedule(plants, speeds, 755.0) == plants
    r = stage.DOBCResult({}, {}, {}, 1, 1, 0.0, speed_max_hz=0.0, identified_hz=(0.0, 755.0))
    assert r.unavailable_above_hz == 0.0
    r.speed_max_hz = 755.0
    assert r.unavailable_above_hz is None


def test_verify_takes_the_filter_for_its_speed():
    s = DOBCSchedule(("Q", "Ru", "Ry"), 0.0, 0.0, "identified_speeds")
    assert s.at(0.0) == ("Q", "Ru", "Ry")
    with pytest.raises(DesignUnavailable, match="valid at 0-0 Hz only, not at 375 Hz"):
        s.at(375.0)
    assert DOBCSchedule(("Q",)).at(755.0) == ("Q",)  # an artefact written before the schedule: every speed


def test_standstill_choice_when_the_one_valid_at_speed_is_below_required():
    """The flexible mode at 600 Hz at speed: the best setting valid at both speeds predicts less
    than required_db, a stronger one refused only at speed meets it at standstill: the rule takes
    that one, standstill only; with required_db below the first, the first is kept."""
    spec = SPEC.model_copy(update=dict(auto_fu_fractions=[0.25, 0.0625], auto_peaks=[640.0], auto_wu_bumps=[]))
    pb = problem(spec, f_speed=600.0, gain=1.02)
    args = (spec, pb["plants"], pb["K"], pb["frd"], DT, pb["design"], pb["alphas"])
    f1 = wt.first_flexible_hz(list(pb["plants"].values()), DT)  # the at-speed mode: the same family in every call
    base = wt.choose(*args, workers=1, flexible_hz=f1)
    assert base.chosen is not None and not base.standstill_only
    p_all = base.chosen_trial.predicted_db
    stronger = [t for t in base.trials if not t.passed]
    assert stronger and all(t.check in wt.AT_SPEED_CHECKS for t in stronger)
    alone = wt.choose(spec, {"model": pb["model"]}, *args[2:], workers=1, flexible_hz=f1)
    p_still = alone.chosen_trial.predicted_db
    assert p_still > p_all + 0.1
    req = 0.5 * (p_all + p_still)
    ch = wt.choose(*args, workers=1, flexible_hz=f1, required_db=req)
    assert ch.standstill_only and ch.chosen == alone.chosen
    assert ch.metrics()["dobc_weights_valid_at_speed_predicted_db"] == pytest.approx(p_all, abs=1e-9)
    keep = wt.choose(*args, workers=1, flexible_hz=f1, required_db=p_all - 0.1)
    assert not keep.standstill_only and keep.chosen == base.chosen


def test_plant_speeds_without_a_spinning_record():
    """A plant file has no PRBS record at speed: its optional group reads as {} (not None), and the
    schedule's speeds must still come out (own_spindle_file's invert stopped with KeyError 'speed_hz')."""
    from types import SimpleNamespace

    from ambdesign.stages.invert import _plant_speeds

    for rec in ({}, None):
        inp = SimpleNamespace(plant=SimpleNamespace(prbs_at_speed=rec, max_speed_hz=300.0, truth={}))
        assert _plant_speeds(inp, {"model": None}) == {"model": 0.0}
    inp = SimpleNamespace(plant=SimpleNamespace(prbs_at_speed={"speed_hz": 250.0}, max_speed_hz=300.0, truth={}))
    assert _plant_speeds(inp, {"model": None, "model_at_speed": None}) == {"model": 0.0, "model_at_speed": 250.0}
