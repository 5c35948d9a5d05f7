"""``energy_audit`` (a plant gate): the twin's energy balance closes to within 0.05 %."""

from __future__ import annotations

from typing import Any, ClassVar

from hil.errors import HilError
from hil.gates.base import Gate
from hil.records import PeriodRecord, RunEnd


class EnergyAudit(Gate):
    """The plant's energy audit over the whole run: ``abs(closure_error_pct) <= closure_max_pct``.

    The plant integrates every power flow into its own accumulator inside
    the step; each ``PeriodRecord.energy_j`` holds their values since the run
    started. At the end of the run the newest non-empty ``energy_j`` goes
    through ``plant.audit.audit_table`` (NumPy only; its docstring defines
    ``closure_error_pct``), and the table is the gate's figures. Decided at
    the end only (a balance over a few seconds says little), so this gate
    is PENDING while the run goes on. INCONCLUSIVE when the accumulators
    cannot be audited (``audit_table`` rejects them, e.g. a missing term);
    NOT_EXERCISED when no plant record carried any.
    """

    name = "energy_audit"
    defaults: ClassVar[dict[str, float]] = {
        "closure_max_pct": 0.05,
    }
    positive = frozenset({"closure_max_pct"})

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.energy_j: dict[str, float] | None = None
        self.energy_time_s: float | None = None
        self.audit: dict[str, Any] = {}

    def on_period(self, rec: PeriodRecord) -> None:
        if rec.energy_j:
            self.energy_j = rec.energy_j
            self.energy_time_s = rec.sim_time_s

    def close(self, end: RunEnd) -> None:
        if self.energy_j is None:
            return
        from hil.plant_adapter import audit_table

        try:
            table = audit_table(self.energy_j)
        except (HilError, KeyError, ValueError, TypeError) as exc:
            self.undecidable(end.seq, end.sim_time_s, {
                "problem": f"the plant's energy accumulators cannot be audited: {exc!r}",
                "keys": sorted(self.energy_j)})
            return
        self.audit = {str(k): (float(v) if isinstance(v, int | float) else v)
                      for k, v in table.items()}
        closure = self.audit.get("closure_error_pct")
        self.exercise(end.seq, end.sim_time_s)
        if closure is None or not abs(closure) <= self.th["closure_max_pct"]:
            self.violate(end.seq, end.sim_time_s, {
                "closure_error_pct": closure, "closure_max_pct": self.th["closure_max_pct"],
                "residual_j": self.audit.get("residual_j")})

    def figures(self) -> dict[str, Any]:
        return {"audit_time_s": self.energy_time_s, **self.audit}
