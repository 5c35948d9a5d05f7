"""The MCAP layout helpers: fast JSON forms, CDR encoding, non-finite tokens."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
from mcaplog_support import ANY_FLOAT, frame_records, period_records, same

from hil.mcaplog import canframe, layout
from hil.records import FrameRecord, PeriodRecord


@settings(max_examples=200, deadline=None)
@given(frame_records())
def test_frame_json_equals_to_json(rec: FrameRecord) -> None:
    fast, slow = layout.frame_json(rec), rec.to_json()
    assert list(fast) == list(slow)
    assert same(fast, slow)


@settings(max_examples=200, deadline=None)
@given(period_records())
def test_period_json_equals_to_json(rec: PeriodRecord) -> None:
    fast, slow = layout.period_json(rec), rec.to_json()
    assert list(fast) == list(slow)
    assert same(fast, slow)


_REFERENCE = serialize_dynamic(layout.CAN_FRAME_SCHEMA_NAME,
                               layout.CAN_FRAME_MSGDEF)[layout.CAN_FRAME_SCHEMA_NAME]
_DECODE = generate_dynamic(layout.CAN_FRAME_SCHEMA_NAME,
                           layout.CAN_FRAME_MSGDEF)[layout.CAN_FRAME_SCHEMA_NAME]


@settings(max_examples=300, deadline=None)
@given(frame_records())
def test_can_frame_encoder_gives_mcap_ros2_bytes(rec: FrameRecord) -> None:
    encode = canframe.can_frame_encoder()
    assert encode.__name__ == "fast"  # the struct path passed its self-check against the library
    expected = _REFERENCE(canframe.can_frame_message(rec))
    assert encode(rec) == expected
    decoded = _DECODE(expected)
    assert decoded.id == rec.arbitration_id
    assert decoded.dlc == rec.dlc
    assert bytes(decoded.data) == rec.data[:8].ljust(8, b"\0")
    stamp_ns = decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec
    assert stamp_ns == max(0, rec.wall_time_ns)
    assert decoded.header.frame_id == rec.direction
    assert (decoded.is_rtr, decoded.is_extended, decoded.is_error) == (
        rec.is_remote_frame, rec.is_extended_id, rec.is_error_frame)


def test_can_frame_encoder_falls_back_for_other_frame_ids() -> None:
    rec = FrameRecord(3, 0.0, 7, "bus", 0x10, False, False, False, 2, b"\x01\x02")
    assert canframe.can_frame_encoder()(rec) == _REFERENCE(canframe.can_frame_message(rec))


def _reject(constant: str) -> object:
    raise ValueError(f"non-standard JSON constant {constant}")


@settings(max_examples=200, deadline=None)
@given(st.recursive(st.one_of(ANY_FLOAT, st.integers(), st.booleans(), st.none(),
                              st.sampled_from(["a", "rx", "NaNa"])),
                    lambda kids: st.one_of(st.lists(kids, max_size=4),
                                           st.dictionaries(st.text(max_size=4), kids,
                                                           max_size=4)),
                    max_leaves=20))
def test_dumps_is_strict_json_and_tokens_round_trip(obj: object) -> None:
    data = layout.dumps(obj)
    back = json.loads(data, parse_constant=_reject)  # a bare NaN / Infinity would raise
    assert same(layout.untokenize(back), obj)


def test_dumps_converts_numpy_scalars() -> None:
    import numpy as np

    data = layout.dumps({"a": np.float64(1.5), "b": np.float32(math.nan), "c": np.int64(3)})
    assert json.loads(data) == {"a": 1.5, "b": "NaN", "c": 3}


def _stdlib(obj: object) -> object:
    """What the standard library's strict encoder, with the tokens, makes of ``obj``."""
    try:
        text = json.dumps(obj, separators=(",", ":"), allow_nan=False)
    except ValueError:
        text = json.dumps(layout._tokenize(obj), separators=(",", ":"), allow_nan=False)
    return json.loads(text)


@pytest.mark.parametrize("obj", [
    {"seq": 1, "t": 2.8143932386993196e-05, "big": 1.5e300, "neg": -0.0, "ok": True},
    {"cross_up_time_s": None, "speed_kmh": 3.25, "signals": {"a": None, "b": [None, 1]}},
    {"speed_kmh": math.nan, "cross_up_time_s": None},  # a NaN beside a None: tokens
    {"worst": [math.inf, -math.inf], "n": 2},
    {"message": "null and void", "x": None},  # "null" in a string: counted, not confused
    {"wall_time_ns": 2**70},  # beyond orjson's 64 bits
    {1: "an int key"},  # orjson refuses it, json writes "1"
])
def test_dumps_writes_what_the_standard_library_writes(obj: dict) -> None:
    data = layout.dumps(obj)
    assert json.loads(data, parse_constant=_reject) == _stdlib(obj)
    assert layout.loads(data) == _stdlib(obj)


def test_loads_reads_a_bare_nan_of_an_older_log() -> None:
    assert math.isnan(layout.loads(b'{"x":NaN}')["x"])


def test_has_tokens_finds_every_token() -> None:
    assert not layout.has_tokens(layout.dumps({"x": 1.0, "name": "NaNo"}))
    for value in (math.nan, math.inf, -math.inf):
        assert layout.has_tokens(layout.dumps({"x": [value]}))


def test_foxglove_levels() -> None:
    assert [layout.foxglove_level(x) for x in (0, 10, 20, 30, 40, 50, 60)] == [
        0, 1, 2, 3, 4, 5, 5]
