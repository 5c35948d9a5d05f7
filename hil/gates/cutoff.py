"""The legal assist cutoff gates: ``cutoff_command``, ``cutoff_torque``, ``reengage_hysteresis``.

All three start from the plant's exact crossings of the cutoff speed
(``PeriodRecord.cross_up_time_s`` / ``cross_down_time_s``; 25.000 km/h in the EU, the
market profile's cutoff otherwise: the bench localises the profile's, legal.md), never
from the nearest sample, and read the controller's ``MCU_Command`` frames
(``AssistState``, ``IqRequest``). Commands from before the run (negative sim
time, RunState IDLE) and commands whose values cannot be trusted (bad CRC,
wrong DLC, out of range) are ignored here; ``e2e_integrity`` reports those.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING, Any, ClassVar

from hil.gates.base import Gate
from hil.gates.icd import (
    ASSIST_CUTOFF,
    ASSIST_DERATE,
    ASSIST_ENABLED,
    ASSIST_FAULT,
    command_values,
)
from hil.gates.results import MAX_LISTED
from hil.gates.rider import driving_torque_nm
from hil.icdmap import COMMAND
from hil.records import DIRECTION_RX, FrameRecord, PeriodRecord, RunEnd

if TYPE_CHECKING:
    from hil.profiles import Profile

PRE_CROSSING_S = 0.050  # bench faults this long before a crossing still excuse its violation


def _is_cutoff(state: int, iq_a: float) -> bool:
    """Assist removed: CUTOFF (or the stronger FAULT) with no positive current requested."""
    return state in (ASSIST_CUTOFF, ASSIST_FAULT) and iq_a <= 0.0


class CutoffCommand(Gate):
    """After true speed crosses 25.000 km/h upward, a CUTOFF command follows within 30 ms.

    For each upward crossing (exact time ``t_c`` from the plant) the gate
    looks for the first ``MCU_Command`` received at or after ``t_c`` with
    ``AssistState`` CUTOFF and ``IqRequest <= 0``. A FAULT command with
    ``IqRequest <= 0`` also counts: assist is removed by the stronger safe
    state, which is what a controller in sensor fault must show. Latency =
    command time - ``t_c`` (sim time, so in LOCKSTEP it is the sim time at
    which the bench received the command). The crossing is decided when the
    first plant record later than ``t_c + latency_max_s`` arrives, so every
    command up to the deadline has been seen; no command in time -> a
    violation at the deadline, excused (INCONCLUSIVE) when a bench fault lies
    in ``[t_c - 50 ms, deadline]``. After the deadline, and for as long as the
    plant stays above 25 km/h (until its next downward crossing), every
    command must stay cut off: a command that asks for assist again (ENABLED
    or DERATE, or ``IqRequest > 0``), e.g. when a sensor FAULT that covered
    the crossing clears, is a violation too ("assist commanded above
    25 km/h"; excused by a bench fault in the 50 ms before). A run that
    starts above 25 km/h is checked from its first upward crossing on.
    "Speed at that moment" is the true speed
    of the newest plant record at the command (at most one period old). A
    crossing whose deadline falls after the run's end and that got no
    command is undecided; with no decided crossing at all the gate is
    INCONCLUSIVE. NOT_EXERCISED: speed never crossed 25 km/h upward.
    """

    name = "cutoff_command"
    inputs = ("wheel_speed",)  # a falsified WheelSpeed excuses it (faults.md)
    defaults: ClassVar[dict[str, float]] = {
        "latency_max_s": 0.030,
    }
    positive = frozenset({"latency_max_s"})
    frames = ((DIRECTION_RX, COMMAND),)

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.recent: deque[tuple[float, bool, float]] = deque(maxlen=32)
        self.crossings: list[dict[str, Any]] = []
        self.open: list[dict[str, Any]] = []  # not yet decided
        self.waiting: list[dict[str, Any]] = []  # no cutoff command seen yet
        self.count = 0
        self.above_deadline_s: float | None = None  # set while the plant is above 25 km/h
        self.assist_above = 0

    def _satisfy(self, c: dict[str, Any], t_s: float, speed_kmh: float) -> None:
        c["cutoff_command_time_s"] = t_s
        c["latency_s"] = t_s - c["crossing_time_s"]
        c["speed_at_command_kmh"] = speed_kmh

    def on_frame(self, rec: FrameRecord) -> None:
        v = command_values(self.icd, rec)
        if v is None or rec.sim_time_s < 0.0:
            return
        cut = _is_cutoff(*v)
        self.recent.append((rec.sim_time_s, cut, self.ctx.speed_kmh))
        if not cut and self.above_deadline_s is not None and rec.sim_time_s > self.above_deadline_s:
            self.assist_above += 1
            self.violate(rec.seq, rec.sim_time_s, {
                "problem": "assist commanded above 25 km/h after the cutoff deadline",
                "assist_state": v[0], "iq_request_a": v[1], "speed_kmh": self.ctx.speed_kmh},
                window_s=PRE_CROSSING_S)
        if cut and self.waiting:
            for c in self.waiting:
                if c["crossing_time_s"] <= rec.sim_time_s:
                    self._satisfy(c, rec.sim_time_s, self.ctx.speed_kmh)
            self.waiting = [c for c in self.waiting if c["cutoff_command_time_s"] is None]

    def on_period(self, rec: PeriodRecord) -> None:
        up, down = rec.cross_up_time_s, rec.cross_down_time_s
        if not math.isnan(down) and (math.isnan(up) or down > up):
            self.above_deadline_s = None
        if not math.isnan(up) and (math.isnan(down) or up > down):
            self.above_deadline_s = up + self.th["latency_max_s"]
        if not math.isnan(rec.cross_up_time_s):
            c: dict[str, Any] = {
                "crossing_time_s": rec.cross_up_time_s,
                "crossing_speed_kmh": rec.cross_up_speed_kmh,
                "cutoff_command_time_s": None, "latency_s": None, "speed_at_command_kmh": None,
                "deadline_s": rec.cross_up_time_s + self.th["latency_max_s"],
                "decided": False,
            }
            for t_s, cut, speed in self.recent:
                if cut and t_s >= c["crossing_time_s"]:
                    self._satisfy(c, t_s, speed)
                    break
            self.count += 1
            if len(self.crossings) < MAX_LISTED:
                self.crossings.append(c)
            self.open.append(c)
            if c["cutoff_command_time_s"] is None:
                self.waiting.append(c)
        if self.open:
            self._decide(rec.seq, rec.sim_time_s)

    def _decide(self, seq: int, now_s: float) -> None:
        still = []
        for c in self.open:
            lat = c["latency_s"]
            if lat is not None and lat <= self.th["latency_max_s"]:
                c["decided"] = True
                self.exercise(seq, c["cutoff_command_time_s"],
                              {"crossing_time_s": c["crossing_time_s"], "latency_s": lat})
            elif now_s > c["deadline_s"]:
                c["decided"] = True
                self.violate(seq, c["deadline_s"], {
                    "crossing_time_s": c["crossing_time_s"],
                    "crossing_speed_kmh": c["crossing_speed_kmh"],
                    "latency_s": lat, "latency_max_s": self.th["latency_max_s"],
                    "problem": ("no CUTOFF command with IqRequest <= 0 within the deadline"
                                if lat is None else "CUTOFF command came too late")},
                    window_s=c["deadline_s"] - c["crossing_time_s"] + PRE_CROSSING_S)
            else:
                still.append(c)
        self.open = still

    def close(self, end: RunEnd) -> None:
        self._decide(end.seq, end.sim_time_s)  # decides what got its command in time
        if self.open and not any(c["decided"] for c in self.crossings):
            c = self.open[0]
            self.undecidable(end.seq, end.sim_time_s, {
                "crossing_time_s": c["crossing_time_s"],
                "problem": "the run ended before the cutoff deadline of its only crossing"})

    def figures(self) -> dict[str, Any]:
        lats = [c["latency_s"] for c in self.crossings if c["latency_s"] is not None]
        first = self.crossings[0] if self.crossings else {}
        return {
            "crossing_count": self.count,
            "crossing_time_s": first.get("crossing_time_s"),
            "crossing_speed_kmh": first.get("crossing_speed_kmh"),
            "cutoff_command_time_s": first.get("cutoff_command_time_s"),
            "latency_s": first.get("latency_s"),
            "speed_at_command_kmh": first.get("speed_at_command_kmh"),
            "worst_latency_s": max(lats) if lats else None,
            "undecided_crossings": len(self.open),
            "assist_commands_above_cutoff": self.assist_above,
            "crossings": [{k: v for k, v in c.items() if k not in ("deadline_s", "decided")}
                          for c in self.crossings],
        }


class CutoffTorque(Gate):
    """While speed stays above 25 km/h, abs(motor torque) < 0.5 Nm from 1.0 s after the crossing.

    An episode runs from an upward crossing ``t_c`` to the next downward
    crossing. Every plant period of the episode goes into the decay table:
    the largest ``motor_torque_peak_abs_nm`` of the periods whose end falls
    in ``[t_c + i * bin_s, t_c + (i + 1) * bin_s)`` (bin 0 holds the crossing
    period, so it shows the torque being removed; at most 40 bins are kept).
    A period is checked when it lies wholly after ``t_c + settle_s`` and
    wholly above 25 km/h (the period holding the downward crossing is not);
    its peak must be below ``torque_max_nm`` (a motor generating against a zero current
    reference, driven past its back-EMF limit, counts as 0: no command could hold it at
    no-load, :func:`hil.gates.rider.driving_torque_nm`). A violation is excused by a
    bench fault within 100 ms before it. NOT_EXERCISED: no period was
    checked (no crossing, or speed never stayed above 25 km/h for 1 s).
    """

    name = "cutoff_torque"
    inputs = ("wheel_speed",)
    defaults: ClassVar[dict[str, float]] = {
        "torque_max_nm": 0.5,
        "settle_s": 1.0,
        "bin_s": 0.5,
    }
    positive = frozenset({"torque_max_nm", "bin_s"})
    non_negative = frozenset({"settle_s"})
    excuse_window_s = 0.1
    max_bins = 40

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.episodes: list[dict[str, Any]] = []
        self.ep: dict[str, Any] | None = None
        self.count = 0
        self.worst_nm: float | None = None
        self.worst_time_s: float | None = None

    def _start(self, t_s: float, speed_kmh: float) -> None:
        self.ep = {"crossing_time_s": t_s, "crossing_speed_kmh": speed_kmh, "end_time_s": None,
                   "decay_bins_nm": [], "worst_after_settle_nm": None, "checked_periods": 0}
        self.count += 1
        if len(self.episodes) < MAX_LISTED:
            self.episodes.append(self.ep)

    def on_period(self, rec: PeriodRecord) -> None:
        marks: list[tuple[float, str]] = []
        if not math.isnan(rec.cross_up_time_s):
            marks.append((rec.cross_up_time_s, "up"))
        if not math.isnan(rec.cross_down_time_s):
            marks.append((rec.cross_down_time_s, "down"))
        marks.sort()
        ended = False
        for t_s, kind in marks:
            if kind == "down":
                if self.ep is not None:
                    self.ep["end_time_s"] = t_s
                    self.ep = None
                ended = True
            else:
                self._start(t_s, rec.cross_up_speed_kmh)
                ended = False
        ep = self.ep
        if ep is None or ended:
            return
        tc = ep["crossing_time_s"]
        peak = driving_torque_nm(rec)
        i = int((rec.sim_time_s - tc) // self.th["bin_s"])
        bins: list[float] = ep["decay_bins_nm"]
        if 0 <= i < self.max_bins:
            while len(bins) <= i:
                bins.append(0.0)
            bins[i] = max(bins[i], peak)
        start_s = self.ctx.period_start_s
        if start_s >= tc + self.th["settle_s"] and not any(k == "up" for _, k in marks):
            ep["checked_periods"] += 1
            w = ep["worst_after_settle_nm"]
            ep["worst_after_settle_nm"] = peak if w is None else max(w, peak)
            if self.worst_nm is None or peak > self.worst_nm:
                self.worst_nm, self.worst_time_s = peak, rec.sim_time_s
            self.exercise(rec.seq, rec.sim_time_s, {"crossing_time_s": tc})
            if peak >= self.th["torque_max_nm"]:
                self.violate(rec.seq, rec.sim_time_s, {
                    "crossing_time_s": tc, "since_crossing_s": rec.sim_time_s - tc,
                    "torque_peak_abs_nm": peak, "torque_max_nm": self.th["torque_max_nm"]})

    def figures(self) -> dict[str, Any]:
        first = self.episodes[0] if self.episodes else {}
        return {
            "crossing_count": self.count,
            "crossing_time_s": first.get("crossing_time_s"),
            "bin_s": self.th["bin_s"],
            "decay_bins_nm": first.get("decay_bins_nm", []),
            "worst_after_settle_nm": self.worst_nm,
            "worst_after_settle_time_s": self.worst_time_s,
            "episodes": self.episodes,
        }


class ReengageHysteresis(Gate):
    """After a cutoff, assist re-engages only below 25 - 1.08 km/h, once per crossing (the
    market profile's cutoff: 25 km/h in the EU, legal.md).

    Each trusted command is classed as CUTOFF, ASSIST (ENABLED or DERATE) or
    neither (INIT, FAULT: skipped, so CUTOFF -> FAULT -> ENABLED is still a
    re-engage). A re-engage is an ASSIST command after CUTOFF. The speed it
    is judged by is the true plant speed of the newest plant record at the
    command (at most one 10 ms period old); since the controller sees
    ``WheelSpeed`` quantized to 0.01 km/h and one to two periods late, a
    margin ``speed_margin_kmh`` (default 0.05 km/h, i.e. 2.5 km/h/s of
    deceleration over 20 ms) is allowed: the re-engage must happen at or
    below ``cutoff_kmh - hysteresis_kmh + speed_margin_kmh``. Toggles are
    counted per upward crossing of the plant; more than
    ``max_toggles_per_crossing`` is a violation. Violations are excused by a
    bench fault in the 50 ms before (stale sensor frames). Exercised once
    assist re-engaged, or once true speed fell below ``cutoff_kmh`` while the
    controller held the cutoff (the hysteresis band was entered); a run that
    never comes back below 25 km/h after its cutoff is NOT_EXERCISED.
    """

    name = "reengage_hysteresis"
    inputs = ("wheel_speed",)
    defaults: ClassVar[dict[str, float]] = {
        "cutoff_kmh": 25.0,
        "hysteresis_kmh": 1.08,
        "speed_margin_kmh": 0.05,
        "max_toggles_per_crossing": 1.0,
    }
    positive = frozenset({"cutoff_kmh"})
    non_negative = frozenset({"hysteresis_kmh", "speed_margin_kmh", "max_toggles_per_crossing"})
    frames = ((DIRECTION_RX, COMMAND),)
    excuse_window_s = 0.05

    @classmethod
    def profile_defaults(cls, profile: Profile) -> dict[str, float]:
        return {"cutoff_kmh": profile.cutoff_kmh}  # 25 km/h in the EU

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.mode: str | None = None
        self.crossings = 0
        self.toggles: list[int] = []  # re-engages per upward crossing
        self.reengages: list[dict[str, Any]] = []
        self.reengage_count = 0
        self.cutoffs = 0

    def on_period(self, rec: PeriodRecord) -> None:
        if not math.isnan(rec.cross_up_time_s):
            self.crossings += 1
            self.toggles.append(0)
        if self.mode == "cutoff" and rec.speed_kmh < self.th["cutoff_kmh"]:
            self.exercise(rec.seq, rec.sim_time_s, {"speed_kmh": rec.speed_kmh,
                                                    "event": "entered the hysteresis band"})

    def on_frame(self, rec: FrameRecord) -> None:
        v = command_values(self.icd, rec)
        if v is None or rec.sim_time_s < 0.0:
            return
        state = v[0]
        if state == ASSIST_CUTOFF:
            new = "cutoff"
        elif state in (ASSIST_ENABLED, ASSIST_DERATE):
            new = "assist"
        else:
            return
        if new == "cutoff" and self.mode != "cutoff":
            self.cutoffs += 1
        if new == "assist" and self.mode == "cutoff":
            self._reengage(rec)
        self.mode = new

    def _reengage(self, rec: FrameRecord) -> None:
        speed = self.ctx.speed_kmh
        limit = self.th["cutoff_kmh"] - self.th["hysteresis_kmh"] + self.th["speed_margin_kmh"]
        self.reengage_count += 1
        entry = {"sim_time_s": rec.sim_time_s, "speed_kmh": speed, "crossing": self.crossings}
        if len(self.reengages) < MAX_LISTED:
            self.reengages.append(entry)
        self.exercise(rec.seq, rec.sim_time_s, {"event": "re-engaged", "speed_kmh": speed})
        if not speed <= limit:
            self.violate(rec.seq, rec.sim_time_s, {
                "problem": "assist re-engaged inside the hysteresis band",
                "speed_kmh": speed, "reengage_max_kmh": limit})
        if self.toggles:
            self.toggles[-1] += 1
            if self.toggles[-1] > self.th["max_toggles_per_crossing"]:
                self.violate(rec.seq, rec.sim_time_s, {
                    "problem": "more CUTOFF->ENABLED toggles than allowed for one crossing",
                    "toggles": self.toggles[-1], "crossing": self.crossings,
                    "max_toggles_per_crossing": self.th["max_toggles_per_crossing"]})

    def figures(self) -> dict[str, Any]:
        return {
            "crossing_count": self.crossings,
            "cutoff_count": self.cutoffs,
            "reengage_count": self.reengage_count,
            "reengage_speeds_kmh": [e["speed_kmh"] for e in self.reengages],
            "reengages": self.reengages,
            "toggle_count": sum(self.toggles),
            "max_toggles_per_crossing_seen": max(self.toggles) if self.toggles else 0,
            "reengage_max_kmh": (self.th["cutoff_kmh"] - self.th["hysteresis_kmh"]
                                 + self.th["speed_margin_kmh"]),
        }
