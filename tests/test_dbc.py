"""dbc/ebike.dbc against the ICD tables (tests/files/icd.json), its round trip, load errors."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import cantools
import pytest
from cantools.database.can import Database

from hil.codec import Codec, default_dbc_path
from hil.errors import DbcError

FILES = Path(__file__).resolve().parent / "files"
ICD: dict[str, Any] = json.loads((FILES / "icd.json").read_text())
ICD_MESSAGES = {m["name"]: m for m in ICD["messages"]}
REL_TOL = 1e-12  # scaling factors and ranges are decimal literals: compare to float precision


@pytest.fixture(scope="module")
def db() -> Database:
    loaded = cantools.database.load_file(default_dbc_path(), strict=True)
    assert isinstance(loaded, Database)
    return loaded


def _raw_range(sig: dict[str, Any]) -> tuple[float, float]:
    n = sig["length"]
    lo, hi = (-(1 << (n - 1)), (1 << (n - 1)) - 1) if sig["signed"] else (0, (1 << n) - 1)
    return lo * sig["scale"] + sig["offset"], hi * sig["scale"] + sig["offset"]


def test_default_path_is_the_repo_dbc() -> None:
    assert default_dbc_path() == Path(__file__).resolve().parent.parent / "dbc" / "ebike.dbc"
    assert default_dbc_path().is_file()


def test_bus_nodes_and_value_tables(db: Database) -> None:
    assert db.version == "1.1"
    assert sorted(n.name for n in db.nodes) == ICD["nodes"]
    assert len(db.buses) == 1
    assert db.buses[0].baudrate == ICD["bus"]["bitrate_bps"]
    assert db.dbc is not None
    tables = {name: {str(k): v for k, v in table.items()}
              for name, table in db.dbc.value_tables.items()}
    assert tables == ICD["value_tables"]


def test_message_set_matches_icd(db: Database) -> None:
    assert sorted(m.name for m in db.messages) == sorted(ICD_MESSAGES)


@pytest.mark.parametrize("name", sorted(ICD_MESSAGES))
def test_message_matches_icd(db: Database, name: str) -> None:
    icd = ICD_MESSAGES[name]
    msg = db.get_message_by_name(name)
    assert msg.frame_id == icd["id"]
    assert not msg.is_extended_frame
    assert not msg.is_fd
    assert msg.length == ICD["bus"]["payload_bytes"]
    assert msg.senders == [icd["sender"]]
    assert msg.cycle_time == icd["cycle_ms"]
    assert msg.dbc is not None
    assert msg.dbc.attributes["GenMsgCycleTime"].value == icd["cycle_ms"]
    assert msg.dbc.attributes["E2EDataId"].value == icd["data_id"]
    assert [s.name for s in msg.signals] == [s["name"] for s in icd["signals"]]
    for sig in icd["signals"]:
        s = msg.get_signal_by_name(sig["name"])
        where = f"{name}.{sig['name']}"
        assert (s.start, s.length) == (sig["start"], sig["length"]), where
        assert s.byte_order == ICD["bus"]["byte_order"], where
        assert s.is_signed == sig["signed"], where
        assert not s.is_float, where
        assert math.isclose(s.scale, sig["scale"], rel_tol=REL_TOL), where
        assert math.isclose(s.offset, sig["offset"], rel_tol=REL_TOL, abs_tol=0.0), where
        lo, hi = sig["range"] if sig["range"] is not None else _raw_range(sig)
        assert s.minimum is not None and s.maximum is not None, where
        assert math.isclose(s.minimum, lo, rel_tol=REL_TOL, abs_tol=1e-12), where
        assert math.isclose(s.maximum, hi, rel_tol=REL_TOL, abs_tol=1e-12), where
        assert (s.unit or "") == sig["unit"], where
        assert s.receivers == [icd["receiver"]], where
        if "values" in sig:
            assert s.choices is not None, where
            assert {str(k): str(v) for k, v in s.choices.items()} == \
                ICD["value_tables"][sig["values"]], where
        else:
            assert not s.choices, where
        if "note" in sig:
            assert s.comment == sig["note"], where


def test_e2e_signals_follow_profile2_layout(db: Database) -> None:
    for msg in db.messages:
        crc = msg.get_signal_by_name(f"{msg.name}_CRC")
        counter = msg.get_signal_by_name(f"{msg.name}_Counter")
        assert (crc.start, crc.length, counter.start, counter.length) == (0, 8, 8, 4), msg.name


def test_data_ids_and_frame_ids_unique(db: Database) -> None:
    ids = [m.frame_id for m in db.messages]
    data_ids = [m.dbc.attributes["E2EDataId"].value for m in db.messages if m.dbc]
    assert len(set(ids)) == len(ids)
    assert len(set(data_ids)) == len(data_ids) == len(ids)


def _snapshot(db: Database) -> dict[str, Any]:
    """Everything the bench relies on, as plain data, for a structural comparison."""
    assert db.dbc is not None
    out: dict[str, Any] = {
        "version": db.version,
        "nodes": [(n.name, n.comment) for n in db.nodes],
        "buses": [(b.name, b.baudrate, b.comment) for b in db.buses],
        "value_tables": {k: dict(v) for k, v in db.dbc.value_tables.items()},
        "db_attributes": {k: a.value for k, a in db.dbc.attributes.items()},
        "messages": [],
    }
    for m in db.messages:
        assert m.dbc is not None
        out["messages"].append({
            "name": m.name, "id": m.frame_id, "ext": m.is_extended_frame, "len": m.length,
            "senders": m.senders, "cycle": m.cycle_time, "comment": m.comment,
            "attributes": {k: a.value for k, a in m.dbc.attributes.items()},
            "signals": [
                (s.name, s.start, s.length, s.byte_order, s.is_signed, s.is_float,
                 s.scale, s.offset, s.minimum, s.maximum, s.unit, s.receivers,
                 dict(s.choices or {}), s.comment)
                for s in m.signals],
        })
    return out


def test_dump_reload_round_trip_has_no_differences(db: Database, tmp_path: Path) -> None:
    dumped = tmp_path / "dumped.dbc"
    cantools.database.dump_file(db, dumped)
    again = cantools.database.load_file(dumped, strict=True)
    assert isinstance(again, Database)
    assert _snapshot(again) == _snapshot(db)
    # and the dump is a fixed point
    assert again.as_dbc_string() == db.as_dbc_string()


def test_snapshot_sees_a_changed_signal(db: Database, tmp_path: Path) -> None:
    """The round-trip comparison can fail: a one-character edit shows up."""
    edited = tmp_path / "edited.dbc"
    text = default_dbc_path().read_text()
    old, new = "IqRequest : 16|16@1- (0.01,0)", "IqRequest : 16|16@1- (0.02,0)"
    assert old in text
    edited.write_text(text.replace(old, new))
    other = cantools.database.load_file(edited, strict=True)
    assert isinstance(other, Database)
    assert _snapshot(other) != _snapshot(db)


def test_codec_reports_version_and_hash() -> None:
    import hashlib

    codec = Codec.load()
    assert codec.dbc_version == "1.1"
    assert codec.dbc_sha256 == hashlib.sha256(default_dbc_path().read_bytes()).hexdigest()
    assert codec.message_names == tuple(m["name"] for m in ICD["messages"])
    for m in ICD["messages"]:
        assert codec.cycle_time_ms(m["name"]) == m["cycle_ms"]
        assert codec.data_id(m["name"]) == m["data_id"]
        assert codec.frame_id(m["name"]) == m["id"]
    assert codec.names_sent_by("BENCH") == tuple(
        m["name"] for m in ICD["messages"] if m["sender"] == "BENCH")


@pytest.mark.parametrize(("fixture", "needle"), [
    ("broken_syntax.dbc", "not a valid DBC"),
    ("broken_overlap.dbc", "overlapping"),
    ("broken_no_data_id.dbc", 'no BA_ "E2EDataId"'),
    ("broken_no_counter.dbc", "no E2E signal BENCH_Wheel_Counter"),
    ("broken_short_dlc.dbc", "6 bytes"),
    ("broken_no_version.dbc", "no VERSION"),
])
def test_broken_dbc_gives_clear_error(fixture: str, needle: str) -> None:
    path = FILES / fixture
    before = path.read_bytes()
    with pytest.raises(DbcError, match=needle) as info:
        Codec.load(path)
    assert str(path) in str(info.value)
    assert path.read_bytes() == before  # loses nothing


def test_missing_dbc_gives_clear_error(tmp_path: Path) -> None:
    with pytest.raises(DbcError, match="DBC file not found"):
        Codec.load(tmp_path / "nope.dbc")


def test_minimal_valid_dbc_loads() -> None:
    codec = Codec.load(FILES / "minimal_ok.dbc")
    assert codec.message_names == ("BENCH_Wheel",)
    assert codec.data_id("BENCH_Wheel") == 32
