"""Scenario files: TOML, validated on load.

A scenario says what the plant does (route, rider, ambient, initial state),
how long the run lasts, which gates it must exercise, which gate thresholds
it overrides, its default time mode, any timed sensor-frame drop-outs, its
market ``profile`` and what the rider's HMI says (ICD 1.1, ``BENCH_HMI``).
Unknown keys, wrong types and out-of-range values are :class:`ScenarioError`
naming the key (``[rider.target_speed_kmh] must be in 0..60, got 80``).

Scenarios shipped in ``scenarios/`` are found by name (``reference_cycle``);
anything else is a path to a ``.toml`` file.

Example::

    name = "reference_cycle"
    duration_s = 60.0
    time_mode = "lockstep"
    required_gates = ["cutoff_command", "cutoff_torque", "current_cap"]

    [route]                      # grade[i] holds from position_m[i] to position_m[i+1]
    position_m = [0.0, 25.0, 90.0]
    grade = [0.0, 0.06, -0.03]

    [rider]
    target_speed_kmh = 22.0

    [ambient]
    temperature_c = 20.0

    [initial]
    soc_pct = 90.0

    [vehicle]
    payload_kg = 60.0            # the cargo (default 60 kg of the plant's 180 kg, plant.md)

    [gates.cutoff_command]
    latency_s = 0.030

    [[dropout]]
    message = "BENCH_Wheel"
    from_s = 20.0
    to_s = 20.5

    profile = "EU"               # EU (default), US1, US3, JP: the cutoff and legal thresholds
    brake_cutoff_switches = false  # every brake lever has a cut-off switch (legal.md)

    [hmi]                        # the rider's HMI at the start (these are the defaults)
    assist_level = "TOUR"        # OFF ECO TOUR SPORT TURBO, or 0..4
    system_enable = 1
    walk_assist = 0
    fault_ack = 0
    brake_lever = 0

    [[event]]                    # the rider's timeline (hil/timeline.py)
    kind = "stop_pedalling"      # stop_pedalling, resume_pedalling, backpedal, walk, ride,
                                 # brake (force_n), release_brake, hmi
    at_s = 30.0                  # or at_m (distance travelled)
    # an hmi event sets fields: fault_ack = 1, assist_level = "ECO", system_enable = 0 ...

    [[fault]]                    # the bench disturbs its own frames (docs/faults.md)
    kind = "crc"
    message = "BENCH_Motor"
    at_s = 30.0                  # or at_m = 150.0 (distance travelled)
    duration_s = 0.3

    [log]
    state_hz = 10.0              # plant state logged at 10 Hz (default: every period);
                                 # the frames are always logged complete
"""

from __future__ import annotations

import hashlib
import itertools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.errors import ScenarioError
from hil.hmi import HmiState
from hil.icdmap import ASSIST_LEVELS, PROFILES
from hil.inject.spec import FaultInjection, InjectionError, from_table
from hil.records import Injection
from hil.resources import scenario_dir
from hil.timeline import Event
from hil.timeline import from_table as event_from_table
from hil.units import ZERO_C_K

TIME_MODES = ("realtime", "scaled", "lockstep")
DEFAULT_PAYLOAD_KG = 60.0  # plant.md's cargo: 60 kg of the 180 kg total mass
MAX_PAYLOAD_KG = 150.0  # a loaded cargo bike


