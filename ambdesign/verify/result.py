"""What a verify scenario returns: gates (one measured number against one limit) and results."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..gates import Gate  # noqa: F401  (the scenarios' gates)


@dataclass
class ScenarioResult:
    name: str
    gates: dict[str, Gate]
    metrics: dict[str, float]
    series: dict[str, np.ndarray] = field(default_factory=dict)
    #: the reason, when the scenario does not apply to this plant (then it has no gates and
    #: counts neither as passed nor as failed)
    not_applicable: str | None = None

    @property
    def passed(self) -> bool:
        return all(g.passed for g in self.gates.values())
