"""The reference controller's transmit side: clip, encode, corrupt on request, send.

Every value is clamped to its signal's DBC range before encoding (the law's outputs
can leave it, a frame never does); a value the codec still refuses (only a non-finite
one can be) is never sent. The ``bad-crc`` fault variant flips the CRC byte of every
n-th frame that has one. A failed send is counted and logged; nothing here raises.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Protocol

import can

from hil.codec import Codec
from hil.dbcattrs import signal_bounds
from hil.errors import CodecError

logger = logging.getLogger(__name__)

BAD_CRC_XOR = 0xFF  # what the bad-crc fault variant does to the CRC byte


class SendCounts(Protocol):
    """Where the sender counts what went wrong (the controller's run summary)."""

    send_errors: int
    frames_corrupted: int


class FrameSender:
    """Sends the controller's frames ``names`` on ``bus`` (see the module docstring).

    ``stuck_counter`` sends every frame with alive counter 0; ``bad_crc_every`` (0: never)
    corrupts every n-th frame sent.
    """

    def __init__(self, bus: can.BusABC, codec: Codec, names: tuple[str, ...],
                 counts: SendCounts, *, stuck_counter: bool = False,
                 bad_crc_every: int = 0) -> None:
        self.bus, self.codec, self.counts = bus, codec, counts
        self.counter = 0 if stuck_counter else None
        self.bad_crc_every = bad_crc_every
        self.frames = 0  # frames encoded for sending
        self._ranges = {name: {s.name: signal_bounds(s)
                               for s in codec.db.get_message_by_name(name).signals}
                        for name in names}

    def send(self, name: str, signals: Mapping[str, float]) -> bool:
        """Clip, encode and send one frame; whether it went out."""
        ranges = self._ranges[name]
        clipped = {k: min(max(v, ranges[k][0]), ranges[k][1]) for k, v in signals.items()}
        try:
            msg = self.codec.encode(name, clipped, counter=self.counter)
        except CodecError as exc:  # only a non-finite value can get here: never send it
            self.counts.send_errors += 1
            logger.error("cannot encode %s %s: %s", name, clipped, exc)
            return False
        self.frames += 1
        every = self.bad_crc_every
        if every and self.frames % every == 0:
            protection = self.codec.protection(name)
            if protection.has_crc:  # a frame without a CRC is sent as is
                msg.data[protection.crc_byte] ^= BAD_CRC_XOR
                self.counts.frames_corrupted += 1
        try:
            self.bus.send(msg)
        except can.CanError as exc:
            self.counts.send_errors += 1
            logger.warning("sending %s failed: %s", name, exc)
            return False
        return True
