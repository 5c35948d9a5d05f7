"""hil.codec and hil.e2e: CRC vectors, counters, every FrameError, encode errors, fuzzing."""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping

import can
import cantools.autosar
import numpy as np
import pytest
from crccheck.crc import Crc8Autosar
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.codec import Codec, Decoded, FrameError
from hil.e2e import CounterCheck, RxCounters, counter_of, profile2_crc
from hil.errors import CodecError

# one valid signal set per message (physical values)
SAMPLE: dict[str, dict[str, float]] = {
    "MCU_Command": {"AssistState": 1, "IqRequest": 12.34, "AssistTorqueRequest": -5.67,
                    "DerateFactor": 0.75, "ClockCounterEcho": 9},
    "MCU_Status": {"FaultCode": 2, "SpeedEstimate": 24.99, "FirmwareVersion": 258},
    "BENCH_Wheel": {"WheelSpeed": 25.0, "WheelPulseCount": 65535},
    "BENCH_Pedal": {"PedalTorque": -300.0, "Cadence": 87.5},
    "BENCH_Motor": {"MotorSpeed": -16383.5, "IqMeasured": 28.57, "MotorCaseTemp": 66.9},
    "BENCH_Battery": {"PackVoltage": 36.12, "PackCurrent": -3.5, "SOC": 99.5, "PackTemp": -40},
    "BENCH_HMI": {"AssistLevel": 4, "WalkAssist": 1, "SystemEnable": 1, "FaultAck": 0,
                  "BrakeLever": 1, "Profile": 3},
    "BENCH_Clock": {"RunState": 1, "SimTime": 4294967295, "TimeMode": 2, "TimeScale": 15},
}


