"""invert.dobc.required_db: no dobc scenario may ask more than the reduction the DOBC is designed
for (a user error naming both keys, exit 2), and null turns the requirement off."""

import pytest

from ambdesign.errors import RecipeError
from ambdesign.recipe import load_recipe
from conftest import write_recipe

SCENARIO = {"kind": "dobc", "name": "d20", "reduction_min_db": 25.0,
            "disturbances": [{"channel": 1, "freq_hz": 20.0, "amplitude_v": 0.2}]}


def test_a_scenario_asking_more_than_required_is_a_user_error(tmp_path):
    p = write_recipe(tmp_path / "r.yaml", {"verify": {"scenarios": [SCENARIO]}})
    with pytest.raises(RecipeError) as e:
        load_recipe(p)
    msg = str(e.value)
    assert str(p) in msg and "verify.scenarios[d20].reduction_min_db = 25 dB" in msg and "invert.dobc.required_db = 20" in msg


@pytest.mark.parametrize("required", [25.0, 30.0, None])
def test_required_at_or_above_the_scenarios_or_null_loads(tmp_path, required):
    p = write_recipe(tmp_path / "r.yaml", {"invert": {"dobc": {"required_db": required}}, "verify": {"scenarios": [SCENARIO]}})
    assert load_recipe(p).invert.dobc.required_db == required
