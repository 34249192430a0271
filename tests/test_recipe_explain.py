"""Recipe field documentation: every field described, and ``explain`` for plain keys, sections,
union variants and unknown keys."""

import typing

import pytest
from pydantic import BaseModel

from ambdesign import recipe as rc
from ambdesign.errors import RecipeError
from ambdesign.recipe import Recipe, explain, load_recipe
from conftest import ROOT


def _models(model=Recipe, seen=None):
    seen = [] if seen is None else seen
    if model not in seen:
        seen.append(model)
        for fi in model.model_fields.values():
            for m in rc._models_in(fi.annotation):
                _models(m, seen)
    return seen


def test_every_field_of_every_model_has_a_description():
    models = _models()
    assert len(models) > 40
    missing = [f"{m.__name__}.{k}" for m in models for k, fi in m.model_fields.items()
               if not (fi.description or "").strip()]
    assert missing == []


@pytest.mark.parametrize("path", sorted((ROOT / "recipes").glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_recipe_loads(path):
    load_recipe(path)


def test_plain_key():
    t = explain("stabilise.sensitivity_gate_db")
    assert t.startswith("stabilise.sensitivity_gate_db")
    assert "float" in t and "9.5" in t and "dB" in t and "> 0" in t and "sensitivity peak" in t


def test_nested_key_through_the_default_plant():
    t = explain("plant.sensors.noise_std_um")
    assert "0.05" in t and "um" in t and ">= 0" in t and "plant[bench]" in t and "plant[fe]" in t
    assert t.count("type:") == 1  # identical in bench and fe: merged


def test_section_lists_its_fields():
    t = explain("detect")
    for k in ("gtdf", "uio", "estimator", "decision", "band_hz"):
        assert f"\n  {k}:" in t
    assert "q" in explain("detect.gtdf") and "gamma / v" in explain("detect.gtdf.q")


@pytest.mark.parametrize("key, expect", [
    ("plant[fe].fe.path", "FE model file"),
    ("plant.fe.path", "FE model file"),
    ("plant[file].path", "state-space file"),
    ("verify.scenarios[fault].onset_s", "Fault onset"),
    ("experiment.controller[chain].front[notch].f_hz", "Notch frequency"),
])
def test_union_variants(key, expect):
    t = explain(key)
    assert expect in t


def test_union_field_lists_variants_and_ambiguous_key_explains_each():
    t = explain("verify.scenarios")
    for tag in ("levitate", "liftoff_lqgi", "step_force", "fault", "healthy", "spin", "dobc"):
        assert f"[{tag}]" in t
    t = explain("verify.scenarios.onset_s")
    assert "verify.scenarios[fault]" in t and "verify.scenarios[dobc]" in t
    assert "[bench]" in explain("plant") and "[measured]" in explain("plant")


def test_units_from_suffixes():
    assert "unit:    Hz" in explain("plant.amplifier.bandwidth_hz")
    assert "unit:    kg m^2" in explain("plant[bench].rotor.disks.ip_kgm2")
    assert "unit:    V/(um s)" in explain("experiment.pid.front.ki_v_per_um_s")
    assert "unit:    N s/m" in explain("plant.touchdown.contact_damping_ns_per_m")
    assert "unit:" not in explain("detect.gtdf.gamma")


@pytest.mark.parametrize("key, near", [
    ("stabilise.sensitivity_gate", "stabilise.sensitivity_gate_db"),
    ("detect.gtdf.qq", "detect.gtdf.q"),
    ("plant[fem].fe.path", "plant[fe].fe.path"),
    ("verify.scenarios[fault].onset", "verify.scenarios[fault].onset_s"),
])
def test_unknown_key_names_closest(key, near):
    with pytest.raises(RecipeError, match="unknown recipe key") as e:
        explain(key)
    assert near in str(e.value)


def test_unknown_key_far_off_lists_sections():
    with pytest.raises(RecipeError, match="top-level keys: name, dt_s, plant"):
        explain("zzzzzz")
    with pytest.raises(RecipeError):
        explain("")


def test_all_keys_explain():
    keys = rc._all_keys()
    assert len(keys) > 250
    for k in keys:
        assert explain(k).startswith(k)