def crc8h2f_bitwise(data: bytes) -> int:
    """CRC8H2F written out bit by bit from its definition (poly 0x2F, init 0xFF, xorout 0xFF)."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


@pytest.fixture
def codec() -> Codec:
    return Codec.load()


def _scale(codec: Codec, message: str, signal: str) -> float:
    return float(codec.db.get_message_by_name(message).get_signal_by_name(signal).scale)


# --- CRC --------------------------------------------------------------------------------

# AUTOSAR SWS CRC Library, CRC8H2F check values
AUTOSAR_VECTORS = [
    ("00000000", 0x12), ("F20183", 0xC2), ("0FAA0055", 0xC6), ("00FF5511", 0x77),
    ("3322 55AA BBCC DDEE FF", 0x11), ("926B55", 0x33), ("FFFFFFFF", 0x6C),
]


@pytest.mark.parametrize(("hex_data", "expected"), AUTOSAR_VECTORS)
def test_crc8h2f_autosar_vectors(hex_data: str, expected: int) -> None:
    data = bytes.fromhex(hex_data.replace(" ", ""))
    assert crc8h2f_bitwise(data) == expected
    assert Crc8Autosar.calc(data) == expected


def test_crc8h2f_check_value() -> None:
    assert crc8h2f_bitwise(b"123456789") == 0xDF


@pytest.mark.parametrize(("payload_hex", "data_id", "expected"), [
    # pinned from crc8h2f_bitwise over bytes 1..7 then the Data ID
    ("00 00 00 00 00 00 00 00", 0x00, 0x21),
    ("FF 01 C4 09 07 00 00 00", 0x20, 0x24),
    ("AB 0F FF FF FF FF FF FF", 0x2F, 0xF1),
    ("00 35 D2 04 2E 16 96 09", 0x11, 0xDE),
])
def test_profile2_crc_matches_independent_implementations(
        payload_hex: str, data_id: int, expected: int) -> None:
    payload = bytes.fromhex(payload_hex.replace(" ", ""))
    want = crc8h2f_bitwise(payload[1:] + bytes([data_id]))
    assert want == expected
    assert Crc8Autosar.calc(payload[1:] + bytes([data_id])) == expected
    assert profile2_crc(payload, data_id) == expected
    # byte 0 does not enter the CRC
    assert profile2_crc(bytes([0x5A]) + payload[1:], data_id) == want


def test_profile2_crc_known_frame() -> None:
    # BENCH_Wheel, counter 0, WheelSpeed 25.00 km/h (raw 2500 = 0x09C4), WheelPulseCount 7
    payload = bytes.fromhex("00 00 C4 09 07 00 00 00".replace(" ", ""))
    assert crc8h2f_bitwise(bytes.fromhex("00C40907000000") + bytes([0x20])) == 0x40
    assert profile2_crc(payload, 0x20) == 0x40
    assert bytes(Codec.load().encode("BENCH_Wheel", {"WheelSpeed": 25.0, "WheelPulseCount": 7})
                 .data) == bytes.fromhex("40 00 C4 09 07 00 00 00".replace(" ", ""))


def test_profile2_crc_rejects_wrong_length() -> None:
    with pytest.raises(ValueError, match="8 bytes"):
        profile2_crc(b"\x00" * 7, 0x20)


def test_encoded_crc_is_checked_by_cantools_with_the_loaded_e2e_properties(codec: Codec) -> None:
    for name, signals in SAMPLE.items():
        msg = codec.encode(name, signals)
        dbc_msg = codec.db.get_message_by_name(name)
        assert dbc_msg.autosar is not None and dbc_msg.autosar.e2e is not None
        assert dbc_msg.autosar.e2e.data_ids == [codec.data_id(name)] * 16
        assert cantools.autosar.check_profile2_crc(bytes(msg.data), dbc_msg) is True
        data = bytes(msg.data)
        assert data[0] == crc8h2f_bitwise(data[1:] + bytes([codec.data_id(name)]))


# --- encode -----------------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(SAMPLE))
def test_encode_decode_round_trip(codec: Codec, name: str) -> None:
    msg = codec.encode(name, SAMPLE[name])
    assert isinstance(msg, can.Message)
    assert msg.arbitration_id == codec.frame_id(name)
    assert not msg.is_extended_id and not msg.is_fd and not msg.is_remote_frame
    assert msg.dlc == 8 and len(msg.data) == 8
    dec = codec.decode(msg)
    assert dec.ok, dec.errors
    assert dec.message == name
    assert dec.signals is not None
    for sig, value in SAMPLE[name].items():
        tol = _scale(codec, name, sig) / 2  # quantization of the raw integer
        assert math.isclose(dec.signals[sig], value, abs_tol=tol), sig
    assert dec.signals[f"{name}_Counter"] == 0
    assert dec.signals[f"{name}_CRC"] == msg.data[0]


def test_enum_signals_decode_as_raw_integers(codec: Codec) -> None:
    dec = codec.decode(codec.encode("BENCH_Clock", SAMPLE["BENCH_Clock"]))
    assert dec.signals is not None
    assert type(dec.signals["RunState"]) is int and dec.signals["RunState"] == 1
    assert type(dec.signals["TimeMode"]) is int and dec.signals["TimeMode"] == 2


def test_counter_wraps_15_to_0_and_decodes_in_sequence(codec: Codec) -> None:
    rx = Codec.load()
    counters = []
    for _ in range(34):
        msg = codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"])
        counters.append(counter_of(msg.data))
        dec = rx.decode(msg)
        assert dec.ok, (counters, dec.errors)
        assert dec.counter_skipped == 0
    assert counters == [i % 16 for i in range(34)]
    assert counters[15:17] == [15, 0]


def test_tx_counters_are_per_message(codec: Codec) -> None:
    for _ in range(3):
        codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"])
    assert counter_of(codec.encode("BENCH_Pedal", SAMPLE["BENCH_Pedal"]).data) == 0
    assert counter_of(codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"]).data) == 3
    codec.reset_tx()
    assert counter_of(codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"]).data) == 0


def test_explicit_counter_does_not_advance_the_sequence(codec: Codec) -> None:
    assert counter_of(codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"]).data) == 0
    assert counter_of(codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"], counter=9).data) == 9
    assert counter_of(codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"]).data) == 1


def test_crc_override(codec: Codec) -> None:
    good = codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"], counter=4)
    bad = codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"], counter=4,
                       crc_override=good.data[0] ^ 0xFF)
    assert bad.data[0] == good.data[0] ^ 0xFF
    assert bad.data[1:] == good.data[1:]


@pytest.mark.parametrize(("name", "signals", "kw", "needle"), [
    ("NoSuchMessage", {}, {}, "unknown message 'NoSuchMessage'; the DBC has: BENCH_Battery"),
    ("BENCH_Wheel", {"WheelSpeed": 1.0}, {}, "missing signal.*WheelPulseCount"),
    ("BENCH_Wheel", {"WheelSpeed": 1.0, "WheelPulseCount": 1, "Bogus": 2}, {},
     "unknown signal.*Bogus"),
    ("BENCH_Wheel", {"WheelSpeed": 1.0, "WheelPulseCount": 1, "BENCH_Wheel_Counter": 2}, {},
     "unknown signal.*BENCH_Wheel_Counter"),
    ("BENCH_Wheel", {"WheelSpeed": 655.36, "WheelPulseCount": 1}, {},
     "WheelSpeed = 655.36 outside"),
    ("BENCH_Wheel", {"WheelSpeed": -0.01, "WheelPulseCount": 1}, {}, "outside its range"),
    ("BENCH_Clock", {"RunState": 0, "SimTime": 0, "TimeMode": 0, "TimeScale": 0}, {},
     r"TimeScale = 0 outside its range \[1.0, 15.0\]"),
    ("MCU_Command", {**SAMPLE["MCU_Command"], "IqRequest": 300.5}, {}, "IqRequest"),
    ("BENCH_Wheel", {"WheelSpeed": math.nan, "WheelPulseCount": 1}, {}, "not a finite number"),
    ("BENCH_Wheel", {"WheelSpeed": math.inf, "WheelPulseCount": 1}, {}, "not a finite number"),
    ("BENCH_Wheel", {"WheelSpeed": "fast", "WheelPulseCount": 1}, {}, "not a finite number"),
    ("BENCH_Wheel", SAMPLE["BENCH_Wheel"], {"counter": 16}, "counter 16 is not in 0..15"),
    ("BENCH_Wheel", SAMPLE["BENCH_Wheel"], {"counter": -1}, "counter -1"),
    ("BENCH_Wheel", SAMPLE["BENCH_Wheel"], {"crc_override": 256}, "crc_override 256"),
])
def test_encode_errors(codec: Codec, name: str, signals: Mapping[str, float],
                       kw: dict[str, int], needle: str) -> None:
    with pytest.raises(CodecError, match=needle):
        codec.encode(name, signals, **kw)
    # a failed encode does not consume a counter value
    if name == "BENCH_Wheel":
        assert counter_of(codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"]).data) == 0


def test_encode_accepts_range_edges(codec: Codec) -> None:
    edges = {"WheelSpeed": 655.34, "WheelPulseCount": 0}
    dec = codec.decode(codec.encode("BENCH_Wheel", edges))
    assert dec.ok and dec.signals is not None
    assert math.isclose(dec.signals["WheelSpeed"], 655.34, abs_tol=0.005)


@pytest.mark.parametrize(("message", "signal", "valid"), [
    ("BENCH_Wheel", "WheelSpeed", 655.34), ("BENCH_Battery", "PackVoltage", 655.34),
    ("BENCH_Battery", "PackTemp", 214.0), ("BENCH_Motor", "MotorSpeed", -16383.5)])
def test_icd_1_1_reserves_one_raw_value_as_invalid(codec: Codec, message: str, signal: str,
                                                    valid: float) -> None:
    """The DBC ranges stop one step short of the invalid value (all ones, or most negative)."""
    sig = codec.db.get_message_by_name(message).get_signal_by_name(signal)
    step = sig.scale if valid > 0 else -sig.scale
    signals = dict(SAMPLE[message])
    signals[signal] = valid
    assert codec.decode(codec.encode(message, signals)).ok
    signals[signal] = valid + step  # the invalid value: refused on the way out
    with pytest.raises(CodecError, match="outside its range"):
        codec.encode(message, signals)
    # the raw invalid value (all ones; the most negative, 0x8000, for a signed one) in a
    # frame with a good CRC: read back as out of range
    raw = 2 ** sig.length - 1 if not sig.is_signed else 2 ** (sig.length - 1)
    msg = codec.encode(message, SAMPLE[message])
    value = int.from_bytes(msg.data, "little") & ~(((1 << sig.length) - 1) << sig.start)
    frame = bytearray((value | raw << sig.start).to_bytes(8, "little"))
    data_id = codec.protection(message).data_id
    assert data_id is not None
    frame[0] = profile2_crc(frame, data_id)
    dec = codec.decode(can.Message(arbitration_id=msg.arbitration_id, data=frame,
                                   is_extended_id=False))
    assert [e.name for e in dec.errors] == ["OUT_OF_RANGE"]


# --- decode: every error class from a crafted frame -----------------------------------------

def _frame(arbitration_id: int, data: bytes, *, is_extended_id: bool = False) -> can.Message:
    """A classical frame (python-can's own default would be a 29-bit ID)."""
    return can.Message(arbitration_id=arbitration_id, is_extended_id=is_extended_id, data=data,
                       dlc=len(data), check=False)


def _protected(codec: Codec, name: str, raw: Mapping[str, int], counter: int) -> bytes:
    """An E2E-correct payload packed from raw values (bypassing the range check)."""
    msg = codec.db.get_message_by_name(name)
    values = {**raw, f"{name}_CRC": 0, f"{name}_Counter": counter}
    payload = msg.encode(values, scaling=False, strict=False)
    out = cantools.autosar.apply_profile2_crc(payload, msg)
    assert out is not None
    return bytes(out)


def test_unknown_id(codec: Codec) -> None:
    dec = codec.decode(_frame(0x123, bytes(8)))
    assert dec.errors == (FrameError.UNKNOWN_ID,)
    assert dec.message is None and dec.signals is None and not dec.ok
    assert dec.arbitration_id == 0x123


@pytest.mark.parametrize("length", [0, 1, 7])
def test_wrong_dlc(codec: Codec, length: int) -> None:
    good = codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"])
    dec = codec.decode(_frame(0x200, bytes(good.data[:length])))
    assert dec.errors == (FrameError.WRONG_DLC,)
    assert dec.message == "BENCH_Wheel" and dec.signals is None


def test_wrong_dlc_fd_frame_longer_than_8(codec: Codec) -> None:
    dec = codec.decode(can.Message(arbitration_id=0x200, is_extended_id=False, data=bytes(12),
                                   is_fd=True))
    assert dec.errors == (FrameError.WRONG_DLC,)


def test_dlc_field_disagreeing_with_data(codec: Codec) -> None:
    good = codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"])
    msg = can.Message(arbitration_id=0x200, is_extended_id=False, data=good.data, dlc=6,
                      check=False)
    assert codec.decode(msg).errors == (FrameError.WRONG_DLC,)


def test_bad_crc(codec: Codec) -> None:
    good = codec.encode("BENCH_Motor", SAMPLE["BENCH_Motor"])
    for bit in range(64):  # every single-bit flip is caught (CRC-8 detects all of them)
        data = bytearray(good.data)
        data[bit // 8] ^= 1 << (bit % 8)
        codec.reset_rx()
        dec = codec.decode(_frame(0x202, bytes(data)))
        assert FrameError.BAD_CRC in dec.errors, bit
        assert dec.message == "BENCH_Motor"


def test_bad_crc_frame_does_not_update_the_counter_state(codec: Codec) -> None:
    a = codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"], counter=3)
    b = codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"], counter=4, crc_override=0)
    if b.data[0] == codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"], counter=4).data[0]:
        b = codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"], counter=4, crc_override=1)
    c = codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"], counter=5)
    assert codec.decode(a).ok
    assert codec.decode(b).errors == (FrameError.BAD_CRC,)
    dec = codec.decode(c)
    assert dec.errors == (FrameError.SKIPPED_COUNTER,) and dec.counter_skipped == 1


def test_repeated_counter(codec: Codec) -> None:
    first = codec.encode("BENCH_Pedal", SAMPLE["BENCH_Pedal"], counter=5)
    assert codec.decode(first).ok
    dec = codec.decode(codec.encode("BENCH_Pedal", SAMPLE["BENCH_Pedal"], counter=5))
    assert dec.errors == (FrameError.REPEATED_COUNTER,)
    assert dec.counter_skipped == 0 and dec.signals is not None


@pytest.mark.parametrize(("first", "second", "skipped"), [(5, 8, 2), (14, 1, 2), (0, 15, 14)])
def test_skipped_counter(codec: Codec, first: int, second: int, skipped: int) -> None:
    assert codec.decode(codec.encode("BENCH_Pedal", SAMPLE["BENCH_Pedal"], counter=first)).ok
    dec = codec.decode(codec.encode("BENCH_Pedal", SAMPLE["BENCH_Pedal"], counter=second))
    assert dec.errors == (FrameError.SKIPPED_COUNTER,)
    assert dec.counter_skipped == skipped
    # back in sequence after the skip
    nxt = (second + 1) % 16
    assert codec.decode(codec.encode("BENCH_Pedal", SAMPLE["BENCH_Pedal"], counter=nxt)).ok


def test_counter_state_is_per_id_and_reset_rx_forgets_it(codec: Codec) -> None:
    assert codec.decode(codec.encode("BENCH_Pedal", SAMPLE["BENCH_Pedal"], counter=2)).ok
    assert codec.decode(codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"], counter=9)).ok
    assert codec.decode(codec.encode("BENCH_Pedal", SAMPLE["BENCH_Pedal"], counter=3)).ok
    codec.reset_rx()
    assert codec.decode(codec.encode("BENCH_Pedal", SAMPLE["BENCH_Pedal"], counter=3)).ok


@pytest.mark.parametrize(("name", "raw", "signal"), [
    ("BENCH_Pedal", {"PedalTorque": 30001, "Cadence": 0}, "PedalTorque"),  # 300.01 Nm
    ("BENCH_Pedal", {"PedalTorque": 0, "Cadence": 2501}, "Cadence"),  # 250.1 rpm
    ("BENCH_Clock", {"RunState": 0, "SimTime": 0, "TimeMode": 0, "TimeScale": 0}, "TimeScale"),
    ("BENCH_Battery", {"PackVoltage": 0, "PackCurrent": 0, "SOC": 201, "PackTemp": 0}, "SOC"),
    ("MCU_Command", {"AssistState": 0, "IqRequest": -30001, "AssistTorqueRequest": 0,
                     "DerateFactor": 0, "ClockCounterEcho": 0}, "IqRequest"),
    ("BENCH_Motor", {"MotorSpeed": 0, "IqMeasured": 0, "MotorCaseTemp": 2901}, "MotorCaseTemp"),
])
def test_out_of_range(codec: Codec, name: str, raw: Mapping[str, int], signal: str) -> None:
    payload = _protected(codec, name, raw, counter=0)
    dec = codec.decode(_frame(codec.frame_id(name), payload))
    assert dec.errors == (FrameError.OUT_OF_RANGE,)
    assert dec.signals is not None and signal in dec.signals


def test_extended_id(codec: Codec) -> None:
    good = codec.encode("BENCH_Wheel", SAMPLE["BENCH_Wheel"])
    dec = codec.decode(_frame(0x200, bytes(good.data), is_extended_id=True))
    assert dec.errors == (FrameError.EXTENDED_ID,) and dec.message is None


def test_error_frame(codec: Codec) -> None:
    dec = codec.decode(can.Message(is_error_frame=True, arbitration_id=0x20000080, dlc=8,
                                   data=bytes(8)))
    assert dec.errors == (FrameError.ERROR_FRAME,)


def test_remote_frame(codec: Codec) -> None:
    dec = codec.decode(can.Message(arbitration_id=0x200, is_remote_frame=True, dlc=8,
                                   is_extended_id=False))
    assert dec.errors == (FrameError.REMOTE_FRAME,)
    assert dec.message == "BENCH_Wheel" and dec.signals is None


def test_frame_error_members() -> None:
    assert [e.name for e in FrameError] == [
        "UNKNOWN_ID", "WRONG_DLC", "BAD_CRC", "REPEATED_COUNTER", "SKIPPED_COUNTER",
        "OUT_OF_RANGE", "EXTENDED_ID", "ERROR_FRAME", "REMOTE_FRAME"]


# --- over a real python-can bus ---------------------------------------------------------------

def test_frames_over_python_can_virtual_bus(codec: Codec) -> None:
    rx_codec = Codec.load()
    with can.Bus(interface="virtual", channel="test_codec", receive_own_messages=False) as tx, \
            can.Bus(interface="virtual", channel="test_codec") as rx:
        for _ in range(20):
            for name, signals in SAMPLE.items():
                tx.send(codec.encode(name, signals))
        tx.send(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=bytes(8)))
        got: list[Decoded] = []
        while (msg := rx.recv(timeout=0.5)) is not None:
            got.append(rx_codec.decode(msg))
    assert len(got) == 20 * len(SAMPLE) + 1
    assert all(d.ok for d in got[:-1])
    assert got[-1].errors == (FrameError.UNKNOWN_ID,)


# --- e2e unit ---------------------------------------------------------------------------------

def test_rx_counters_unit() -> None:
    rx = RxCounters()
    assert rx.check(1, 15) == (CounterCheck.FIRST, 0)
    assert rx.check(1, 0) == (CounterCheck.OK, 0)
    assert rx.check(1, 0) == (CounterCheck.REPEATED, 0)
    assert rx.check(1, 3) == (CounterCheck.SKIPPED, 2)
    assert rx.check(2, 3) == (CounterCheck.FIRST, 0)
    rx.reset()
    assert rx.check(1, 9) == (CounterCheck.FIRST, 0)


# --- fuzzing: decode never raises ----------------------------------------------------------

ICD_IDS = [0x110, 0x111, 0x200, 0x201, 0x202, 0x203, 0x2F0]
FUZZ_CODEC = Codec.load()  # one codec across examples: counter state builds up, as on a bus


class _Collect(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


@st.composite
def frames(draw: st.DrawFn) -> can.Message:
    extended = draw(st.booleans())
    max_id = 0x1FFFFFFF if extended else 0x7FF
    arbitration_id = draw(st.one_of(st.sampled_from(ICD_IDS), st.integers(0, max_id),
                                    st.integers(-5, 0x3FFFFFFF)))
    data = draw(st.binary(min_size=0, max_size=64))
    dlc = draw(st.one_of(st.just(len(data)), st.integers(-2, 70)))
    return can.Message(arbitration_id=arbitration_id, is_extended_id=extended,
                       is_error_frame=draw(st.booleans()), is_remote_frame=draw(st.booleans()),
                       is_fd=draw(st.booleans()), dlc=dlc, data=data, check=False)


@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(msg=frames())
def test_fuzzed_frames_never_raise(msg: can.Message) -> None:
    logger = logging.getLogger("hil.codec")
    handler = _Collect()
    records = handler.records
    logger.addHandler(handler)
    try:
        dec = FUZZ_CODEC.decode(msg)
    finally:
        logger.removeHandler(handler)
    assert isinstance(dec, Decoded)
    assert not records, "decode fell back to its catch-all: a frame it does not classify"
    assert dec.ok == (not dec.errors)
    if dec.ok:
        assert dec.message is not None and dec.signals is not None


@settings(max_examples=500, deadline=None)
@given(name=st.sampled_from(sorted(SAMPLE)), body=st.binary(min_size=7, max_size=7))
def test_fuzzed_well_protected_payloads_decode(name: str, body: bytes) -> None:
    """Any payload with a correct CRC decodes; the only possible complaints are about values."""
    payload = bytes([profile2_crc(b"\x00" + body, FUZZ_CODEC.data_id(name))]) + body
    FUZZ_CODEC.reset_rx()
    dec = FUZZ_CODEC.decode(_frame(FUZZ_CODEC.frame_id(name), payload))
    assert dec.message == name and dec.signals is not None
    assert set(dec.errors) <= {FrameError.OUT_OF_RANGE}


def test_table_crc_equals_cantools_on_every_data_id_and_fuzzed_payloads() -> None:
    """The bench's table CRC against cantools' profile-2 CRC, bit for bit."""
    rng = np.random.default_rng(2026)
    for data_id in range(256):
        for _ in range(20):
            payload = bytes(rng.integers(0, 256, size=8, dtype=np.uint8))
            assert profile2_crc(payload, data_id) == \
                cantools.autosar.compute_profile2_crc(payload, data_id), (payload.hex(), data_id)
    with pytest.raises(ValueError, match="one byte"):
        profile2_crc(bytes(8), 256)
