"""A gate: one measured number against one limit, recorded as data by every stage (safety gates
that refuse to write, quality gates that are reported) and by every verify scenario."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_OPS = {"<": np.less, "<=": np.less_equal, ">": np.greater, ">=": np.greater_equal}


@dataclass
class Gate:
    """``value op limit`` must hold.

    Attributes
    ----------
    value, limit : float
        The measured number and its limit, in ``unit``.
    op : str
        ``"<"``, ``"<="``, ``">"`` or ``">="``.
    unit : str
        Unit of value and limit (``"dB"``, ``"1/sample"``, ...).
    meaning : str
        One line: what the gate protects (``"LQGi stable with every truth plant"``).
    reason : str
        Why a scenario could not run (the ``available`` gate of a failed one).
    """

    value: float
    limit: float
    op: str
    unit: str = ""
    meaning: str = ""
    reason: str = ""

    def __post_init__(self):
        if self.op not in _OPS:
            raise ValueError(f"gate comparison must be one of {sorted(_OPS)}, got {self.op!r}")

    @property
    def passed(self) -> bool:
        return bool(_OPS[self.op](self.value, self.limit))

    @property
    def margin(self) -> float:
        """How far inside the limit (positive) or outside it (negative), in ``unit``."""
        return float(self.limit - self.value) if self.op in ("<", "<=") else float(self.value - self.limit)

    def as_dict(self) -> dict:
        d = dict(passed=self.passed, value=float(self.value), limit=float(self.limit), op=self.op, unit=self.unit)
        if self.meaning:
            d["meaning"] = self.meaning
        if self.reason:
            d["reason"] = self.reason
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Gate":
        num = lambda v: float("nan") if v is None else float(v)  # noqa: E731  (strict JSON: null, "inf")
        return cls(num(d["value"]), num(d["limit"]), d["op"], d.get("unit", ""), d.get("meaning", ""),
                   d.get("reason", ""))


class GateBook(dict):
    """The gates of one stage run, by name, in the order applied (a dict of :class:`Gate`)."""

    def require(self, name: str, value: float, op: str, limit: float, unit: str, meaning: str, error) -> Gate:
        """A safety gate: record it and, when it fails, raise :class:`~ambdesign.errors.GateError`
        with ``error`` (a string or a function of the gate returning one); nothing is written."""
        from .errors import GateError

        g = self.report(name, value, op, limit, unit, meaning)
        if not g.passed:
            exc = GateError(error(g) if callable(error) else error)
            exc.gates = GateBook(self)  # what was applied up to and including the failing gate
            raise exc
        return g

    def report(self, name: str, value: float, op: str, limit: float, unit: str, meaning: str) -> Gate:
        """A quality gate: recorded with pass/fail, never blocks."""
        g = Gate(float(value), float(limit), op, unit, meaning)
        self[name] = g
        return g


#: ISO 14839-3 zone limits of the sensitivity peak (dB): A <= 9.5, B <= 12, C <= 14, D above.
ISO_ZONES = (("A", 9.5), ("B", 12.0), ("C", 14.0))


def iso_zone(peak_db: float) -> str:
    """The ISO 14839-3 zone of a sensitivity peak (dB): A, B, C or D."""
    return next((z for z, lim in ISO_ZONES if peak_db <= lim), "D")
