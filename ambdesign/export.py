"""``amb export``: an artefact's systems, metrics and datasets as .mat, .npz or .json."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np
import scipy.io

from .artefact import read_artefact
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


def export_artefact(file: Path, fmt: str, output: Path | None = None) -> Path:
    fmt = fmt.lower()
    if fmt not in ("mat", "npz", "json"):
        raise AmbError(f"--format: expected one of mat, npz, json; got '{fmt}'")
    art = read_artefact(file)
    output = Path(output) if output else Path(file).with_suffix("." + fmt)
    fd, tmp = tempfile.mkstemp(prefix=f".{output.name}.", suffix="." + fmt, dir=output.parent)
    os.close(fd)
    try:
        if fmt == "mat":
            scipy.io.savemat(tmp, {k[:63]: v for k, v in _flat(art).items()}, do_compression=True)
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
        os.replace(tmp, output)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return output
