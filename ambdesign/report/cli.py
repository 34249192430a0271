"""Bodies of ``amb report`` and ``amb diff`` (cli.py wires them)."""

from __future__ import annotations

from pathlib import Path

from ..errors import AmbError


def report_command(dir: Path, out: Path | None = None) -> Path:
    """Write the review page of the run in ``dir`` (default ``dir/report.html``); returns its path."""
    from .report import write_report

    return write_report(dir, out)


def diff_command(a: Path, b: Path, fmt: str = "text", out: Path | None = None, rtol: float = 1e-3) -> str | Path:
    """Compare two run folders: ``fmt`` text or json (returns the text, or writes ``out`` and
    returns its path) or html (writes ``out``, default ``diff.html``)."""
    from .diff import diff

    if fmt not in ("text", "json", "html"):
        raise AmbError(f"amb diff: format must be text, json or html, got '{fmt}'")
    if not rtol >= 0:
        raise AmbError(f"amb diff: --rtol must be >= 0, got {rtol}")
    return diff(a, b, fmt, out, rtol)
