"""``amb report DIR``: one self-contained HTML page of a run for a design review."""

from __future__ import annotations

import os
import tempfile
from datetime import datetime, timezone
from pathlib import Path

from .render import render
from .run import ISO_TEXT, THESIS, Run, git_commit, load_run, machine


def _stage_summary(run: Run) -> dict:
    out = {}
    for name, st in run.stages.items():
        rows = st.gates
        worst = min(rows, key=lambda r: r.gate.margin / (abs(r.gate.limit) or 1.0)) if rows else None
        out[name] = dict(total=len(rows), failed=sum(not r.gate.passed for r in rows), worst=worst)
    return out


def _recipe(run: Run):
    """(path, text) of the recipe as run, noting whether it still gives the artefacts' keys."""
    got = run.recipe_text()
    if got is None:
        return None
    p, text = got
    try:
        from .. import contracts
        from ..recipe import load_recipe

        r = load_recipe(Path(p))
        differ = [n for n, st in run.stages.items()
                  if n in contracts.BY_NAME and contracts.BY_NAME[n].recipe_hash(r) != st.art.header.recipe_sha256]
        note = ("matches every artefact's recipe-field hash" if not differ
                else f"CHANGED since the run: the recipe-field hash differs for {', '.join(differ)}")
    except Exception:
        note = "could not be checked against the artefacts"
    return f"{p} ({note})", text


def html(run: Run, title: str | None = None) -> str:
    gates = run.all_gates
    failed = run.failed_gates
    return render("report.html", run=run, title=title or _title(run), failed=failed, n_gates=len(gates),
                  summary=_stage_summary(run), iso=run.iso_rows, iso_text=ISO_TEXT, thesis=THESIS,
                  times=run.stage_times(), recipe=_recipe(run), machine=machine(), commit=git_commit(),
                  now=datetime.now(timezone.utc).isoformat(timespec="seconds"))


def _title(run: Run) -> str:
    p = (run.verify_json or {}).get("recipe")
    return Path(p).stem if p else run.folder.name


def write_report(folder: str | Path, out: str | Path | None = None) -> Path:
    """Write the report of the run in ``folder`` to ``out`` (default ``folder/report.html``), atomically."""
    run = load_run(folder)
    out = Path(out) if out else Path(folder) / "report.html"
    out.parent.mkdir(parents=True, exist_ok=True)
    text = html(run)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    os.chmod(tmp, 0o644)  # a page to share, not a secret (mkstemp makes it 0600)
    os.replace(tmp, out)
    return out
