"""Stage order and up-to-date checks, from the contracts in :mod:`ambdesign.contracts`.

A stage is skipped when its artefact exists, reads cleanly, records the same recipe-section
hash and the same input hashes as the files on disk now.  Before a stage runs, each input
artefact must be current: its own inputs unchanged on disk and made from the current recipe
(its recorded recipe hash equals its contract's hash of this recipe) and written with the schema
version this ambdesign writes (an older one may lack records a later stage reads); ``force``
accepts stale inputs and re-runs a current stage.

A stage's key (:meth:`Stage.recipe_hash`) covers the *contents* of the files its recipe fields
point to; input artefacts are compared by their content digest (a byte-identical re-run of an
earlier stage keeps the later ones current).  While a stage runs, its reads are logged
(:func:`ambdesign.artefact.read_session`): a user file that changed since the key was computed
refuses the write, and each input is recorded with the digest of what was read.
"""

from __future__ import annotations

import os
import secrets
import shutil
from pathlib import Path

from . import artefact as h5layer
from .contracts import BY_NAME, DESIGN_STAGES, STAGES, Stage  # noqa: F401  (re-exported)
from .errors import ArtefactError, NonFiniteError
from .recipe import Recipe
from .runtime import deferred_figures, ensure_blas_pinned
from .stages.context import StageContext


def context(stage: Stage, recipe: Recipe, recipe_path: Path, out_dir: Path, force: bool, quiet: bool = False,
            files: dict[str, str] | None = None, figures: bool = True) -> StageContext:
    inputs = {}
    for name in stage.inputs:
        p = out_dir / BY_NAME[name].filename
        if not p.is_file():
            raise ArtefactError(f"{p}: missing input artefact of stage '{stage.name}'; run `amb {name}` (or `amb run`) first")
        inputs[name] = p
    return StageContext(recipe=recipe, recipe_path=recipe_path, out_dir=out_dir, recipe_hash=stage.recipe_hash(recipe, files),
                        input_files=inputs, force=force, quiet=quiet, stage=stage.name, figures_on=figures)


def up_to_date(stage: Stage, ctx: StageContext) -> tuple[bool, str]:
    out = ctx.out_dir / stage.filename
    if not out.is_file():
        return False, "no artefact yet"
    try:
        art = stage.artefact.read(out, expected_inputs=ctx.input_files)
    except ArtefactError as exc:
        return False, str(exc)
    if art.header.schema_version < stage.artefact.VERSION:
        return False, older_schema(art, stage)
    if art.header.recipe_sha256 != ctx.recipe_hash:
        return False, "recipe section changed"
    # the artefacts it read (a measured plant also records its user files, which are in the key)
    if {k for k in art.header.inputs if k in BY_NAME} != set(ctx.input_files):
        return False, "inputs changed"
    return True, "up to date"


def older_schema(art, stage: Stage) -> str:
    """Why an artefact written by an older ambdesign is stale: its ``schema_version`` is below the
    one this ambdesign writes (the version grows when a stage adds a record a later stage reads,
    e.g. afc.h5 version 3: the normalised GAFC's gain limit that verify applies)."""
    return (f"written by an older ambdesign (schema_version {art.header.schema_version}; this one writes "
            f"{stage.artefact.VERSION})")


def check_inputs(stage: Stage, recipe: Recipe, out_dir: Path, force: bool = False):
    """Refuse (ArtefactError) an input artefact that is stale: one of its own inputs changed on
    disk since it was written, or it was made from other values of its recipe fields than the
    current recipe's (name the stage to re-run); ``force`` accepts both."""
    for name in stage.inputs:
        up = BY_NAME[name]
        p = out_dir / up.filename
        upstream = {m: out_dir / BY_NAME[m].filename for m in up.inputs}
        art = up.artefact.read(p, expected_inputs=upstream, force=force)
        if not force and art.header.schema_version < up.artefact.VERSION:
            raise ArtefactError(f"{p}: stale: {older_schema(art, up)}; re-run `amb {name}` (or `amb run`), or pass "
                                f"--force to use it anyway (what the newer version adds is then missing)")
        if not force and art.header.recipe_sha256 != up.recipe_hash(recipe):
            files = f" (or the files they point to: {', '.join(up.input_files(recipe))})" if up.input_files(recipe) else ""
            raise ArtefactError(
                f"{p}: stale: made from other values of the recipe fields {', '.join(up.recipe_fields)}{files} than "
                f"{recipe.name}'s; re-run `amb {name}` (or `amb run`), or pass --force to use it anyway")


