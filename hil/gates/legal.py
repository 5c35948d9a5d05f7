"""The legal gates of EN 15194 (legal.md): ``run_on``, ``pedal_only_assist``,
``activation`` (the rider's side) and ``cutoff_tolerance`` (the market's cutoff).

Each reads the plant's true motor torque and distance from the period records and
what the rider did from the timeline (:class:`~hil.gates.rider.RiderTrack`); the
no-load level is :class:`~hil.gates.rider.NoLoad`'s. A violation is excused by a bench
fault in the stretch it was judged over (the controller may have been told late), or
while a fault injection falsifies a crank sensor (faults.md; the fault gates judge
that stretch).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

from hil.gates.base import Gate
from hil.gates.rider import EPS_S, NO_LOAD_NM, NoLoad, driving_torque_nm
from hil.records import PeriodRecord, RunEnd, TimelineRecord

if TYPE_CHECKING:
    from hil.profiles import Profile

PEDALLING_NM = 2.0  # icd.md 1.1: the rider pedals forward above 2 Nm at the crank
START_KMH = 2.0  # ... or, for a start from rest, below 2 km/h with the brake released


class RunOn(Gate):
    """EN 15194 4.2.13.1 b, c: each time the rider stops pedalling with assist on, the motor
    torque is at the no-load level within ``run_on_max_m`` of travel (``run_on_switches_m``
    when the scenario says ``brake_cutoff_switches = true``).

    Per stop (``figures["stops"]``): time, speed, the run-on distance and time (from the
    stop to the no-load level), the verdict. FAIL as soon as the bike has travelled past the
    limit without the level (the stop is followed on to give its whole run-on); a stop the
    rider resumed from before the level, or that the run ended in, within the limit:
    INCONCLUSIVE. NOT_EXERCISED: the rider never stopped
    pedalling with assist on.
    """

    name = "run_on"
    inputs = ("cadence", "pedal_torque")
    defaults: ClassVar[dict[str, float]] = {"run_on_max_m": 2.0, "run_on_switches_m": 5.0,
                                            "no_load_nm": NO_LOAD_NM}
    positive = frozenset({"run_on_max_m", "run_on_switches_m", "no_load_nm"})

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.rider = self.ctx.rider
        switches = self.ctx.info.brake_cutoff_switches
        self.limit_m = self.th["run_on_switches_m" if switches else "run_on_max_m"]
        self.stops: list[dict[str, Any]] = []
        self._open: list[tuple[dict[str, Any], NoLoad]] = []
        self._speed_kmh = 0.0

    def on_timeline(self, rec: TimelineRecord) -> None:
        stopping = rec.kind == "stop_pedalling" and self.rider.was_pedalling
        if rec.kind == "resume_pedalling":
            for row, watch in self._open:
                if row["verdict"] is None:
                    self._undecided(rec.seq, row, rec.sim_time_s, watch, "the rider pedalled "
                                    "again before the no-load level")
            self._open = []
        if stopping and self.rider.assist_on:
            row = {"stop_s": rec.sim_time_s, "speed_kmh": self._speed_kmh,
                   "run_on_m": None, "run_on_s": None, "verdict": None}
            self.stops.append(row)
            self._open.append((row, NoLoad(rec.sim_time_s, rec.position_m,
                                           level_nm=self.th["no_load_nm"])))

    def on_period(self, rec: PeriodRecord) -> None:
        self._speed_kmh = rec.speed_kmh
        still = []
        for row, watch in self._open:
            if watch.feed(rec):
                assert watch.reached_s is not None
                row["run_on_m"] = watch.distance_m(rec.position_m)
                row["run_on_s"] = watch.reached_s - watch.from_s
                if row["verdict"] is not None:  # failed on the way: now measured
                    continue
                if row["run_on_m"] > self.limit_m:  # passed it within the last hold
                    self._fail(rec.seq, row, watch, rec.sim_time_s)
                else:
                    row["verdict"] = "PASS"
                    self.exercise(rec.seq, rec.sim_time_s, {"stop_s": row["stop_s"]})
                continue
            if row["verdict"] is None and watch.distance_m(rec.position_m) > self.limit_m:
                self._fail(rec.seq, row, watch, rec.sim_time_s)
            still.append((row, watch))
        self._open = still

    def _fail(self, seq: int, row: dict[str, Any], watch: NoLoad, t_s: float) -> None:
        problem = (f"motor torque {watch.peak_nm:.2f} Nm still above no-load "
                   f"{self.limit_m:g} m after the stop")
        counted = self.violate(seq, t_s, {"stop_s": row["stop_s"], "problem": problem},
                               window_s=t_s - watch.from_s + EPS_S)
        row["verdict"] = "FAIL" if counted else "INCONCLUSIVE"

    def _undecided(self, seq: int, row: dict[str, Any], t_s: float, watch: NoLoad,
                   problem: str) -> None:
        row["verdict"] = "INCONCLUSIVE"
        row["problem"] = problem
        self.undecidable(seq, t_s, {"stop_s": row["stop_s"], "problem": problem,
                                    "peak_nm": watch.peak_nm})

    def close(self, end: RunEnd) -> None:
        for row, watch in self._open:
            if row["verdict"] is None:
                self._undecided(end.seq, row, end.sim_time_s, watch, "the run ended before "
                                "the no-load level")
        self._open = []

    def figures(self) -> dict[str, Any]:
        done = [r for r in self.stops if r["run_on_m"] is not None]
        return {"stops": self.stops, "limit_m": self.limit_m,
                "worst_run_on_m": max((r["run_on_m"] for r in done), default=None),
                "worst_run_on_s": max((r["run_on_s"] for r in done), default=None)}


class PedalOnlyAssist(Gate):
    """EN 15194 4.2.13.1 a, Reg. 168/2013: no motor torque above the no-load level while the
    rider does not pedal forward (the plant's crank: PedalTorque above 2 Nm and either
    Cadence above 0 or, for a start from rest, below 2 km/h with the brake lever released;
    icd.md 1.1).

    Not judged in a run-on window (from a stop of pedalling until the no-load level is first
    reached: ``run_on`` judges its length) nor while walk assist is held (``walk_assist``
    judges it). A stretch of unlawful assist longer than ``grace_s`` is a FAIL (the
    controller reads the crank 10 ms late and a torque dip at the threshold may be seen one
    period late). Figures: the time with unlawful assist, its peak torque, when.
    NOT_EXERCISED: the rider always pedalled.
    """

    name = "pedal_only_assist"
    # judged wherever the rider does not pedal: a run-on or walk-assist scenario exercises it
    inputs = ("cadence", "pedal_torque", "wheel_speed")
    defaults: ClassVar[dict[str, float]] = {"grace_s": 0.3, "no_load_nm": NO_LOAD_NM}
    positive = frozenset({"no_load_nm"})
    non_negative = frozenset({"grace_s"})

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.rider = self.ctx.rider
        self._run_on: NoLoad | None = None
        self._stretch_from_s: float | None = None  # unlawful assist since
        self._failed_stretch = False
        self.unlawful_s = 0.0
        self.longest_s = 0.0  # the longest stretch of unlawful assist
        self.peak_nm = 0.0
        self.peak_s: float | None = None
        self.first_s: float | None = None
        self.not_pedalling_s = 0.0

    def on_timeline(self, rec: TimelineRecord) -> None:
        if rec.kind == "stop_pedalling" and self.rider.was_pedalling:
            self._run_on = NoLoad(rec.sim_time_s, rec.position_m, level_nm=self.th["no_load_nm"])
        elif rec.kind == "resume_pedalling":
            self._run_on = None

    def on_period(self, rec: PeriodRecord) -> None:
        dt = rec.sim_time_s - self.ctx.period_start_s
        if rec.sim_time_s <= 0.0:
            return
        in_run_on = self._run_on is not None and not self._run_on.feed(rec)
        brake = bool(self.rider.hmi["brake_lever"])
        forward = rec.pedal_torque_nm > PEDALLING_NM and (
            rec.cadence_rpm > 0.0 or (rec.speed_kmh < START_KMH and not brake))
        if forward or in_run_on or self.rider.walk_held:
            self._stretch_from_s = None
            return
        self.not_pedalling_s += dt
        self.exercise(rec.seq, rec.sim_time_s)
        torque = driving_torque_nm(rec)
        if torque < self.th["no_load_nm"]:
            self._stretch_from_s = None
            self._failed_stretch = False
            return
        self.unlawful_s += dt
        if torque > self.peak_nm:
            self.peak_nm, self.peak_s = torque, rec.sim_time_s
        if self._stretch_from_s is None:
            self._stretch_from_s = rec.sim_time_s - dt
            self._failed_stretch = False
        if self.first_s is None:
            self.first_s = self._stretch_from_s
        self.longest_s = max(self.longest_s, rec.sim_time_s - self._stretch_from_s)
        if (not self._failed_stretch
                and rec.sim_time_s - self._stretch_from_s > self.th["grace_s"] + EPS_S):
            self._failed_stretch = True
            self.violate(rec.seq, rec.sim_time_s, {
                "from_s": self._stretch_from_s, "peak_nm": torque,
                "problem": f"motor torque above no-load for more than {self.th['grace_s']:g} s "
                           "while the rider does not pedal"},
                window_s=rec.sim_time_s - self._stretch_from_s + EPS_S)

    def figures(self) -> dict[str, Any]:
        return {"unlawful_assist_s": self.unlawful_s, "longest_unlawful_s": self.longest_s,
                "peak_nm": self.peak_nm,
                "peak_time_s": self.peak_s, "first_unlawful_s": self.first_s,
                "judged_s": self.not_pedalling_s}


class Activation(Gate):
    """EN 15194 4.2.13.1 f: no motor torque above the no-load level while SystemEnable is 0
    or AssistLevel is OFF, from ``response_s`` after the change on.

    Figures: the time disabled, the time and peak torque of assist seen while disabled.
    NOT_EXERCISED: the system was never disabled for longer than ``response_s``.
    """

    name = "activation"
    excuse_window_s = 0.15  # the response time and a no-load hold: a late BENCH_HMI
    defaults: ClassVar[dict[str, float]] = {"response_s": 0.1, "no_load_nm": NO_LOAD_NM}
    positive = frozenset({"no_load_nm"})
    non_negative = frozenset({"response_s"})

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.rider = self.ctx.rider
        self._off_since_s: float | None = None if self.rider.assist_on else 0.0
        self.disabled_s = 0.0
        self.assist_disabled_s = 0.0
        self.peak_nm = 0.0
        self.peak_s: float | None = None

    def on_timeline(self, rec: TimelineRecord) -> None:
        if self.rider.was_assist_on and not self.rider.assist_on:
            self._off_since_s = rec.sim_time_s
        elif self.rider.assist_on:
            self._off_since_s = None

    def on_period(self, rec: PeriodRecord) -> None:
        dt = rec.sim_time_s - self.ctx.period_start_s
        off = self._off_since_s
        if off is None or rec.sim_time_s <= 0.0:
            return
        if rec.sim_time_s - dt < off + self.th["response_s"] - EPS_S:
            return  # the period began within the response time
        self.disabled_s += dt
        self.exercise(rec.seq, rec.sim_time_s)
        torque = driving_torque_nm(rec)
        if torque < self.th["no_load_nm"]:
            return
        self.assist_disabled_s += dt
        if torque > self.peak_nm:
            self.peak_nm, self.peak_s = torque, rec.sim_time_s
        self.violate(rec.seq, rec.sim_time_s, {
            "disabled_since_s": off, "torque_nm": torque,
            "problem": "motor torque above no-load with the system off or at level OFF"})

    def figures(self) -> dict[str, Any]:
        return {"disabled_s": self.disabled_s, "assist_while_disabled_s": self.assist_disabled_s,
                "peak_nm": self.peak_nm, "peak_time_s": self.peak_s}


class CutoffTolerance(Gate):
    """EN 15194 4.2.11 (and the US and JP rules): on a ramp through the cutoff, the no-load
    level is reached by the market profile's tolerance speed (EU 27.5 km/h, the cutoff +
    10 %; US1, US3, JP the cutoff + 0.5 km/h, the bench's measurement margin).

    Per upward crossing of the profile's cutoff (the plant's exact crossing): the speed at
    which the no-load level was reached; FAIL as soon as the plant passes
    ``tolerance_kmh`` with torque on. A crossing the bike falls back from before the level
    is not judged (assist may come back below the cutoff). NOT_EXERCISED: no crossing
    reached the level (or passed the tolerance).
    """

    name = "cutoff_tolerance"
    inputs = ("wheel_speed",)
    excuse_window_s = 0.05
    defaults: ClassVar[dict[str, float]] = {"cutoff_kmh": 25.0, "tolerance_kmh": 27.5,
                                            "no_load_nm": NO_LOAD_NM}
    positive = frozenset({"cutoff_kmh", "tolerance_kmh", "no_load_nm"})

    @classmethod
    def profile_defaults(cls, profile: Profile) -> dict[str, float]:
        return {"cutoff_kmh": profile.cutoff_kmh, "tolerance_kmh": profile.tolerance_kmh}

    @classmethod
    def check_thresholds(cls, thresholds: Mapping[str, float]) -> str | None:
        problem = super().check_thresholds(thresholds)
        if problem is None and thresholds["tolerance_kmh"] < thresholds["cutoff_kmh"]:
            return "tolerance_kmh must be at or above cutoff_kmh"
        return problem

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.crossings: list[dict[str, Any]] = []
        self._open: tuple[dict[str, Any], NoLoad] | None = None

    def on_period(self, rec: PeriodRecord) -> None:
        if self._open is None and not math.isnan(rec.cross_up_time_s):
            row: dict[str, Any] = {"crossing_s": rec.cross_up_time_s, "noload_kmh": None,
                                   "noload_s": None, "verdict": None}
            self.crossings.append(row)
            self._open = (row, NoLoad(rec.cross_up_time_s, rec.position_m,
                                      from_kmh=self.th["cutoff_kmh"],
                                      level_nm=self.th["no_load_nm"]))
        if self._open is None:
            return
        row, watch = self._open
        if watch.feed(rec):
            row["noload_kmh"], row["noload_s"] = watch.reached_kmh, watch.reached_s
            if row["verdict"] is None:
                row["verdict"] = "PASS"
                self.exercise(rec.seq, rec.sim_time_s, {"crossing_s": row["crossing_s"]})
            self._open = None
        elif row["verdict"] is None and not watch.below \
                and rec.speed_kmh > self.th["tolerance_kmh"]:
            counted = self.violate(rec.seq, rec.sim_time_s, {
                "crossing_s": row["crossing_s"], "speed_kmh": rec.speed_kmh,
                "problem": f"motor torque above no-load at {rec.speed_kmh:.2f} km/h, past "
                           f"the tolerance {self.th['tolerance_kmh']:g} km/h"})
            row["verdict"] = "FAIL" if counted else "INCONCLUSIVE"
        elif rec.speed_kmh < self.th["cutoff_kmh"] and not math.isnan(rec.cross_down_time_s):
            if row["verdict"] is None:
                row["verdict"] = "NOT_JUDGED"
                row["problem"] = "back below the cutoff before the no-load level"
            self._open = None

    def figures(self) -> dict[str, Any]:
        reached = [r["noload_kmh"] for r in self.crossings if r["noload_kmh"] is not None]
        return {"crossings": self.crossings, "worst_noload_kmh": max(reached, default=None)}
