"""``amb export``: an artefact's systems, metrics, datasets and root attributes as .mat, .npz or .json.

Every format keeps what a reader needs to use a system without this package: the channel names
and units, ``dt`` as a scalar (0 for a continuous system), and the artefact's text attributes
(the controllers' sign convention ``controller_convention``, configuration, method, ...).

- ``.mat``: each system as a struct ``<name>`` with the fields of MATLAB's ``ss``: ``A B C D Ts
  InputName OutputName InputUnit OutputUnit`` (cell arrays of char), so
  ``ss(s.A, s.B, s.C, s.D, s.Ts, 'InputName', s.InputName, 'OutputName', s.OutputName)`` rebuilds
  it; the flat ``<name>_A`` ... ``<name>_dt`` too; datasets with ``/`` as ``_``; ``metric_*``;
  ``attr_*`` for text attributes.  Names are cut to MATLAB's 63 characters.
- ``.npz``: the flat arrays, ``<name>_input_names`` ... as unicode arrays (no pickle needed),
  ``attr_*`` as 0-d unicode arrays, ``<name>_dt`` a 0-d float.
- ``.json``: header, parsed ``gates`` and ``libraries``, metrics, systems with names and units,
  and every dataset (``datasets``: name -> nested lists; text decoded, JSON text parsed); strict
  JSON: a "not applicable" NaN as ``null``, an infinite gate value as ``"inf"``.

Metrics that do not apply are absent in every format; ``not_applicable`` (JSON; ``attr_not_applicable``
in .mat and .npz) names them.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import scipy.io

from .artefact import atomic_output, read_artefact
from .artefacts import not_applicable
from .errors import AmbError

#: root attributes that are bookkeeping, kept as JSON in the header (not ``attr_*``)
_HEADER = ("schema", "schema_version", "created_utc", "ambdesign_version", "recipe_sha256", "inputs", "input_paths",
           "libraries", "gates", "content_sha256", "files_read", "not_applicable")


def _text_attrs(art) -> dict[str, str]:
    """The artefact's own root attributes (convention, configuration, ...) as text."""
    out = {}
    for k, v in art.attrs.items():
        if k in _HEADER:
            continue
        v = v.item() if hasattr(v, "item") and np.ndim(v) == 0 else v
        out[k] = v.decode() if isinstance(v, bytes) else str(v)
    return out


def jsonable(v):
    """``v`` with every float JSON can hold: NaN ("not applicable") as None, +-Inf (a gate's
    value, e.g. an unstable loop's peak) as the strings "inf" / "-inf"."""
    if isinstance(v, dict):
        return {k: jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, float) and not np.isfinite(v):
        return None if np.isnan(v) else ("inf" if v > 0 else "-inf")
    return v


def _decode(v: np.ndarray):
    """A stored dataset as a plain value: text decoded (JSON text parsed), numbers as lists."""
    v = np.asarray(v)
    if v.dtype.kind in "SO":
        items = [x.decode() if isinstance(x, bytes) else str(x) for x in v.ravel()]
        if v.ndim == 0:
            s = items[0]
            try:
                return json.loads(s) if s[:1] in "{[" else s
            except ValueError:
                return s
        return np.array(items, dtype=object).reshape(v.shape).tolist()
    if v.dtype.kind == "c":
        return {"re": v.real.tolist(), "im": v.imag.tolist()}
    return v.tolist()  # "not applicable" NaN entries become null in jsonable


def _flat(art) -> dict[str, np.ndarray]:
    out = {}
    for k, s in art.systems.items():
        for m in "ABCD":
            out[f"{k}_{m}"] = getattr(s, m)
        out[f"{k}_dt"] = np.float64(s.dt)
        out[f"{k}_input_names"] = np.array(s.input_names, dtype=str)
        out[f"{k}_output_names"] = np.array(s.output_names, dtype=str)
        out[f"{k}_input_units"] = np.array(s.input_units, dtype=str)
        out[f"{k}_output_units"] = np.array(s.output_units, dtype=str)
    for k, v in art.data.items():
        v = np.asarray(v)
        if v.dtype.kind in "SO":  # text: unicode, so that neither MATLAB nor np.load needs pickle
            v = np.array([x.decode() if isinstance(x, bytes) else str(x) for x in v.ravel()]).reshape(v.shape)
        out[k.replace("/", "_")] = v
    for k, v in art.metrics.items():
        key = "metric_" + k.replace(".", "_")
        out[key] = np.str_(v) if isinstance(v, str) else np.asarray(v, float)
    for k, v in _text_attrs(art).items():
        out[f"attr_{k}"] = np.str_(v)
    if "not_applicable" in art.attrs:
        out["attr_not_applicable"] = np.array(not_applicable(art.attrs), dtype=str)
    return out


