"""Versioned HDF5 artefacts (one per stage), written atomically and validated on read.

Layout (any HDF5 or MATLAB user can read it):

    /                 attrs: schema, schema_version, created_utc, ambdesign_version,
                             recipe_sha256, inputs (JSON name -> sha256), libraries (JSON)
    /metrics/<name>   scalar, array or string datasets
    /systems/<name>   group with datasets A B C D and attrs dt, input_names, output_names,
                      input_units, output_units
    /<path>           any other dataset (``data`` mapping, '/'-separated paths)
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import control as ct
import h5py
import numpy as np

from . import __version__
from .errors import ArtefactError

@dataclass
class System:
    """A discrete (or continuous, dt = 0) state-space system with channel names and units."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    input_names: list[str]
    output_names: list[str]
    input_units: list[str]
    output_units: list[str]

    def to_control(self) -> ct.StateSpace:
        return ct.ss(self.A, self.B, self.C, self.D, self.dt if self.dt else 0,
                     inputs=self.input_names, outputs=self.output_names)

    @classmethod
    def from_matrices(cls, A, B, C, D, dt, input_names, output_names, input_units=None, output_units=None):
        A, B, C, D = (np.atleast_2d(np.asarray(m, float)) for m in (A, B, C, D))
        return cls(A, B, C, D, float(dt), list(input_names), list(output_names),
                   list(input_units or [""] * len(input_names)), list(output_units or [""] * len(output_names)))


@dataclass
class Artefact:
    schema: str
    attrs: dict
    metrics: dict = field(default_factory=dict)
    systems: dict[str, System] = field(default_factory=dict)
    data: dict[str, np.ndarray] = field(default_factory=dict)
    path: Path | None = None

    @property
    def inputs(self) -> dict[str, str]:
        return json.loads(self.attrs.get("inputs", "{}"))


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _library_versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {}
    for lib in ["numpy", "scipy", "control", "slycot", "h5py", "numba", "cvxpy", "clarabel"]:
        try:
            out[lib] = md.version(lib)
        except md.PackageNotFoundError:
            pass
    return out


def _check_finite(where: str, arr: np.ndarray):
    if np.issubdtype(arr.dtype, np.number) and not np.all(np.isfinite(arr)):
        raise ArtefactError(f"{where}: contains NaN or Inf")


