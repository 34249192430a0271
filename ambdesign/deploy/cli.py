"""``amb deploy DIR --out OUT [--precision double|single] [--recipe RECIPE]`` (wired into the
``amb`` command by :mod:`ambdesign.cli`)."""

from __future__ import annotations

from pathlib import Path

from ..errors import AmbError, ArtefactError
from .codegen import generate
from .spec import build_spec


def deploy_command(dir: Path, out: Path, precision: str = "double", recipe: Path | None = None) -> Path:
    """Write the C library of the controller in ``dir``'s artefacts to ``out``; returns ``out``.

    The residual canceller (speed-tracking notches and DC tracker) is the one detect.h5 records
    (an older detect.h5 without the record is refused: re-run ``amb detect``).  ``recipe``: the
    recipe the artefacts were made from, optional, only checked: its ``detect.decision`` notch
    keys must equal detect.h5's and every artefact must be current for it
    (:func:`~ambdesign.deploy.spec.check_recipe`); a disagreement is a user error, never an
    override.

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
    rec = None
    if recipe is not None:
        from ..recipe import load_recipe

        rec = load_recipe(recipe)
    spec = build_spec(dir, recipe=rec, recipe_path=recipe)
    return generate(spec, out, precision)
