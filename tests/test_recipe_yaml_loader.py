"""The recipe's YAML loader (issue 19): libyaml's C parser where PyYAML has it, the same data as the
pure-Python SafeLoader on the default recipe, and the duplicate-key refusal kept on both."""
from pathlib import Path

import pytest
import yaml

from ambdesign import recipe

ROOT = Path(__file__).resolve().parents[1]


def test_loader_is_libyamls_where_present():
    if getattr(yaml, "CSafeLoader", None) is None:
        pytest.skip("PyYAML built without libyaml")
    assert issubclass(recipe._UniqueKeyLoader, yaml.CSafeLoader)


@pytest.mark.parametrize("name", ["ambs.yaml", "zoo_s0_001.yaml"])
def test_same_data_as_pure_python_safe_loader(name):
    text = (ROOT / "recipes" / name).read_text()
    assert yaml.load(text, Loader=recipe._UniqueKeyLoader) == yaml.load(text, Loader=yaml.SafeLoader)  # noqa: S506


def test_duplicate_key_refused_with_its_lines():
    with pytest.raises(yaml.constructor.ConstructorError) as exc:
        yaml.load("plant:\n  a: 1\n  b: 2\n  a: 3\n", Loader=recipe._UniqueKeyLoader)  # noqa: S506
    assert "duplicate key 'a' (first given at line 2)" in str(exc.value)
