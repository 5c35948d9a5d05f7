"""``winding_limit``: the true winding temperature stays within the insulation limit."""

from __future__ import annotations

from typing import Any, ClassVar

from hil.gates.base import Gate
from hil.records import PeriodRecord
from hil.units import ZERO_C_K


class WindingLimit(Gate):
    """True winding temperature <= 120 degC (393.15 K) at every plant period.

    Only the bench knows the winding temperature (the controller sees the
    case), which is why this is a gate. Checked at every period end (the
    winding's thermal time constant is minutes, so 10 ms sampling misses
    nothing). An invariant: exercised by any run with plant records; a bench
    fault cannot heat the winding, so violations are never excused.
    ``time_above_s`` counts whole periods above the limit.
    """

    name = "winding_limit"
    defaults: ClassVar[dict[str, float]] = {
        "winding_max_k": 393.15,
    }
    positive = frozenset({"winding_max_k"})

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.peak_k: float | None = None
        self.peak_time_s: float | None = None
        self.periods_above = 0

    def on_period(self, rec: PeriodRecord) -> None:
        w = rec.winding_temp_k
        self.exercise(rec.seq, rec.sim_time_s)
        if self.peak_k is None or w > self.peak_k:
            self.peak_k, self.peak_time_s = w, rec.sim_time_s
        if w > self.th["winding_max_k"]:
            self.periods_above += 1
            self.violate(rec.seq, rec.sim_time_s, {
                "winding_temp_k": w, "winding_max_k": self.th["winding_max_k"]})

    def figures(self) -> dict[str, Any]:
        return {
            "peak_winding_temp_k": self.peak_k,
            "peak_winding_temp_c": (self.peak_k - ZERO_C_K if self.peak_k is not None
                                    else None),
            "peak_time_s": self.peak_time_s,
            "time_above_s": self.periods_above * self.icd.control_period_s,
            "margin_k": (self.th["winding_max_k"] - self.peak_k if self.peak_k is not None
                         else None),
        }
