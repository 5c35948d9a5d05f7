"""Signal packing compiled from the DBC: cantools' own conversions, without its per-call checks.

cantools' ``Message.encode`` spends most of its ~4 us per frame on
generality (choices, multiplexing, both byte orders through bitstruct); the
bench sends five frames per 10 ms period on its hot path. For a message whose
signals are all little-endian (Intel) integers (enums included) without
multiplexing, the
payload is the OR of each signal's raw value shifted to its start bit, so
:func:`compile_message` turns the DBC layout into a list of (conversion,
shift, mask) once and packs with integer arithmetic. The raw values come
from the signal's own cantools conversion (``numeric_scaled_to_raw``, the call
cantools makes), so the bytes are cantools' bytes; ``tests/test_fastpack.py``
checks that on every message of the DBC with fuzzed values. Any other layout
gets ``None`` and the codec packs it with cantools.

Decoding is the reverse (``raw_to_scaled``, cantools' own call, with two's
complement for signed signals).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from cantools.database.can import Message as DbcMessage


@dataclass(frozen=True, slots=True)
class _Field:
    name: str
    to_raw: Callable[[float], int | float]
    to_scaled: Callable[..., Any]
    shift: int
    mask: int
    sign_bit: int  # 0 for unsigned signals
    lo: float  # the DBC range with cantools' encode tolerance: pack_checked refuses outside
    hi: float


class FastMessage:
    """Pack and unpack one message's payload (8 bytes, little-endian integer signals)."""

    def __init__(self, fields: tuple[_Field, ...], length: int, counter_signal: str | None,
                 crc_signal: str | None) -> None:
        self.fields = fields
        self.length = length
        # E2E fields are filled by pack_checked itself: the counter from its argument, CRC 0
        self.payload = tuple(f for f in fields if f.name not in (counter_signal, crc_signal))
        counter = [f for f in fields if f.name == counter_signal]
        self.counter_shift = counter[0].shift if counter else -1
        self.counter_mask = counter[0].mask if counter else 0

    def pack_checked(self, values: Mapping[str, float], counter: int) -> bytearray | None:
        """Pack the payload signals in ``values`` plus ``counter`` (CRC byte left 0).

        None when ``values`` is not exactly the payload signals, each a number in its
        DBC range: the caller then finds out what is wrong, on its slow path.
        """
        if len(values) != len(self.payload):
            return None
        word = (counter & self.counter_mask) << self.counter_shift if self.counter_shift >= 0 \
            else 0
        try:
            for f in self.payload:
                v = values[f.name]
                if not f.lo <= v <= f.hi:  # NaN fails too
                    return None
                word |= (f.to_raw(v) & f.mask) << f.shift  # type: ignore[operator]
        except (KeyError, TypeError):
            return None
        return bytearray(word.to_bytes(self.length, "little"))

    def pack(self, values: Mapping[str, float]) -> bytearray:
        """The payload of ``values`` (every signal of the message, physical, in range)."""
        word = 0
        for f in self.fields:
            word |= (f.to_raw(values[f.name]) & f.mask) << f.shift  # type: ignore[operator]
        return bytearray(word.to_bytes(self.length, "little"))

    def unpack(self, payload: bytes) -> dict[str, float]:
        """Physical values of every signal (enums as raw numbers), as cantools decodes them."""
        word = int.from_bytes(payload, "little")
        out: dict[str, float] = {}
        for f in self.fields:
            raw = (word >> f.shift) & f.mask
            if f.sign_bit and raw & f.sign_bit:
                raw -= f.mask + 1
            out[f.name] = f.to_scaled(raw, False)
        return out


def compile_message(message: DbcMessage, *, ranges: Mapping[str, tuple[float, float]] | None = None,
                    counter_signal: str | None = None, crc_signal: str | None = None
                    ) -> FastMessage | None:
    """The fast packer for ``message``, or None when its layout needs cantools.

    ``ranges`` (physical, tolerance included) bound what :meth:`FastMessage.pack_checked`
    accepts; a signal without one accepts any value.
    """
    ranges = ranges or {}
    if message.is_multiplexed() or message.length > 8:
        return None
    fields = []
    for sig in message.signals:
        conv = sig.conversion
        if sig.byte_order != "little_endian" or conv.is_float or sig.length > 64:
            return None
        fields.append(_Field(
            name=sig.name, to_raw=conv.numeric_scaled_to_raw, to_scaled=conv.raw_to_scaled,
            shift=sig.start, mask=(1 << sig.length) - 1,
            sign_bit=(1 << (sig.length - 1)) if sig.is_signed else 0,
            lo=ranges.get(sig.name, (-math.inf, math.inf))[0],
            hi=ranges.get(sig.name, (-math.inf, math.inf))[1]))
    return FastMessage(tuple(fields), message.length, counter_signal, crc_signal)
