"""E2E profiles of hil.protection against independent implementations.

Profile 1 (computed through the ``autosar-e2e`` library) against the AUTOSAR definition
written out with crccheck (CRC-8, polynomial 0x1D, start value 0x00, no final XOR, over
the Data ID bytes of the mode and then bytes 1..n-1); profile 2 (the bench's own table)
against ``autosar-e2e``'s ``e2e.p02``; and profile 1 in a codec through a binding.
"""

from __future__ import annotations

import random
from pathlib import Path

import can
import e2e
import pytest
from crccheck.crc import Crc8Base

from hil.binding import BindingError, default_binding_path, load
from hil.codec import Codec, FrameError
from hil.codec import default_dbc_path as dbc_path
from hil.protection import Protection


class _Crc8P01(Crc8Base):
    """CRC-8 SAE J1850 polynomial, start value 0x00, no final XOR (AUTOSAR E2E profile 1)."""

    _width = 8
    _poly = 0x1D
    _initvalue = 0x00
    _reflect_input = False
    _reflect_output = False
    _xor_output = 0x00


def _p01_by_definition(payload: bytes, data_id: int, mode: str) -> int:
    lo, hi = data_id & 0xFF, data_id >> 8
    counter = payload[1] & 0x0F
    head = {"both": bytes([lo, hi]), "low": bytes([lo]),
            "alt": bytes([lo if counter % 2 == 0 else hi])}[mode]
    return int(_Crc8P01.calc(head + payload[1:]))


@pytest.mark.parametrize("mode", ["both", "alt", "low"])
def test_profile1_is_the_autosar_definition(mode: str) -> None:
    rng = random.Random(11)
    for _ in range(500):
        length = rng.randint(2, 8)
        payload = bytes(rng.getrandbits(8) for _ in range(length))
        data_id = rng.getrandbits(16)
        p = Protection("autosar_p1", "CRC", "Counter", data_id, 0, tuple(range(1, length)), 15,
                       mode)
        assert p.crc(payload) == _p01_by_definition(payload, data_id, mode), payload.hex()


def test_profile2_agrees_with_autosar_e2e() -> None:
    rng = random.Random(12)
    for _ in range(500):
        payload = bytearray(rng.getrandbits(8) for _ in range(8))
        data_id = rng.getrandbits(8)
        p = Protection("autosar_p2", "CRC", "Counter", data_id, 0, tuple(range(1, 8)))
        ref = bytearray(payload)
        e2e.p02.e2e_p02_protect(ref, bytes([data_id]) * 16, increment_counter=False)
        assert p.crc(payload) == ref[0]


def _p1_binding(tmp_path: Path, extra: str = "") -> Path:
    (tmp_path / "ebike.dbc").write_text(dbc_path().read_text())
    binding = tmp_path / "ebike.binding.toml"
    binding.write_text(default_binding_path().read_text() + f'''
[e2e.MCU_Command]
profile = "autosar_p1"
data_id = 0x1234
{extra}''')
    return binding


def test_a_profile1_command_counts_0_to_14_and_is_checked(tmp_path: Path) -> None:
    b = load(_p1_binding(tmp_path, 'data_id_mode = "alt"'))
    prot = b.protections["MCU_Command"]
    assert (prot.profile, prot.data_id, prot.counter_modulus, prot.data_id_mode) == (
        "autosar_p1", 0x1234, 15, "alt")
    assert b.protections["MCU_Status"].profile == "autosar_p2"  # the DBC's, untouched
    tx, rx = Codec.load(b.dbc_path, b.protections), Codec.load(b.dbc_path, b.protections)
    signals = {"AssistState": 1.0, "IqRequest": 3.0, "AssistTorqueRequest": 1.26,
               "DerateFactor": 1.0, "ClockCounterEcho": 2.0}
    frames = [tx.encode("MCU_Command", signals) for _ in range(16)]
    assert [f.data[1] & 0x0F for f in frames] == [*range(15), 0]
    for f in frames:
        assert f.data[0] == _p01_by_definition(bytes(f.data), 0x1234, "alt")
        assert rx.decode(f).ok
    bad = can.Message(arbitration_id=0x110, is_extended_id=False, dlc=8,
                      data=bytes([frames[0].data[0] ^ 1]) + bytes(frames[0].data[1:]))
    assert FrameError.BAD_CRC in rx.decode(bad).errors


@pytest.mark.parametrize(("extra", "key", "fragment"), [
    ('data_id_mode = "nibble"', "e2e.MCU_Command", "data_id_mode 'nibble' is not one of"),
    ("bytes = [1, 2]", "e2e.MCU_Command.bytes", "autosar_p1 covers bytes 1..n-1"),
])
def test_a_bad_profile1_entry_names_its_key(tmp_path: Path, extra: str, key: str,
                                             fragment: str) -> None:
    with pytest.raises(BindingError) as caught:
        load(_p1_binding(tmp_path, extra))
    assert caught.value.key == key and fragment in str(caught.value)