def _cell(names: list[str]) -> np.ndarray:
    c = np.empty((1, len(names)), dtype=object)
    for i, n in enumerate(names):
        c[0, i] = n
    return c


def _mat(art) -> dict:
    out = {}
    for k, v in _flat(art).items():
        out[k[:63]] = v
    for k, s in art.systems.items():
        out[k[:63]] = {"A": s.A, "B": s.B, "C": s.C, "D": s.D, "Ts": float(s.dt), "InputName": _cell(s.input_names),
                       "OutputName": _cell(s.output_names), "InputUnit": _cell(s.input_units),
                       "OutputUnit": _cell(s.output_units)}
    return out


def _json(art) -> dict:
    a = art.attrs

    def parsed(key):
        try:
            return json.loads(a.get(key, "{}"))
        except ValueError:
            return {}

    return {
        "schema": art.schema,
        "header": {k: (a[k].item() if hasattr(a[k], "item") else a[k]) for k in _HEADER[:5] if k in a}
        | {"inputs": parsed("inputs"), "input_paths": parsed("input_paths")},
        "libraries": parsed("libraries"),
        "attrs": _text_attrs(art),
        "gates": parsed("gates"),
        "metrics": art.metrics,
        "not_applicable": not_applicable(a),
        "systems": {k: {"A": s.A.tolist(), "B": s.B.tolist(), "C": s.C.tolist(), "D": s.D.tolist(), "dt": s.dt,
                        "input_names": s.input_names, "output_names": s.output_names,
                        "input_units": s.input_units, "output_units": s.output_units}
                    for k, s in art.systems.items()},
        "datasets": {k: _decode(v) for k, v in art.data.items()},
    }


#: files of a run folder an export's default name must not replace (the verify stage's report)
RUN_FILES = ("verify.json",)


def _default_name(file: Path, fmt: str) -> str:
    """``NAME.FMT``, or ``NAME_export.FMT`` where that is a file the pipeline writes
    (``amb export verify.h5 --format json`` would replace the run's verify.json)."""
    name = Path(file).stem + "." + fmt
    return Path(file).stem + "_export." + fmt if name in RUN_FILES else name


def output_path(file: Path, fmt: str, output: Path | None) -> Path:
    """Where the export goes, checked before anything is read: ``-o`` a folder puts
    ``NAME.FMT`` in it (``verify_export.json`` for verify.h5, beside the run's verify.json); a
    missing folder, a path below a file or a suffix that is not the format's are refused."""
    fmt = fmt.lower()
    if fmt not in ("mat", "npz", "json"):
        raise AmbError(f"--format: expected one of mat, npz, json; got '{fmt}'")
    if output is None:
        return Path(file).parent / _default_name(file, fmt)
    output = Path(output)
    if output.is_dir():
        return output / _default_name(file, fmt)
    if output.suffix.lower() != "." + fmt:
        raise AmbError(f"-o {output}: the name ends in '{output.suffix or '(no suffix)'}' but --format is {fmt}; "
                       f"name it {output.with_suffix('.' + fmt).name} or change --format")
    parent = output.parent
    for anc in [parent, *parent.parents]:
        if anc.exists():
            if not anc.is_dir():
                raise AmbError(f"-o {output}: {anc} is a file, not a folder")
            break
    if not parent.is_dir():
        raise AmbError(f"-o {output}: the folder {parent} does not exist; create it first")
    if not os.access(parent, os.W_OK):
        raise AmbError(f"-o {output}: the folder {parent} is not writable")
    return output


def export_artefact(file: Path, fmt: str, output: Path | None = None) -> Path:
    """Write the export atomically (a temporary beside it, fsync'ed, mode from the umask);
    the output path is checked (:func:`output_path`) before the artefact is read."""
    fmt = fmt.lower()
    output = output_path(file, fmt, output)
    art = read_artefact(file)
    with atomic_output(output) as tmp:
        if fmt == "mat":
            with open(tmp, "wb") as f:
                scipy.io.savemat(f, _mat(art), do_compression=True, long_field_names=True)
        elif fmt == "npz":
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **_flat(art))
        else:
            Path(tmp).write_text(json.dumps(jsonable(_json(art)), indent=1, default=str, allow_nan=False))
    return output
