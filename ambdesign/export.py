"""``amb export``: an artefact's systems, metrics and datasets as .mat, .npz or .json."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import scipy.io

from .artefact import atomic_output, read_artefact
from .errors import AmbError


def _flat(art) -> dict[str, np.ndarray]:
    out = {}
    for k, s in art.systems.items():
        for m in "ABCD":
            out[f"{k}_{m}"] = getattr(s, m)
        out[f"{k}_dt"] = np.array(s.dt)
    for k, v in art.data.items():
        out[k.replace("/", "_")] = v
    for k, v in art.metrics.items():
        if not isinstance(v, str):
            out["metric_" + k.replace(".", "_")] = np.asarray(v, float)
    return out


def output_path(file: Path, fmt: str, output: Path | None) -> Path:
    """Where the export goes, checked before anything is read: ``-o`` a folder puts
    ``NAME.FMT`` in it; a missing folder, a path below a file or a suffix that is not the
    format's are refused."""
    fmt = fmt.lower()
    if fmt not in ("mat", "npz", "json"):
        raise AmbError(f"--format: expected one of mat, npz, json; got '{fmt}'")
    if output is None:
        return Path(file).with_suffix("." + fmt)
    output = Path(output)
    if output.is_dir():
        return output / (Path(file).stem + "." + fmt)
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
    fmt = fmt.lower()
    output = output_path(file, fmt, output)
    art = read_artefact(file)
    with atomic_output(output) as tmp:
        if fmt == "mat":
            with open(tmp, "wb") as f:
                scipy.io.savemat(f, {k[:63]: v for k, v in _flat(art).items()}, do_compression=True)
        elif fmt == "npz":
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **_flat(art))
        else:
            obj = {
                "schema": art.schema,
                "attrs": {k: (v.item() if hasattr(v, "item") else v) for k, v in art.attrs.items()},
                "metrics": art.metrics,
                "systems": {k: {"A": s.A.tolist(), "B": s.B.tolist(), "C": s.C.tolist(), "D": s.D.tolist(), "dt": s.dt,
                                "input_names": s.input_names, "output_names": s.output_names,
                                "input_units": s.input_units, "output_units": s.output_units}
                            for k, s in art.systems.items()},
            }
            Path(tmp).write_text(json.dumps(obj, indent=1, default=str))
    return output
