"""AUTOSAR E2E profile 2 as the ICD uses it: a CRC-8 and a 4-bit alive counter.

Layout of every frame on the bench bus (``dbc/ebike.dbc``):

- byte 0: CRC-8, CRC8H2F (polynomial 0x2F, init 0xFF, final XOR 0xFF), computed
  over bytes 1..7 followed by the message's one-byte Data ID (what
  ``cantools.autosar.compute_profile2_crc`` computes; here by table);
- bits 8..11: the alive counter, +1 (mod 16) on every transmission.

The ICD gives every message a single Data ID (AUTOSAR profile 2 allows a list of
16, one per counter value; here all 16 are the same).

:class:`RxCounters` is the receive-side alive-counter check, kept per
arbitration ID: the first frame of an ID is accepted; a repeated counter
(delta 0) and skipped counters (delta > 1, ``skipped = delta - 1``) are
reported. Only frames whose CRC checked out update it (AUTOSAR: a corrupted
frame carries no trustworthy counter), so a bad-CRC frame is seen as one
skipped counter on the next good frame.
"""

from __future__ import annotations

import enum

COUNTER_MODULUS = 16
COUNTER_MASK = COUNTER_MODULUS - 1
PROTECTED_PAYLOAD_BYTES = 8
CRC8H2F_POLYNOMIAL = 0x2F


def _crc8h2f_table() -> tuple[int, ...]:
    """CRC8H2F (polynomial 0x2F, MSB first) of every byte value: one table step a byte."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ CRC8H2F_POLYNOMIAL) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8H2F_TABLE = _crc8h2f_table()


def profile2_crc(payload: bytes | bytearray, data_id: int) -> int:
    """The profile-2 CRC-8 of an 8-byte payload (byte 0 is ignored) and a Data ID.

    CRC8H2F over bytes 1..7 then the Data ID byte, by table (init 0xFF, final XOR 0xFF):
    the same value as ``cantools.autosar.compute_profile2_crc`` (tests check it on
    every Data ID and fuzzed payloads), about a quarter of its cost
    (``benchmarks/bench_codec.py``).
    """
    if len(payload) != PROTECTED_PAYLOAD_BYTES:
        raise ValueError(f"E2E profile 2 here protects {PROTECTED_PAYLOAD_BYTES} bytes, "
                         f"got {len(payload)}")
    if not 0 <= data_id <= 0xFF:
        raise ValueError(f"E2E profile 2 Data ID {data_id} is not one byte")
    table = _CRC8H2F_TABLE
    crc = 0xFF
    for byte in payload[1:]:
        crc = table[crc ^ byte]
    return table[crc ^ data_id] ^ 0xFF


def counter_of(payload: bytes | bytearray) -> int:
    """The alive counter (bits 8..11) of a payload."""
    return payload[1] & COUNTER_MASK


class CounterCheck(enum.Enum):
    """Outcome of one alive-counter check."""

    FIRST = "first"  # first frame of this ID since start/reset: accepted
    OK = "ok"  # exactly previous + 1 (mod 16)
    REPEATED = "repeated"  # same as previous
    SKIPPED = "skipped"  # one or more values missing in between


class RxCounters:
    """Per-ID receive alive-counter state (not thread-safe; one per receiving loop)."""

    __slots__ = ("_last",)

    def __init__(self) -> None:
        self._last: dict[int, int] = {}

    def check(self, arbitration_id: int, counter: int, modulus: int = COUNTER_MODULUS
              ) -> tuple[CounterCheck, int]:
        """Check ``counter`` against the last one seen for this ID and remember it.

        ``modulus`` is the counter's range (16 for the ICD's 4-bit counter). Returns the
        outcome and how many counter values were skipped (0 unless SKIPPED).
        """
        counter %= modulus
        last = self._last.get(arbitration_id)
        self._last[arbitration_id] = counter
        if last is None:
            return CounterCheck.FIRST, 0
        delta = (counter - last) % modulus
        if delta == 1:
            return CounterCheck.OK, 0
        if delta == 0:
            return CounterCheck.REPEATED, 0
        return CounterCheck.SKIPPED, delta - 1

    def reset(self) -> None:
        """Forget every ID: the next frame of each is accepted as the first."""
        self._last.clear()
