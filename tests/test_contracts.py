"""The stage contracts (ambdesign/contracts.py): each stage declares every recipe field it
reads, and its key changes when, and only when, one of them changes."""

import json

import pytest

from ambdesign import contracts
from ambdesign.recipe import Recipe


@pytest.mark.parametrize("name", [s.name for s in contracts.STAGES])
def test_stage_reads_only_declared_fields(stage_chain, name):
    """Run on a recording view of the recipe (tests/conftest.py): a field read but not
    declared would leave the stage 'up to date' after that field changed."""
    _, out = stage_chain(name)
    reads = set(json.loads((out.parent / f"reads_{name}.json").read_text()))
    assert reads, f"{name} read no recipe field at all: the recording view is not in use"
    missing = contracts.undeclared_reads(contracts.BY_NAME[name], reads)
    assert not missing, f"stage {name} reads {missing} but its contract declares {contracts.BY_NAME[name].recipe_fields}"


def test_hash_follows_declared_fields_only():
    r = Recipe()
    st = contracts.BY_NAME["stabilise"]
    h0 = st.recipe_hash(r)
    assert st.recipe_hash(r.model_copy(update={"name": "renamed"})) == h0  # cosmetic
    assert st.recipe_hash(r.model_copy(update={"detect": r.detect.model_copy(update={})})) == h0
    s2 = r.stabilise.model_copy(update={"sensitivity_gate_db": r.stabilise.sensitivity_gate_db + 1})
    assert st.recipe_hash(r.model_copy(update={"stabilise": s2})) != h0
    afc = contracts.BY_NAME["afc"]
    p2 = r.plant.model_copy(update={"speeds_hz": [0.0, 123.0]})
    assert afc.recipe_hash(r.model_copy(update={"plant": p2})) != afc.recipe_hash(r)


def test_recording_view_behaves_like_the_recipe():
    from ambdesign.recipe import BenchPlant

    r = Recipe()
    v = contracts.RecordingRecipe(r)
    assert isinstance(v.plant, BenchPlant)
    assert v.stabilise.sensitivity_gate_db == r.stabilise.sensitivity_gate_db
    assert "stabilise.sensitivity_gate_db" in v.reads and not any(p.startswith("plant.") for p in v.reads)
    with pytest.raises(AttributeError):
        v.dt_s = 1.0


def test_readme_stage_table_is_the_declared_one():
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert contracts.stage_table() in readme, "README's stage table is stale: paste `python -m ambdesign.contracts`"
