"""``amb diff DIR_A DIR_B``: gates and metrics of two runs side by side, changes beyond a
relative tolerance flagged, figures of the same name side by side (HTML)."""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

from .render import num, render
from .run import Run, load_run

#: absolute floor of the tolerance, so that 1e-17 against 0 is no change
ATOL = 1e-12


@dataclass
class Row:
    key: str  # "stage.name"
    a: float | str | None
    b: float | str | None
    status: str  # same | changed | added | removed | flipped (a gate's pass/fail differs)
    rel: float | None = None  # |b - a| / max(|a|, |b|)
    passed_a: bool | None = None
    passed_b: bool | None = None
    unit: str = ""
    limit_a: float | None = None
    limit_b: float | None = None
    op: str = ""


def _changed(a: float, b: float, rtol: float) -> tuple[bool, float]:
    if math.isnan(a) and math.isnan(b):
        return False, 0.0
    if math.isnan(a) or math.isnan(b):
        return True, math.inf
    d = abs(b - a)
    scale = max(abs(a), abs(b))
    rel = d / scale if scale else 0.0
    return d > rtol * scale + ATOL, rel


def _gate_rows(A: Run, B: Run, rtol: float) -> list[Row]:
    ga = {g.key: g.gate for g in A.all_gates}
    gb = {g.key: g.gate for g in B.all_gates}
    rows = []
    for k in list(ga) + [k for k in gb if k not in ga]:
        a, b = ga.get(k), gb.get(k)
        if a is None or b is None:
            g = a or b
            rows.append(Row(k, a.value if a else None, b.value if b else None, "removed" if b is None else "added",
                            passed_a=a.passed if a else None, passed_b=b.passed if b else None, unit=g.unit,
                            limit_a=a.limit if a else None, limit_b=b.limit if b else None, op=g.op))
            continue
        ch, rel = _changed(a.value, b.value, rtol)
        lim_ch, _ = _changed(a.limit, b.limit, rtol)
        status = "flipped" if a.passed != b.passed else ("changed" if ch or lim_ch else "same")
        rows.append(Row(k, a.value, b.value, status, rel, a.passed, b.passed, a.unit, a.limit, b.limit, a.op))
    return rows


def _metric_rows(A: Run, B: Run, rtol: float) -> list[Row]:
    def flat(run):
        out = {}
        for st in run.stages.values():
            for k, v in st.metrics.items():
                out[f"{st.name}.{k}"] = v
        return out

    ma, mb = flat(A), flat(B)
    rows = []
    for k in list(ma) + [k for k in mb if k not in ma]:
        a, b = ma.get(k), mb.get(k)
        if a is None or b is None:
            rows.append(Row(k, _plain(a), _plain(b), "removed" if b is None else "added"))
            continue
        try:
            fa, fb = float(a), float(b)
        except (TypeError, ValueError):
            fa = fb = None
        if fa is not None:
            ch, rel = _changed(fa, fb, rtol)
            rows.append(Row(k, fa, fb, "changed" if ch else "same", rel))
        elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
            try:
                pairs = [_changed(float(x), float(y), rtol) for x, y in zip(a, b)]
                ch, rel = any(p[0] for p in pairs), max((p[1] for p in pairs), default=0.0)
            except (TypeError, ValueError):
                ch, rel = a != b, None
            rows.append(Row(k, num(a), num(b), "changed" if ch else "same", rel))
        else:
            rows.append(Row(k, _plain(a), _plain(b), "changed" if a != b else "same"))
    return rows


def _plain(v):
    if v is None or isinstance(v, (int, float, str)):
        return v
    return num(v)