@dataclass(frozen=True)
class Rider:
    """The rider: pedals toward ``target_speed_kmh`` within a W'-balance budget."""

    target_speed_kmh: float = 22.0
    critical_power_w: float = 150.0
    w_prime_j: float = 12000.0
    enabled: bool = True


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (units in the names; temperatures converted to kelvin)."""

    name: str
    path: Path
    sha256: str
    text: str
    description: str
    duration_s: float
    time_mode: str
    time_scale: int
    route_position_m: tuple[float, ...]
    route_grade: tuple[float, ...]
    rider: Rider
    ambient_temp_k: float
    wind_mps: float
    initial_soc_pct: float
    initial_battery_temp_k: float
    initial_winding_temp_k: float
    initial_case_temp_k: float
    initial_speed_kmh: float
    required_gates: tuple[str, ...]
    thresholds: dict[str, dict[str, float]] = field(default_factory=dict)
    dropouts: tuple[Injection, ...] = ()
    profile: str = "EU"  # the market (legal.md), sent in the HMI frame
    brake_cutoff_switches: bool = False  # legal.md: run-on 5 m, brake_cutoff judged
    hmi: HmiState = field(default_factory=HmiState)  # the rider's HMI at the start
    log_state_hz: float | None = None  # [log] state_hz: plant state logged at this rate
    faults: tuple[FaultInjection, ...] = ()  # [[fault]]: the bench's frames disturbed
    events: tuple[Event, ...] = ()  # [[event]]: the rider's timeline (hil.timeline)
    payload_kg: float = DEFAULT_PAYLOAD_KG  # [vehicle] payload_kg: the cargo on the bike


def resolve(name_or_path: str) -> Path:
    """A shipped scenario by name, or a path to a TOML file."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or candidate.exists():
        if not candidate.is_file():
            raise ScenarioError(str(candidate), "file", "no such scenario file")
        return candidate
    shipped = scenario_dir() / f"{name_or_path}.toml"
    if shipped.is_file():
        return shipped
    names = ", ".join(shipped_names()) or "(none)"
    raise ScenarioError(name_or_path, "name", f"unknown scenario; shipped ones are: {names}")


def shipped_names() -> list[str]:
    return sorted(p.stem for p in scenario_dir().glob("*.toml"))


class _Table:
    """Typed access to one TOML table that remembers which keys were read."""

    def __init__(self, path: str, prefix: str, data: Any) -> None:
        if not isinstance(data, dict):
            raise ScenarioError(path, prefix, f"must be a table, got {type(data).__name__}")
        self.path, self.prefix, self.data = path, prefix, data
        self.seen: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def get(self, name: str, kind: type, default: Any = None, *, lo: float | None = None,
            hi: float | None = None) -> Any:
        self.seen.add(name)
        if name not in self.data:
            if default is None:
                raise ScenarioError(self.path, self.key(name), "is required")
            return default
        value = self.data[name]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if kind is int and isinstance(value, bool):
            raise ScenarioError(self.path, self.key(name), f"must be an integer, got {value!r}")
        if not isinstance(value, kind):
            raise ScenarioError(self.path, self.key(name),
                                f"must be {kind.__name__}, got {type(value).__name__} {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise ScenarioError(self.path, self.key(name), f"must be finite, got {value!r}")
        if isinstance(value, int | float) and (
                (lo is not None and value < lo) or (hi is not None and value > hi)):
            raise ScenarioError(self.path, self.key(name), f"must be in {lo}..{hi}, got {value!r}")
        return value

    def sub(self, name: str) -> _Table:
        self.seen.add(name)
        return _Table(self.path, self.key(name), self.data.get(name, {}))

    def float_list(self, name: str, *, lo: float, hi: float) -> tuple[float, ...]:
        self.seen.add(name)
        if name not in self.data:
            raise ScenarioError(self.path, self.key(name), "is required")
        values = self.data[name]
        if not isinstance(values, list) or not values:
            raise ScenarioError(self.path, self.key(name), "must be a non-empty list of numbers")
        out = []
        for i, v in enumerate(values):
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ScenarioError(self.path, f"{self.key(name)}[{i}]",
                                    f"must be a number, got {v!r}")
            if not lo <= float(v) <= hi:
                raise ScenarioError(self.path, f"{self.key(name)}[{i}]",
                                    f"must be in {lo}..{hi}, got {v!r}")
            out.append(float(v))
        return tuple(out)

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.seen)
        if unknown:
            valid = ", ".join(sorted(self.seen))
            raise ScenarioError(self.path, self.key(unknown[0]),
                                f"unknown key (valid keys here: {valid})")


