"""The order of ``make test`` (tests/conftest.py, issue 19): the modules by what of the small
chain they need, the dearest first within each level by tests/costs.json, a module not in it last
in collection order; the modules stay in one piece; and costs.json names only modules that exist."""

import json
import types

import conftest
from conftest import ROOT


def _item(path, fixtures=()):
    mod = path.rsplit("/", 1)[-1][: -len(".py")]
    return types.SimpleNamespace(nodeid=f"{path}::test_x", module=types.SimpleNamespace(__name__=mod),
                                 fixturenames=list(fixtures), _fixtureinfo=None)


def test_need_levels_first_then_the_dearest_modules(monkeypatch):
    costs = {"tests/test_b.py": 1.0, "tests/test_c.py": 9.0, "tests/test_d.py": 5.0, "tests/test_e.py": 0.5}
    monkeypatch.setattr(conftest, "_module_costs", lambda: costs)
    items = [_item("tests/test_a.py"), _item("tests/test_b.py", ["small_chain"]), _item("tests/test_c.py"),
             _item("tests/test_a.py"), _item("tests/test_d.py", ["stage_chain"]), _item("tests/test_e.py"),
             _item("tests/test_f.py"), _item("tests/test_c.py", ["stage_chain"])]
    conftest.pytest_collection_modifyitems(None, items)
    order = [it.nodeid.split("::")[0][len("tests/test_"):-3] for it in items]
    # level 0: e (0.5) before a and f (not in the file: 0, collection order); level 1: c (9, one test of it
    # needs stage_chain, so the whole module waits) before d (5); level 2: b
    assert order == ["e", "a", "a", "f", "c", "c", "d", "b"]


def test_costs_file_names_existing_modules():
    data = json.loads((ROOT / "tests" / "costs.json").read_text())
    assert data["modules"]
    for name, v in data["modules"].items():
        assert (ROOT / name).is_file(), name
        assert v["cpu_s"] >= 0 and v["tests"] >= 1
    assert conftest._module_costs() == {k: v["cpu_s"] for k, v in data["modules"].items()}
