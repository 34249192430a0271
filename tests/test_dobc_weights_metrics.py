"""invert.h5's record of the DOBC weight rule (ambdesign.invert.weights.WeightChoice.metrics)
where the rig has no model at speed (a plant file: recipes/own_spindle_file.yaml): the at-speed
index of the LQGi is NaN there and is left out, not written as a NaN metric (which the stage's
contract refuses: exit 2 before s38); with a model at speed it is written."""

import math

from ambdesign.invert.weights import WeightChoice


def _choice(at_speed: float) -> WeightChoice:
    return WeightChoice("strongest_passing", 1000.0, "small_gain", 0.37, [], lqgi_small_gain_at_speed=at_speed)


def test_no_model_at_speed_no_at_speed_metric():
    m = _choice(float("nan")).metrics()
    assert "dobc_weights_lqgi_small_gain_at_speed" not in m
    assert all(not (isinstance(v, float) and math.isnan(v)) for v in m.values())
    assert m["dobc_weights_lqgi_small_gain"] == 0.37 and m["dobc_weights_refused"] == "none"


def test_with_a_model_at_speed_the_metric_is_written():
    assert _choice(0.69).metrics()["dobc_weights_lqgi_small_gain_at_speed"] == 0.69
