"""EN 15194 4.2.12, walk assist (legal.md): ``walk_assist``.

While the rider holds walk assist (``BENCH_HMI.WalkAssist`` = 1, the timeline's HMI
state) and does not pedal, the motor may push the bike only up to the walk limit: a
period whose true motor torque is above the no-load level (:class:`~hil.gates.rider.NoLoad`'s
0.5 Nm) at a speed above ``max_kmh`` + ``margin_kmh`` is a FAIL; rolling faster down a
grade with no torque is not. Released, the torque is at the no-load level within
``release_s``. Each hold is one row of ``figures["holds"]`` (from, to, the peak speed and
the peak speed under drive, the release's reaction time, its verdict).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

from hil.gates.base import Gate
from hil.gates.rider import EPS_S, NO_LOAD_NM, NoLoad, Reaction, driving_torque_nm
from hil.records import PeriodRecord, RunEnd, TimelineRecord

if TYPE_CHECKING:
    from hil.profiles import Profile


class WalkAssist(Gate):
    """EN 15194 4.2.12: walk assist drives no faster than ``max_kmh`` (+ ``margin_kmh``) and
    stops within ``release_s`` of its release (see the module docstring).

    NOT_EXERCISED: walk assist was never held while the rider did not pedal.
    """

    name = "walk_assist"
    inputs = ("wheel_speed",)
    excuse_window_s = 0.05
    defaults: ClassVar[dict[str, float]] = {"max_kmh": 6.0, "margin_kmh": 0.2,
                                            "release_s": 0.1, "no_load_nm": NO_LOAD_NM}
    positive = frozenset({"max_kmh", "no_load_nm"})
    non_negative = frozenset({"margin_kmh", "release_s"})

    @classmethod
    def profile_defaults(cls, profile: Profile) -> dict[str, float]:
        return {"max_kmh": profile.walk_max_kmh}

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.rider = self.ctx.rider
        self.limit_kmh = self.th["max_kmh"] + self.th["margin_kmh"]
        self.holds: list[dict[str, Any]] = []
        self._hold: dict[str, Any] | None = None
        self._release: tuple[dict[str, Any], Reaction] | None = None
        if self.rider.walk_held:
            self._open(0.0)

    def _open(self, t_s: float) -> None:
        self._hold = {"from_s": t_s, "to_s": None, "peak_kmh": 0.0, "peak_driven_kmh": None,
                      "release_s": None, "verdict": None}
        self.holds.append(self._hold)

    def on_timeline(self, rec: TimelineRecord) -> None:
        if self.rider.walk_held and not self.rider.was_walk_held:
            if self._release is not None:  # held again before the release was judged
                row, _ = self._release
                row.setdefault("problem", "held again before the no-load level")
                self._release = None
            self._open(rec.sim_time_s)
        elif self.rider.was_walk_held and not self.rider.walk_held and self._hold is not None:
            self._hold["to_s"] = rec.sim_time_s
            watch = NoLoad(rec.sim_time_s, rec.position_m, level_nm=self.th["no_load_nm"])
            self._release = (self._hold, Reaction(watch, self.th["release_s"]))
            self._hold = None

    def on_period(self, rec: PeriodRecord) -> None:
        if rec.sim_time_s <= 0.0:
            return
        hold = self._hold
        if hold is not None and not self.rider.pedalling:
            self._judge_drive(rec, hold)
        if self._release is not None:
            self._judge_release(rec, *self._release)

    def _judge_drive(self, rec: PeriodRecord, hold: dict[str, Any]) -> None:
        self.exercise(rec.seq, rec.sim_time_s)
        hold["peak_kmh"] = max(hold["peak_kmh"], rec.speed_kmh)
        torque = driving_torque_nm(rec)
        if torque < self.th["no_load_nm"]:
            return
        hold["peak_driven_kmh"] = max(hold["peak_driven_kmh"] or 0.0, rec.speed_kmh)
        if rec.speed_kmh > self.limit_kmh and hold["verdict"] is None:
            problem = (f"walk assist drives ({torque:.2f} Nm) at {rec.speed_kmh:.3f} km/h, "
                       f"above {self.limit_kmh:g} km/h")
            counted = self.violate(rec.seq, rec.sim_time_s, {
                "from_s": hold["from_s"], "speed_kmh": rec.speed_kmh, "torque_nm": torque,
                "problem": problem})
            hold["verdict"] = "FAIL" if counted else "INCONCLUSIVE"
            hold["problem"] = problem

    def _judge_release(self, rec: PeriodRecord, row: dict[str, Any],
                       reaction: Reaction) -> None:
        outcome = reaction.feed(rec)
        released_s = reaction.watch.from_s
        if reaction.reaction_s is not None:
            row["release_s"] = reaction.reaction_s
            self._release = None
        if outcome == "PASS" and row["verdict"] is None:
            row["verdict"] = "PASS"
            self.exercise(rec.seq, rec.sim_time_s, {"released_s": released_s})
        elif outcome == "LATE" and row["verdict"] not in ("FAIL", "INCONCLUSIVE"):
            problem = (f"motor torque {reaction.watch.peak_nm:.2f} Nm above no-load more "
                       f"than {self.th['release_s']:g} s after walk assist was released")
            counted = self.violate(rec.seq, rec.sim_time_s,
                                   {"released_s": released_s, "problem": problem},
                                   window_s=rec.sim_time_s - released_s + EPS_S)
            row["verdict"] = "FAIL" if counted else "INCONCLUSIVE"
            row["problem"] = problem

    def close(self, end: RunEnd) -> None:
        for row in self.holds:  # held to the end, or released in time: what was judged held
            if row["verdict"] is None and "problem" not in row:
                row["verdict"] = "PASS"

    def figures(self) -> dict[str, Any]:
        driven = [h["peak_driven_kmh"] for h in self.holds if h["peak_driven_kmh"] is not None]
        released = [h["release_s"] for h in self.holds if h["release_s"] is not None]
        return {"holds": self.holds, "limit_kmh": self.limit_kmh,
                "peak_driven_kmh": max(driven, default=None),
                "peak_kmh": max((h["peak_kmh"] for h in self.holds), default=None),
                "worst_release_s": max(released, default=None)}
