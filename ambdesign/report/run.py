"""One run folder read for a review: every artefact present (typed, gates, metrics, header and
the raw root attributes), verify.json, the figures, and what the reviewer's page needs derived
from them (the verdict, the ISO 14839-3 zone of each sensitivity peak, provenance)."""

from __future__ import annotations

import base64
import json
import math
import platform
import re
import subprocess
import sys
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import h5py
import numpy as np

from .. import __version__
from ..artefacts import ARTEFACTS
from ..errors import AmbError, ArtefactError
from ..gates import ISO_ZONES, Gate, iso_zone

#: stage -> metrics shown first ("key metrics"); the others are listed after them, folded.
KEY_METRICS = {
    "plant": ["initial_controller_spectral_radius", "prbs_y_rms_um", "truth_sweep_error_db_median",
              "truth_sweep_error_db_max", "sweep_n_freq"],
    "identify": ["model_states", "fit_validation_percent", "frd_error_db_median", "frd_error_db_max"],
    "stabilise": ["sensitivity_peak_db", "sensitivity_peak_hz", "sensitivity_peak_sv_db", "sensitivity_bandwidth_hz",
                  "disk_margin_db_min", "disk_phase_margin_deg_min", "spectral_radius_truth",
                  "liftoff_sensitivity_peak_db"],
    "detect": [],
    "invert": [],
    "afc": ["delay", "mu", "dominant_pole_radius_max"],
    "verify": ["gates_total", "gates_failed"],
}

#: stage -> thesis figures its figures reproduce (subtitle of the stage section).
THESIS = {"plant": "ch. 2, Fig. 2.3", "identify": "ch. 2.1, Fig. 2.3", "stabilise": "ch. 2.1, Fig. 6.1, eqs. 6.3/6.4",
          "detect": "ch. 3, 4.3, Figs. 4.5-4.8", "invert": "ch. 4.2, 5.5, 6.3", "afc": "ch. 5.6-5.7, 6.2-6.4",
          "verify": "ch. 3.4, 4.5, 6.4"}


@dataclass
class GateRow:
    stage: str
    name: str
    gate: Gate

    @property
    def key(self) -> str:
        return f"{self.stage}.{self.name}"


@dataclass
class StageView:
    name: str
    path: Path
    art: object  # the TypedArtefact
    attrs: dict  # raw root attributes (libraries, input_paths, created_utc, ...)
    figures: list[Path] = field(default_factory=list)

    @property
    def gates(self) -> list[GateRow]:
        return [GateRow(self.name, k, g) for k, g in self.art.gates.items()]

    @property
    def metrics(self) -> dict:
        """The artefact's metrics, then those it records as not applicable, as NaN (printed n/a)."""
        return {**self.art.metrics, **{k: math.nan for k in self.art.not_applicable if k not in self.art.metrics}}

    @property
    def numeric_metrics(self) -> dict[str, float]:
        out = {}
        for k, v in self.art.metrics.items():
            if isinstance(v, (bool, int, float, np.integer, np.floating)):
                out[k] = float(v)
        return out

    @property
    def key_metrics(self) -> list[str]:
        want = [m for m in KEY_METRICS.get(self.name, []) if m in self.metrics]
        return want or list(self.metrics)[:8]

    @property
    def created(self) -> datetime | None:
        try:
            return datetime.fromisoformat(str(self.attrs.get("created_utc", "")))
        except ValueError:
            return None

    @property
    def libraries(self) -> dict:
        try:
            return json.loads(self.attrs.get("libraries", "{}"))
        except ValueError:
            return {}

    @property
    def input_paths(self) -> dict:
        try:
            return json.loads(self.attrs.get("input_paths", "{}"))
        except ValueError:
            return {}

    @property
    def run_time_s(self) -> float | None:
        """Recorded run time of the stage (root attribute ``run_time_s``), when the stage has one."""
        v = self.attrs.get("run_time_s")
        return float(v) if v is not None else None


