"""A scenario's timeline (``[[event]]``, legal.md): what the rider does, and when.

An event fires once, at its sim time (``at_s``) or at the first period whose plant has
travelled ``at_m``, in the order written among those due together:

- ``stop_pedalling``: the rider stops pedalling (no crank torque; the crank stands on its
  freewheel, so the plant's cadence is 0); ``resume_pedalling``: pedals toward the
  scenario's target speed again, or toward its own ``target_speed_kmh`` (which then
  holds for later resumes too), seated again if they were walking;
- ``backpedal``: turns the crank backward (no drive; the crank sensor reads a negative
  torque, Cadence 0); a ``stop_pedalling`` or ``resume_pedalling`` ends it;
- ``walk``: gets off and walks beside the bike, pushing it (the plant's walking rider);
  ``ride``: gets back on, not pedalling until a ``resume_pedalling``;
- ``brake``: pulls the brake lever, a force at the wheel (``force_n``, default 100 N);
  on a bike with ``brake_cutoff_switches`` the lever's switch also says so in
  ``BENCH_HMI.BrakeLever``; ``release_brake`` lets go;
- ``hmi``: the rider's HMI changes (``BENCH_HMI``): any of ``assist_level`` (a name of
  :data:`hil.icdmap.ASSIST_LEVELS` or 0..4), ``system_enable``, ``walk_assist``,
  ``fault_ack``, ``brake_lever`` (0 or 1).

:func:`from_table` reads one ``[[event]]`` table (a :class:`~hil.errors.ScenarioError`
naming the key for anything wrong); :class:`Timeline` is what the transmitter asks once
per period what has changed, and it sets the plant's rider inputs
(:meth:`Timeline.drive`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from hil.errors import ScenarioError
from hil.hmi import HmiState
from hil.icdmap import ASSIST_LEVELS
from hil.trigger import start_s

if TYPE_CHECKING:
    from hil.pacers.base import PlantInputs

KINDS = ("stop_pedalling", "resume_pedalling", "backpedal", "walk", "ride", "brake",
         "release_brake", "hmi")
# the plant's rider modes (plant.rider's RIDE, BACKPEDAL, WALK: a test keeps them equal;
# hil does not import the plant's JAX modules to read a scenario)
RIDER_MODES = {"ride": 0.0, "backpedal": 1.0, "walk": 2.0}
DEFAULT_BRAKE_N = 100.0  # a firm pull: about 0.55 m/s^2 on the 180 kg bike
MAX_BRAKE_N = 1000.0
MAX_TARGET_KMH = 60.0  # a rider's cruising aim, as [rider] target_speed_kmh allows
HMI_FLAGS = ("system_enable", "walk_assist", "fault_ack", "brake_lever")


@dataclass(frozen=True)
class Event:
    """One ``[[event]]``: ``kind`` at ``at_s`` or ``at_m``; ``hmi``: the fields it sets."""

    kind: str
    at_s: float | None = None
    at_m: float | None = None
    hmi: Mapping[str, Any] = field(default_factory=dict)
    where: str = ""
    target_speed_kmh: float | None = None  # resume_pedalling toward this speed
    force_n: float | None = None  # brake: the lever's force at the wheel

    def record_detail(self) -> dict[str, Any]:
        """What its :class:`~hil.records.TimelineRecord` carries besides kind and time."""
        detail: dict[str, Any] = {"label": self.label(), "where": self.where}
        if self.hmi:
            detail["fields"] = dict(self.hmi)
        if self.target_speed_kmh is not None:
            detail["target_speed_kmh"] = self.target_speed_kmh
        if self.force_n is not None:
            detail["force_n"] = self.force_n
        return detail

    def label(self) -> str:
        start = f"{self.at_s:g} s" if self.at_s is not None else f"{self.at_m:g} m"
        what = ", ".join(f"{k} = {v}" for k, v in self.hmi.items())
        if self.target_speed_kmh is not None:
            what = f"toward {self.target_speed_kmh:g} km/h"
        if self.force_n is not None:
            what = f"{self.force_n:g} N" + (f", {what}" if what else "")
        return f"{self.kind}{f' ({what})' if what else ''} at {start}"


def _number(path: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or value < 0:
        raise ScenarioError(path, key, f"must be a number >= 0, got {value!r}")
    return float(value)


def from_table(path: str, where: str, entry: Any, duration_s: float, *,
               brake_cutoff_switches: bool = False) -> Event:
    """One ``[[event]]`` table (``where``: its key, ``event[i]``); with
    ``brake_cutoff_switches`` a brake lever's pull and release also set
    ``BENCH_HMI.BrakeLever``."""
    if not isinstance(entry, dict):
        raise ScenarioError(path, where, "must be a table")
    kind = entry.get("kind")
    if kind not in KINDS:
        raise ScenarioError(path, f"{where}.kind", f"one of {', '.join(KINDS)}, got {kind!r}")
    if ("at_s" in entry) == ("at_m" in entry):
        raise ScenarioError(path, where, "give the time as exactly one of at_s and at_m")
    at_s = _number(path, f"{where}.at_s", entry["at_s"]) if "at_s" in entry else None
    at_m = _number(path, f"{where}.at_m", entry["at_m"]) if "at_m" in entry else None
    if at_s is not None and at_s >= duration_s:
        raise ScenarioError(path, f"{where}.at_s", f"must be before the end of the run "
                            f"({duration_s:g} s)")
    rest = {k: v for k, v in entry.items() if k not in ("kind", "at_s", "at_m")}
    if kind == "resume_pedalling" and "target_speed_kmh" in rest:
        target = rest.pop("target_speed_kmh")
        if isinstance(target, bool) or not isinstance(target, int | float) \
                or not 0.0 < target <= MAX_TARGET_KMH:
            raise ScenarioError(path, f"{where}.target_speed_kmh", f"must be a speed in "
                                f"(0, {MAX_TARGET_KMH:g}] km/h, got {target!r}")
        if rest:
            raise ScenarioError(path, f"{where}.{sorted(rest)[0]}", "unknown key (valid "
                                "keys: kind, at_s, at_m, target_speed_kmh)")
        return Event(kind, at_s, at_m, {}, where, float(target))
    if kind in ("brake", "release_brake"):
        return _brake(path, where, kind, at_s, at_m, rest, brake_cutoff_switches)
    if kind != "hmi":
        if rest:
            raise ScenarioError(path, f"{where}.{sorted(rest)[0]}", f"{kind} takes no "
                                "field (valid keys: kind, at_s, at_m)")
        return Event(kind, at_s, at_m, {}, where)
    if not rest:
        raise ScenarioError(path, where, "an hmi event sets at least one of assist_level, "
                            + ", ".join(HMI_FLAGS))
    fields: dict[str, Any] = {}
    for key, value in rest.items():
        if key == "assist_level":
            if isinstance(value, int) and not isinstance(value, bool) \
                    and 0 <= value < len(ASSIST_LEVELS):
                value = ASSIST_LEVELS[value]
            if value not in ASSIST_LEVELS:
                raise ScenarioError(path, f"{where}.assist_level", f"one of "
                                    f"{', '.join(ASSIST_LEVELS)} (or 0..4), got {value!r}")
        elif key in HMI_FLAGS:
            if isinstance(value, bool) or value not in (0, 1):
                raise ScenarioError(path, f"{where}.{key}", f"must be 0 or 1, got {value!r}")
            value = int(value)
        else:
            raise ScenarioError(path, f"{where}.{key}", "unknown key (valid keys: kind, at_s, "
                                "at_m, assist_level, " + ", ".join(HMI_FLAGS) + ")")
        fields[key] = value
    return Event(kind, at_s, at_m, fields, where)


def _brake(path: str, where: str, kind: str, at_s: float | None, at_m: float | None,
           rest: dict[str, Any], switches: bool) -> Event:
    force = rest.pop("force_n", DEFAULT_BRAKE_N) if kind == "brake" else None
    if force is not None and (isinstance(force, bool) or not isinstance(force, int | float)
                              or not 0.0 < force <= MAX_BRAKE_N):
        raise ScenarioError(path, f"{where}.force_n", f"must be a force in (0, "
                            f"{MAX_BRAKE_N:g}] N, got {force!r}")
    if rest:
        valid = "kind, at_s, at_m" + (", force_n" if kind == "brake" else "")
        raise ScenarioError(path, f"{where}.{sorted(rest)[0]}", f"unknown key (valid keys: "
                            f"{valid})")
    lever = {"brake_lever": int(kind == "brake")} if switches else {}
    return Event(kind, at_s, at_m, lever, where,
                 force_n=float(force) if force is not None else None)


class Timeline:
    """The rider's state over a run: seated or walking, whether they pedal (toward which
    speed), the brake's force and what the HMI says."""

    def __init__(self, events: Sequence[Event], hmi: HmiState, *, pedalling: bool,
                 target_speed_mps: float = 0.0) -> None:
        self._pending = list(events)
        self.hmi = hmi
        self.pedalling = pedalling
        self.mode = "ride"  # a key of RIDER_MODES
        self.brake_force_n = 0.0
        self.target_speed_kmh: float | None = None  # None: the scenario's [rider] target
        self._scenario_target_mps = target_speed_mps

    def due(self, t_s: float, position_m: float) -> list[Event]:
        """Apply the events due at ``t_s`` with the plant at ``position_m``; those applied."""
        fired = [e for e in self._pending
                 if start_s(e.at_s, e.at_m, t_s, position_m) is not None]
        for e in fired:
            self._pending.remove(e)
            if e.kind in ("stop_pedalling", "backpedal", "walk"):
                self.pedalling = False
                self.mode = {"stop_pedalling": "ride"}.get(e.kind, e.kind)
            elif e.kind in ("resume_pedalling", "ride"):
                self.pedalling = e.kind == "resume_pedalling"
                self.mode = "ride"
                if e.target_speed_kmh is not None:
                    self.target_speed_kmh = e.target_speed_kmh
            elif e.kind in ("brake", "release_brake"):
                self.brake_force_n = e.force_n or 0.0
            if e.hmi:
                self.hmi = dataclasses.replace(self.hmi, **e.hmi)
        return fired

    def drive(self, inputs: PlantInputs) -> None:
        """Set the plant's rider inputs from the state: the target speed while pedalling
        (0 else), the rider's mode, the brake's force."""
        target = (self._scenario_target_mps if self.target_speed_kmh is None
                  else self.target_speed_kmh / 3.6)
        inputs.target_speed_mps = target if self.pedalling else 0.0
        inputs.rider_mode = RIDER_MODES[self.mode]
        inputs.brake_force_n = self.brake_force_n

    @property
    def pending(self) -> list[Event]:
        return list(self._pending)
