"""An ICD binding: which signal of a DBC carries which plant quantity, in which unit.

A binding is a TOML file next to its DBC (``docs/binding.md`` is the reference; the
bench ships ``dbc/ebike.binding.toml`` for its own ICD). It says which node of the DBC
is the bench and which the controller, and for each plant quantity the bench sends
(``[sensors]``) the ``Message.Signal`` that carries it and the unit that signal is in;
the bench converts from the plant's units (the suffixes of its output names) and
clamps to the signal's DBC range.

:func:`load` checks the whole file against its DBC and raises :class:`BindingError`
(a ``ConfigError``: exit 3) naming the key and the message or signal it could not
find. ``[command]`` and ``[status]`` bind what the controller sends (the assist state
with its value names from the DBC's value table, the current request in A or a torque
request in Nm with its ``nm_per_a``, the clock echo, the fault code, the firmware
version), ``[clock]`` the bench's clock frame (without one a controller runs REALTIME
only), and ``[e2e.<Message>]`` a message's E2E protection where the DBC does not say it
(:mod:`hil.protection`). The result is resolved once into an :class:`~hil.icdmap.IcdMap`
(what the gates, the report and the executive read, stored in the run's MCAP) and the
:class:`~hil.protection.Protection` of every message (what the codec applies).
``hil run --binding`` and ``hil-controller --binding`` use it.
"""

from __future__ import annotations

import functools
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cantools
from cantools.database.can import Database

from hil.errors import ConfigError, DbcError
from hil.icdmap import ASSIST_STATES, FAULT_CODES, RUN_STATES, TIME_MODES, BoundMessage, IcdMap
from hil.protection import (
    PROFILES,
    Protection,
    autosar_p1,
    autosar_p2,
    crc8_sae_j1850,
    data_id_attribute,
)
from hil.protection import from_dbc as protection_from_dbc
from hil.resources import shipped_dir
from hil.units import UNITS, canonical, conversion

CYCLE_TIME_ATTRIBUTE = "GenMsgCycleTime"

FORMAT_VERSION = 1
DEFAULT_BINDING_NAME = "ebike.binding.toml"


class BindingError(ConfigError):
    """A binding file that does not fit its DBC (or is not a binding at all)."""

    def __init__(self, path: Path | str, key: str, problem: str) -> None:
        super().__init__(f"binding {path}: {key}: {problem}")
        self.path = str(path)
        self.key = key
        self.problem = problem


@dataclass(frozen=True)
class Quantity:
    """A plant quantity the bench can send: its output column and that column's unit."""

    column: str
    unit: str
    wraps: bool = False  # a counter: sent modulo the signal's range, not clamped


SENSOR_QUANTITIES: dict[str, Quantity] = {
    "wheel_speed": Quantity("wheel_speed_kmh", "km/h"),
    "wheel_pulse_count": Quantity("wheel_pulse_count", "count", wraps=True),
    "pedal_torque": Quantity("pedal_torque_nm", "Nm"),
    "cadence": Quantity("cadence_rpm", "rpm"),
    "motor_speed": Quantity("motor_speed_rpm", "rpm"),
    "iq_measured": Quantity("iq_a", "A"),
    "case_temp": Quantity("case_temp_k", "K"),
    "pack_voltage": Quantity("pack_voltage_v", "V"),
    "pack_current": Quantity("pack_current_a", "A"),
    "soc": Quantity("soc_pct", "%"),
    "pack_temp": Quantity("pack_temp_k", "K"),
}
"""The ``[sensors]`` keys a binding may use (plant.md's sensed outputs)."""


@dataclass(frozen=True)
class SensorBinding:
    """One ``[sensors]`` entry, resolved: signal value = plant value * scale + offset."""

    quantity: str
    message: str
    signal: str
    unit: str
    column: str
    scale: float
    offset: float
    wraps: bool


@dataclass(frozen=True)
class Role:
    """A controller or clock quantity a binding may map: its unit, or its states (an enum)."""

    unit: str | None  # the bench's unit for it; None: an enum with ``states``
    states: tuple[str, ...] = ()
    required: bool = True