@dataclass
class Diff:
    a: Path
    b: Path
    rtol: float
    gates: list[Row]
    metrics: list[Row]
    figures: list[tuple[str, Path | None, Path | None]]
    verdict_a: bool
    verdict_b: bool

    @property
    def n_changed(self) -> int:
        return sum(r.status != "same" for r in self.gates + self.metrics)

    def as_json(self) -> dict:
        return {"a": str(self.a), "b": str(self.b), "rtol": self.rtol,
                "passed": {"a": self.verdict_a, "b": self.verdict_b},
                "changed": self.n_changed,
                "gates": [_json_row(r) for r in self.gates],
                "metrics": [_json_row(r) for r in self.metrics],
                "figures": [{"name": n, "a": pa is not None, "b": pb is not None} for n, pa, pb in self.figures]}


def _json_row(r: Row) -> dict:
    d = {k: v for k, v in asdict(r).items() if v not in (None, "")}
    for k in ("a", "b", "rel", "limit_a", "limit_b"):  # JSON has no NaN or inf: "n/a" (not applicable), "inf"
        if isinstance(d.get(k), float) and not math.isfinite(d[k]):
            d[k] = num(d[k])
    return d


def compare(dir_a: str | Path, dir_b: str | Path, rtol: float = 1e-3) -> Diff:
    A, B = load_run(dir_a), load_run(dir_b)
    fa = {p.name: p for st in A.stages.values() for p in st.figures}
    fb = {p.name: p for st in B.stages.values() for p in st.figures}
    names = sorted(set(fa) | set(fb))
    return Diff(Path(dir_a), Path(dir_b), rtol, _gate_rows(A, B, rtol), _metric_rows(A, B, rtol),
                [(n, fa.get(n), fb.get(n)) for n in names], A.passed, B.passed)


def text(d: Diff, all_rows: bool = False) -> str:
    """Plain text: the verdicts, then every gate and metric that changed (all with ``all_rows``)."""
    lines = [f"A: {d.a}  ({'PASS' if d.verdict_a else 'FAIL'})",
             f"B: {d.b}  ({'PASS' if d.verdict_b else 'FAIL'})",
             f"{d.n_changed} changes beyond rtol {d.rtol:g}", ""]

    def pf(p):
        return "-" if p is None else ("PASS" if p else "FAIL")

    def col(v):
        return "-" if v is None else (num(v) if isinstance(v, float) else str(v))

    for title, rows, gate in (("gates", d.gates, True), ("metrics", d.metrics, False)):
        shown = [r for r in rows if all_rows or r.status != "same"]
        lines.append(f"{title}: {sum(r.status != 'same' for r in rows)} of {len(rows)} differ")
        w = max((len(r.key) for r in shown), default=10)
        for r in shown:
            mark = {"same": " ", "changed": "*", "flipped": "!", "added": "+", "removed": "-"}[r.status]
            extra = f"  {pf(r.passed_a)} -> {pf(r.passed_b)}" if gate else ""
            rel = f"  ({r.rel:+.3g} rel)" if r.rel not in (None, 0.0) and math.isfinite(r.rel) else ""
            lines.append(f" {mark} {r.key:<{w}}  {col(r.a):>14}  {col(r.b):>14} {r.unit}{extra}{rel}")
        lines.append("")
    fig_only = [n for n, pa, pb in d.figures if pa is None or pb is None]
    if fig_only:
        lines.append("figures in one run only: " + ", ".join(fig_only))
    return "\n".join(lines).rstrip() + "\n"


def html(d: Diff) -> str:
    return render("diff.html", d=d)


def diff(dir_a, dir_b, fmt: str = "text", out: Path | None = None, rtol: float = 1e-3) -> str | Path:
    d = compare(dir_a, dir_b, rtol)
    if fmt == "json":
        s = json.dumps(d.as_json(), indent=2)
    elif fmt == "html":
        s = html(d)
        out = Path(out) if out else Path("diff.html")
    elif fmt == "text":
        s = text(d)
    else:
        raise ValueError(fmt)
    if out is None:
        return s
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(s)
    os.chmod(tmp, 0o644)
    os.replace(tmp, out)
    return out
