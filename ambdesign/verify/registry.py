"""The verify scenario registry: each scenario kind of the recipe (``levitate``, ``spin``, ...)
registers, in its own module of this package, its runner, the designs it needs and its figure.

Adding a scenario kind = one module here that calls :func:`register` (the module is found by
:func:`lookup`, which imports every module of ``ambdesign.verify``), its recipe model in
``ambdesign/recipe.py``, and a test.  The stage looks the kind up, runs it on a
:class:`ScenarioContext` and draws its figure; nothing in the stage names a kind.

A runner whose design is unavailable (the invert stage refused the DOBC, the detect bank lacks
an estimator, ...) or that raises :class:`~ambdesign.errors.GateError` or ``ValueError`` is
recorded by :func:`run_scenario` as a failed scenario with the reason (gate ``available``,
value 0, limit 1), and the remaining scenarios still run.

On a linear plant file (``ScenarioContext.linear_plant`` set) a kind runs only when it
registered ``linear_plant=True``; any other is recorded by :func:`not_applicable` with the
reason it gave (no gates, neither passed nor failed; see :mod:`ambdesign.verify.linear`).
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ..errors import ArtefactError, GateError
from .result import Gate, ScenarioResult


class DesignUnavailable(Exception):
    """A design a scenario needs is not in the artefacts (refused by its stage, or missing)."""


@dataclass
class ScenarioContext:
    """What every runner needs: the loop timing and noise, the limits, the truth spindle, and
    the designs of the earlier stages, each loaded on first use.

    ``loaders`` maps a design name (``"initial controller"``, ``"lqgi"``, ``"liftoff"``,
    ``"handover_s"``, ``"detect bank"``, ``"afc design"``, ``"dobc"``, ``"identified model"``)
    to a function of no arguments that returns it or raises :class:`DesignUnavailable`."""

    dt: float  # controller sample time (s)
    substeps: int  # plant integration substeps per sample
    noise_std_um: float  # sensor noise (um rms)
    command_limit_v: float | None  # amplifier command limit (V); None: a plant file (no amplifier model)
    clearance_um: float | None  # touchdown clearance (um); None: a plant file (no touchdown bearing)
    spindle: Any  # the nonlinear truth plant (bench.spindle.Spindle)
    alarm_level: float  # activation alpha_i at which a detector fires
    loaders: dict[str, Callable[[], Any]] = field(default_factory=dict)
    #: a plant file's (A, B, C, D) when the plant is a linear file (then ``spindle`` is None and
    #: ``clearance_um``, ``command_limit_v`` are None: the file models neither)
    linear_plant: tuple | None = None
    plant_label: str = "truth plant"  # what the results were computed on (figures, verify.json)
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def plant(self):
        """The plant the scenarios run on: the nonlinear truth spindle, or the file's (A, B, C, D)."""
        return self.spindle if self.linear_plant is None else self.linear_plant

    def design(self, name: str):
        """The design ``name``, loaded once; :class:`DesignUnavailable` with the reason when the
        artefacts do not hold it (a missing system or dataset included)."""
        if name not in self._cache:
            if name not in self.loaders:
                raise DesignUnavailable(f"no design '{name}' is provided to verify")
            try:
                self._cache[name] = self.loaders[name]()
            except (ArtefactError, KeyError) as exc:
                raise DesignUnavailable(f"{name}: {exc}") from None
        return self._cache[name]


@dataclass(frozen=True)
class ScenarioKind:
    """One registered scenario kind.

    ``run(sc, c) -> ScenarioResult`` runs the scenario ``sc`` (its recipe model) on the
    :class:`ScenarioContext` ``c``; ``figure(fig_dir, sc, res, c)`` draws its figures from the
    result; ``needs`` names the designs it always uses (checked before the run, so a missing
    one costs no simulation); ``linear_plant`` is True when the runner also runs on a linear plant
    file, else the reason it cannot (recorded as not applicable there)."""

    kind: str
    run: Callable[[Any, ScenarioContext], ScenarioResult]
    figure: Callable[[Path, Any, ScenarioResult, ScenarioContext], None]
    needs: tuple[str, ...] = ()
    linear_plant: bool | str = False


_KINDS: dict[str, ScenarioKind] = {}


def register(kind: str, run, figure, needs: tuple[str, ...] = (), linear_plant: bool | str = False) -> ScenarioKind:
    """Register a scenario kind (called at import of its module); ``linear_plant``: True if
    ``run`` also runs on a linear plant file, else the reason it is not applicable there."""
    if kind in _KINDS and _KINDS[kind].run is not run:
        raise ValueError(f"verify scenario kind '{kind}' registered twice")
    _KINDS[kind] = ScenarioKind(kind, run, figure, tuple(needs), linear_plant)
    return _KINDS[kind]


