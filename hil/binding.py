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
(:mod:`hil.protection`). The checks live in :mod:`hil.bindingcheck`, the controller's
side and the clock in :mod:`hil.bindingroles`, the E2E tables in :mod:`hil.bindinge2e`.
The result is resolved once into an :class:`~hil.icdmap.IcdMap`
(what the gates, the report and the executive read, stored in the run's MCAP) and the
:class:`~hil.protection.Protection` of every message (what the codec applies).
``hil run --binding`` and ``hil-controller --binding`` use it.
"""

from __future__ import annotations

import functools
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cantools.database.can import Database

from hil.bindingcheck import BindingError, check_unit, load_dbc, resolve_ref, table_of, text_of
from hil.bindinge2e import protections as e2e_protections
from hil.bindingroles import (
    CLOCK_ROLES,
    COMMAND_ROLES,
    HMI_ROLES,
    STATUS_ROLES,
    FieldBinding,
    Role,
    fields,
    request,
)
from hil.dbcattrs import CYCLE_TIME_ATTRIBUTE, attribute_int
from hil.errors import DbcError
from hil.icdmap import BoundMessage, IcdMap
from hil.protection import Protection
from hil.resources import shipped_dir
from hil.units import conversion

__all__ = ["CLOCK_ROLES", "COMMAND_ROLES", "HMI_ROLES", "SENSOR_QUANTITIES", "STATUS_ROLES",
           "Binding", "BindingError", "FieldBinding", "Role", "SensorBinding", "default",
           "default_binding_path", "load"]

FORMAT_VERSION = 1
DEFAULT_BINDING_NAME = "ebike.binding.toml"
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
    hmi: dict[str, FieldBinding] | None = None  # the rider's HMI frame (ICD 1.1), None: none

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

    @property
    def hmi_message(self) -> str | None:
        return self.icd.hmi.name if self.icd.hmi is not None else None

    def check_time_mode(self, time_mode: str) -> None:
        """ConfigError when this binding cannot run ``time_mode`` (no clock: REALTIME only)."""
        if self.clock is None and time_mode != "REALTIME":
            raise BindingError(self.path, "clock", f"none: its controller runs REALTIME only, "
                               f"not {time_mode} (--time-mode realtime)")


_TOP = {"binding": {"version", "dbc", "bench_node", "controller_node"}, "sensors": None,
        "command": None, "status": None, "clock": None, "hmi": None, "e2e": None}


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
    head = table_of(file, data, "binding")
    for key in head:
        if key not in _TOP["binding"]:  # type: ignore[operator]
            raise BindingError(file, f"binding.{key}", "unknown key; [binding] has "
                               f"{sorted(_TOP['binding'])}")  # type: ignore[arg-type]
    version = head.get("version")
    if version != FORMAT_VERSION:
        raise BindingError(file, "binding.version",
                           f"is {version!r}; this bench reads version {FORMAT_VERSION}")
    dbc_path = (file.parent / text_of(file, head, "binding.dbc", "dbc")).resolve()
    db = load_dbc(file, dbc_path)
    nodes = {n.name for n in db.nodes}
    bench = text_of(file, head, "binding.bench_node", "bench_node")
    controller = text_of(file, head, "binding.controller_node", "controller_node")
    for key, node in (("binding.bench_node", bench), ("binding.controller_node", controller)):
        if node not in nodes:
            raise BindingError(file, key, f"node {node!r} is not in {dbc_path.name} "
                               f"(its nodes: {', '.join(sorted(nodes)) or 'none'})")
    sensors = tuple(_sensor(file, db, bench, q, entry)
                    for q, entry in table_of(file, data, "sensors").items())
    command = fields(file, db, controller, "command", table_of(file, data, "command"),
                      COMMAND_ROLES)
    status = fields(file, db, controller, "status", table_of(file, data, "status"), STATUS_ROLES)
    clock = (fields(file, db, bench, "clock", table_of(file, data, "clock"), CLOCK_ROLES)
             if "clock" in data else None)
    hmi = (fields(file, db, bench, "hmi", table_of(file, data, "hmi"), HMI_ROLES)
           if "hmi" in data else None)
    nm_per_a = request(file, data["command"], command)
    protections = e2e_protections(file, db, data.get("e2e", {}))
    icd = _icd(file, db, bench, sensors, command, status, clock, hmi, protections, nm_per_a)
    return Binding(file, dbc_path, bench, controller, sensors, command, status, clock,
                   protections, icd, nm_per_a, hmi)


def _sensor(file: Path, db: Database, bench: str, quantity: str, entry: Any) -> SensorBinding:
    key = f"sensors.{quantity}"
    q = SENSOR_QUANTITIES.get(quantity)
    if q is None:
        raise BindingError(file, key, "not a quantity the bench sends; it sends "
                           f"{', '.join(SENSOR_QUANTITIES)}")
    if not isinstance(entry, dict) or set(entry) != {"signal", "unit"}:
        raise BindingError(file, key, "must be { signal = \"Message.Signal\", unit = \"...\" }"
                           f", got {entry!r}")
    ref = text_of(file, entry, f"{key}.signal", "signal")
    _, signal = resolve_ref(file, db, f"{key}.signal", ref, bench)
    message_name, signal_name = ref.split(".", 1)
    unit_text = text_of(file, entry, f"{key}.unit", "unit") if entry.get("unit") != "" else ""
    unit = check_unit(file, key, ref, signal, quantity, q.unit, unit_text)
    scale, offset = conversion(q.unit, unit)
    return SensorBinding(quantity, message_name, signal_name, unit, q.column, scale, offset,
                         q.wraps)


def _bound(file: Path, message: Any) -> BoundMessage:
    try:
        cycle = attribute_int(message, CYCLE_TIME_ATTRIBUTE) or 0
    except DbcError:  # not an integer: said below as "no positive" too
        cycle = 0
    if cycle <= 0:
        raise BindingError(file, "binding.dbc", f"message {message.name} has no positive "
                           f'BA_ "{CYCLE_TIME_ATTRIBUTE}"; every bound message is cyclic')
    return BoundMessage(message.name, int(message.frame_id), bool(message.is_extended_frame),
                        cycle)


def _icd(file: Path, db: Database, bench: str, sensors: tuple[SensorBinding, ...],
         command: dict[str, FieldBinding], status: dict[str, FieldBinding],
         clock: dict[str, FieldBinding] | None, hmi: dict[str, FieldBinding] | None,
         protections: dict[str, Protection], nm_per_a: float | None) -> IcdMap:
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
    hmi_message = next(iter(hmi.values())).message if hmi else None
    if hmi_message is not None and hmi_message == clock_message:
        raise BindingError(file, "hmi", f"{hmi_message} is the clock; the HMI needs its own "
                           "message")
    bound_sensors = {s.message for s in sensors} | ({hmi_message} if hmi_message else set())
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
        run_state_raw=dict(clock["run_state"].values or {}) if clock else {},
        hmi=_bound(file, db.get_message_by_name(hmi_message)) if hmi_message else None,
        fault_code_raw=dict(fault.values or {}) if fault else {},
        sensor_signals={s.quantity: f"{s.message}.{s.signal}" for s in sensors},
        sensor_units={s.quantity: s.unit for s in sensors},
        fault_ack_signal=hmi["fault_ack"].signal if hmi and "fault_ack" in hmi else None)
