"""Shared helpers of the bad-input suite (tests/test_bad_inputs*.py): run ``amb`` in-process and
check the promise of the README's bad-input table: one paragraph on stderr, the right exit code
(0 ok, 1 gate failed, 2 user error, 3 internal error), never a traceback, never an uncaught
exception (which the console entry point would turn into exit 3)."""

from __future__ import annotations

import copy
from pathlib import Path

import yaml
from typer.testing import CliRunner

from ambdesign.cli import app

runner = CliRunner()


def amb(*args, code: int | None = None, says: str | tuple = ()):
    """``amb ARGS`` in-process; asserts no uncaught exception and no traceback; with ``code``,
    the exit code; with ``says``, text(s) in the output (case-insensitive)."""
    r = runner.invoke(app, [str(a) for a in args])
    exc = r.exception
    assert exc is None or isinstance(exc, SystemExit), f"uncaught {type(exc).__name__}: {exc} (exit 3 in the CLI)"
    assert "Traceback" not in r.output, r.output
    if code is not None:
        assert r.exit_code == code, f"exit {r.exit_code}, expected {code}: {r.output}"
    for s in (says,) if isinstance(says, str) else says:
        assert s.lower() in r.output.lower(), f"{s!r} not in: {r.output}"
    if r.exit_code == 2:
        assert "\n\n" not in r.output.strip(), f"more than one paragraph: {r.output}"
    return r


def nested(d: dict, dotted: str, value) -> dict:
    """A deep copy of ``d`` with ``dotted`` (a.b.c) set to ``value``."""
    d = copy.deepcopy(d)
    cur = d
    parts = dotted.split(".")
    for p in parts[:-1]:
        cur = cur.setdefault(p, {})
    cur[parts[-1]] = value
    return d


def recipe_file(tmp_path: Path, data: dict, name: str = "r.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p