def _discover():
    from .. import verify as pkg

    for mod in pkgutil.iter_modules(pkg.__path__):
        if mod.name != "registry":
            importlib.import_module(f"{pkg.__name__}.{mod.name}")


def lookup(kind: str) -> ScenarioKind:
    """The registered kind ``kind`` (every module of ``ambdesign.verify`` imported first)."""
    if kind not in _KINDS:
        _discover()
    if kind not in _KINDS:
        raise KeyError(f"no verify scenario kind '{kind}' is registered (known: {sorted(_KINDS)})")
    return _KINDS[kind]


def kinds() -> list[str]:
    """Every registered kind."""
    _discover()
    return sorted(_KINDS)


def failed(name: str, reason: str) -> ScenarioResult:
    """The result of a scenario that could not run: one gate ``available`` = 0 (limit 1) with
    the reason, no metrics, no series."""
    return ScenarioResult(name, {"available": Gate(0.0, 1.0, ">=", reason=reason)}, {}, {})


def not_applicable(name: str, reason: str) -> ScenarioResult:
    """The result of a scenario that does not apply to the plant (a touchdown scenario on a
    linear plant file): no gates, no metrics, the reason."""
    return ScenarioResult(name, {}, {}, {}, not_applicable=reason)


def run_scenario(sc, c: ScenarioContext, fig_dir: Path | None) -> ScenarioResult:
    """Look up the kind of ``sc``, check its designs, run it and draw its figure.  A missing
    design, a ``GateError`` or a ``ValueError`` inside the run gives :func:`failed` with the
    reason instead (no figure); on a linear plant file a kind that does not run there gives
    :func:`not_applicable` with its reason (no design is loaded, nothing is simulated).
    ``fig_dir`` None (``amb verify --figures off``): no figure, the same result."""
    k = lookup(sc.kind)
    if c.linear_plant is not None and k.linear_plant is not True:
        why = k.linear_plant or f"the scenario kind '{sc.kind}' does not declare a run on a linear plant"
        return not_applicable(sc.name, f"not applicable on a linear file plant: {why}")
    try:
        for need in k.needs:
            c.design(need)
        res = k.run(sc, c)
    except (DesignUnavailable, GateError, ValueError) as exc:
        return failed(sc.name, f"scenario {sc.name} ({sc.kind}) not run: {exc}")
    if fig_dir is not None:
        k.figure(fig_dir, sc, res, c)
    return res


#: Weight of a sample simulated at speed against one at standstill in :func:`cost`: the spinning
#: truth runs at about half the standstill rate (issue 19's benchmark: 2.1e5 against 4e5 samples/s),
#: and a spin scenario's figures (spectrograms, PSDs) cost about as much CPU again as its runs.
SPIN_WEIGHT = 2.0


def cost(sc, dt: float) -> float:
    """An estimate of the cost of scenario ``sc`` from its recipe alone, to dispatch the dearest
    first (it changes no result): the samples simulated times the runs.

    The simulated time is ``duration_s`` where the kind has one, else a speed profile's
    ``2 ramp_s + hold_s`` (profile ramp) or ``hold_s``, else ``lift_s + settle_s + hold_s``; the
    runs are one (the loop under test) plus one per entry of ``runs`` (the AFC runs beside the
    LQGi alone), plus one for a decay check; samples at speed (``speed_hz`` > 0) weigh
    :data:`SPIN_WEIGHT`.

    Parameters
    ----------
    sc : recipe scenario model
    dt : float
        Controller sample time (s).

    Returns
    -------
    float
        Estimated cost in standstill-sample equivalents.
    """
    if getattr(sc, "duration_s", None) is not None:
        span = float(sc.duration_s)
    elif getattr(sc, "profile", None) == "ramp":
        span = 2.0 * float(sc.ramp_s) + float(sc.hold_s)
    elif getattr(sc, "profile", None) is not None:
        span = float(sc.hold_s)
    else:
        span = sum(float(getattr(sc, k, 0.0) or 0.0) for k in ("lift_s", "settle_s", "hold_s"))
    runs = 1 + len(getattr(sc, "runs", None) or ()) + int(bool(getattr(sc, "decay_check", False)))
    weight = SPIN_WEIGHT if float(getattr(sc, "speed_hz", 0.0) or 0.0) > 0.0 else 1.0
    return span / dt * runs * weight
