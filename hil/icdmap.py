"""The ICD as the gates, the report and the executive see it: messages by role, signals by meaning.

An :class:`IcdMap` is what a binding (:mod:`hil.binding`) resolves to: which message
is the controller's command, its status, the bench's clock and its sensor frames
(name, frame ID, 29-bit or not, cycle), which signal carries the assist state, the
current request (and the factor from its unit to A), the clock echo, the fault code
and the firmware version, and the raw value of every enum state the bench must
recognise, taken from the DBC's value tables. It holds plain values only, so it
travels in the run's :class:`~hil.records.RunInfo` into the MCAP, and ``hil check``
judges a run with the very map the bench ran with.

Canonical codes: the gates speak of assist states by the codes below
(:data:`ASSIST_STATES`); :meth:`IcdMap.command_values` turns a command's raw
AssistState into one (unknown raw values become -1).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

ASSIST_STATES = ("INIT", "ENABLED", "CUTOFF", "DERATE", "FAULT")
"""The assist states a controller must be able to say, by canonical code (their index)."""
RUN_STATES = ("IDLE", "RUNNING", "PAUSED", "STOPPED")
TIME_MODES = ("REALTIME", "SCALED", "LOCKSTEP")
FAULT_CODES = ("NONE", "SENSOR_TIMEOUT", "E2E_ERROR", "OVERTEMP", "UNDERVOLTAGE", "INTERNAL")
"""The fault codes of ICD 1.0: a binding's fault code must have them all."""
FAULT_CODES_1_1 = ("HMI_TIMEOUT", "SPEED_PLAUSIBILITY", "TORQUE_PLAUSIBILITY", "SIGNAL_INVALID")
"""Added by ICD 1.1: bound where the DBC's value table has them (a 1.0 DBC has not)."""
ASSIST_LEVELS = ("OFF", "ECO", "TOUR", "SPORT", "TURBO")
"""The rider's assist levels on the HMI (ICD 1.1 ``BENCH_HMI.AssistLevel``)."""
PROFILES = ("EU", "US1", "US3", "JP")
"""The market profiles (``legal.md``; ICD 1.1 ``BENCH_HMI.Profile``)."""

# decode errors that make a frame's signal values untrustworthy
VALUE_ERRORS = frozenset({"BAD_CRC", "WRONG_DLC", "OUT_OF_RANGE", "ERROR_FRAME", "REMOTE_FRAME",
                          "EXTENDED_ID", "UNKNOWN_ID"})

COMMAND, STATUS, CLOCK, HMI = "command", "status", "clock", "hmi"
SENSORS = "sensors"  # every bench message except the clock (the HMI's included)
SUPERVISED = "supervised"  # bench sensor messages sent every control period
PERIODIC = "periodic"  # every bench message sent every control period (the clock included)


@dataclass(frozen=True, slots=True)
class BoundMessage:
    name: str
    frame_id: int
    extended: bool
    cycle_ms: int

    @property
    def label(self) -> str:
        """``0x110`` or ``0x18FF1001``: 3 hex digits for 11 bits, 8 for 29 (as candump)."""
        return f"0x{self.frame_id:08X}" if self.extended else f"0x{self.frame_id:03X}"


@dataclass(frozen=True)
class IcdMap:
    """Messages by role and signals by meaning (see the module docstring)."""

    command: BoundMessage
    status: BoundMessage
    clock: BoundMessage | None
    sensors: tuple[BoundMessage, ...]  # the bench's messages other than the clock, ID order
    assist_state_signal: str
    assist_raw: dict[str, int]  # canonical state name -> raw value on the wire
    current_signal: str  # the command's current (or torque) request
    current_to_a: float  # its value times this is the q-axis current in A
    clock_echo_signal: str | None
    fault_code_signal: str | None
    firmware_version_signal: str | None
    clock_counter_signal: str | None = None
    run_state_signal: str | None = None
    run_state_raw: dict[str, int] = field(default_factory=dict)
    hmi: BoundMessage | None = None  # the rider's HMI frame (ICD 1.1), None: not bound
    # FaultCode name (FAULT_CODES, FAULT_CODES_1_1) -> raw value; empty: a run recorded before
    # it was kept (then the raw value is the name's index, as in the bench's own ICD)
    fault_code_raw: dict[str, int] = field(default_factory=dict)
    # the bound sensors: plant quantity -> "Message.Signal" (empty: a run recorded before)
    sensor_signals: dict[str, str] = field(default_factory=dict)
    sensor_units: dict[str, str] = field(default_factory=dict)  # plant quantity -> its unit
    fault_ack_signal: str | None = None  # the HMI frame's FaultAck (ICD 1.1), None: not bound
    _assist_code: dict[int, int] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        codes = {raw: ASSIST_STATES.index(name) for name, raw in self.assist_raw.items()}
        object.__setattr__(self, "_assist_code", codes)

    # ------------------------------------------------------------------ roles
    @property
    def control_period_s(self) -> float:
        """One controller step: the command's cycle."""
        return self.command.cycle_ms / 1000.0

    def messages(self, role: str) -> tuple[BoundMessage, ...]:
        """The messages of a role (:data:`COMMAND`, :data:`SENSORS`, ...)."""
        if role == COMMAND:
            return (self.command,)
        if role == STATUS:
            return (self.status,)
        if role == CLOCK:
            return (self.clock,) if self.clock is not None else ()
        if role == HMI:
            return (self.hmi,) if self.hmi is not None else ()
        period_ms = self.command.cycle_ms
        if role == SENSORS:
            return self.sensors
        if role == SUPERVISED:
            return tuple(m for m in self.sensors if m.cycle_ms == period_ms and m != self.hmi)
        if role == PERIODIC:
            return self.messages(SUPERVISED) + (
                (self.clock,) if self.clock is not None and self.clock.cycle_ms == period_ms
                else ())
        raise KeyError(f"no ICD role {role!r}")

    # ---------------------------------------------------------------- signals
    def assist_code(self, raw: float) -> int:
        """The canonical code (index in :data:`ASSIST_STATES`) of a raw AssistState; -1: none."""
        return self._assist_code.get(int(raw), -1)

    def command_values(self, signals: Mapping[str, float] | None, errors: tuple[str, ...]
                       ) -> tuple[int, float] | None:
        """(canonical AssistState, current request in A) of a trustworthy command, else None."""
        if signals is None or any(e in VALUE_ERRORS for e in errors):
            return None
        raw = signals.get(self.assist_state_signal)
        request = signals.get(self.current_signal)
        return (self.assist_code(raw) if raw is not None else -1,
                float(request) * self.current_to_a if request is not None else math.nan)

    def fault_code_value(self, name: str) -> int:
        """The raw FaultCode of a fault code name (KeyError for a name the binding lacks)."""
        if self.fault_code_raw:
            return self.fault_code_raw[name]
        return (FAULT_CODES + FAULT_CODES_1_1).index(name)

    def current_a(self, signals: Mapping[str, float]) -> float:
        """The current a command asks for, in A (KeyError when the signal is missing)."""
        return float(signals[self.current_signal]) * self.current_to_a

    # ------------------------------------------------------------------- JSON
    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("_assist_code")
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> IcdMap:
        d = dict(d)
        d.pop("_assist_code", None)
        for key in ("command", "status"):
            d[key] = BoundMessage(**d[key])
        d["clock"] = BoundMessage(**d["clock"]) if d.get("clock") else None
        d["hmi"] = BoundMessage(**d["hmi"]) if d.get("hmi") else None  # runs before ICD 1.1
        d["sensors"] = tuple(BoundMessage(**m) for m in d["sensors"])
        return cls(**d)