def run_stage(stage: Stage, recipe: Recipe, recipe_path: Path, out_dir: Path, *, force: bool = False,
              skip_if_current: bool = False, quiet: bool = False, figures: bool = True) -> tuple[Path, bool]:
    """Run one stage (or skip it when current and allowed); returns (artefact, ran).

    The contents of the recipe's input files are hashed once, into the stage's key; the stage's
    readers hash what they read and a file that changed in between refuses the write.  Figures
    go to a staging folder and are moved into ``out_dir/figures`` once the artefact is written;
    a failed stage leaves the old figures (and the old artefact) as they were.  The figures the
    stage saves in this process are drawn on forked processes while it goes on
    (:func:`ambdesign.figures.deferred`, the same PNGs) and waited for before they are published;
    one that fails to draw after the stage wrote its artefact fails the command (the error raised,
    exit 3) with the stage's old figures removed, as with ``figures=False``.

    ``figures=False`` (``--figures off``) draws none: the artefact is the same (the switch is not in
    the stage's key, so a current stage is skipped either way), and once it is written the
    stage's figures of an earlier run are removed, so that none of them sits beside an artefact
    it was not drawn from (the report says "figures not drawn")."""
    ensure_blas_pinned()  # as cli.main does, for the callers in-process (tests, benchmarks)
    h5layer.check_writable_folder(out_dir)
    h5layer.clean_stale_temporaries(out_dir)
    h5layer.clean_stale_temporaries(out_dir / "figures")
    files = stage.input_files(recipe)
    ctx = context(stage, recipe, recipe_path, out_dir, force, quiet, files, figures)
    if skip_if_current and not force:
        ok, why = up_to_date(stage, ctx)
        if ok:
            return out_dir / stage.filename, False
    check_inputs(stage, recipe, out_dir, force)
    staging = out_dir / f".figures.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    h5layer._LIVE.add(str(staging))
    ctx.figures_dir = staging
    try:
        with h5layer.read_session(expected=files), deferred_figures(figures) as wait_figures:
            try:
                path = stage.run(ctx)
            except NonFiniteError as exc:
                raise NonFiniteError(
                    f"{exc}; `amb {stage.name}` computed it from the recipe fields {', '.join(stage.recipe_fields)} of "
                    f"{recipe_path}" + (f" and {', '.join(BY_NAME[i].filename for i in stage.inputs)}" if stage.inputs else "")
                    + " (check them for values out of range); the previous artefact is unchanged") from None
            try:
                wait_figures()
            except BaseException:
                # the artefact is written, its figures failed: none of the old run's may stay beside it
                remove_figures(out_dir / "figures", stage.name)
                raise
        if not figures:
            remove_figures(out_dir / "figures", stage.name)
        publish_figures(staging, out_dir / "figures")
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        h5layer._LIVE.discard(str(staging))
    return path, True


def remove_figures(figures: Path, stage: str) -> list[Path]:
    """Remove the figures of ``stage`` (``figures/<stage>_*.png``, the names the report shows for it)."""
    gone = sorted(figures.glob(f"{stage}_*.png")) if figures.is_dir() else []
    for p in gone:
        p.unlink(missing_ok=True)
    if gone:
        h5layer.fsync_dir(figures)
    return gone


def publish_figures(staging: Path, figures: Path) -> list[Path]:
    """Move a stage's staged figures into ``figures`` (each an atomic rename, mode from the umask)."""
    if not staging.is_dir():
        return []
    moved = []
    items = sorted(p for p in staging.rglob("*") if p.is_file())
    mode = h5layer.file_mode()
    for p in items:
        dest = figures / p.relative_to(staging)
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.chmod(p, mode)
        os.replace(p, dest)
        moved.append(dest)
    if moved:
        h5layer.fsync_dir(figures)
    return moved
