"""Bad recipes through ``amb check`` (in-process, milliseconds each): bytes that are not a YAML
text, YAML that is not a recipe, duplicate keys, non-finite numbers, sizes that would run for
hours or allocate terabytes, values only a stage would have found wrong, wrong types and missing
files.  Each: exit 2, one paragraph naming the file and the key, no traceback."""

import gzip

import pytest

from bad_inputs import amb, nested, recipe_file
from conftest import ROOT, SMALL

# ------------------------------------------------------------------ the file's bytes ---------
BYTES = {
    "latin1": (b"name: caf\xe9\n", "UTF-8"),
    "utf16": ("name: x\n".encode("utf-16"), "binary"),
    "png": (b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR", "binary"),
    "nul": (b"name: a\0b\n", "binary"),
    "gzip": (gzip.compress(b"name: x\n" * 10), ""),
    "cp1252_quote": (b"name: \x93quoted\x94\n", "UTF-8"),
    "truncated_utf8": (b"name: \xe2\x82\n", "UTF-8"),
    "huge": (b"# " + b"x" * (1 << 20) + b"\n", "MB"),
}


@pytest.mark.parametrize("case", sorted(BYTES))
def test_recipe_bytes(tmp_path, case):
    data, says = BYTES[case]
    p = tmp_path / "r.yaml"
    p.write_bytes(data)
    amb("check", p, code=2, says=(str(p), says))


def test_recipe_utf8_bom_is_read(tmp_path):
    p = tmp_path / "r.yaml"
    p.write_bytes(b"\xef\xbb\xbfname: with-bom\n")
    amb("check", p, code=0, says="with-bom")


def test_recipe_is_a_folder(tmp_path):
    amb("check", tmp_path, code=2, says="is a folder")


def test_recipe_missing(tmp_path):
    amb("check", tmp_path / "none.yaml", code=2, says="not found")


# ------------------------------------------------------------------ YAML ---------------------
_BOMB = "a: &a [x,x,x,x,x,x,x,x,x,x]\n" + "".join(
    f"{n}: &{n} [{','.join(['*' + p] * 10)}]\n" for p, n in zip("abcde", "bcdef"))
YAML = {
    "tab_indent": ("plant:\n\tsource: bench\n", "not valid YAML"),
    "unclosed_bracket": ("identify: {na: [1, 2\n", "not valid YAML"),
    "top_level_list": ("- name: x\n", "mapping"),
    "top_level_scalar": ("just a sentence\n", "mapping"),
    "python_tag": ("!!python/object/apply:os.system ['echo hi']\n", "not valid YAML"),
    "deep_nesting": ("[" * 3000 + "]" * 3000, "nested too deeply"),
    "alias_bomb": (_BOMB, "expands to more than"),
    "recursive_alias": ("name: &a [*a]\n", "name"),
    "non_string_key": ("1: 2\n", "Keys should be strings"),
    "list_key": ("? [a]\n: 1\n", "key must be a name"),
    "bad_anchor": ("name: *nowhere\n", "not valid YAML"),
    "dup_top": ("name: a\nname: b\n", "duplicate key 'name'"),
    "dup_nested": ("experiment:\n  prbs:\n    seed: 1\n    seed: 2\n", "duplicate key 'seed'"),
    "dup_section": ("identify:\n  na: 10\nidentify:\n  nb: 10\n", "duplicate key 'identify'"),
    "dup_in_list_item": ("verify:\n  scenarios:\n    - kind: healthy\n      duration_s: 1\n      duration_s: 2\n",
                         "duplicate key 'duration_s'"),
    "dup_flow_mapping": ("identify: {na: 10, na: 12}\n", "duplicate key 'na'"),
}


@pytest.mark.parametrize("case", sorted(YAML))
def test_recipe_yaml(tmp_path, case):
    text, says = YAML[case]
    p = tmp_path / "r.yaml"
    p.write_text(text)
    amb("check", p, code=2, says=(str(p), says))


# ------------------------------------------------------------------ values -------------------
NAN, INF = float("nan"), float("inf")
CHAIN = {"kind": "chain", "front": [{"type": "pid", "kp_v_per_um": 0.015, "ki_v_per_um_s": 0.3, "kd_v_s_per_um": 2e-5}],
         "rear": [{"type": "pid", "kp_v_per_um": 0.015, "ki_v_per_um_s": 0.3, "kd_v_s_per_um": 2e-5}]}
VALUES = {
    # non-finite
    "nan_phase": ("plant.unbalance.phase_deg", NAN, "phase_deg"),
    "inf_duration": ("experiment.prbs.duration_s", INF, "duration_s"),
    "nan_dt": ("dt_s", NAN, "dt_s"),
    "inf_amplitude": ("experiment.prbs.amplitude_v", INF, "amplitude_v"),
    "nan_noise": ("plant.sensors.noise_std_um", NAN, "noise_std_um"),
    "inf_gate": ("stabilise.sensitivity_gate_db", INF, "sensitivity_gate_db"),
    "inf_band": ("identify.frd_band_hz", [10.0, INF], "frd_band_hz"),
    "nan_kp": ("experiment.pid.front.kp_v_per_um", NAN, "kp_v_per_um"),
    "nan_chain_gain": ("experiment.controller", nested(CHAIN, "front", [{"type": "gain", "k": NAN}]), "k"),
    "inf_leadlag_gain": ("experiment.controller", nested(CHAIN, "rear", [
        {"type": "lead_lag", "f_zero_hz": 100.0, "f_pole_hz": 300.0, "gain": INF}]), "gain"),
    "nan_chain_kd": ("experiment.controller", nested(CHAIN, "front", [
        {"type": "pid", "kp_v_per_um": 0.015, "ki_v_per_um_s": 0.3, "kd_v_s_per_um": NAN}]), "kd_v_s_per_um"),
    "inf_gain_margin": ("afc.gain_margin", INF, "gain_margin"),
    "nan_tone": ("invert.dobc.tones_hz", [NAN], "tones_hz"),
    "nan_gamma": ("detect.gtdf.gamma", NAN, "gamma"),
    "minus_inf_gravity": ("plant.gravity_m_per_s2", -INF, "gravity_m_per_s2"),
    "nan_log10_range": ("stabilise.lqgi.search.log10_q_i", [NAN, 1.0], "log10_q_i"),
    "nan_speed": ("plant.speeds_hz", [0.0, NAN], "speeds_hz"),
    "inf_force": ("verify.scenarios", [{"kind": "step_force", "force_n": INF}], "force_n"),
    # sizes that run for hours or allocate terabytes: bounded, or estimated and refused
    "duration_1e9": ("experiment.prbs.duration_s", 1e9, "less than or equal to 600"),
    "register_bits_31": ("experiment.prbs.register_bits", 31, "register_bits"),
    "validation_1e6": ("experiment.prbs.validation_duration_s", 1e6, "validation_duration_s"),
    "dt_1e-9": ("dt_s", 1e-9, "samples"),
    "dt_1e-7_estimate": ("dt_s", 1e-7, "GB"),
    "sweep_hours": ("experiment.sweep", {"n_freq": 400, "settle_s": 10.0, "measure_s": 10.0}, "simulates"),
    "arx_memory": ("experiment.prbs.duration_s", 600.0, "ARX regressor"),
    "mesh_tiny_elements": ("plant.rotor.max_element_m", 1e-5, "nodes"),
    "n_random_1e9": ("stabilise.lqgi.search.n_random", 10**9, "n_random"),
    "recheck_1e9": ("invert.recheck_points", 10**9, "recheck_points"),
    "healthy_1e5": ("detect.decision.healthy_duration_s", 1e5, "healthy_duration_s"),
    "scenario_1e7": ("verify.scenarios", [{"kind": "healthy", "duration_s": 1e7}], "duration_s"),
    "delays_1000": ("invert.delays", [1000], "delays"),
    "modes_1000": ("plant.rotor.n_modes_per_plane", 1000, "n_modes_per_plane"),
    "clock_divider_1e6": ("experiment.prbs.clock_divider", 10**6, "clock_divider"),
    "spin_ramp_1e6": ("verify.scenarios", [{"kind": "spin", "ramp_s": 1e6}], "ramp_s"),
    "n_freq_1e6": ("experiment.sweep.n_freq", 10**6, "n_freq"),
    "seed_2_64": ("experiment.prbs.seed", 2**64, "seed"),
    # values only a stage found wrong: checked when the recipe is loaded
    "sensor_off_shaft": ("plant.sensors.positions_m", [0.0, 5.0], "beyond the end of the shaft"),
    "bearing_off_shaft": ("plant.front_bearing", {"position_m": 2.0, "capacity_n": 1400.0}, "beyond the end"),
    "touchdown_off_shaft": ("plant.touchdown.positions_m", [0.09, 9.0], "beyond the end"),
    "disk_off_shaft": ("plant.rotor.disks", [{"name": "motor_rotor", "position_m": 3.0, "mass_kg": 2.0,
                                              "ip_kgm2": 1e-3, "id_kgm2": 1e-3}], "beyond the end"),
    "modes_beyond_mesh": ("plant.rotor", {"max_element_m": 0.5, "n_modes_per_plane": 40}, "the mesh has only"),
    "frd_band_reversed": ("identify.frd_band_hz", [2500.0, 10.0], "frd_band_hz"),
    "detect_band_reversed": ("detect.band_hz", [100.0, 1.0], "band_hz"),
    "dobc_band_reversed": ("invert.dobc.band_hz", [100.0, 10.0], "band_hz"),
    "sweep_above_nyquist": ("experiment.sweep.f_max_hz", 6000.0, "Nyquist"),
    "sweep_reversed": ("experiment.sweep", {"f_min_hz": 500.0, "f_max_hz": 100.0}, "f_max_hz"),
    "tone_above_nyquist": ("invert.dobc.tones_hz", [20.0, 7000.0], "Nyquist"),
    "notch_above_nyquist": ("experiment.controller", nested(CHAIN, "front", [{"type": "notch", "f_hz": 6000.0}]),
                            "Nyquist"),
    "seed_prbs_negative": ("experiment.prbs.seed", -1, "seed"),
    "seed_sweep_negative": ("experiment.sweep.seed", -1, "seed"),
    "seed_search_negative": ("stabilise.lqgi.search.seed", -5, "seed"),
    "seed_decision_negative": ("detect.decision.seed", -1, "seed"),
    "seed_scenario_negative": ("verify.scenarios", [{"kind": "healthy", "seed": -2}], "seed"),
    "unbalance_disk_unknown": ("plant.unbalance.disk", "flywheel", "not one of the rotor disks"),
    "afc_speeds_reversed": ("afc", {"speed_min_hz": 100.0, "speed_max_hz": 50.0}, "speed_max_hz"),
    "configurations_differ": ("afc.configuration", 2, "invert.configuration"),
    "highpass_config1": ("invert.reference", "highpass", "highpass"),
    "step_after_run": ("verify.scenarios", [{"kind": "step_force", "step_at_s": 2.0, "duration_s": 1.0}], "step_at_s"),
    "lowpass_short_delays": ("invert", {"reference": "lowpass", "delays": [1, 3], "lowpass_taps": 9}, "lowpass"),
    "gtdf_divergent": ("detect.gtdf", {"gamma": 1e-5, "q": 1e-4}, "convergence"),
    "log10_reversed": ("stabilise.liftoff.search.log10_r_u", [6.0, 2.0], "log10_r_u"),
    "fault_tone_lengths": ("verify.scenarios", [{"kind": "fault", "faults": [
        {"channel": 1, "tones_hz": [4.0, 5.0], "amplitude_v": [0.1]}]}], "same length"),
    "fault_window_empty": ("verify.scenarios", [{"kind": "fault", "onset_s": 1.9, "duration_s": 2.0}], "window"),
    "dobc_window": ("verify.scenarios", [{"kind": "dobc", "onset_s": 2.9, "duration_s": 3.0}], "transient_s"),
    "spin_constant_afc_late": ("verify.scenarios", [{"kind": "spin", "profile": "constant", "hold_s": 1.0,
                                                     "afc_on_s": 2.0}], "afc_on_s"),
    "objective_y_config2": ("afc", {"configuration": 2, "objective": "y"}, None),
    "channel_5": ("verify.scenarios", [{"kind": "dobc", "disturbances": [{"channel": 5, "freq_hz": 20.0,
                                                                          "amplitude_v": 0.1}]}], "channel"),
    # wrong types, unknown keys, unknown variants
    "unknown_top_key": ("stabilize", {"lqgi": {}}, "stabilize"),
    "typo_nested_key": ("experiment.prbs.durtion_s", 2.0, "durtion_s"),
    "string_for_number": ("dt_s", "fast", "dt_s"),
    "list_for_section": ("plant", [1, 2], "plant"),
    "unknown_plant_source": ("plant", {"source": "magic"}, "magic"),
    "unknown_controller_kind": ("experiment.controller", {"kind": "fuzzy"}, "fuzzy"),
    "unknown_scenario_kind": ("verify.scenarios", [{"kind": "earthquake"}], "earthquake"),
    "float_for_int": ("identify.na", 2.5, "na"),
    # YAML true/false where a number is expected (pydantic's lax mode would read them as 1/0)
    "bool_for_int": ("identify.na", True, "na"),
    "bool_for_float": ("stabilise.sensitivity_gate_db", True, "sensitivity_gate_db"),
    "bool_in_tuple": ("identify.frd_band_hz", [True, 100.0], "frd_band_hz"),
    "bool_in_list": ("invert.delays", [1, False], "delays"),
    "bool_for_seed": ("experiment.prbs.seed", True, "expected a number"),
    "string_for_list": ("invert.delays", "1,3,5", "delays"),
    "null_section": ("identify", None, "identify"),
    "dt_zero": ("dt_s", 0.0, "dt_s"),
    "negative_amplitude": ("experiment.prbs.amplitude_v", -0.3, "amplitude_v"),
    "order_below_4": ("identify.order", 2, "order"),
}


@pytest.mark.parametrize("case", sorted(VALUES))
def test_recipe_value(tmp_path, case):
    key, value, says = VALUES[case]
    p = recipe_file(tmp_path, nested(SMALL, key, value))
    amb("check", p, code=2, says=(str(p),) + ((says,) if says else ()))


# ------------------------------------------------------------------ files it points to -------
FILES = {
    "plant_file_missing": {"source": "file", "path": "nowhere.npz"},
    "fe_file_missing": {"source": "fe", "fe": {"path": "nowhere.npz"}},
    "measured_missing": {"source": "measured", "prbs_path": "p.csv", "validation_path": "v.csv", "sweep_path": "s.csv"},
    "plant_path_is_folder": {"source": "file", "path": "."},
}


@pytest.mark.parametrize("case", sorted(FILES))
def test_recipe_points_to_missing_file(tmp_path, case):
    data = dict(SMALL, plant=FILES[case], verify={"scenarios": []})
    amb("check", recipe_file(tmp_path, data), code=2, says="file not found")


def test_controller_file_missing(tmp_path):
    data = nested(SMALL, "experiment.controller", {"kind": "file", "path": "k.npz", "input": "error"})
    amb("check", recipe_file(tmp_path, data), code=2, says=("experiment.controller.path", "file not found"))


def test_shipped_recipes_pass_the_meaning_check():
    for name in ("ambs", "ambs_variant", "ambs_config2", "own_spindle_file"):
        amb("check", ROOT / "recipes" / f"{name}.yaml", code=0, says="valid recipe")
