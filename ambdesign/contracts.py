"""Every stage's contract, declared once: its name, the stages whose artefacts it reads, the
recipe fields it depends on, its artefact class and the function that runs it.

The pipeline's order and up-to-date check, the CLI's stage commands and the README's stage table
all come from :data:`STAGES`.  A stage's up-to-date key is the hash of the recipe fields it
declares (:meth:`Stage.recipe_hash`), never a hand-written hash; ``tests/test_contracts.py``
runs every stage on a recipe that records each field read and fails when a stage reads a field
its contract does not declare.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable

from .artefacts import (AFCArtefact, DetectArtefact, IdentifyArtefact, InvertArtefact, PlantArtefact,
                        StabiliseArtefact, TypedArtefact, VerifyArtefact)
from .recipe import Recipe, canonical, input_files, section_sha256

#: Recipe fields no stage hashes: they change labels only (figure titles), never a result.
COSMETIC_FIELDS = ("name",)


@dataclass(frozen=True)
class Stage:
    """One stage of the chain.

    Attributes
    ----------
    name : str
        The ``amb`` subcommand and the artefact's stem.
    inputs : tuple of str
        Earlier stages whose artefacts it reads.
    recipe_fields : tuple of str
        Dotted paths into the recipe (``"stabilise"``, ``"afc.objective"``) whose values decide
        its result; their canonical JSON is the up-to-date key.
    artefact : type
        The typed artefact class it writes.
    runner : str
        ``"module:function"`` of the stage body, imported when the stage runs.
    help : str
        One line for ``amb --help`` and the README's stage table.
    """

    name: str
    inputs: tuple[str, ...]
    recipe_fields: tuple[str, ...]
    artefact: type[TypedArtefact]
    runner: str
    help: str

    @property
    def filename(self) -> str:
        return self.artefact.FILENAME

    @property
    def schema(self) -> str:
        return self.artefact.SCHEMA

    def recipe_values(self, recipe: Recipe) -> list:
        return [resolve(recipe, f) for f in self.recipe_fields]

    def recipe_hash(self, recipe: Recipe, files: dict[str, str] | None = None) -> str:
        """sha256 of the canonical JSON of the declared recipe fields, each input file (plant,
        FE model, controller, measured records) entering by the sha256 of its *contents*
        (``files``: path -> digest, from :meth:`input_files`, else hashed now)."""
        files = self.input_files(recipe) if files is None else files
        return section_sha256(*[canonical(v, files.__getitem__) if v is not None else "<absent>"
                                for v in self.recipe_values(recipe)])

    def input_files(self, recipe: Recipe) -> dict[str, str]:
        """path -> sha256 of the contents of every file the declared recipe fields point to."""
        from .artefact import sha256_file
        from .errors import RecipeError

        out = {}
        for field_ in self.recipe_fields:
            for key, path in input_files(resolve(recipe, field_), field_ + "."):
                try:
                    out[path] = sha256_file(path)
                except OSError as exc:
                    raise RecipeError(f"{key}: cannot read {path}: {exc.strerror or exc}") from None
        return out

    @property
    def run(self) -> Callable:
        mod, fn = self.runner.split(":")
        return getattr(importlib.import_module(mod), fn)


def resolve(recipe: Recipe, dotted: str):
    """The value at a dotted recipe path; None where the path does not exist for this recipe
    (for example ``plant.speeds_hz`` with a measured plant)."""
    obj = recipe
    for part in dotted.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            return None
    return obj


STAGES: list[Stage] = [
    Stage("plant", (), ("plant", "experiment", "dt_s"), PlantArtefact, "ambdesign.stages.plant:run",
          "build the bench spindle (or read a plant file or measured records) and run the experiments"),
    Stage("identify", ("plant",), ("identify", "dt_s"), IdentifyArtefact, "ambdesign.stages.identify:run",
          "MIMO ARX on the closed-loop PRBS record -> state space, checked on the validation record and the sweep"),
    Stage("stabilise", ("identify", "plant"),
          ("stabilise", "plant.front_bearing", "plant.rear_bearing", "plant.amplifier", "plant.touchdown",
           "plant.gravity_m_per_s2"), StabiliseArtefact, "ambdesign.stages.stabilise:run",
          "LQGi and lift-off LQGi, ranked on the FRD, gated on the model and the high-order plant"),
    Stage("detect", ("identify", "stabilise", "plant"), ("detect", "plant", "dt_s", "experiment.sweep.amplitude_v", "afc.speed_max_hz", "afc.chirp_ramp_s"), DetectArtefact,
          "ambdesign.stages.detect:run",
          "the detection-filter bank: GTDF per channel, target-fault estimators, direct UIO, thresholds"),
    Stage("invert", ("stabilise", "identify", "detect", "plant"), ("invert", "afc.objective"), InvertArtefact,
          "ambdesign.stages.invert:run",
          "plant-inversion filters F_R with a delay (eq. 5.37), H-infinity and H2; the DOBC estimator"),
    Stage("afc", ("identify", "stabilise", "invert"), ("afc", "plant.speeds_hz"), AFCArtefact,
          "ambdesign.stages.afc:run",
          "IAFC of the unbalance: delay d and gain mu from the closed-loop dominant pole over the speed range"),
    Stage("verify", ("plant", "identify", "stabilise", "detect", "invert", "afc"),
          ("verify", "plant", "dt_s", "detect", "afc"), VerifyArtefact, "ambdesign.stages.verify:run",
          "the recipe's closed-loop scenarios on the truth plant: verify.h5, verify.json"),
]
BY_NAME: dict[str, Stage] = {s.name: s for s in STAGES}
DESIGN_STAGES = ["stabilise", "detect", "invert", "afc"]  # `amb design` runs these in order


class RecordingRecipe:
    """A read-only view of a recipe that records every field path read through it (for the
    contract test: a stage must declare every field it reads).  ``isinstance`` sees the wrapped
    model's class; a pydantic method called on a section (``model_dump``, ``model_copy``)
    records the whole section."""

    __slots__ = ("_obj", "_path", "_reads")

    def __init__(self, obj, path: str = "", reads: set | None = None):
        object.__setattr__(self, "_obj", obj)
        object.__setattr__(self, "_path", path)
        object.__setattr__(self, "_reads", set() if reads is None else reads)

    @property
    def reads(self) -> set[str]:
        return self._reads

    @property
    def __class__(self):  # isinstance(view, BenchPlant) is that of the wrapped section
        return type(self._obj)

    def __getattr__(self, name):
        from pydantic import BaseModel

        v = getattr(self._obj, name)
        path = f"{self._path}.{name}" if self._path else name
        if isinstance(v, BaseModel):
            return RecordingRecipe(v, path, self._reads)
        if callable(v) or name.startswith("model_"):
            self._reads.add(self._path or "<whole recipe>")
            return v
        self._reads.add(path)
        return v

    def __setattr__(self, name, value):
        raise AttributeError("a recipe is read-only inside a stage")


def undeclared_reads(stage: Stage, reads: set[str]) -> list[str]:
    """The recorded field paths a stage read that its contract does not cover."""
    cover = tuple(stage.recipe_fields) + COSMETIC_FIELDS
    return sorted(p for p in reads if not any(p == f or p.startswith(f + ".") for f in cover))


def stage_table() -> str:
    """The README's stage table (markdown), from the declarations: ``python -m ambdesign.contracts``
    prints it; tests/test_contracts.py checks the README holds it verbatim."""
    rows = ["| stage | reads | recipe fields (its up-to-date key) | writes | what it does |", "|---|---|---|---|---|"]
    for s in STAGES:
        rows.append(f"| `amb {s.name}` | {', '.join(BY_NAME[i].filename for i in s.inputs) or 'the recipe'} | "
                    f"{', '.join(f'`{f}`' for f in s.recipe_fields)} | `{s.filename}` (`{s.artefact.__name__}`) | "
                    f"{s.help} |")
    return "\n".join(rows)


if __name__ == "__main__":  # pragma: no cover
    print(stage_table())
