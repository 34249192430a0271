"""One typed class per stage artefact: the only code that spells an artefact's schema, version,
file name and HDF5 names.

Each class is a dataclass whose fields are the artefact's contents; the field's metadata says
where it lives in the file (``artefact.py`` holds the generic HDF5 layer):

- ``system("lqgi")``: a state-space group under ``/systems``;
- ``systems("F_R_d{}", int)``: a family of systems keyed by the ``{}`` part (``dict[int, System]``);
- ``dataset("frd/freq_hz")``: one dataset; ``text=True`` decodes a string dataset;
  ``nan_allowed=True``: its NaN entries mean "not applicable" (any other NaN is refused);
- ``group("experiments/prbs")``: every dataset directly below a path (``dict[str, ndarray]``);
  ``nan_members``: the members that may hold "not applicable" NaN entries;
- ``groups("gtdf_{}", int)``: a family of such groups;
- ``attr("configuration")``: a root attribute.

``metrics`` (name -> number, list or string), ``not_applicable`` (the metrics that do not apply to
this run: absent from ``metrics``, a writer sets them to ``None``; readers print "n/a", never -1)
and ``header`` (what the file records of its making: recipe hash, input hashes, creation time,
versions) are on every artefact.  A writer
builds the object and calls :meth:`TypedArtefact.write`; a reader calls ``Cls.read(path)``, which
validates the schema, the version, every required item and finiteness, and (unless forced) that
the recorded inputs still match the files on disk.
"""

from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar, TypeVar

import numpy as np

from .artefact import Artefact, System, read_artefact, write_artefact
from .errors import ArtefactError
from .gates import Gate, GateBook

A = TypeVar("A", bound="TypedArtefact")

# ---------------------------------------------------------------------------------------------
# field declarations


@dataclass(frozen=True)
class _Loc:
    where: str  # system | systems | dataset | group | groups | attr
    path: str
    key: Callable[[str], Any] | None = None  # parses the {} part of a family
    fmt: Callable[[Any], str] | None = None  # formats it back
    optional: bool = False
    text: bool = False
    members: tuple[str, ...] = ()  # datasets a group must hold
    nan: tuple[str, ...] = ()  # members (a dataset: "") whose NaN entries mean "not applicable"


def _decl(loc: _Loc, doc: str, default=None, factory=None):
    md = {"h5": loc, "doc": doc}
    if factory is not None:
        return field(default_factory=factory, metadata=md)
    return field(default=default, metadata=md)


def system(path: str, doc: str = "", optional: bool = False):
    return _decl(_Loc("system", path, optional=optional), doc)


def systems(pattern: str, key=str, doc: str = "", fmt=None):
    return _decl(_Loc("systems", pattern, key=key, fmt=fmt or str, optional=True), doc, factory=dict)


def dataset(path: str, doc: str = "", optional: bool = False, text: bool = False, nan_allowed: bool = False):
    return _decl(_Loc("dataset", path, optional=optional, text=text, nan=("",) if nan_allowed else ()), doc)


def group(path: str, doc: str = "", optional: bool = False, members: tuple[str, ...] = (),
          nan_members: tuple[str, ...] = ()):
    return _decl(_Loc("group", path, optional=optional, members=tuple(members), nan=tuple(nan_members)), doc,
                 factory=dict)


def groups(pattern: str, key=str, doc: str = ""):
    return _decl(_Loc("groups", pattern, key=key, fmt=str, optional=True), doc, factory=dict)


def attr(name: str, doc: str = "", optional: bool = False):
    return _decl(_Loc("attr", name, optional=optional), doc)


def speed_key(speed_hz: float) -> str:
    """The name part of a speed: 0 -> '0', 2.5 -> '2p5' (HDF5 and MATLAB names have no dots)."""
    return f"{speed_hz:g}".replace(".", "p")


def parse_speed(text: str) -> float:
    return float(text.replace("p", "."))


def _family_regex(pattern: str) -> re.Pattern:
    head, tail = pattern.split("{}")
    return re.compile(re.escape(head) + r"([A-Za-z0-9_.+\-]+?)" + re.escape(tail) + r"$")


# ---------------------------------------------------------------------------------------------
# the base class


