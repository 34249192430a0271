"""Stage order and up-to-date checks.

A stage is skipped when its artefact exists, reads cleanly, records the same recipe-section
hash and the same input hashes as the files on disk now.  ``force`` re-runs it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .artefact import read_artefact
from .errors import ArtefactError
from .recipe import Recipe
from .stages import afc as st_afc
from .stages import detect as st_detect
from .stages import identify as st_identify
from .stages import invert as st_invert
from .stages import plant as st_plant
from .stages import stabilise as st_stabilise
from .stages import verify as st_verify
from .stages.context import StageContext


@dataclass(frozen=True)
class StageDef:
    name: str
    filename: str
    schema: str
    inputs: tuple[str, ...]  # names of earlier stages whose artefacts it reads
    recipe_hash: Callable[[Recipe], str]
    run: Callable[[StageContext], Path]


STAGES: list[StageDef] = [
    StageDef("plant", "plant.h5", st_plant.SCHEMA, (), st_plant.recipe_hash, st_plant.run),
    StageDef("identify", "identify.h5", st_identify.SCHEMA, ("plant",), st_identify.recipe_hash, st_identify.run),
    StageDef("stabilise", "stabilise.h5", st_stabilise.SCHEMA, ("identify", "plant"), st_stabilise.recipe_hash,
             st_stabilise.run),
    StageDef("detect", "detect.h5", st_detect.SCHEMA, ("identify", "stabilise", "plant"), st_detect.recipe_hash, st_detect.run),
    StageDef("invert", "invert.h5", st_invert.SCHEMA, ("stabilise", "identify", "detect", "plant"), st_invert.recipe_hash,
             st_invert.run),
    StageDef("afc", "afc.h5", st_afc.SCHEMA, ("identify", "stabilise", "invert"), st_afc.recipe_hash, st_afc.run),
    StageDef("verify", "verify.h5", st_verify.SCHEMA, ("plant", "identify", "stabilise", "detect", "invert", "afc"), st_verify.recipe_hash, st_verify.run),
]
BY_NAME = {s.name: s for s in STAGES}
DESIGN_STAGES = ["stabilise", "detect", "invert", "afc"]  # `amb design` runs these in order


def context(stage: StageDef, recipe: Recipe, recipe_path: Path, out_dir: Path, force: bool, quiet: bool = False) -> StageContext:
    inputs = {}
    for name in stage.inputs:
        p = out_dir / BY_NAME[name].filename
        if not p.is_file():
            raise ArtefactError(f"{p}: missing input artefact of stage '{stage.name}'; run `amb {name}` (or `amb run`) first")
        inputs[name] = p
    return StageContext(recipe=recipe, recipe_path=recipe_path, out_dir=out_dir, recipe_hash=stage.recipe_hash(recipe),
                        input_files=inputs, force=force, quiet=quiet, stage=stage.name)


def up_to_date(stage: StageDef, ctx: StageContext) -> tuple[bool, str]:
    out = ctx.out_dir / stage.filename
    if not out.is_file():
        return False, "no artefact yet"
    try:
        art = read_artefact(out, stage.schema, expected_inputs=ctx.input_files)
    except ArtefactError as exc:
        return False, str(exc)
    if art.attrs.get("recipe_sha256") != ctx.recipe_hash:
        return False, "recipe section changed"
    if set(art.inputs) != set(ctx.input_files):
        return False, "inputs changed"
    return True, "up to date"


def run_stage(stage: StageDef, recipe: Recipe, recipe_path: Path, out_dir: Path, *, force: bool = False,
              skip_if_current: bool = False, quiet: bool = False) -> tuple[Path, bool]:
    """Run one stage (or skip it when current and allowed); returns (artefact, ran)."""
    ctx = context(stage, recipe, recipe_path, out_dir, force, quiet)
    if skip_if_current and not force:
        ok, why = up_to_date(stage, ctx)
        if ok:
            return out_dir / stage.filename, False
    # inputs must be current unless forced
    for name, p in ctx.input_files.items():
        upstream = {m: out_dir / BY_NAME[m].filename for m in BY_NAME[name].inputs}
        read_artefact(p, BY_NAME[name].schema, expected_inputs=upstream, force=force)
    out_dir.mkdir(parents=True, exist_ok=True)
    return stage.run(ctx), True
