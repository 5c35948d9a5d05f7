"""The ``[e2e.<Message>]`` tables of a binding, resolved into :class:`~hil.protection.Protection`.

A message without a table gets what its DBC says (:func:`hil.protection.from_dbc`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cantools.database.can import Database

from hil.bindingcheck import BindingError
from hil.errors import DbcError
from hil.protection import (
    PROFILES,
    Protection,
    autosar_p1,
    autosar_p2,
    crc8_sae_j1850,
    data_id_attribute,
)
from hil.protection import from_dbc as protection_from_dbc

E2E_KEYS = {"profile", "crc", "counter", "data_id", "bytes", "data_id_mode"}


def protections(file: Path, db: Database, table: Any) -> dict[str, Protection]:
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
                                 else protection(file, key, message, entry))
        except DbcError as exc:
            raise BindingError(file, key, str(exc)) from None
    return out


def protection(file: Path, key: str, message: Any, entry: Any) -> Protection:
    if not isinstance(entry, dict) or set(entry) - E2E_KEYS:
        raise BindingError(file, key, f"must be a table with keys {sorted(E2E_KEYS)}")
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