@dataclass
class Header:
    """What an artefact records of its making (root attributes)."""

    recipe_sha256: str = ""
    inputs: dict = field(default_factory=dict)  # input name -> sha256 of the file read
    created_utc: str = ""
    ambdesign_version: str = ""
    schema_version: int = 0


@dataclass
class TypedArtefact:
    """Base of the stage artefact classes (see the module docstring)."""

    STAGE: ClassVar[str] = ""
    SCHEMA: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1
    FILENAME: ClassVar[str] = ""

    metrics: dict = field(default_factory=dict, metadata={"doc": "every number a user asks 'how good is it?' about"})
    gates: GateBook = field(default_factory=GateBook, metadata={"doc": "name -> Gate: every gate the stage applied, with "
                                                               "value, limit, comparison, unit, meaning"})
    header: Header = field(default_factory=Header, metadata={"doc": "recipe and input hashes, time, versions"})
    not_applicable: list = field(default_factory=list, metadata={"doc": "metrics that do not apply to this run "
                                                                 "(absent from metrics; shown as n/a)"})
    path: Path | None = field(default=None, metadata={"doc": "the file it was read from"})

    # -- declarations ---------------------------------------------------------------------------
    @classmethod
    def items(cls) -> list[tuple[str, _Loc, str]]:
        return [(f.name, f.metadata["h5"], f.metadata.get("doc", "")) for f in dataclasses.fields(cls) if "h5" in f.metadata]

    @classmethod
    def name_of(cls, field_name: str, key=None) -> str:
        """The stored name of a declared item (of one member of a family, with ``key``)."""
        loc = next(loc for name, loc, _ in cls.items() if name == field_name)
        return loc.path.format(loc.fmt(key)) if key is not None else loc.path

    # -- writing --------------------------------------------------------------------------------
    def write(self, folder: str | Path, *, recipe_sha256: str, inputs: dict[str, Path] | None = None) -> Path:
        """Write ``folder/FILENAME`` atomically (see :func:`ambdesign.artefact.write_artefact`)."""
        systems_, data, attrs, nan_ok = {}, {}, {}, set()
        for name, loc, _ in self.items():
            v = getattr(self, name)
            if v is None or (loc.where in ("systems", "group", "groups") and not v):
                if not loc.optional and loc.where not in ("systems", "groups", "group"):
                    raise ValueError(f"{type(self).__name__}.{name}: required item is missing")
                continue
            if loc.where == "system":
                systems_[loc.path] = v
            elif loc.where == "systems":
                for k, s in v.items():
                    systems_[loc.path.format(loc.fmt(k))] = s
            elif loc.where == "dataset":
                data[loc.path] = np.array(v, dtype="S") if loc.text else np.asarray(v)
                nan_ok.update([loc.path] if loc.nan else [])
            elif loc.where == "group":
                for k, arr in v.items():
                    data[f"{loc.path}/{k}" if loc.path else k] = np.asarray(arr)
                    nan_ok.update([f"{loc.path}/{k}" if loc.path else k] if k in loc.nan else [])
            elif loc.where == "groups":
                for k, grp in v.items():
                    for j, arr in grp.items():
                        data[f"{loc.path.format(loc.fmt(k))}/{j}"] = np.asarray(arr)
            elif loc.where == "attr":
                attrs[loc.path] = v
        if self.gates:
            attrs["gates"] = json.dumps({k: g.as_dict() for k, g in self.gates.items()})
        metrics = {k: v for k, v in self.metrics.items() if v is not None}
        na = sorted(set(self.not_applicable) | {k for k, v in self.metrics.items() if v is None})
        if na:
            attrs["not_applicable"] = json.dumps(na)
        return write_artefact(Path(folder) / self.FILENAME, self.SCHEMA, schema_version=self.VERSION,
                              recipe_sha256=recipe_sha256, inputs=inputs, metrics=metrics,
                              systems=systems_, data=data, attrs=attrs, nan_allowed=nan_ok)

    # -- reading --------------------------------------------------------------------------------
    @classmethod
    def read(cls: type[A], path: str | Path, *, expected_inputs: dict[str, Path] | None = None,
             force: bool = False) -> A:
        """Read and validate; raises :class:`ArtefactError` naming the file and the item."""
        raw = read_artefact(path, cls.SCHEMA, version=cls.VERSION, expected_inputs=expected_inputs, force=force)
        return cls.from_raw(raw)

    @classmethod
    def from_raw(cls: type[A], raw: Artefact) -> A:
        values: dict[str, Any] = {}
        declared = {loc.path for _, loc, _ in cls.items() if loc.where == "dataset"}
        for name, loc, _ in cls.items():
            values[name] = _take(raw, loc, f"{raw.path}: {cls.STAGE} artefact item '{name}'", declared)
        a = raw.attrs
        header = Header(recipe_sha256=str(a.get("recipe_sha256", "")), inputs=raw.inputs,
                        created_utc=str(a.get("created_utc", "")), ambdesign_version=str(a.get("ambdesign_version", "")),
                        schema_version=int(a.get("schema_version", 0)))
        gates = GateBook({k: Gate.from_dict(d) for k, d in json.loads(a.get("gates", "{}")).items()})
        return cls(metrics=dict(raw.metrics), gates=gates, header=header, path=raw.path,
                   not_applicable=not_applicable(raw.attrs), **values)


