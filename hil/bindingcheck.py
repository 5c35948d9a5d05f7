"""Checks of a binding's entries against its DBC: the errors they raise and the look-ups.

Every problem is a :class:`BindingError` (a ``ConfigError``: exit 3) that names the
binding file, the key and what could not be found (:mod:`hil.binding` is the format).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cantools
from cantools.database.can import Database

from hil.errors import ConfigError
from hil.units import UNITS, canonical


class BindingError(ConfigError):
    """A binding file that does not fit its DBC (or is not a binding at all)."""

    def __init__(self, path: Path | str, key: str, problem: str) -> None:
        super().__init__(f"binding {path}: {key}: {problem}")
        self.path = str(path)
        self.key = key
        self.problem = problem


def table_of(file: Path, data: Mapping[str, Any], key: str) -> dict[str, Any]:
    """The table ``data[key]``; BindingError when it is missing or not a table."""
    value = data.get(key)
    if not isinstance(value, dict):
        raise BindingError(file, key, "missing, or not a table")
    return value


def text_of(file: Path, table: Mapping[str, Any], key: str, name: str) -> str:
    """The non-empty string ``table[name]`` (``key``: its full name, for the error)."""
    value = table.get(name)
    if not isinstance(value, str) or not value:
        raise BindingError(file, key, f"must be a non-empty string, got {value!r}")
    return value


def load_dbc(file: Path, dbc_path: Path) -> Database:
    """The binding's DBC, loaded strictly by cantools."""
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


def resolve_ref(file: Path, db: Database, key: str, ref: str, sender: str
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


def check_unit(file: Path, key: str, ref: str, signal: Any, quantity: str, wanted: str,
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
