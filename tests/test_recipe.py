"""Recipe validation: defaults, and one clear message naming file and key path."""

import pytest

from ambdesign.errors import RecipeError
from ambdesign.recipe import Recipe, load_recipe, section_sha256
from conftest import ROOT, write_recipe


def test_default_recipe_is_valid_and_matches_defaults():
    r = load_recipe(ROOT / "recipes" / "ambs.yaml")
    assert r.dt_s == 1e-4
    assert r.plant.source == "bench"
    # the shipped recipe spells out the defaults (same hashes as the bare model)
    assert section_sha256(r.plant) == section_sha256(Recipe().plant)
    assert section_sha256(r.experiment) == section_sha256(Recipe().experiment)


@pytest.mark.parametrize(
    "data, key, expect",
    [
        ({"plant": {"rotor": {"colour": "red"}}}, "plant.bench.rotor.colour", "Extra inputs are not permitted"),
        ({"dt_s": "fast"}, "dt_s", "valid number"),
        ({"experiment": {"prbs": {"amplitude_v": -1}}}, "experiment.prbs.amplitude_v", "greater than 0"),
        ({"experiment": {"sweep": {"f_min_hz": 100, "f_max_hz": 50}}}, "experiment.sweep", "f_max_hz must be above"),
        ({"plant": {"unbalance": {"disk": "nope"}}}, "plant.bench", "not one of the rotor disks"),
        ({"plant": {"source": "magic"}}, "plant", "does not match any of the expected tags"),
    ],
)
def test_errors_name_file_and_key(tmp_path, data, key, expect):
    p = write_recipe(tmp_path / "bad.yaml", data)
    with pytest.raises(RecipeError) as e:
        load_recipe(p)
    msg = str(e.value)
    assert str(p) in msg and key in msg and expect in msg


def test_missing_plant_file(tmp_path):
    p = write_recipe(tmp_path / "r.yaml", {"plant": {"source": "file", "path": "nowhere.npz"}, "verify": {"scenarios": []}})
    with pytest.raises(RecipeError, match=r"plant.path: file not found"):
        load_recipe(p)


def test_not_yaml_and_missing(tmp_path):
    p = tmp_path / "r.yaml"
    p.write_text("a: [1, 2\n")
    with pytest.raises(RecipeError, match="not valid YAML"):
        load_recipe(p)
    with pytest.raises(RecipeError, match="not found"):
        load_recipe(tmp_path / "none.yaml")
    p.write_text("- 1\n- 2\n")
    with pytest.raises(RecipeError, match="mapping"):
        load_recipe(p)


def test_scenarios_need_a_plant_model(tmp_path):
    """Measured records have no plant model to run a scenario on; a plant file has its linear
    model (the linear scenarios run on it, the others are reported not applicable)."""
    for k in ("prbs", "val", "sweep"):
        (tmp_path / f"{k}.csv").write_text("")
    p = write_recipe(tmp_path / "r.yaml", {"plant": {"source": "measured", "prbs_path": "prbs.csv",
                                                     "validation_path": "val.csv", "sweep_path": "sweep.csv"}})
    with pytest.raises(RecipeError, match="verify.scenarios: the scenarios run on a plant model"):
        load_recipe(p)
    (tmp_path / "p.npz").write_bytes(b"")
    p = write_recipe(tmp_path / "f.yaml", {"plant": {"source": "file", "path": "p.npz"}})
    assert [s.kind for s in load_recipe(p).verify.scenarios] == ["levitate", "liftoff_lqgi", "step_force"]
