"""EN 15194 4.2.13.1 c, the brake cut-off (legal.md): ``brake_cutoff``.

On a bike declared with brake cut-off switches (the scenario's
``brake_cutoff_switches = true``), each pull of a brake lever (``BENCH_HMI.BrakeLever``
0 -> 1, the timeline's HMI state) takes the true motor torque to the no-load level
(:class:`~hil.gates.rider.NoLoad`) within ``response_s``. Each pull is one row of
``figures["pulls"]`` (when, at what speed, the reaction time, its verdict).
"""

from __future__ import annotations

from typing import Any, ClassVar

from hil.gates.base import Gate
from hil.gates.rider import EPS_S, NO_LOAD_NM, NoLoad, Reaction
from hil.records import PeriodRecord, RunEnd, TimelineRecord


class BrakeCutoff(Gate):
    """With brake cut-off switches, a lever pull reaches the no-load level within
    ``response_s`` (see the module docstring).

    A pull released before ``response_s`` without the level is not judged.
    NOT_EXERCISED: no cut-off switches, or no pull.
    """

    name = "brake_cutoff"
    excuse_window_s = 0.15  # the response time and a no-load hold: a late BENCH_HMI
    defaults: ClassVar[dict[str, float]] = {"response_s": 0.1, "no_load_nm": NO_LOAD_NM}
    positive = frozenset({"no_load_nm"})
    non_negative = frozenset({"response_s"})

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.rider = self.ctx.rider
        self.applies = self.ctx.info.brake_cutoff_switches
        self.pulls: list[dict[str, Any]] = []
        self._open: tuple[dict[str, Any], Reaction] | None = None
        self._speed_kmh = 0.0

    def on_timeline(self, rec: TimelineRecord) -> None:
        if not self.applies:
            return
        if self.rider.lever and not self.rider.was_lever:
            row: dict[str, Any] = {"pull_s": rec.sim_time_s, "speed_kmh": self._speed_kmh,
                                   "reaction_s": None, "verdict": None}
            self.pulls.append(row)
            watch = NoLoad(rec.sim_time_s, rec.position_m, level_nm=self.th["no_load_nm"])
            self._open = (row, Reaction(watch, self.th["response_s"]))
        elif self.rider.was_lever and not self.rider.lever and self._open is not None:
            row, _ = self._open
            if row["verdict"] is None:
                row["verdict"] = "NOT_JUDGED"
                row["problem"] = "released before the no-load level"
            self._open = None

    def on_period(self, rec: PeriodRecord) -> None:
        self._speed_kmh = rec.speed_kmh
        if self._open is None:
            return
        row, reaction = self._open
        outcome = reaction.feed(rec)
        if reaction.reaction_s is not None:
            row["reaction_s"] = reaction.reaction_s
            self._open = None
        if outcome == "PASS" and row["verdict"] is None:
            row["verdict"] = "PASS"
            self.exercise(rec.seq, rec.sim_time_s, {"pull_s": row["pull_s"]})
        elif outcome == "LATE" and row["verdict"] is None:
            problem = (f"motor torque {reaction.watch.peak_nm:.2f} Nm above no-load more "
                       f"than {self.th['response_s']:g} s after the brake lever was pulled")
            counted = self.violate(rec.seq, rec.sim_time_s,
                                   {"pull_s": row["pull_s"], "problem": problem},
                                   window_s=rec.sim_time_s - row["pull_s"] + EPS_S)
            row["verdict"] = "FAIL" if counted else "INCONCLUSIVE"
            row["problem"] = problem

    def close(self, end: RunEnd) -> None:
        if self._open is not None:
            row, _ = self._open
            if row["verdict"] is None:
                row["verdict"] = "INCONCLUSIVE"
                row["problem"] = "the run ended before the no-load level"
                self.undecidable(end.seq, end.sim_time_s, {"pull_s": row["pull_s"],
                                                           "problem": row["problem"]})
            self._open = None

    def figures(self) -> dict[str, Any]:
        times = [p["reaction_s"] for p in self.pulls if p["reaction_s"] is not None]
        return {"pulls": self.pulls, "applies": self.applies,
                "worst_reaction_s": max(times, default=None)}
