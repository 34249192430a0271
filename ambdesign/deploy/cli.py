"""``amb deploy DIR --out OUT [--precision double|single] [--recipe RECIPE]`` (wired into the
``amb`` command by :mod:`ambdesign.cli`)."""

from __future__ import annotations

from pathlib import Path

from ..errors import AmbError, ArtefactError
from .codegen import generate
from .spec import build_spec


def deploy_command(dir: Path, out: Path, precision: str = "double", recipe: Path | None = None) -> Path:
    """Write the C library of the controller in ``dir``'s artefacts to ``out``; returns ``out``.

    ``recipe``: the recipe the artefacts were made from; its ``detect.decision`` notch keys
    (``notch_harmonics``, ``notch_bandwidth_hz``, ``notch_dc_bandwidth_hz``) set the bank's
    speed-tracking notches and DC tracker (detect.h5 does not record them); None: the recipe
    defaults, as the info JSON and README of the output say.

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
    decision = None
    if recipe is not None:
        from ..recipe import load_recipe

        decision = load_recipe(recipe).detect.decision
    spec = build_spec(dir, decision=decision)
    return generate(spec, out, precision)
