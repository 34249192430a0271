"""``amb deploy DIR --out OUT [--precision double|single]`` (wired into the ``amb`` command by
:mod:`ambdesign.cli`)."""

from __future__ import annotations

from pathlib import Path

from ..errors import AmbError, ArtefactError
from .codegen import generate
from .spec import build_spec


def deploy_command(dir: Path, out: Path, precision: str = "double") -> Path:
    """Write the C library of the controller in ``dir``'s artefacts to ``out``; returns ``out``.

    Raises :class:`~ambdesign.errors.ArtefactError` (missing, stale, corrupt or mismatched
    artefacts, naming the file), :class:`~ambdesign.errors.GateError` (a realisation that would
    overflow single precision) or :class:`~ambdesign.errors.AmbError` (bad arguments)."""
    dir, out = Path(dir), Path(out)
    if precision not in ("double", "single"):
        raise AmbError(f"--precision must be 'double' or 'single', not {precision!r}")
    if not dir.is_dir():
        raise ArtefactError(f"{dir}: no such artefact folder")
    if out.resolve() == dir.resolve():
        raise AmbError(f"{out}: --out must not be the artefact folder")
    spec = build_spec(dir)
    return generate(spec, out, precision)
