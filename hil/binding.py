"""An ICD binding: which signal of a DBC carries which plant quantity, in which unit.

A binding is a TOML file next to its DBC (``docs/binding.md`` is the reference; the
bench ships ``dbc/ebike.binding.toml`` for its own ICD). It says which node of the DBC
is the bench and which the controller, and for each plant quantity the bench sends
(``[sensors]``) the ``Message.Signal`` that carries it and the unit that signal is in;
the bench converts from the plant's units (the suffixes of its output names) and
clamps to the signal's DBC range.

:func:`load` checks the whole file against its DBC and raises :class:`BindingError`
(a ``ConfigError``: exit 3) naming the key and the message or signal it could not
find. ``hil run --binding`` and ``hil-controller --binding`` use it (the bench's sensor
frames, the reference controller's law inputs). What this first version binds is the
sensor side; the message names and IDs, the controller's side (the command, the status,
the clock echo) and the E2E protection still follow the bench's own ICD
(``hil/gates/icd.py``, ``hil/codec.py``).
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

from hil.errors import ConfigError
from hil.resources import shipped_dir
from hil.units import UNITS, canonical, conversion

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
class Binding:
    path: Path
    dbc_path: Path
    bench_node: str
    controller_node: str
    sensors: tuple[SensorBinding, ...]

    def sensors_of(self, message: str) -> tuple[SensorBinding, ...]:
        return tuple(s for s in self.sensors if s.message == message)

    def unbound(self) -> list[str]:
        """The sensor quantities this binding does not send."""
        bound = {s.quantity for s in self.sensors}
        return [q for q in SENSOR_QUANTITIES if q not in bound]


_TOP = {"binding": {"version", "dbc", "bench_node", "controller_node"}, "sensors": None}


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
    return Binding(file, dbc_path, bench, controller, sensors)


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
    message_name, _, signal_name = ref.partition(".")
    if not message_name or not signal_name:
        raise BindingError(file, f"{key}.signal", f"{ref!r} is not Message.Signal")
    try:
        message = db.get_message_by_name(message_name)
    except KeyError:
        raise BindingError(file, f"{key}.signal", f"message {message_name!r} is not in the DBC"
                           ) from None
    if bench not in message.senders:
        raise BindingError(file, f"{key}.signal", f"{message_name} is sent by "
                           f"{', '.join(message.senders) or 'no node'}, not by {bench}")
    try:
        signal = message.get_signal_by_name(signal_name)
    except KeyError:
        raise BindingError(file, f"{key}.signal", f"{message_name} has no signal "
                           f"{signal_name!r} (it has {', '.join(s.name for s in message.signals)})"
                           ) from None
    unit_text = _text(file, entry, f"{key}.unit", "unit") if entry.get("unit") != "" else ""
    unit = canonical(unit_text)
    if unit is None:
        raise BindingError(file, f"{key}.unit", f"unknown unit {unit_text!r}; the bench knows "
                           f"{', '.join(UNITS)}")
    if UNITS[unit].dimension != UNITS[q.unit].dimension:
        raise BindingError(file, f"{key}.unit", f"{quantity} is a {UNITS[q.unit].dimension}; "
                           f"{unit!r} is a {UNITS[unit].dimension}")
    declared = canonical(signal.unit or "")
    if signal.unit and declared != unit:
        raise BindingError(file, f"{key}.unit", f"{ref} carries {signal.unit!r} in the DBC, "
                           f"not {unit!r}")
    scale, offset = conversion(q.unit, unit)
    return SensorBinding(quantity, message_name, signal_name, unit, q.column, scale, offset,
                         q.wraps)
