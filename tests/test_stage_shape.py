"""The shape of a stage (docs/architecture.md): short functions, no numerics, artefacts only
through their typed classes.  A static check of ambdesign/stages/*.py and of the package."""

import ast
import re
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "ambdesign"
STAGES = sorted(p for p in (PKG / "stages").glob("*.py") if p.name not in ("__init__.py", "context.py"))
MAX_LINES = 50
#: calls that are numerics and belong in a core package
NUMERIC = re.compile(r"\b(np\.linalg\.(?!LinAlgError)|sla\.|scipy\.|eigvals|freqresp|ct\.feedback|\.poles\(\)|np\.fft|"
                     r"minimize|solve_discrete|np\.max\(np\.abs)")


@pytest.mark.parametrize("path", STAGES, ids=lambda p: p.stem)
def test_stage_functions_are_short(path):
    tree = ast.parse(path.read_text())
    long = [(n.name, n.end_lineno - n.lineno + 1) for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.end_lineno - n.lineno + 1 > MAX_LINES]
    assert not long, f"{path.name}: functions over {MAX_LINES} lines: {long}"


@pytest.mark.parametrize("path", STAGES, ids=lambda p: p.stem)
def test_stages_hold_no_numerics(path):
    hits = [f"{i}: {line.strip()}" for i, line in enumerate(path.read_text().splitlines(), 1)
            if NUMERIC.search(line.split("#")[0])]
    assert not hits, f"{path.name} does numerics; move them into a core package:\n" + "\n".join(hits)


def test_artefact_names_are_spelled_only_by_their_classes():
    """No schema string, raw reader/writer or f-string system name outside the HDF5 layer and the
    typed classes (the generic `amb show` / `amb export` read any artefact without naming items)."""
    allowed = {"artefact.py", "artefacts.py", "cli.py", "export.py"}
    schema = re.compile(r"[\"']ambdesign\.(plant|identify|stabilise|detect|invert|afc|verify)[\"']")
    raw = re.compile(r"\b(read_artefact|write_artefact)\(")
    bad = []
    for p in PKG.rglob("*.py"):
        if p.name in allowed and p.parent == PKG:
            continue
        for i, line in enumerate(p.read_text().splitlines(), 1):
            if schema.search(line) or raw.search(line):
                bad.append(f"{p.relative_to(PKG)}:{i}: {line.strip()}")
    assert not bad, "\n".join(bad)
