"""``amb diff DIR_A DIR_B``: gates and metrics side by side, changes beyond the tolerance
flagged, a flipped gate shown as such, figures of the same name side by side (issue 16, item 3)."""

import json
import shutil

import h5py
import pytest

from ambdesign.artefact import _tree_digest
from ambdesign.errors import AmbError
from ambdesign.report.cli import diff_command


@pytest.fixture(scope="module")
def runs(small_chain, tmp_path_factory):
    """A: the small chain; B: a copy whose stabilise gate moved by 5 % and whose first plant gate fails."""
    _, a = small_chain
    b = tmp_path_factory.mktemp("diff") / "b"
    shutil.copytree(a, b)
    with h5py.File(b / "stabilise.h5", "a") as f:
        gates = json.loads(f.attrs["gates"])
        name = next(k for k in gates if "sensitivity" in k)
        gates[name]["value"] *= 1.05
        f.attrs["gates"] = json.dumps(gates)
        f.attrs["content_sha256"] = _tree_digest(f)  # re-signed as a stage writing these gates would
    with h5py.File(b / "plant.h5", "a") as f:
        g = json.loads(f.attrs["gates"])
        first = next(iter(g))
        g[first]["value"] = g[first]["limit"] * 2.0 if g[first]["op"] in ("<", "<=") else -abs(g[first]["limit"])
        f.attrs["gates"] = json.dumps(g)
        f.attrs["content_sha256"] = _tree_digest(f)
    return a, b, f"stabilise.{name}", f"plant.{first}"


def test_same_run_has_no_changes(runs):
    a, _, _, _ = runs
    j = json.loads(diff_command(a, a, "json", None, 1e-9))
    assert j["changed"] == 0 and all(r["status"] == "same" for r in j["gates"] + j["metrics"])


def test_changes_beyond_rtol_flagged(runs):
    a, b, moved, flipped = runs
    j = json.loads(diff_command(a, b, "json", None, 1e-3))
    rows = {r["key"]: r for r in j["gates"]}
    assert rows[moved]["status"] == "changed" and rows[moved]["rel"] == pytest.approx(0.05 / 1.05, rel=1e-6)
    assert rows[flipped]["status"] == "flipped" and rows[flipped]["passed_a"] and not rows[flipped]["passed_b"]
    assert j["passed"]["b"] is False
    loose = json.loads(diff_command(a, b, "json", None, 0.1))
    assert {r["key"]: r for r in loose["gates"]}[moved]["status"] == "same"


def test_text_lists_changes(runs):
    a, b, moved, flipped = runs
    t = diff_command(a, b, "text", None, 1e-3)
    assert f"* {moved}" in t and f"! {flipped}" in t and "PASS -> FAIL" in t


def test_html_side_by_side_figures(runs, tmp_path):
    a, b, moved, flipped = runs
    out = diff_command(a, b, "html", tmp_path / "diff.html", 1e-3)
    text = out.read_text()
    figs = sorted(p.name for p in (a / "figures").glob("*.png"))
    for name in figs:
        assert text.count(f'alt="A: {name}"') == 1 and text.count(f'alt="B: {name}"') == 1
    assert f'data-key="{flipped}" data-status="flipped"' in text
    assert f'data-key="{moved}" data-status="changed"' in text
    assert "http://" not in text and "https://" not in text


def test_bad_format(runs):
    a, _, _, _ = runs
    with pytest.raises(AmbError, match="format"):
        diff_command(a, a, "xml", None, 1e-3)