def metric_or_na(v) -> float | None:
    """A metric's value, or None where it does not apply (``v`` None, NaN or infinite: no
    solution, never happened); :meth:`TypedArtefact.write` leaves a None metric out of the
    metrics and lists it in ``not_applicable`` (issue 16: never -1 or 1e300)."""
    return float(v) if v is not None and np.isfinite(v) else None


def not_applicable(attrs: dict) -> list[str]:
    """The metrics an artefact records as not applicable (root attribute ``not_applicable``)."""
    try:
        return list(json.loads(attrs.get("not_applicable", "[]")))
    except (TypeError, ValueError):
        return []


def _take(raw: Artefact, loc: _Loc, where: str, declared: set[str]):
    if loc.where == "system":
        if loc.path in raw.systems:
            return raw.systems[loc.path]
        if loc.optional:
            return None
        raise ArtefactError(f"{where}: missing system '{loc.path}'")
    if loc.where == "systems":
        rx = _family_regex(loc.path)
        out = {}
        for k, s in raw.systems.items():
            m = rx.match(k)
            if m:
                try:
                    out[loc.key(m.group(1))] = s
                except ValueError:
                    continue
        return dict(sorted(out.items()))
    if loc.where == "dataset":
        if loc.path not in raw.data:
            if loc.optional:
                return None
            raise ArtefactError(f"{where}: missing dataset '{loc.path}'")
        v = raw.data[loc.path]
        if loc.text:
            v = np.asarray(v)
            return v.astype(str).tolist() if v.ndim else (v.item().decode() if isinstance(v.item(), bytes) else str(v.item()))
        return v
    if loc.where == "group":
        pre = loc.path + "/" if loc.path else ""
        out = {k[len(pre):]: v for k, v in raw.data.items()
               if k.startswith(pre) and "/" not in k[len(pre):] and k not in declared}
        if not out and not loc.optional:
            raise ArtefactError(f"{where}: missing group '{loc.path}'")
        lacking = [m for m in loc.members if m not in out]
        if out and lacking:
            raise ArtefactError(f"{where}: group '{loc.path}' lacks datasets {lacking}")
        return out
    if loc.where == "groups":
        rx = _family_regex(loc.path)
        out: dict = {}
        for k, v in raw.data.items():
            head, _, leaf = k.rpartition("/")
            m = rx.match(head) if head and k not in declared else None
            if m:
                try:
                    out.setdefault(loc.key(m.group(1)), {})[leaf] = v
                except ValueError:
                    continue
        return dict(sorted(out.items()))
    if loc.where == "attr":
        if loc.path in raw.attrs:
            v = raw.attrs[loc.path]
            return v.item() if isinstance(v, np.generic) else v
        if loc.optional:
            return None
        raise ArtefactError(f"{where}: missing root attribute '{loc.path}'")
    raise AssertionError(loc.where)


