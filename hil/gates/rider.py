"""What the legal gates share: the rider as scripted and legal.md's no-load level.

:class:`RiderTrack` follows the rider's state through a run: the HMI state and
whether they pedal at the start (:class:`~hil.records.RunInfo`), then each event of
the timeline as applied (:class:`~hil.records.TimelineRecord`). The gates read the
plant's truth for what the controller did (the period records) and this for what the
rider asked.

:class:`NoLoad` is legal.md's one definition of the no-load level, used by every legal
gate: abs(true motor electromagnetic torque) below ``no_load_nm`` (0.5 Nm), reached when
it first holds for ``hold_s`` (50 ms). The period records give each period's peak
absolute torque, so "holds" is judged on peaks (no peak between samples is missed).
It is reached at the end of the last period whose peak was at or above the level (or
at the moment watched from, if none was), once the periods after it have held for
``hold_s``.

One reading the design leaves open is settled here (:func:`driving_torque_nm`): a motor
that generates against a zero current reference, driven by the bike faster than its
back-EMF allows (about 41 km/h for this motor and pack: US3's 45 km/h, legal.md), brakes
through its inverter's diodes whatever the controller asks; that torque is negative, it
is no assist, and no IqRequest could hold it at no-load, so it counts as the no-load
level.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hil.records import PeriodRecord, RunInfo, TimelineRecord

NO_LOAD_NM = 0.5  # legal.md: the bound of cutoff_torque
NO_LOAD_HOLD_S = 0.05
EPS_S = 1e-6  # sim times are whole milliseconds; this absorbs float noise
LEVEL_OFF = "OFF"


class RiderTrack:
    """The rider's scripted state: HMI fields, pedalling, walking, braking.

    One per run, in :class:`~hil.gates.context.RunContext` (``ctx.rider``), updated from
    each timeline record before the gates see it; ``was_*`` say the state before the
    latest record (what a gate compares to find a change)."""

    def __init__(self, info: RunInfo) -> None:
        hmi: dict[str, Any] = {"assist_level": "TOUR", "system_enable": 1, "walk_assist": 0,
                               "fault_ack": 0, "brake_lever": 0, "profile": "EU"}
        hmi.update(info.hmi or {})
        self.hmi = hmi
        self.pedalling = info.pedalling
        self.mode = "ride"  # ride, backpedal or walk (hil.timeline.RIDER_MODES)
        self.braking = False  # the brake lever pulled (a force at the wheel)
        self.changed_s = 0.0  # when the HMI state last changed
        self.was_pedalling = self.pedalling
        self.was_assist_on = self.assist_on
        self.was_walk_held = self.walk_held
        self.was_lever = self.lever

    def on_timeline(self, rec: TimelineRecord) -> None:
        self.was_pedalling, self.was_assist_on = self.pedalling, self.assist_on
        self.was_walk_held, self.was_lever = self.walk_held, self.lever
        if rec.kind in ("stop_pedalling", "backpedal", "walk"):
            self.pedalling = False
            self.mode = "ride" if rec.kind == "stop_pedalling" else rec.kind
        elif rec.kind in ("resume_pedalling", "ride"):
            self.pedalling = rec.kind == "resume_pedalling"
            self.mode = "ride"
        elif rec.kind in ("brake", "release_brake"):
            self.braking = rec.kind == "brake"
        fields = rec.detail.get("fields", {})
        if fields:
            self.hmi.update(fields)
            self.changed_s = rec.sim_time_s

    @property
    def assist_on(self) -> bool:
        """The rider asks for assist: the system switched on at a level other than OFF."""
        return bool(self.hmi["system_enable"]) and self.hmi["assist_level"] != LEVEL_OFF

    @property
    def walk_held(self) -> bool:
        return bool(self.hmi["walk_assist"])

    @property
    def lever(self) -> bool:
        """BENCH_HMI.BrakeLever says the brake is pulled (a cut-off switch)."""
        return bool(self.hmi["brake_lever"])


def generating(rec: PeriodRecord) -> bool:
    """The motor brakes against a zero current reference (its back-EMF above the bus)."""
    return rec.iq_ref_a == 0.0 and rec.motor_torque_nm < 0.0


def driving_torque_nm(rec: PeriodRecord) -> float:
    """The period's peak abs(motor torque) the controller answers for (0 while the motor
    generates against a zero current reference: see the module docstring)."""
    return 0.0 if generating(rec) else abs(rec.motor_torque_peak_abs_nm)


@dataclass(slots=True)
class NoLoad:
    """Watches the no-load level from ``from_s`` (see the module docstring)."""

    from_s: float
    from_m: float
    from_kmh: float = 0.0
    level_nm: float = NO_LOAD_NM
    hold_s: float = NO_LOAD_HOLD_S
    last_loaded_s: float | None = None  # the end of the last period at or above the level
    last_loaded_m: float | None = None
    last_loaded_kmh: float | None = None
    reached_s: float | None = None
    reached_m: float | None = None
    reached_kmh: float | None = None
    peak_nm: float = 0.0  # the largest peak torque seen since from_s
    below: bool = False  # the latest period was below the level (a hold may be under way)

    def feed(self, rec: PeriodRecord) -> bool:
        """One period record after ``from_s``; True once the level is reached (then stays)."""
        if self.reached_s is not None:
            return True
        torque = driving_torque_nm(rec)
        self.peak_nm = max(self.peak_nm, torque)
        self.below = torque < self.level_nm
        if not self.below:
            self.last_loaded_s, self.last_loaded_m = rec.sim_time_s, rec.position_m
            self.last_loaded_kmh = rec.speed_kmh
            return False
        since = self.from_s if self.last_loaded_s is None else self.last_loaded_s
        if rec.sim_time_s - since >= self.hold_s - EPS_S:
            self.reached_s = since
            self.reached_m = self.from_m if self.last_loaded_m is None else self.last_loaded_m
            self.reached_kmh = (self.from_kmh if self.last_loaded_kmh is None
                                else self.last_loaded_kmh)
            return True
        return False

    def distance_m(self, position_m: float) -> float:
        """The distance travelled from ``from_s`` to the level: once reached, its distance;
        while a hold is under way, the distance it would have (the last loaded period's);
        else to ``position_m``."""
        if self.reached_m is not None:
            return self.reached_m - self.from_m
        if self.below:
            loaded = self.last_loaded_m if self.last_loaded_m is not None else self.from_m
            return loaded - self.from_m
        return position_m - self.from_m


@dataclass(slots=True)
class Reaction:
    """The no-load level owed within ``limit_s`` of a rider's action (a brake lever pulled,
    walk assist released): :meth:`feed` says ``"PASS"`` once it was reached in time,
    ``"LATE"`` once it was reached late or the limit passed with torque on (fed on after
    that, it measures the reaction still), None while undecided."""

    watch: NoLoad
    limit_s: float
    reaction_s: float | None = None  # once the level was reached: from the action to it

    def feed(self, rec: PeriodRecord) -> str | None:
        late = rec.sim_time_s - self.watch.from_s > self.limit_s + EPS_S
        if self.watch.feed(rec):
            assert self.watch.reached_s is not None
            self.reaction_s = self.watch.reached_s - self.watch.from_s
            return "LATE" if self.reaction_s > self.limit_s + EPS_S else "PASS"
        return "LATE" if late and not self.watch.below else None
