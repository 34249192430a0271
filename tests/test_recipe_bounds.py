"""New bounds and cross-field rules of the recipe: each rejects a bad value at load time with a
message naming the key; every value the tests and shipped recipes use still loads."""

import copy

import pytest

from ambdesign.errors import RecipeError
from ambdesign.recipe import load_recipe
from conftest import SMALL, write_recipe


def _load(tmp_path, data):
    return load_recipe(write_recipe(tmp_path / "r.yaml", data))


def test_small_recipe_loads(tmp_path):
    _load(tmp_path, SMALL)


SPIN_OK = {"kind": "spin", "name": "c500", "profile": "constant", "speed_hz": 500.0, "hold_s": 0.8, "afc_on_s": 0.1}


@pytest.mark.parametrize("data, key, expect", [
    # non-finite floats
    ({"plant": {"sensors": {"noise_std_um": float("inf")}}}, "plant.bench.sensors.noise_std_um", "finite"),
    ({"stabilise": {"sensitivity_gate_db": float("nan")}}, "stabilise.sensitivity_gate_db", ""),
    ({"plant": {"unbalance": {"phase_deg": float("inf")}}}, "plant.bench.unbalance.phase_deg", "finite"),
    # sizes that allocate or hang
    ({"experiment": {"prbs": {"duration_s": 1e9}}}, "experiment.prbs.duration_s", "less than or equal to 600"),
    ({"experiment": {"prbs": {"register_bits": 31}}}, "experiment.prbs.register_bits", "less than or equal to 20"),
    ({"verify": {"scenarios": [{"kind": "healthy", "duration_s": 1e6}]}}, "verify.scenarios.0.healthy.duration_s",
     "less than or equal to 600"),
    # negative seeds
    ({"experiment": {"prbs": {"seed": -1}}}, "experiment.prbs.seed", "greater than or equal to 0"),
    ({"detect": {"decision": {"seed": -3}}}, "detect.decision.seed", "greater than or equal to 0"),
    # reversed bands and ranges
    ({"identify": {"frd_band_hz": [2500.0, 10.0]}}, "identify.frd_band_hz", "upper end 10 must be above"),
    ({"detect": {"band_hz": [100.0, 1.0]}}, "detect.band_hz", "upper end"),
    ({"invert": {"dobc": {"band_hz": [100.0, 10.0]}}}, "invert.dobc.band_hz", "upper end"),
    ({"stabilise": {"lqgi": {"bandwidth_min_hz": 16.0, "search": {"log10_r_u": [6.0, 2.0]}}}},
     "log10_r_u", "upper end 2 must be at least"),
    ({"afc": {"speed_min_hz": 100.0, "speed_max_hz": 50.0}}, "afc.speed_max_hz", "must be above afc.speed_min_hz"),
    # above Nyquist (dt_s = 1e-4: 5 kHz)
    ({"experiment": {"sweep": {"f_max_hz": 6000.0}}}, "experiment.sweep.f_max_hz", "Nyquist"),
    ({"identify": {"frd_band_hz": [10.0, 5000.0]}}, "identify.frd_band_hz[1]", "Nyquist"),
    ({"dt_s": 1e-3}, "experiment.sweep.f_max_hz = 3000", "Nyquist frequency 1/(2 dt_s) = 500"),
    ({"invert": {"dobc": {"tones_hz": [20.0, 7000.0]}}}, "invert.dobc.tones_hz[1]", "Nyquist"),
    ({"invert": {"reference": "lowpass", "lowpass_cutoff_hz": 5000.0}}, "invert.lowpass_cutoff_hz", "Nyquist"),
    ({"verify": {"scenarios": [{"kind": "dobc", "disturbances": [{"channel": 1, "freq_hz": 8000.0, "amplitude_v": 0.1}]}]}},
     "verify.scenarios[dobc_20hz].disturbances[0].freq_hz", "Nyquist"),
    ({"verify": {"scenarios": [{"kind": "fault", "faults": [{"channel": 1, "tones_hz": [9000.0], "amplitude_v": [0.1]}]}]}},
     "verify.scenarios[fault_case1_robust].faults[0].tones_hz", "Nyquist"),
    ({"experiment": {"controller": {"kind": "chain", "front": [{"type": "notch", "f_hz": 6000.0}],
                                    "rear": [{"type": "gain", "k": 1.0}]}}},
     "experiment.controller.front[0].f_hz", "Nyquist"),
    # detect: convergence condition of (3.25)
    ({"detect": {"gtdf": {"gamma": 1e-5, "q": 1e-4}}}, "detect.gtdf.q", "expected q < gamma / v"),
    # invert: the lowpass reference needs a causal delay
    ({"invert": {"reference": "lowpass", "delays": [1, 3, 5], "lowpass_taps": 9}}, "invert.reference",
     "lowpass_taps - 1 = 8"),
    # bench positions on the shaft
    ({"plant": {"sensors": {"positions_m": [0.0, 0.9]}}}, "plant.sensors.positions_m[1] = 0.9", "beyond the end"),
    ({"plant": {"rear_bearing": {"position_m": 1.0, "capacity_n": 600.0}}}, "plant.rear_bearing.position_m",
     "beyond the end of the shaft"),
    # scenario windows
    ({"verify": {"scenarios": [{"kind": "step_force", "step_at_s": 2.0, "duration_s": 1.5}]}},
     "verify.scenarios[step_force].step_at_s", "below duration_s"),
    ({"verify": {"scenarios": [{"kind": "fault", "onset_s": 1.9, "duration_s": 2.0}]}},
     "verify.scenarios[fault_case1_robust].onset_s + score_after_s", "below duration_s"),
    ({"verify": {"scenarios": [{"kind": "dobc", "onset_s": 2.9, "duration_s": 3.0}]}},
     "verify.scenarios[dobc_20hz].onset_s + transient_s", "below duration_s"),
    ({"verify": {"scenarios": [{"kind": "dobc", "onset_s": 2.5, "transient_s": 0.1, "duration_s": 3.0}]}},
     "verify.scenarios[dobc_20hz].score_window_s", "duration_s - onset_s"),
    ({"verify": {"scenarios": [dict(SPIN_OK, afc_on_s=0.9)]}}, "verify.scenarios[c500].afc_on_s", "below hold_s"),
    ({"verify": {"scenarios": [{"kind": "spin", "profile": "ramp", "hold_s": 0.5}]}},
     "verify.scenarios[spin_500hz].hold_s", "above 1 s"),
])
def test_bad_value_names_the_key(tmp_path, data, key, expect):
    with pytest.raises(RecipeError) as e:
        _load(tmp_path, data)
    msg = str(e.value)
    assert key in msg and expect in msg, msg


@pytest.mark.parametrize("data", [
    {"afc": {"speed_min_hz": 20.0, "speed_max_hz": 400.0}},
    {"invert": {"reference": "lowpass", "delays": [1, 3, 10]}},  # short delays are skipped by the stage
    {"verify": {"scenarios": [SPIN_OK]}},
    {"stabilise": {"lqgi": {"bandwidth_min_hz": 16.0, "search": {"log10_r_u": [3.0, 3.0]}}}},  # a fixed weight
    {"detect": {"gtdf": {"gamma": 1e-5, "q": 1e-5, "v": 0.7, "n": 1.0}}},  # the thesis weights
])
def test_good_values_still_load(tmp_path, data):
    d = copy.deepcopy(SMALL)
    d.update(data)
    _load(tmp_path, d)