def sweep_frd(group_: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(freq_hz (F,), P (F, 4, 4) complex) from a sweep/FRD group {freq_hz, P_re, P_im}."""
    return np.asarray(group_["freq_hz"], float), np.asarray(group_["P_re"]) + 1j * np.asarray(group_["P_im"])


def frd_group(f_hz, P) -> dict[str, np.ndarray]:
    """The inverse of :func:`sweep_frd`."""
    P = np.asarray(P)
    return {"freq_hz": np.asarray(f_hz, float), "P_re": P.real, "P_im": P.imag}


# ---------------------------------------------------------------------------------------------
# the stage artefacts


_RECORD = ("u", "y", "excitation")
_FRD = ("freq_hz", "P_re", "P_im")


@dataclass
class PlantArtefact(TypedArtefact):
    """``plant.h5``: what a rig gives (experiment records, the sweep FRD, the initial controller)
    and, for bench and FE plants, the high-order truth (for labelled truth checks and verify)."""

    STAGE: ClassVar[str] = "plant"
    SCHEMA: ClassVar[str] = "ambdesign.plant"
    FILENAME: ClassVar[str] = "plant.h5"

    initial: System | None = system("initial", "the controller that levitated the rotor in the experiments (e -> u)")
    dt_s: np.ndarray | None = dataset("experiments/dt_s", "sample period of the records (s)")
    prbs: dict = group("experiments/prbs", "closed-loop PRBS record: u (V), y (um), excitation (N x 4)",
                       members=_RECORD)
    validation: dict = group("experiments/validation", "validation record, same layout", members=_RECORD)
    prbs_at_speed: dict = group("experiments/prbs_at_speed", "PRBS with the rotor spinning (+ speed_hz, angle_rad)",
                                optional=True, members=_RECORD + ("speed_hz", "angle_rad"))
    contact: dict = group("experiments/contact", "PRBS with the rotor resting on its touchdown bearings, no controller: "
                          "u (V), y (um), excitation (N x 4)", optional=True, members=_RECORD)
    sweep: dict = group("experiments/sweep", "sine-sweep FRD: freq_hz (F), P_re, P_im (F x 4 x 4), P = Y U^-1; "
                        "log_spaced (F, bool; absent: all), False at the points the adaptive sweep added",
                        members=_FRD)
    truth: dict = systems("truth_{}hz", parse_speed, "TRUTH: the high-order plant u -> y at each speed", fmt=speed_key)
    truth_force: dict = systems("truth_force_{}hz", parse_speed, "TRUTH: force inputs (N) -> y at each speed",
                                fmt=speed_key)
    truth_speeds_hz: np.ndarray | None = dataset("truth/speeds_hz", "TRUTH: the recipe speeds (Hz)", optional=True)
    truth_bench: dict = group("truth/bench", "TRUTH: bench constants (ks, ki, km, i0, g0, free_modes_hz)", optional=True)

    @property
    def max_speed_hz(self) -> float:
        return float(np.max(self.truth_speeds_hz)) if self.truth_speeds_hz is not None else 0.0

    def truth_models(self) -> dict[str, tuple]:
        """TRUTH: {label: (A, B, C, D)} of the high-order plant u -> y at every speed, labelled
        by :func:`truth_label` (empty for measured data)."""
        return {truth_label(v): (s.A, s.B, s.C, s.D) for v, s in self.truth.items()}


def truth_label(speed_hz: float) -> str:
    """The name of the truth model at ``speed_hz`` (``truth_0hz``, ``truth_12p5hz``): its system
    name in plant.h5 and its label in every truth check."""
    return PlantArtefact.name_of("truth", float(speed_hz))


@dataclass
class IdentifyArtefact(TypedArtefact):
    """``identify.h5``: the identified model, the ARX it came from, the FRD, the model at speed."""

    STAGE: ClassVar[str] = "identify"
    SCHEMA: ClassVar[str] = "ambdesign.identify"
    FILENAME: ClassVar[str] = "identify.h5"

    model: System | None = system("model", "the reduced design model u (V) -> y (um)")
    arx_realisation: System | None = system("arx_realisation", "the ARX model's observer-form realisation",
                                            optional=True)
    model_at_speed: System | None = system("model_at_speed", "the model identified with the rotor spinning",
                                           optional=True)
    arx_realisation_at_speed: System | None = system(
        "arx_realisation_at_speed", "the full ARX realisation the model at speed was reduced from", optional=True)
    arx: dict = group("arx", "ARX coefficients A (na x 4 x 4), B (nb x 4 x 4), nk", optional=True)
    frd: dict = group("frd", "the measured FRD the designs use: freq_hz, P_re, P_im", members=_FRD)
    reduction: dict = group("reduction", "hankel_singular_values of the stable part", optional=True)


@dataclass
class StabiliseArtefact(TypedArtefact):
    """``stabilise.h5``: the LQGi and the lift-off LQGi (e = r - y (um) -> u (V)), their gains and
    weights, and the maps of the AFC injection points."""

    STAGE: ClassVar[str] = "stabilise"
    SCHEMA: ClassVar[str] = "ambdesign.stabilise"
    FILENAME: ClassVar[str] = "stabilise.h5"

    lqgi: System | None = system("lqgi", "the LQGi (eqs. 6.3/6.4), e -> u")
    liftoff: System | None = system("liftoff", "the gentler lift-off LQGi, e -> u")
    G_r1: System | None = system("G_r1", "r1 (at the integrators) -> [u, y] of the LQGi loop on the model")
    G_r2: System | None = system("G_r2", "r2 (at the plant input) -> [u, y]")
    lqgi_gains: dict = group("lqgi", "the LQGi's K0, Ki, L0, log10_weights, candidates")
    liftoff_gains: dict = group("liftoff", "the lift-off LQGi's K0, Ki, L0, log10_weights, candidates")
    candidate_columns: list | None = dataset("candidate_columns", "columns of the candidates tables", text=True)
    weights_json: str | None = dataset("lqgi/weights_json", "the LQGi weights as JSON", text=True, optional=True)
    controller_convention: str | None = attr("controller_convention", "sign convention of the controllers")


@dataclass
class DetectArtefact(TypedArtefact):
    """``detect.h5``: the detection bank (GTDF residual generators, target-fault estimators,
    direct UIO), the thresholds and the decision parameters."""

    STAGE: ClassVar[str] = "detect"
    SCHEMA: ClassVar[str] = "ambdesign.detect"
    FILENAME: ClassVar[str] = "detect.h5"
    # 2: the decision's residual canceller (notch_harmonics, notch_bandwidth_hz, notch_dc_bandwidth_hz of
    # detect.decision, ambdesign.detect.notch), which `amb deploy` compiles into the bank: a detect.h5 of
    # version 1 is stale (ambdesign.pipeline.older_schema) and `amb deploy` refuses it (re-run amb detect)
    VERSION: ClassVar[int] = 2

    residual: dict = systems("residual_{}", int, "GTDF residual generator i: [u - u0, y] -> projected residual")
    estimator: dict = systems("estimator_{}", int, "target-fault estimator i: [u - u0, y] -> f_hat_i(t - d)")
    direct: dict = systems("direct_{}", str, "direct UIO per fault case ('case1', 'case2') where it exists")
    gtdf: dict = groups("gtdf_{}", int, "GTDF i: H, L, L_printed, W_star, U, sigma_min_history (Fig. 4.5), "
                                 "lambda (eq. 3.32, virtual-plant UIO only), R (eq. 4.21, when weighted)")
    direct_info: dict = groups("direct_{}", str, "per fault case: channels (1-based), shift")
    threshold: np.ndarray | None = dataset("threshold", "eps_i of the decision (4)")
    u0: np.ndarray | None = dataset("u0", "levitation operating point of the healthy record (V)")
    window_samples: np.ndarray | None = dataset("window_samples", "moving-average length of alpha")
    norm_window_samples: np.ndarray | None = dataset("norm_window_samples", "residual-norm window", optional=True)
    residual_sizes: np.ndarray | None = dataset("residual_sizes", "outputs of each residual generator")
    freq_hz: np.ndarray | None = dataset("freq_hz", "grid of the frequency maps", optional=True)
    separation_model_db: np.ndarray | None = dataset("separation_model_db", "target/nuisance separation on the model",
                                                     optional=True)
    estimate_model_re: np.ndarray | None = dataset("estimate_model_re", "estimator maps on the model (real)", optional=True)
    estimate_model_im: np.ndarray | None = dataset("estimate_model_im", "estimator maps on the model (imag)", optional=True)
    bank_inputs: str | None = attr("bank_inputs", "what the bank reads")
    estimate_delay_samples: int | None = attr("estimate_delay_samples", "fixed lag d of the estimates")
    notch_harmonics: np.ndarray | None = attr("notch_harmonics", "detect.decision.notch_harmonics: the harmonics of "
                                              "the speed-tracking notches (empty: none)", optional=True)
    notch_bandwidth_hz: float | None = attr("notch_bandwidth_hz", "detect.decision.notch_bandwidth_hz: -3 dB "
                                            "bandwidth of each notch (Hz)", optional=True)
    notch_dc_bandwidth_hz: float | None = attr("notch_dc_bandwidth_hz", "detect.decision.notch_dc_bandwidth_hz: "
                                               "corner of the DC tracker (Hz; 0: none)", optional=True)

    arm_s: float | None = attr("arm_s", "detect.decision.arm_s as designed (auto: the start_transient rule's): the "
                               "decision's arming time (s)", optional=True)

    #: the recipe keys (of ``detect.decision``) the canceller settings above record
    NOTCH_KEYS: ClassVar[tuple[str, ...]] = ("notch_harmonics", "notch_bandwidth_hz", "notch_dc_bandwidth_hz")

    def notch_settings(self) -> dict:
        """The decision's residual canceller as the detect stage recorded it (version 2 on):
        ``{"notch_harmonics": [int], "notch_bandwidth_hz": float, "notch_dc_bandwidth_hz": float}``,
        the arguments of :func:`ambdesign.detect.notch.canceller_lines`.  Raises
        :class:`ArtefactError` naming the file when it does not record them (a detect.h5 of an
        older ambdesign: re-run ``amb detect``)."""
        missing = [k for k in self.NOTCH_KEYS if getattr(self, k) is None]
        if missing:
            raise ArtefactError(
                f"{self.path}: does not record the decision's notch settings ({', '.join(missing)}; schema_version "
                f"{self.header.schema_version}, written by an older ambdesign; this one writes {self.VERSION}): re-run "
                f"amb detect (or `amb run`) on the recipe of these artefacts, then amb deploy")
        return {"notch_harmonics": [int(h) for h in np.atleast_1d(np.asarray(self.notch_harmonics)).tolist()],
                "notch_bandwidth_hz": float(self.notch_bandwidth_hz),
                "notch_dc_bandwidth_hz": float(self.notch_dc_bandwidth_hz)}


@dataclass
class InvertArtefact(TypedArtefact):
    """``invert.h5``: the inversion filters F_R per delay (eq. 5.37), the DOBC estimator."""

    STAGE: ClassVar[str] = "invert"
    SCHEMA: ClassVar[str] = "ambdesign.invert"
    FILENAME: ClassVar[str] = "invert.h5"
    VERSION: ClassVar[int] = 2  # 2: "not applicable" is NaN in table (was -1), delays_y absent (was [-1])

    F_R: dict = systems("F_R_d{}", int, "F_R for delay d (the AFC's objective u)")
    F_R_y: dict = systems("F_R_y_d{}", int, "F_R of G_yr1 for delay d (objective y)")
    dobc_Q: System | None = system("dobc_Q", "DOBC estimator Q: r -> d_hat", optional=True)
    dobc_Ru: System | None = system("dobc_Ru", "DOBC residual, u part", optional=True)
    dobc_Ry: System | None = system("dobc_Ry", "DOBC residual, y part", optional=True)
    delays: np.ndarray | None = dataset("delays", "delays with a filter F_R")
    delays_y: np.ndarray | None = dataset("delays_y", "delays with a filter F_R_y (absent: none, objective u)",
                                          optional=True)
    table: np.ndarray | None = dataset("table", "per configuration and delay: the synthesis figures (NaN: no "
                                       "solution, not applicable)", optional=True, nan_allowed=True)
    table_columns: list | None = dataset("table_columns", "columns of table", text=True, optional=True)
    notes: list | None = dataset("notes", "per row of table: what the synthesis said", text=True, optional=True)
    dobc_tones_hz: np.ndarray | None = dataset("dobc_tones_hz", "DOBC design tones (Hz)", optional=True)
    dobc_unavailable_reason: str | None = dataset("dobc_unavailable_reason", "why the DOBC was not written",
                                                  text=True, optional=True)
    configuration: int | None = attr("configuration", "1: AFC at the integrators, 2: at the plant input")
    method: str | None = attr("method", "hinf or h2")
    problem: str | None = attr("problem", "the matching problem solved")

    @property
    def dobc_available(self) -> bool:
        return self.dobc_Q is not None

    @staticmethod
    def error_metric(d: int, objective: str = "u") -> str:
        """Name of the metric holding ||E||_inf of the F_R for delay ``d`` (objective u or y)."""
        return f"fr_hinf_error_d{d}" if objective == "u" else f"fr_y_hinf_error_d{d}"

    def filters(self, objective: str = "u") -> dict:
        """{d: F_R} for the AFC's objective: F_R of G_ur (u) or of G_yr1 (y)."""
        return self.F_R if objective == "u" else self.F_R_y

    def dobc_systems(self) -> tuple:
        """(Q, R_u, R_y) as control.StateSpace; ArtefactError with the stage's reason when absent."""
        if not self.dobc_available:
            raise ArtefactError(f"{self.path}: no DOBC: the invert stage's safety gate refused it "
                                f"({self.dobc_unavailable_reason or 'not designed'})")
        return tuple(s.to_control() for s in (self.dobc_Q, self.dobc_Ru, self.dobc_Ry))


@dataclass
class AFCArtefact(TypedArtefact):
    """``afc.h5``: the IAFC design (delay d, gain mu) and the loop it runs in."""

    STAGE: ClassVar[str] = "afc"
    SCHEMA: ClassVar[str] = "ambdesign.afc"
    FILENAME: ClassVar[str] = "afc.h5"
    # 2: "not applicable" is NaN in mu_bar_by_speed and table (was -1); 3: the normalised GAFC's gain
    # limit on the whole loop (metrics gain_margin, gafc_normalised_mu_bar_at_speed_model, 035ee0d), which
    # verify applies: an afc.h5 of version 2 is stale (ambdesign.pipeline.older_schema)
    VERSION: ClassVar[int] = 3

    F_R: System | None = system("F_R", "the chosen inversion filter")
    lqgi_r1: System | None = system("lqgi_r1", "the LQGi with the AFC input r1: [e, r1] -> u")
    G_ur: dict = systems("G_ur{}", int, "r -> u (or y for objective y) of the loop, by configuration")
    G_ur_at_speed: System | None = system(
        "G_ur_at_speed", "the same loop with the model at speed closest to the spinning record (metrics "
        "speed_model_hz, at_speed_loop_full_realisation); verify's decay prediction at that speed", optional=True)
    curves: dict = group("", "analysis curves over the speed range (speeds_hz, p_by_speed, ...; NaN in "
                         "mu_bar_by_speed and table: no stability limit, not applicable)", optional=True,
                         nan_members=("mu_bar_by_speed", "table"))
    configuration: int | None = attr("configuration", "1 or 2")
    objective: str | None = attr("objective", "u (automation balancing) or y (imbalance compensation)")
    law: str | None = attr("law", "the adaptation law")


@dataclass
class VerifyArtefact(TypedArtefact):
    """``verify.h5``: every scenario's gates, metrics and time series (``verify.json`` mirrors
    the gates)."""

    STAGE: ClassVar[str] = "verify"
    SCHEMA: ClassVar[str] = "ambdesign.verify"
    FILENAME: ClassVar[str] = "verify.h5"

    series: dict = groups("scenarios/{}", str, "per scenario: its time series")
    passed: bool | None = attr("passed", "every gate passed")


ARTEFACTS: dict[str, type[TypedArtefact]] = {
    c.STAGE: c for c in (PlantArtefact, IdentifyArtefact, StabiliseArtefact, DetectArtefact, InvertArtefact,
                         AFCArtefact, VerifyArtefact)
}
SCHEMAS = {c.SCHEMA: c.VERSION for c in ARTEFACTS.values()}