COMMAND_ROLES: dict[str, Role] = {
    "assist_state": Role(None, ASSIST_STATES),
    "current_request": Role("A", required=False),  # one of current_request, torque_request
    "torque_request": Role("Nm", required=False),
    "clock_echo": Role("count", required=False),  # the clock's counter echoed back
    "assist_torque": Role("Nm", required=False),  # informational
    "derate_factor": Role("1", required=False),  # informational
}
STATUS_ROLES: dict[str, Role] = {
    "fault_code": Role(None, FAULT_CODES),
    "firmware_version": Role("count", required=False),
    "speed_estimate": Role("km/h", required=False),
}
CLOCK_ROLES: dict[str, Role] = {
    "run_state": Role(None, RUN_STATES),
    "sim_time": Role("ms"),
    "time_mode": Role(None, TIME_MODES),
    "time_scale": Role("count", required=False),
}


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


@dataclass(frozen=True)
class Binding:
    path: Path
    dbc_path: Path
    bench_node: str
    controller_node: str
    sensors: tuple[SensorBinding, ...]
    command: dict[str, FieldBinding]
    status: dict[str, FieldBinding]
    clock: dict[str, FieldBinding] | None  # None: the controller runs REALTIME only
    protections: dict[str, Protection]  # every message of the DBC
    icd: IcdMap
    nm_per_a: float | None = None  # a torque request's torque per ampere of q-axis current

    def sensors_of(self, message: str) -> tuple[SensorBinding, ...]:
        return tuple(s for s in self.sensors if s.message == message)

    def unbound(self) -> list[str]:
        """The sensor quantities this binding does not send."""
        bound = {s.quantity for s in self.sensors}
        return [q for q in SENSOR_QUANTITIES if q not in bound]

    @property
    def command_message(self) -> str:
        return self.icd.command.name

    @property
    def status_message(self) -> str:
        return self.icd.status.name

    @property
    def clock_message(self) -> str | None:
        return self.icd.clock.name if self.icd.clock is not None else None

    def check_time_mode(self, time_mode: str) -> None:
        """ConfigError when this binding cannot run ``time_mode`` (no clock: REALTIME only)."""
        if self.clock is None and time_mode != "REALTIME":
            raise BindingError(self.path, "clock", f"none: its controller runs REALTIME only, "
                               f"not {time_mode} (--time-mode realtime)")


_TOP = {"binding": {"version", "dbc", "bench_node", "controller_node"}, "sensors": None,
        "command": None, "status": None, "clock": None, "e2e": None}


def default_binding_path() -> Path:
    """The binding of the bench's own ICD, next to ``dbc/ebike.dbc``."""
    return shipped_dir("dbc") / DEFAULT_BINDING_NAME


@functools.lru_cache(maxsize=1)
def default() -> Binding:
    """The checked binding of the bench's own ICD (read once per process)."""
    return load(default_binding_path())


def load(path: Path | str | None = None) -> Binding:
    """Read and check a binding file (default: :func:`default_binding_path`)."""
    file = Path(path) if path is not None else default_binding_path()
    try:
        data = tomllib.loads(file.read_text())
    except OSError as exc:
        raise BindingError(file, "file", f"cannot be read: {exc.strerror or exc}") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise BindingError(file, "file", f"is not valid TOML: {exc}") from exc
    for key in data:
        if key not in _TOP:
            raise BindingError(file, key, f"unknown table; a binding has {sorted(_TOP)}")
    head = _table(file, data, "binding")
    for key in head:
        if key not in _TOP["binding"]:  # type: ignore[operator]
            raise BindingError(file, f"binding.{key}", "unknown key; [binding] has "
                               f"{sorted(_TOP['binding'])}")  # type: ignore[arg-type]
    version = head.get("version")
    if version != FORMAT_VERSION:
        raise BindingError(file, "binding.version",
                           f"is {version!r}; this bench reads version {FORMAT_VERSION}")
    dbc_path = (file.parent / _text(file, head, "binding.dbc", "dbc")).resolve()
    db = _load_dbc(file, dbc_path)
    nodes = {n.name for n in db.nodes}
    bench = _text(file, head, "binding.bench_node", "bench_node")
    controller = _text(file, head, "binding.controller_node", "controller_node")
    for key, node in (("binding.bench_node", bench), ("binding.controller_node", controller)):
        if node not in nodes:
            raise BindingError(file, key, f"node {node!r} is not in {dbc_path.name} "
                               f"(its nodes: {', '.join(sorted(nodes)) or 'none'})")
    sensors = tuple(_sensor(file, db, bench, q, entry)
                    for q, entry in _table(file, data, "sensors").items())
    command = _fields(file, db, controller, "command", _table(file, data, "command"),
                      COMMAND_ROLES)
    status = _fields(file, db, controller, "status", _table(file, data, "status"), STATUS_ROLES)
    clock = (_fields(file, db, bench, "clock", _table(file, data, "clock"), CLOCK_ROLES)
             if "clock" in data else None)
    nm_per_a = _request(file, data["command"], command)
    protections = _protections(file, db, data.get("e2e", {}))
    icd = _icd(file, db, bench, sensors, command, status, clock, protections, nm_per_a)
    return Binding(file, dbc_path, bench, controller, sensors, command, status, clock,
                   protections, icd, nm_per_a)


