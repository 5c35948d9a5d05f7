"""examples/customer_dbc bound: 29-bit IDs, Motorola signals, short frames, CRC-8 SAE J1850.

The codec on the customer's DBC with the binding's E2E, checked against independent
implementations (crccheck's CRC-8 SAE J1850, cantools' own packing), and the binding
resolved into the map the gates read.
"""

from __future__ import annotations

from pathlib import Path

import can
import cantools
import pytest
from crccheck.crc import Crc8SaeJ1850

from hil.binding import load
from hil.codec import Codec, FrameError
from hil.controller.core import Command, ControllerCore
from hil.controller.faults import ControllerOptions
from hil.controller.wire import ControllerWire
from hil.gates.icd import ASSIST_CUTOFF, ASSIST_FAULT, command_values
from hil.icdmap import SUPERVISED, IcdMap
from hil.protection import Protection
from hil.records import FrameRecord

REPO = Path(__file__).resolve().parent.parent
BINDING = REPO / "examples" / "customer_dbc" / "drive.binding.toml"
B = load(BINDING)
DB = cantools.database.load_file(str(B.dbc_path))


def _codec() -> Codec:
    return Codec.load(B.dbc_path, B.protections)


def test_crc8_sae_j1850_is_the_catalogued_crc() -> None:
    """CRC-8/SAE-J1850: poly 0x1D, init 0xFF, xorout 0xFF, check value 0x4B."""
    p = Protection("crc8_sae_j1850", "Crc", None, None, 8, tuple(range(9)))
    assert p.crc(b"123456789\x00") == 0x4B


def test_the_command_is_a_29_bit_frame_with_its_crc_in_byte_7() -> None:
    codec = _codec()
    wire = ControllerWire(B, codec)
    signals = wire.command(Command(ASSIST_CUTOFF, 10.0, 0.0, 0.8, 9))
    msg = codec.encode("DU_TorqueCmd", signals)
    assert msg.is_extended_id and msg.arbitration_id == 0x18FF1001 and msg.dlc == 8
    data = bytes(msg.data)
    assert data[7] == Crc8SaeJ1850.calc(data[:7] + bytes([0x5A]))
    # what cantools itself decodes from these bytes (Motorola TorqueReq included)
    ref = DB.get_message_by_name("DU_TorqueCmd").decode(data, decode_choices=False)
    assert ref["TorqueReq"] == pytest.approx(4.2, abs=0.001)  # 10 A * 0.42 Nm/A
    assert ref["AssistMode"] == 2 and ref["SyncEcho"] == 9 and ref["AliveCtr"] == 0
    assert ref["DerateRatio"] == pytest.approx(80.0)
    # ... and what the bench makes of it: the current, the canonical assist state
    rx = _codec().decode(msg)
    assert rx.ok and rx.message == "DU_TorqueCmd"
    rec = FrameRecord(0, 1.0, 0, "rx", msg.arbitration_id, True, False, False, 8, data,
                      rx.message, rx.signals, ())
    state, iq = command_values(B.icd, rec) or (None, None)
    assert state == ASSIST_CUTOFF and iq == pytest.approx(10.0, abs=0.003)


def test_a_corrupted_or_repeated_frame_is_caught_with_the_binding_protection() -> None:
    tx, rx = _codec(), _codec()
    wire = ControllerWire(B, tx)
    first = tx.encode("DU_TorqueCmd", wire.command(Command(ASSIST_FAULT, 0.0, 0.0, 1.0, 0)))
    assert rx.decode(first).ok
    bad = can.Message(arbitration_id=first.arbitration_id, is_extended_id=True, dlc=8,
                      data=bytes(first.data[:3]) + bytes([first.data[3] ^ 0x01])
                      + bytes(first.data[4:]))
    assert FrameError.BAD_CRC in rx.decode(bad).errors
    again = tx.encode("DU_TorqueCmd", wire.command(Command(ASSIST_FAULT, 0.0, 0.0, 1.0, 0)),
                      counter=0)
    assert FrameError.REPEATED_COUNTER in rx.decode(again).errors
    # the same ID as an 11-bit frame is not the command; a 29-bit sensor ID is not a sensor
    std = can.Message(arbitration_id=0x18FF1001 & 0x7FF, is_extended_id=False, dlc=8,
                      data=bytes(first.data))
    assert rx.decode(std).errors == (FrameError.UNKNOWN_ID,)
    ext = can.Message(arbitration_id=0x300, is_extended_id=True, dlc=4, data=bytes(4))
    assert rx.decode(ext).errors == (FrameError.EXTENDED_ID,)


def test_short_frames_and_motorola_sensor_signals() -> None:
    codec = _codec()
    msg = codec.encode("HIL_Speed", {"WheelSpd": 24.37, "PulseCnt": 1234.0})
    assert msg.dlc == 4 and len(msg.data) == 4 and not msg.is_extended_id
    assert DB.get_message_by_name("HIL_Speed").decode(bytes(msg.data)) == {
        "WheelSpd": pytest.approx(24.37), "PulseCnt": 1234}
    assert bytes(msg.data[:2]) == (2437).to_bytes(2, "big")  # Motorola: MSB first
    rx = _codec()
    assert rx.decode(msg).ok
    short = can.Message(arbitration_id=0x300, is_extended_id=False, dlc=3,
                        data=bytes(msg.data[:3]))
    assert rx.decode(short).errors == (FrameError.WRONG_DLC,)
    # no counter in an unprotected frame: the same frame twice is fine
    assert rx.decode(msg).ok


def test_the_clock_carries_the_bound_state_names_and_its_counter_is_echoed() -> None:
    from hil.txschedule import ClockSignals

    codec = _codec()
    clock = ClockSignals(codec, B)
    signals = clock.signals("RUNNING", 12_345, "LOCKSTEP", 1)
    assert signals == {"Phase": 1.0, "Mode": 2.0, "SimTimeMs": 12345.0, "Scale": 1.0}
    msgs = [codec.encode("HIL_Sync", signals) for _ in range(17)]
    counters = [codec.counter_in("HIL_Sync", m.data) for m in msgs]
    assert counters == [*range(16), 0]
    wire = ControllerWire(B, _codec())
    decoded = _codec().decode(msgs[5])
    assert decoded.ok and decoded.signals is not None
    values = wire.clock(decoded.signals)
    assert (values.run_state, values.sim_time_ms, values.time_mode, values.counter) == (
        1, 12_345, 2, 5)


def test_the_map_travels_as_json_and_names_the_customer_roles() -> None:
    icd = B.icd
    assert IcdMap.from_json(icd.to_json()) == icd
    assert icd.command.label == "0x18FF1001" and icd.status.extended
    assert icd.clock is not None and icd.clock.label == "0x3F0"
    assert [m.name for m in icd.messages(SUPERVISED)] == ["HIL_Speed", "HIL_Crank", "HIL_Motor"]
    assert icd.current_to_a == pytest.approx(1 / 0.42)
    assert icd.assist_raw["FAULT"] == 4 and icd.run_state_raw["RUNNING"] == 1


def test_the_status_sends_the_dbc_fault_names() -> None:
    codec = _codec()
    core = ControllerCore(ControllerOptions(), binding=B)
    status = ControllerWire(B, codec).status(core)
    assert status == {"ErrCode": 0.0, "SwVersion": float(ControllerOptions().firmware_version),
                      "SpeedEst": 0.0}
    msg = codec.encode("DU_State", status)
    assert msg.is_extended_id and msg.dlc == 6
