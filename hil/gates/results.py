"""A gate's verdicts, events and results, and the figures helpers the gates share."""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from hil.jsonvalues import json_clean

MAX_LISTED = 50  # per-event lists in figures are cut to this many entries (counts stay exact)


class Verdict(enum.StrEnum):
    """A gate's verdict; PENDING only in the live display (nothing decided yet)."""

    PASS = "PASS"
    FAIL = "FAIL"
    NOT_EXERCISED = "NOT_EXERCISED"
    INCONCLUSIVE = "INCONCLUSIVE"
    PENDING = "PENDING"


@dataclass(slots=True)
class GateEvent:
    """Something a gate decided or noticed (logged to MCAP by the executive)."""

    seq: int
    sim_time_s: float
    gate: str
    verdict: Verdict
    detail: dict[str, Any]


@dataclass(slots=True)
class GateResult:
    """A gate's final verdict with the figures and the thresholds in force.

    ``failure`` (FAIL and INCONCLUSIVE only): the first decisive violation,
    with its sim time and the values that broke the requirement.
    """

    name: str
    verdict: Verdict
    required: bool
    figures: dict[str, Any]
    thresholds: dict[str, float]
    failure: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "verdict": str(self.verdict),
            "required": self.required,
            "figures": json_clean(self.figures),
            "thresholds": json_clean(self.thresholds),
            "failure": json_clean(self.failure),
        }


@dataclass(slots=True)
class RunVerdict:
    """The run's verdict (gates.md rule, see :func:`hil.gates.gateset.run_verdict`)."""

    verdict: Verdict
    gates: dict[str, GateResult] = field(default_factory=dict)


def percentiles(values: Any, qs: Sequence[float]) -> list[float | None]:
    """Linear-interpolation percentiles (numpy's default method) of a sequence or array.

    None for each when there is no data.
    """
    import numpy as np

    arr = np.asarray(values, dtype=np.float64)
    if arr.size == 0:
        return [None for _ in qs]
    return [float(v) for v in np.percentile(arr, list(qs))]