def write_artefact(
    path: str | Path,
    schema: str,
    *,
    schema_version: int | None = None,
    recipe_sha256: str,
    inputs: dict[str, str | Path] | None = None,
    metrics: dict | None = None,
    systems: dict[str, System] | None = None,
    data: dict[str, np.ndarray] | None = None,
    attrs: dict | None = None,
) -> Path:
    """Write an artefact atomically: a temporary file in the same folder, then ``os.replace``.
    ``inputs`` maps a name to the input file whose sha256 is recorded."""
    path = Path(path)
    if schema_version is None:
        from .artefacts import SCHEMAS

        if schema not in SCHEMAS:
            raise ValueError(f"unknown schema {schema}")
        schema_version = SCHEMAS[schema]
    path.parent.mkdir(parents=True, exist_ok=True)
    in_hashes = {k: sha256_file(v) for k, v in (inputs or {}).items()}
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["schema"] = schema
            f.attrs["schema_version"] = int(schema_version)
            f.attrs["created_utc"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
            f.attrs["ambdesign_version"] = __version__
            f.attrs["recipe_sha256"] = recipe_sha256
            f.attrs["inputs"] = json.dumps(in_hashes, sort_keys=True)
            f.attrs["input_paths"] = json.dumps({k: str(Path(v).name) for k, v in (inputs or {}).items()}, sort_keys=True)
            f.attrs["libraries"] = json.dumps(_library_versions(), sort_keys=True)
            for k, v in (attrs or {}).items():
                f.attrs[k] = v
            g = f.create_group("metrics")
            for k, v in (metrics or {}).items():
                if isinstance(v, str):
                    g.create_dataset(k, data=v)
                else:
                    arr = np.asarray(v)
                    arr = arr.astype(np.int64) if arr.dtype.kind in "iub" else arr.astype(float)
                    _check_finite(f"metric {k}", arr)
                    g.create_dataset(k, data=arr)
            sg = f.create_group("systems")
            for k, s in (systems or {}).items():
                h = sg.create_group(k)
                for m in "ABCD":
                    arr = np.asarray(getattr(s, m), float)
                    _check_finite(f"system {k}.{m}", arr)
                    h.create_dataset(m, data=arr)
                h.attrs["dt"] = float(s.dt)
                h.attrs["input_names"] = list(s.input_names)
                h.attrs["output_names"] = list(s.output_names)
                h.attrs["input_units"] = list(s.input_units)
                h.attrs["output_units"] = list(s.output_units)
            for k, v in (data or {}).items():
                arr = np.asarray(v)
                _check_finite(f"dataset {k}", arr)
                f.create_dataset(k, data=arr, compression="gzip" if arr.size > 4096 else None)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _strs(a) -> list[str]:
    return [x.decode() if isinstance(x, bytes) else str(x) for x in np.atleast_1d(a)]


def read_artefact(
    path: str | Path,
    schema: str | None = None,
    *,
    version: int | None = None,
    required: list[str] = (),
    required_systems: list[str] = (),
    expected_inputs: dict[str, str | Path] | None = None,
    force: bool = False,
) -> Artefact:
    """Read and validate an artefact.  Refuses (ArtefactError) a missing, truncated or non-HDF5
    file, a wrong schema, a newer schema_version, missing datasets or systems, NaN/Inf, and,
    unless ``force``, recorded input hashes that no longer match ``expected_inputs``."""
    path = Path(path)
    if not path.is_file():
        raise ArtefactError(f"{path}: artefact not found (run the stage that writes it first)")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ArtefactError(f"{path}: not a readable HDF5 file (truncated or corrupt?): {exc}") from None
    try:
        with f:
            attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
            got = attrs.get("schema")
            if got is None:
                raise ArtefactError(f"{path}: no 'schema' attribute; not an ambdesign artefact")
            if schema is not None and got != schema:
                raise ArtefactError(f"{path}: schema is '{got}', expected '{schema}'")
            if version is None:
                from .artefacts import SCHEMAS  # the typed classes own the schema names and versions

                if got not in SCHEMAS:
                    raise ArtefactError(f"{path}: unknown schema '{got}'")
                version = SCHEMAS[got]
            ver = int(attrs.get("schema_version", -1))
            if ver > version:
                raise ArtefactError(
                    f"{path}: schema_version {ver} is newer than this ambdesign reads ({version}); upgrade ambdesign")
            if ver < 1:
                raise ArtefactError(f"{path}: invalid schema_version {ver}")
            for key in ["created_utc", "recipe_sha256", "inputs"]:
                if key not in attrs:
                    raise ArtefactError(f"{path}: missing root attribute '{key}'")
            art = Artefact(schema=got, attrs=attrs, path=path)
            if "metrics" in f:
                for k, ds in f["metrics"].items():
                    v = ds[()]
                    if isinstance(v, bytes):
                        art.metrics[k] = v.decode()
                    else:
                        arr = np.asarray(v)
                        _check_finite(f"{path}: metric {k}", arr)
                        art.metrics[k] = arr.item() if arr.ndim == 0 else arr.tolist()
            if "systems" in f:
                for k, g in f["systems"].items():
                    try:
                        mats = [np.asarray(g[m][()], float) for m in "ABCD"]
                    except KeyError as exc:
                        raise ArtefactError(f"{path}: system '{k}' lacks dataset {exc}") from None
                    for m, arr in zip("ABCD", mats):
                        _check_finite(f"{path}: system {k}.{m}", arr)
                    art.systems[k] = System(*mats, float(g.attrs.get("dt", 0.0)),
                                            _strs(g.attrs.get("input_names", [])), _strs(g.attrs.get("output_names", [])),
                                            _strs(g.attrs.get("input_units", [])), _strs(g.attrs.get("output_units", [])))

            def visit(name, obj):
                if isinstance(obj, h5py.Dataset) and not name.startswith(("metrics/", "systems/")):
                    arr = obj[()]
                    arr = np.asarray(arr)
                    _check_finite(f"{path}: dataset {name}", arr)
                    art.data[name] = arr

            f.visititems(visit)
    except ArtefactError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise ArtefactError(f"{path}: unreadable artefact content: {exc}") from None
    missing = [r for r in required if r not in art.data]
    if missing:
        raise ArtefactError(f"{path}: missing datasets {missing}")
    missing = [r for r in required_systems if r not in art.systems]
    if missing:
        raise ArtefactError(f"{path}: missing systems {missing}")
    if expected_inputs and not force:
        rec = art.inputs
        for name, p in expected_inputs.items():
            if name not in rec:
                raise ArtefactError(f"{path}: records no input '{name}'")
            if not Path(p).is_file():
                raise ArtefactError(f"{path}: its input '{name}' ({p}) is missing")
            if sha256_file(p) != rec[name]:
                raise ArtefactError(
                    f"{path}: stale: input '{name}' ({p}) changed since it was written; re-run the stage or pass --force")
    return art