def _table(file: Path, data: Mapping[str, Any], key: str) -> dict[str, Any]:
    value = data.get(key)
    if not isinstance(value, dict):
        raise BindingError(file, key, "missing, or not a table")
    return value


def _text(file: Path, table: Mapping[str, Any], key: str, name: str) -> str:
    value = table.get(name)
    if not isinstance(value, str) or not value:
        raise BindingError(file, key, f"must be a non-empty string, got {value!r}")
    return value


def _load_dbc(file: Path, dbc_path: Path) -> Database:
    try:
        db = cantools.database.load_file(str(dbc_path), database_format="dbc", strict=True)
    except OSError as exc:
        raise BindingError(file, "binding.dbc", f"{dbc_path}: {exc.strerror or exc}") from exc
    except Exception as exc:  # cantools raises its own and plain errors for a broken file
        raise BindingError(file, "binding.dbc", f"{dbc_path} is not a usable DBC: {exc}"
                           ) from exc
    if not isinstance(db, Database):
        raise BindingError(file, "binding.dbc", f"{dbc_path} is not a CAN database")
    return db


def _sensor(file: Path, db: Database, bench: str, quantity: str, entry: Any) -> SensorBinding:
    key = f"sensors.{quantity}"
    q = SENSOR_QUANTITIES.get(quantity)
    if q is None:
        raise BindingError(file, key, "not a quantity the bench sends; it sends "
                           f"{', '.join(SENSOR_QUANTITIES)}")
    if not isinstance(entry, dict) or set(entry) != {"signal", "unit"}:
        raise BindingError(file, key, "must be { signal = \"Message.Signal\", unit = \"...\" }"
                           f", got {entry!r}")
    ref = _text(file, entry, f"{key}.signal", "signal")
    _, signal = _ref(file, db, f"{key}.signal", ref, bench)
    message_name, signal_name = ref.split(".", 1)
    unit_text = _text(file, entry, f"{key}.unit", "unit") if entry.get("unit") != "" else ""
    unit = _unit(file, key, ref, signal, quantity, q.unit, unit_text)
    scale, offset = conversion(q.unit, unit)
    return SensorBinding(quantity, message_name, signal_name, unit, q.column, scale, offset,
                         q.wraps)


def _ref(file: Path, db: Database, key: str, ref: str, sender: str
         ) -> tuple[Any, Any]:
    """The (message, signal) of a ``Message.Signal`` reference sent by ``sender``."""
    message_name, _, signal_name = ref.partition(".")
    if not message_name or not signal_name:
        raise BindingError(file, key, f"{ref!r} is not Message.Signal")
    try:
        message = db.get_message_by_name(message_name)
    except KeyError:
        raise BindingError(file, key, f"message {message_name!r} is not in the DBC") from None
    if sender not in message.senders:
        raise BindingError(file, key, f"{message_name} is sent by "
                           f"{', '.join(message.senders) or 'no node'}, not by {sender}")
    try:
        signal = message.get_signal_by_name(signal_name)
    except KeyError:
        raise BindingError(file, key, f"{message_name} has no signal {signal_name!r} (it has "
                           f"{', '.join(s.name for s in message.signals)})") from None
    return message, signal


_FIELD_KEYS = {"signal", "unit", "values", "nm_per_a"}


