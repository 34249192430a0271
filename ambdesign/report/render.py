"""Jinja2 environment of the report and diff pages (templates in ``templates/``)."""

from __future__ import annotations

import math
from pathlib import Path

import jinja2

from .run import png_data_uri

TEMPLATES = Path(__file__).parent / "templates"


def num(v, digits: int = 6, signed: bool = False) -> str:
    """A number with ``digits`` significant digits; NaN -> 'n/a'; lists element-wise; text as is."""
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, (list, tuple)):
        inner = ", ".join(num(x, digits) for x in v[:12])
        return "[" + inner + (", ..." if len(v) > 12 else "") + "]"
    try:
        x = float(v)
    except (TypeError, ValueError):
        return str(v)
    if math.isnan(x):
        return "n/a"
    if math.isinf(x):
        return ("+" if signed and x > 0 else "") + ("inf" if x > 0 else "-inf")
    s = f"{x:+.{digits}g}" if signed else f"{x:.{digits}g}"
    return s


def environment() -> jinja2.Environment:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)),
                             autoescape=jinja2.select_autoescape(["html"]), undefined=jinja2.StrictUndefined,
                             trim_blocks=True, lstrip_blocks=True)
    env.filters["num"] = num
    env.filters["datauri"] = png_data_uri
    return env


def render(template: str, **context) -> str:
    return environment().get_template(template).render(**context)
