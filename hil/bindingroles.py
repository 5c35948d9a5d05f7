"""The controller's side, the clock and the HMI of a binding: ``[command]``, ``[status]``,
``[clock]``, ``[hmi]``.

Each entry names a signal for one quantity the bench reads or writes; an enum's states
take their raw values from the DBC's value table (``values`` renames a state the DBC
spells otherwise); a quantity with a unit gets the conversion from the bench's unit.
``docs/binding.md`` is the reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cantools.database.can import Database

from hil.bindingcheck import BindingError, check_unit, resolve_ref, text_of
from hil.icdmap import (
    ASSIST_LEVELS,
    ASSIST_STATES,
    FAULT_CODES,
    FAULT_CODES_1_1,
    PROFILES,
    RUN_STATES,
    TIME_MODES,
)
from hil.units import conversion


@dataclass(frozen=True)
class Role:
    """A controller or clock quantity a binding may map: its unit, or its states (an enum)."""

    unit: str | None  # the bench's unit for it; None: an enum with ``states``
    states: tuple[str, ...] = ()
    required: bool = True
    optional_states: tuple[str, ...] = ()  # an enum's states bound only where the DBC has them


COMMAND_ROLES: dict[str, Role] = {
    "assist_state": Role(None, ASSIST_STATES),
    "current_request": Role("A", required=False),  # one of current_request, torque_request
    "torque_request": Role("Nm", required=False),
    "clock_echo": Role("count", required=False),  # the clock's counter echoed back
    "assist_torque": Role("Nm", required=False),  # informational
    "derate_factor": Role("1", required=False),  # informational
}


STATUS_ROLES: dict[str, Role] = {
    "fault_code": Role(None, FAULT_CODES, optional_states=FAULT_CODES_1_1),
    "firmware_version": Role("count", required=False),
    "speed_estimate": Role("km/h", required=False),
}


CLOCK_ROLES: dict[str, Role] = {
    "run_state": Role(None, RUN_STATES),
    "sim_time": Role("ms"),
    "time_mode": Role(None, TIME_MODES),
    "time_scale": Role("count", required=False),
}


HMI_ROLES: dict[str, Role] = {
    "assist_level": Role(None, ASSIST_LEVELS),
    "system_enable": Role("count"),
    "walk_assist": Role("count", required=False),
    "fault_ack": Role("count", required=False),
    "brake_lever": Role("count", required=False),
    "profile": Role(None, PROFILES, required=False),
}
"""ICD 1.1's rider commands, sent by the bench in its HMI frame (``BENCH_HMI``)."""


@dataclass(frozen=True)
class FieldBinding:
    """One ``[command]``/``[status]``/``[clock]`` entry: signal value = value * scale + offset.

    ``values`` (enums): state name -> raw value, from the DBC's value table.
    """

    role: str
    message: str
    signal: str
    unit: str | None
    scale: float = 1.0
    offset: float = 0.0
    values: dict[str, int] | None = None

    def to_signal(self, value: float) -> float:
        return value * self.scale + self.offset

    def from_signal(self, value: float) -> float:
        return (value - self.offset) / self.scale


FIELD_KEYS = {"signal", "unit", "values", "nm_per_a"}


def fields(file: Path, db: Database, sender: str, table: str, entries: dict[str, Any],
            roles: dict[str, Role]) -> dict[str, FieldBinding]:
    out: dict[str, FieldBinding] = {}
    for role, entry in entries.items():
        key = f"{table}.{role}"
        spec = roles.get(role)
        if spec is None:
            raise BindingError(file, key, f"not a [{table}] quantity; it has {', '.join(roles)}")
        if isinstance(entry, str):
            entry = {"signal": entry}
        if not isinstance(entry, dict) or "signal" not in entry or set(entry) - FIELD_KEYS:
            raise BindingError(file, key, 'must be "Message.Signal" or { signal = '
                               f'"Message.Signal", ... }} with keys {sorted(FIELD_KEYS)}, '
                               f"got {entry!r}")
        ref = text_of(file, entry, f"{key}.signal", "signal")
        message, signal = resolve_ref(file, db, f"{key}.signal", ref, sender)
        if spec.unit is None:
            out[role] = FieldBinding(role, message.name, signal.name, None,
                                     values=states(file, key, signal, spec, entry))
            continue
        unit = check_unit(file, key, ref, signal, role, spec.unit, entry.get("unit", spec.unit))
        scale, offset = conversion(spec.unit, unit)
        out[role] = FieldBinding(role, message.name, signal.name, unit, scale, offset)
    for role, spec in roles.items():
        if spec.required and role not in out:
            raise BindingError(file, f"{table}.{role}", "missing; the bench needs it")
    messages = {f.message for f in out.values()}
    if len(messages) > 1:
        raise BindingError(file, table, f"its signals are in {len(messages)} messages "
                           f"({', '.join(sorted(messages))}); they must share one")
    return out


def states(file: Path, key: str, signal: Any, spec: Role, entry: dict[str, Any]
            ) -> dict[str, int]:
    """State name -> raw value, from the signal's DBC value table (``values`` renames)."""
    choices = {str(name): int(raw) for raw, name in (signal.choices or {}).items()}
    if not choices:
        raise BindingError(file, f"{key}.signal", f"{signal.name} has no value table in the "
                           f"DBC (VAL_); the bench needs its {', '.join(spec.states)}")
    renames = entry.get("values", {})
    if not isinstance(renames, dict) or not all(isinstance(v, str) for v in renames.values()):
        raise BindingError(file, f"{key}.values", 'must be { STATE = "DBC value name", ... }')
    for state in renames:
        if state not in spec.states + spec.optional_states:
            raise BindingError(file, f"{key}.values.{state}", "not a state the bench knows; "
                               f"it knows {', '.join(spec.states + spec.optional_states)}")
    out = {}
    for state in spec.states:
        name = renames.get(state, state)
        if name not in choices:
            raise BindingError(file, f"{key}.values.{state}", f"{signal.name} has no value "
                               f"named {name!r} (its value table: {', '.join(choices)})")
        out[state] = choices[name]
    for state in spec.optional_states:
        name = renames.get(state, state)
        if name in choices:
            out[state] = choices[name]
        elif state in renames:
            raise BindingError(file, f"{key}.values.{state}", f"{signal.name} has no value "
                               f"named {name!r} (its value table: {', '.join(choices)})")
    return out


def request(file: Path, entries: dict[str, Any], command: dict[str, FieldBinding]
             ) -> float | None:
    """The torque per ampere of a torque request (None for a current request)."""
    has_current, has_torque = "current_request" in command, "torque_request" in command
    if has_current == has_torque:
        raise BindingError(file, "command", "needs exactly one of current_request (A) and "
                           "torque_request (Nm, with nm_per_a)")
    for role, entry in entries.items():
        if isinstance(entry, dict) and "nm_per_a" in entry and role != "torque_request":
            raise BindingError(file, f"command.{role}.nm_per_a", "only torque_request has one")
    if has_current:
        return None
    value = entries["torque_request"].get("nm_per_a") \
        if isinstance(entries["torque_request"], dict) else None
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise BindingError(file, "command.torque_request.nm_per_a", "must be a number > 0: "
                           f"the motor-shaft torque per ampere of q-axis current, got {value!r}")
    return float(value)