def load(name_or_path: str, *, known_gates: dict[str, dict[str, float]] | None = None,
         droppable: tuple[str, ...] | None = None) -> Scenario:
    """Load and validate a scenario.

    ``known_gates`` maps each gate name to its default thresholds; when given,
    ``required_gates`` and ``[gates.*]`` overrides are checked against it.
    ``droppable``: the sensor messages a ``[[dropout]]`` may name (the binding's;
    default: the bench's own ICD's).
    """
    if droppable is None:
        from hil.binding import default

        droppable = tuple(m.name for m in default().icd.sensors)
    path = resolve(name_or_path)
    raw_bytes = path.read_bytes()
    spath = str(path)
    try:
        text = raw_bytes.decode("utf-8")
        data = tomllib.loads(text)
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError(spath, "file", f"is not valid TOML: {exc}") from exc

    top = _Table(spath, "", data)
    name = top.get("name", str, path.stem)
    description = top.get("description", str, "")
    duration_s = top.get("duration_s", float, lo=0.01, hi=86400.0)
    time_mode = top.get("time_mode", str, "lockstep")
    if time_mode not in TIME_MODES:
        raise ScenarioError(spath, "time_mode", f"must be one of {', '.join(TIME_MODES)}")
    time_scale = top.get("time_scale", int, 1, lo=1, hi=15)

    route = top.sub("route")
    position_m = route.float_list("position_m", lo=0.0, hi=1e6)
    grade = route.float_list("grade", lo=-0.3, hi=0.3)
    route.done()
    if len(position_m) != len(grade):
        raise ScenarioError(spath, "route", f"position_m has {len(position_m)} entries "
                                            f"but grade has {len(grade)}")
    if position_m[0] != 0.0 or any(b <= a for a, b in itertools.pairwise(position_m)):
        raise ScenarioError(spath, "route.position_m", "must start at 0 and strictly increase")

    rider_t = top.sub("rider")
    rider = Rider(
        target_speed_kmh=rider_t.get("target_speed_kmh", float, 22.0, lo=0.0, hi=60.0),
        critical_power_w=rider_t.get("critical_power_w", float, 150.0, lo=0.0, hi=600.0),
        w_prime_j=rider_t.get("w_prime_j", float, 12000.0, lo=0.0, hi=60000.0),
        enabled=rider_t.get("enabled", bool, True),
    )
    rider_t.done()

    amb = top.sub("ambient")
    ambient_c = amb.get("temperature_c", float, 20.0, lo=-30.0, hi=50.0)
    wind_mps = amb.get("wind_mps", float, 0.0, lo=-20.0, hi=20.0)
    amb.done()

    vehicle = top.sub("vehicle")
    payload_kg = vehicle.get("payload_kg", float, DEFAULT_PAYLOAD_KG, lo=0.0, hi=MAX_PAYLOAD_KG)
    vehicle.done()

    init = top.sub("initial")
    soc_pct = init.get("soc_pct", float, 90.0, lo=0.0, hi=100.0)
    battery_c = init.get("battery_temp_c", float, ambient_c, lo=-30.0, hi=60.0)
    motor_c = init.get("motor_temp_c", float, ambient_c, lo=-30.0, hi=120.0)
    winding_c = init.get("winding_temp_c", float, motor_c, lo=-30.0, hi=150.0)
    case_c = init.get("case_temp_c", float, motor_c, lo=-30.0, hi=120.0)
    speed_kmh = init.get("speed_kmh", float, 0.0, lo=0.0, hi=60.0)
    init.done()

    top.seen.add("required_gates")
    req = data.get("required_gates", [])
    if not isinstance(req, list) or not all(isinstance(g, str) for g in req):
        raise ScenarioError(spath, "required_gates", "must be a list of gate names")
    if known_gates is not None:
        for g in req:
            if g not in known_gates:
                raise ScenarioError(spath, "required_gates",
                                    f"unknown gate {g!r}; valid: {', '.join(sorted(known_gates))}")

    gates_t = top.sub("gates")
    thresholds: dict[str, dict[str, float]] = {}
    for gate_name in list(gates_t.data):
        if known_gates is not None and gate_name not in known_gates:
            raise ScenarioError(spath, f"gates.{gate_name}",
                                f"unknown gate; valid: {', '.join(sorted(known_gates))}")
        gt = gates_t.sub(gate_name)
        overrides: dict[str, float] = {}
        for key in list(gt.data):
            if known_gates is not None and key not in known_gates[gate_name]:
                valid = ", ".join(sorted(known_gates[gate_name])) or "(none)"
                raise ScenarioError(spath, f"gates.{gate_name}.{key}",
                                    f"unknown threshold; valid: {valid}")
            overrides[key] = gt.get(key, float, lo=-1e9, hi=1e9)
        thresholds[gate_name] = overrides
    gates_t.done()

    top.seen.add("dropout")
    dropouts = []
    raw_drop = data.get("dropout", [])
    if not isinstance(raw_drop, list):
        raise ScenarioError(spath, "dropout", "must be an array of tables ([[dropout]])")
    for i, entry in enumerate(raw_drop):
        dt = _Table(spath, f"dropout[{i}]", entry)
        message = dt.get("message", str)
        if message not in droppable:
            raise ScenarioError(spath, f"dropout[{i}].message",
                                f"must be one of {', '.join(droppable)} (the bound sensor "
                                f"messages), got {message!r}")
        from_s = dt.get("from_s", float, lo=0.0, hi=duration_s)
        to_s = dt.get("to_s", float, lo=0.0, hi=duration_s)
        if to_s <= from_s:
            raise ScenarioError(spath, f"dropout[{i}].to_s", f"must be after from_s ({from_s})")
        dt.done()
        dropouts.append(Injection(message=message, from_s=from_s, to_s=to_s))

    top.seen.add("fault")
    raw_faults = data.get("fault", [])
    if not isinstance(raw_faults, list):
        raise ScenarioError(spath, "fault", "must be an array of tables ([[fault]])")
    faults = []
    for i, entry in enumerate(raw_faults):
        try:
            fault = from_table(entry, f"fault[{i}]")
        except InjectionError as exc:
            raise ScenarioError(spath, exc.key, exc.problem) from None
        if fault.at_s is not None and fault.at_s >= duration_s:
            raise ScenarioError(spath, f"fault[{i}].at_s", f"must be before the end of the "
                                f"run ({duration_s:g} s)")
        faults.append(fault)

    top.seen.add("event")
    raw_events = data.get("event", [])
    if not isinstance(raw_events, list):
        raise ScenarioError(spath, "event", "must be an array of tables ([[event]])")
    switches = top.get("brake_cutoff_switches", bool, False)
    events = tuple(event_from_table(spath, f"event[{i}]", e, duration_s,
                                    brake_cutoff_switches=switches)
                   for i, e in enumerate(raw_events))

    profile = top.get("profile", str, "EU")
    if profile not in PROFILES:
        raise ScenarioError(spath, "profile", f"must be one of {', '.join(PROFILES)}, "
                                              f"got {profile!r}")
    hmi = _hmi(top.sub("hmi"), profile)
    log_t = top.sub("log")
    state_hz = log_t.get("state_hz", float, math.inf, lo=1e-3, hi=1e6)
    log_t.done()
    top.done()

    return Scenario(
        name=name, path=path, sha256=hashlib.sha256(raw_bytes).hexdigest(), text=text,
        description=description, duration_s=duration_s, time_mode=time_mode,
        time_scale=time_scale, route_position_m=position_m, route_grade=grade, rider=rider,
        ambient_temp_k=ambient_c + ZERO_C_K, wind_mps=wind_mps, initial_soc_pct=soc_pct,
        initial_battery_temp_k=battery_c + ZERO_C_K, initial_winding_temp_k=winding_c + ZERO_C_K,
        initial_case_temp_k=case_c + ZERO_C_K, initial_speed_kmh=speed_kmh,
        required_gates=tuple(req), thresholds=thresholds, dropouts=tuple(dropouts),
        profile=profile, hmi=hmi, brake_cutoff_switches=switches,
        log_state_hz=None if math.isinf(state_hz) else state_hz,
        faults=tuple(faults), events=events, payload_kg=payload_kg,
    )


def _hmi(table: _Table, profile: str) -> HmiState:
    """The ``[hmi]`` table: the rider's HMI at the start (ICD 1.1 defaults)."""
    level: Any = table.data.get("assist_level", "TOUR")
    table.seen.add("assist_level")
    if isinstance(level, int) and not isinstance(level, bool) and 0 <= level < len(ASSIST_LEVELS):
        level = ASSIST_LEVELS[level]
    if level not in ASSIST_LEVELS:
        raise ScenarioError(table.path, table.key("assist_level"),
                            f"must be one of {', '.join(ASSIST_LEVELS)} (or 0..4), "
                            f"got {level!r}")
    flags = {name: table.get(name, int, default, lo=0, hi=1) for name, default in
             (("system_enable", 1), ("walk_assist", 0), ("fault_ack", 0), ("brake_lever", 0))}
    table.done()
    return HmiState(assist_level=level, profile=profile, **flags)
