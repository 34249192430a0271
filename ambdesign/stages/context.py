"""What a stage gets: the validated recipe, where to write, its input files, and a logger."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..recipe import Recipe


@dataclass
class StageContext:
    recipe: Recipe
    recipe_path: Path
    out_dir: Path
    recipe_hash: str
    input_files: dict[str, Path] = field(default_factory=dict)
    force: bool = False
    quiet: bool = False
    stage: str = ""
    #: where the stage's figures go while it runs: the pipeline points it at a staging folder and
    #: moves the figures into ``out_dir/figures`` after the artefact is written (none on failure)
    figures_dir: Path | None = None
    #: draw the stage's figures (``amb ... --figures on|off``; default on).  Not a design input: the
    #: artefact is the same either way and the recipe hash does not see it; off, the figures and
    #: the data computed only for them are skipped (the zoo benchmark, tests that read metrics)
    figures_on: bool = True
    _t0: float = field(default_factory=time.perf_counter)

    @property
    def figures(self) -> Path:
        return self.figures_dir if self.figures_dir is not None else self.out_dir / "figures"

    def log(self, msg: str):
        """Progress line on stderr (stdout stays clean for --json output)."""
        if not self.quiet:
            print(f"  [{self.stage} {time.perf_counter() - self._t0:6.1f} s] {msg}", file=sys.stderr, flush=True)
