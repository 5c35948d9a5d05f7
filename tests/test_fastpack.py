"""The compiled packer is cantools, byte for byte: every message of the DBC, fuzzed values."""

from __future__ import annotations

import math
import random

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.codec import Codec, default_dbc_path
from hil.errors import CodecError
from hil.fastpack import compile_message

DB = cantools.database.load_file(default_dbc_path(), database_format="dbc", strict=True)
MESSAGES = [m.name for m in DB.messages]


def _raw_range(sig: cantools.database.can.Signal) -> tuple[int, int]:
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


def _physical(sig: cantools.database.can.Signal, raw: int, nudge: float) -> float:
    """A physical value near ``raw`` (off-grid by ``nudge`` of a step), inside the DBC range."""
    value = raw * sig.scale + sig.offset + nudge * sig.scale
    lo = sig.minimum if sig.minimum is not None else value
    hi = sig.maximum if sig.maximum is not None else value
    return min(max(value, lo), hi)


@pytest.mark.parametrize("name", MESSAGES)
def test_every_message_of_the_dbc_compiles(name: str) -> None:
    assert compile_message(DB.get_message_by_name(name)) is not None


@pytest.mark.parametrize("name", MESSAGES)
@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_pack_and_unpack_equal_cantools(name: str, data: st.DataObject) -> None:
    msg = DB.get_message_by_name(name)
    fast = compile_message(msg)
    assert fast is not None
    values = {}
    for sig in msg.signals:
        lo, hi = _raw_range(sig)
        raw = data.draw(st.integers(lo, hi), label=sig.name)
        nudge = data.draw(st.sampled_from([0.0, 0.49, -0.49, 0.5, -0.5, 1e-9, 0.25]))
        values[sig.name] = _physical(sig, raw, nudge)
    want = msg.encode(values, scaling=True, padding=False, strict=False)
    assert bytes(fast.pack(values)) == want
    payload = bytes(data.draw(st.binary(min_size=8, max_size=8), label="payload"))
    got = fast.unpack(payload)
    ref = msg.decode(payload, decode_choices=False, scaling=True)
    assert got == ref
    assert [type(v) for v in got.values()] == [type(v) for v in ref.values()]
    assert list(got) == list(ref)


def test_codec_frames_equal_cantools_encoded_frames() -> None:
    """Whole frames (CRC and counter included): the codec's fast path against cantools'."""
    fast, slow = Codec.load(), Codec.load()
    for name in MESSAGES:
        object.__setattr__(slow._spec(name), "fast", None)  # this codec packs with cantools
    rng = random.Random(7)
    for name in MESSAGES:
        msg = DB.get_message_by_name(name)
        spec = fast._spec(name)
        for _ in range(200):
            values = {}
            for sig in msg.signals:
                if sig.name in (spec.protection.crc_signal, spec.protection.counter_signal):
                    continue
                lo, hi = _raw_range(sig)
                values[sig.name] = _physical(sig, rng.randint(lo, hi), rng.uniform(-0.5, 0.5))
            assert bytes(fast.encode(name, values).data) == bytes(slow.encode(name, values).data)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "1.0", None, 1e9])
def test_the_fast_path_refuses_what_the_checks_refuse(bad: object) -> None:
    codec = Codec.load()
    good = {"WheelSpeed": 10.0, "WheelPulseCount": 3.0}
    with pytest.raises(CodecError):
        codec.encode("BENCH_Wheel", {**good, "WheelSpeed": bad})  # type: ignore[dict-item]
    with pytest.raises(CodecError, match="missing"):
        codec.encode("BENCH_Wheel", {"WheelSpeed": 10.0})
    with pytest.raises(CodecError, match="unknown signal"):
        codec.encode("BENCH_Wheel", {**good, "Extra": 1.0})
    # nothing refused advanced the alive counter
    assert codec.encode("BENCH_Wheel", good).data[1] & 0x0F == 0
