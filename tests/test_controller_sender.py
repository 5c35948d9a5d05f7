"""The reference controller's transmit side (hil.controller.sender) over python-can ``virtual``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import can
import pytest

from hil.codec import Codec, FrameError
from hil.controller.sender import BAD_CRC_XOR, FrameSender
from hil.dbcattrs import signal_bounds

NAMES = ("MCU_Command", "MCU_Status")


@dataclass
class Counts:
    send_errors: int = 0
    frames_corrupted: int = 0


def _pair(channel: str) -> tuple[can.BusABC, can.BusABC]:
    return (can.Bus(interface="virtual", channel=channel),
            can.Bus(interface="virtual", channel=channel))


def _command(iq_a: float) -> dict[str, float]:
    return {"AssistState": 1, "IqRequest": iq_a, "AssistTorqueRequest": 0.0,
            "DerateFactor": 1.0, "ClockCounterEcho": 3}


def _iq_bounds(codec: Codec) -> tuple[float, float]:
    message = codec.db.get_message_by_name("MCU_Command")
    return signal_bounds(message.get_signal_by_name("IqRequest"))


def test_values_are_clamped_to_their_dbc_range_and_decode_back() -> None:
    tx, rx = _pair("sender-clip")
    codec, counts = Codec.load(), Counts()
    sender = FrameSender(tx, codec, NAMES, counts)
    lo, hi = _iq_bounds(codec)
    assert sender.send("MCU_Command", _command(hi + 100.0))
    assert sender.send("MCU_Command", _command(lo - 100.0))
    got = [Codec.load().decode(rx.recv(1.0)) for _ in range(2)]
    assert [d.signals["IqRequest"] for d in got] == pytest.approx([hi, lo])
    assert [d.errors for d in got] == [(), ()]
    assert counts == Counts() and sender.frames == 2
    tx.shutdown()
    rx.shutdown()


def test_a_non_finite_value_is_never_sent_and_is_counted() -> None:
    tx, rx = _pair("sender-nan")
    counts = Counts()
    sender = FrameSender(tx, Codec.load(), NAMES, counts)
    assert not sender.send("MCU_Command", _command(math.nan))
    assert counts.send_errors == 1 and sender.frames == 0
    assert rx.recv(0.05) is None
    tx.shutdown()
    rx.shutdown()


def test_bad_crc_every_second_frame_flips_its_crc_byte() -> None:
    tx, rx = _pair("sender-crc")
    codec, counts = Codec.load(), Counts()
    sender = FrameSender(tx, codec, NAMES, counts, bad_crc_every=2)
    for _ in range(4):
        assert sender.send("MCU_Command", _command(5.0))
    frames = [rx.recv(1.0) for _ in range(4)]
    errors = [Codec.load().decode(f).errors for f in frames]
    assert errors == [(), (FrameError.BAD_CRC,), (), (FrameError.BAD_CRC,)]
    crc_byte = codec.protection("MCU_Command").crc_byte
    fresh = Codec.load()  # the same frames, uncorrupted
    good = [fresh.encode("MCU_Command", _command(5.0)) for _ in range(4)]
    assert [f.data[crc_byte] ^ g.data[crc_byte] for f, g in zip(frames, good, strict=True)] \
        == [0, BAD_CRC_XOR, 0, BAD_CRC_XOR]
    assert [bytes(f.data[1:]) for f in frames] == [bytes(g.data[1:]) for g in good]
    assert counts.frames_corrupted == 2
    tx.shutdown()
    rx.shutdown()


def test_a_stuck_counter_sends_counter_zero_every_time() -> None:
    tx, rx = _pair("sender-stuck")
    codec = Codec.load()
    sender = FrameSender(tx, codec, NAMES, Counts(), stuck_counter=True)
    for _ in range(3):
        assert sender.send("MCU_Command", _command(5.0))
    payloads = {bytes(rx.recv(1.0).data) for _ in range(3)}
    assert len(payloads) == 1  # same values, same counter, same CRC
    tx.shutdown()
    rx.shutdown()


def test_a_failed_send_is_counted_not_raised() -> None:
    tx = can.Bus(interface="virtual", channel="sender-closed")
    counts = Counts()
    sender = FrameSender(tx, Codec.load(), NAMES, counts)
    tx.shutdown()  # python-can now raises CanOperationError on send
    assert not sender.send("MCU_Status", {})
    assert counts.send_errors == 1