@dataclass
class Run:
    folder: Path
    stages: dict[str, StageView]
    verify_json: dict | None
    problems: list[str]  # artefacts that could not be read, and why

    # -- the verdict ----------------------------------------------------------------------------
    @property
    def all_gates(self) -> list[GateRow]:
        return [g for st in self.stages.values() for g in st.gates]

    @property
    def failed_gates(self) -> list[GateRow]:
        return [g for g in self.all_gates if not g.gate.passed]

    @property
    def verify_passed(self) -> bool | None:
        if self.verify_json is not None:
            return bool(self.verify_json.get("passed"))
        v = self.stages.get("verify")
        return None if v is None else bool(v.art.passed)

    @property
    def verify_failed(self) -> list[tuple[str, str, Gate]]:
        """(scenario, gate, Gate) of every failed gate of verify.json."""
        out = []
        for sc, d in (self.verify_json or {}).get("scenarios", {}).items():
            for k, g in d.get("gates", {}).items():
                if not g.get("passed", False):
                    out.append((sc, k, Gate.from_dict(g)))
        return out

    @property
    def passed(self) -> bool:
        """Every gate of every stage passed (verify's through verify.json when it is there), no
        artefact unreadable and verify ran."""
        return (not self.failed_gates and not self.verify_failed and not self.problems
                and self.verify_passed is True)

    # -- ISO 14839-3 ----------------------------------------------------------------------------
    @property
    def iso_rows(self) -> list[dict]:
        """Each sensitivity gate of stabilise: design, case, speed (Hz, None on the model/FRD),
        peak (dB), gate limit (dB) and the ISO 14839-3 zone."""
        st = self.stages.get("stabilise")
        rows = []
        if st is None:
            return rows
        rx = re.compile(r"^(?P<design>[a-z0-9]+)_sensitivity_(?P<case>.+)$")
        for k, g in st.art.gates.items():
            m = rx.match(k)
            if not m or m["case"] == "target":
                continue
            sp = re.match(r"truth_([0-9p]+)hz$", m["case"])
            rows.append(dict(design=m["design"], case=m["case"], speed_hz=float(sp[1].replace("p", ".")) if sp else None,
                             peak_db=g.value, limit_db=g.limit, zone=iso_zone(g.value), passed=g.passed))
        rows.sort(key=lambda r: (r["design"] != "lqgi", r["design"], -1 if r["speed_hz"] is None else r["speed_hz"]))
        return rows

    # -- provenance -----------------------------------------------------------------------------
    @property
    def libraries(self) -> dict[str, list[str]]:
        """library -> the versions recorded (one unless the artefacts were made by different installs)."""
        out: dict[str, list[str]] = {}
        for st in self.stages.values():
            for lib, v in st.libraries.items():
                out.setdefault(lib, [])
                if v not in out[lib]:
                    out[lib].append(v)
        return dict(sorted(out.items()))

    @property
    def tool_versions(self) -> list[str]:
        return sorted({str(st.art.header.ambdesign_version) for st in self.stages.values()})

    def stage_times(self) -> dict[str, float | None]:
        """Run time per stage (s): the recorded one, else the time since the artefact before it
        was written (an estimate, None for the first or a reordered one)."""
        out, prev = {}, None
        for name, st in self.stages.items():
            t = st.run_time_s
            if t is None and prev is not None and st.created and prev.created:
                d = (st.created - prev.created).total_seconds()
                t = d if d >= 0 else None
            out[name] = t
            prev = st
        return out

    def recipe_text(self) -> tuple[str, str] | None:
        """(path, resolved recipe as YAML) of the recipe verify.json names, when it can be read."""
        p = (self.verify_json or {}).get("recipe")
        if not p:
            return None
        try:
            import yaml

            from ..recipe import load_recipe

            r = load_recipe(Path(p))
            return p, yaml.safe_dump(json.loads(r.model_dump_json()), sort_keys=False)
        except Exception as exc:  # the recipe moved or changed: say so, the report still renders
            return p, f"(could not be read now: {type(exc).__name__}: {str(exc).splitlines()[0][:200]})"


def load_run(folder: str | Path) -> Run:
    """Read every artefact of a run folder (``amb run --out DIR``), without the staleness check
    (a review reads what is there; a stale input is named under problems)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise AmbError(f"{folder}: not a folder of artefacts (the --out of amb run)")
    stages, problems = {}, []
    for name, cls in ARTEFACTS.items():
        p = folder / cls.FILENAME
        if not p.is_file():
            continue
        try:
            art = cls.read(p, force=True)
        except ArtefactError as exc:
            problems.append(str(exc))
            continue
        with h5py.File(p, "r") as f:
            attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
        figs = sorted((folder / "figures").glob(f"{name}_*.png"))
        stages[name] = StageView(name, p, art, attrs, figs)
        for inp, h in art.header.inputs.items():
            q = folder / ARTEFACTS[inp].FILENAME if inp in ARTEFACTS else None
            if q is not None and q.is_file():
                from ..artefact import matches_recorded

                if not matches_recorded(q, h):
                    problems.append(f"{p.name}: stale: its input {q.name} changed since it was written")
    if not stages:
        raise AmbError(f"{folder}: no ambdesign artefacts in it (run `amb run RECIPE --out {folder}` first)")
    vj = folder / "verify.json"
    verify_json = None
    if vj.is_file():
        try:
            verify_json = json.loads(vj.read_text())
        except ValueError as exc:
            problems.append(f"{vj}: not JSON: {exc}")
    return Run(folder, stages, verify_json, problems)


def png_data_uri(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")


def git_commit() -> str | None:
    """The tool's git commit (and '-dirty'), when it runs from a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if rev.returncode:
            return None
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5)
        return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def machine() -> dict:
    return {"python": sys.version.split()[0], "platform": platform.platform(), "machine": platform.machine(),
            "node": platform.node(), "tool_version": __version__}


ISO_TEXT = ", ".join(f"{z} <= {lim:g} dB" for z, lim in ISO_ZONES) + ", D above"