def _fields(file: Path, db: Database, sender: str, table: str, entries: dict[str, Any],
            roles: dict[str, Role]) -> dict[str, FieldBinding]:
    out: dict[str, FieldBinding] = {}
    for role, entry in entries.items():
        key = f"{table}.{role}"
        spec = roles.get(role)
        if spec is None:
            raise BindingError(file, key, f"not a [{table}] quantity; it has {', '.join(roles)}")
        if isinstance(entry, str):
            entry = {"signal": entry}
        if not isinstance(entry, dict) or "signal" not in entry or set(entry) - _FIELD_KEYS:
            raise BindingError(file, key, 'must be "Message.Signal" or { signal = '
                               f'"Message.Signal", ... }} with keys {sorted(_FIELD_KEYS)}, '
                               f"got {entry!r}")
        ref = _text(file, entry, f"{key}.signal", "signal")
        message, signal = _ref(file, db, f"{key}.signal", ref, sender)
        if spec.unit is None:
            out[role] = FieldBinding(role, message.name, signal.name, None,
                                     values=_states(file, key, signal, spec, entry))
            continue
        unit = _unit(file, key, ref, signal, role, spec.unit, entry.get("unit", spec.unit))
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


def _states(file: Path, key: str, signal: Any, spec: Role, entry: dict[str, Any]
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
        if state not in spec.states:
            raise BindingError(file, f"{key}.values.{state}", "not a state the bench knows; "
                               f"it knows {', '.join(spec.states)}")
    out = {}
    for state in spec.states:
        name = renames.get(state, state)
        if name not in choices:
            raise BindingError(file, f"{key}.values.{state}", f"{signal.name} has no value "
                               f"named {name!r} (its value table: {', '.join(choices)})")
        out[state] = choices[name]
    return out


def _request(file: Path, entries: dict[str, Any], command: dict[str, FieldBinding]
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


_E2E_KEYS = {"profile", "crc", "counter", "data_id", "bytes", "data_id_mode"}


def _protections(file: Path, db: Database, table: Any) -> dict[str, Protection]:
    if not isinstance(table, dict):
        raise BindingError(file, "e2e", "must be a table of [e2e.<Message>] tables")
    names = {m.name for m in db.messages}
    for name in table:
        if name not in names:
            raise BindingError(file, f"e2e.{name}", f"message {name!r} is not in the DBC")
    out: dict[str, Protection] = {}
    for message in db.messages:
        key = f"e2e.{message.name}"
        entry = table.get(message.name)
        try:
            out[message.name] = (protection_from_dbc(message, "the DBC") if entry is None
                                 else _protection(file, key, message, entry))
        except DbcError as exc:
            raise BindingError(file, key, str(exc)) from None
    return out


def _protection(file: Path, key: str, message: Any, entry: Any) -> Protection:
    if not isinstance(entry, dict) or set(entry) - _E2E_KEYS:
        raise BindingError(file, key, f"must be a table with keys {sorted(_E2E_KEYS)}")
    profile = entry.get("profile")
    if profile not in PROFILES:
        raise BindingError(file, f"{key}.profile", f"{profile!r} is not one of "
                           f"{', '.join(PROFILES)}")
    if profile == "none":
        if set(entry) != {"profile"}:
            raise BindingError(file, key, 'profile "none" takes no other key')
        return Protection("none")
    data_id_value = entry.get("data_id", "attribute")
    if data_id_value == "attribute":
        data_id = data_id_attribute(message)
    elif isinstance(data_id_value, int) and not isinstance(data_id_value, bool) \
            and 0 <= data_id_value <= (0xFFFF if profile == "autosar_p1" else 0xFF):
        data_id = data_id_value
    else:
        size = "16-bit number" if profile == "autosar_p1" else "byte (0..255)"
        raise BindingError(file, f"{key}.data_id", f'must be a {size} or "attribute" '
                           f"(the message's E2EDataId), got {data_id_value!r}")
    if "data_id_mode" in entry and profile != "autosar_p1":
        raise BindingError(file, f"{key}.data_id_mode", "only autosar_p1 has one")
    crc = entry.get("crc", f"{message.name}_CRC")
    counter = entry.get("counter", f"{message.name}_Counter")
    if profile in ("autosar_p1", "autosar_p2") and "bytes" in entry:
        raise BindingError(file, f"{key}.bytes", f"{profile} covers bytes 1..n-1; no bytes")
    if profile == "autosar_p1":
        return autosar_p1(message, crc, counter, data_id, entry.get("data_id_mode", "both"), key)
    if profile == "autosar_p2":
        return autosar_p2(message, crc, counter, data_id, key)
    covered = entry.get("bytes")
    if not isinstance(covered, list) or not all(isinstance(b, int) for b in covered):
        raise BindingError(file, f"{key}.bytes", "must be the list of byte indices the CRC "
                           f"covers, got {covered!r}")
    return crc8_sae_j1850(message, crc, counter if "counter" in entry else None,
                          tuple(covered), data_id if "data_id" in entry else None, key)


def _bound(file: Path, message: Any) -> BoundMessage:
    dbc = message.dbc
    attr = dbc.attributes.get(CYCLE_TIME_ATTRIBUTE) if dbc is not None else None
    try:
        cycle = int(attr.value) if attr is not None else 0
    except (TypeError, ValueError):
        cycle = 0
    if cycle <= 0:
        raise BindingError(file, "binding.dbc", f"message {message.name} has no positive "
                           f'BA_ "{CYCLE_TIME_ATTRIBUTE}"; every bound message is cyclic')
    return BoundMessage(message.name, int(message.frame_id), bool(message.is_extended_frame),
                        cycle)


def _icd(file: Path, db: Database, bench: str, sensors: tuple[SensorBinding, ...],
         command: dict[str, FieldBinding], status: dict[str, FieldBinding],
         clock: dict[str, FieldBinding] | None, protections: dict[str, Protection],
         nm_per_a: float | None) -> IcdMap:
    request = command.get("current_request") or command["torque_request"]
    # signal value -> A: undo the unit conversion, then torque -> current
    to_a = 1.0 / request.scale
    if nm_per_a is not None:
        to_a /= nm_per_a
    if request.offset != 0.0:
        raise BindingError(file, f"command.{request.role}.unit", "needs a unit without offset")
    clock_message = clock["run_state"].message if clock is not None else None
    clock_counter = protections[clock_message].counter_signal if clock_message else None
    if clock_message is not None and clock_counter is None:
        raise BindingError(file, "clock", f"{clock_message} has no alive counter (its E2E "
                           "protection has none); the clock echo needs one")
    bench_messages = sorted((m for m in db.messages if bench in m.senders),
                            key=lambda m: (m.frame_id, m.is_extended_frame))
    if clock_message is not None and bench_messages[-1].name != clock_message:
        raise BindingError(file, "clock", f"{clock_message} must have the highest frame ID of "
                           f"the {bench} messages (it is sent last in each period)")
    bound_sensors = {s.message for s in sensors}
    sensor_messages = tuple(_bound(file, m) for m in bench_messages
                            if m.name != clock_message and m.name in bound_sensors)
    unused = [m.name for m in bench_messages
              if m.name != clock_message and m.name not in bound_sensors]
    if unused:
        raise BindingError(file, "sensors", f"{bench} message(s) {', '.join(unused)} carry no "
                           "bound sensor: bind one of their signals or take them out of the "
                           f"{bench} node")
    echo = command.get("clock_echo")
    fault = status.get("fault_code")
    version = status.get("firmware_version")
    return IcdMap(
        command=_bound(file, db.get_message_by_name(command["assist_state"].message)),
        status=_bound(file, db.get_message_by_name(status["fault_code"].message)),
        clock=_bound(file, db.get_message_by_name(clock_message)) if clock_message else None,
        sensors=sensor_messages,
        assist_state_signal=command["assist_state"].signal,
        assist_raw=dict(command["assist_state"].values or {}),
        current_signal=request.signal, current_to_a=to_a,
        clock_echo_signal=echo.signal if echo else None,
        fault_code_signal=fault.signal if fault else None,
        firmware_version_signal=version.signal if version else None,
        clock_counter_signal=clock_counter,
        run_state_signal=clock["run_state"].signal if clock else None,
        run_state_raw=dict(clock["run_state"].values or {}) if clock else {})


def _unit(file: Path, key: str, ref: str, signal: Any, quantity: str, wanted: str,
          unit_text: Any) -> str:
    """The canonical unit a binding names for ``signal``, checked against the quantity's
    dimension (``wanted`` is the bench's unit of it) and the unit the DBC declares."""
    unit = canonical(unit_text) if isinstance(unit_text, str) else None
    if unit is None:
        raise BindingError(file, f"{key}.unit", f"unknown unit {unit_text!r}; the bench knows "
                           f"{', '.join(UNITS)}")
    if UNITS[unit].dimension != UNITS[wanted].dimension:
        raise BindingError(file, f"{key}.unit", f"{quantity} is a {UNITS[wanted].dimension}; "
                           f"{unit!r} is a {UNITS[unit].dimension}")
    if signal.unit and canonical(signal.unit) != unit:
        raise BindingError(file, f"{key}.unit", f"{ref} carries {signal.unit!r} in the DBC, "
                           f"not {unit!r}")
    return unit
