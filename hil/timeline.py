"""A scenario's timeline (``[[event]]``, legal.md): what the rider does, and when.

An event fires once, at its sim time (``at_s``) or at the first period whose plant has
travelled ``at_m``, in the order written among those due together:

- ``stop_pedalling``: the rider stops pedalling (no crank torque; the crank stands on its
  freewheel, so the plant's cadence is 0); ``resume_pedalling``: pedals toward the
  scenario's target speed again, or toward its own ``target_speed_kmh`` (which then
  holds for later resumes too);
- ``hmi``: the rider's HMI changes (``BENCH_HMI``): any of ``assist_level`` (a name of
  :data:`hil.icdmap.ASSIST_LEVELS` or 0..4), ``system_enable``, ``walk_assist``,
  ``fault_ack``, ``brake_lever`` (0 or 1).

``backpedal``, ``walk``, ``ride``, ``brake`` and ``release_brake`` need rider and brake
states the plant does not have yet: asking for them says so.

:func:`from_table` reads one ``[[event]]`` table (a :class:`~hil.errors.ScenarioError`
naming the key for anything wrong); :class:`Timeline` is what the executive asks once per
period what has changed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from hil.errors import ScenarioError
from hil.hmi import HmiState
from hil.icdmap import ASSIST_LEVELS
from hil.trigger import start_s

KINDS = ("stop_pedalling", "resume_pedalling", "hmi")
NOT_BUILT = ("backpedal", "walk", "ride", "brake", "release_brake")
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

    def record_detail(self) -> dict[str, Any]:
        """What its :class:`~hil.records.TimelineRecord` carries besides kind and time."""
        detail: dict[str, Any] = {"label": self.label(), "where": self.where}
        if self.hmi:
            detail["fields"] = dict(self.hmi)
        if self.target_speed_kmh is not None:
            detail["target_speed_kmh"] = self.target_speed_kmh
        return detail

    def label(self) -> str:
        start = f"{self.at_s:g} s" if self.at_s is not None else f"{self.at_m:g} m"
        what = ", ".join(f"{k} = {v}" for k, v in self.hmi.items())
        if self.target_speed_kmh is not None:
            what = f"toward {self.target_speed_kmh:g} km/h"
        return f"{self.kind}{f' ({what})' if what else ''} at {start}"


def _number(path: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or value < 0:
        raise ScenarioError(path, key, f"must be a number >= 0, got {value!r}")
    return float(value)


def from_table(path: str, where: str, entry: Any, duration_s: float) -> Event:
    """One ``[[event]]`` table (``where``: its key, ``event[i]``)."""
    if not isinstance(entry, dict):
        raise ScenarioError(path, where, "must be a table")
    kind = entry.get("kind")
    if kind in NOT_BUILT:
        raise ScenarioError(path, f"{where}.kind", f"{kind} needs rider and brake states "
                            f"the plant does not have yet; built: {', '.join(KINDS)}")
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


class Timeline:
    """The rider's state over a run: whether they pedal, and what the HMI says."""

    def __init__(self, events: Sequence[Event], hmi: HmiState, *, pedalling: bool) -> None:
        self._pending = list(events)
        self.hmi = hmi
        self.pedalling = pedalling
        self.target_speed_kmh: float | None = None  # None: the scenario's [rider] target

    def due(self, t_s: float, position_m: float) -> list[Event]:
        """Apply the events due at ``t_s`` with the plant at ``position_m``; those applied."""
        fired = [e for e in self._pending
                 if start_s(e.at_s, e.at_m, t_s, position_m) is not None]
        for e in fired:
            self._pending.remove(e)
            if e.kind == "stop_pedalling":
                self.pedalling = False
            elif e.kind == "resume_pedalling":
                self.pedalling = True
                if e.target_speed_kmh is not None:
                    self.target_speed_kmh = e.target_speed_kmh
            else:
                self.hmi = dataclasses.replace(self.hmi, **e.hmi)
        return fired

    @property
    def pending(self) -> list[Event]:
        return list(self._pending)
