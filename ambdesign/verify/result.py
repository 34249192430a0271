"""What a verify scenario returns: gates (one measured number against one limit) and results."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Gate:
    value: float
    limit: float
    op: str  # "<" or "<=" or ">" or ">="
    unit: str = ""
    reason: str = ""  # why the scenario could not run (the ``available`` gate of a failed one)

    @property
    def passed(self) -> bool:
        v, lim = self.value, self.limit
        return bool({"<": v < lim, "<=": v <= lim, ">": v > lim, ">=": v >= lim}[self.op])

    def as_dict(self) -> dict:
        d = dict(passed=self.passed, value=float(self.value), limit=float(self.limit), op=self.op, unit=self.unit)
        if self.reason:
            d["reason"] = self.reason
        return d


@dataclass
class ScenarioResult:
    name: str
    gates: dict[str, Gate]
    metrics: dict[str, float]
    series: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(g.passed for g in self.gates.values())
