"""The bench's side of the bus: encode and send, receive and decode, one frame at a time.

The port is polled by the loop that owns it (no thread: threads fight the loop
for the GIL). It turns each frame into a :class:`~hil.records.FrameRecord` and
hands it on through ``on_tx`` / ``on_rx``; a send that fails or a receive that
errors is counted in :class:`PortCounters`, logged, and the run goes on.

A period's frames go out as a burst (:meth:`FramePort.transmit`, one after the
other) and are recorded after the last one (:meth:`FramePort.record_sent`), so
the controller has the whole period, clock included, while the bench makes the
records and the gates read them; the records (and their order) are the same as
sending and recording one frame at a time.

``udp_multicast`` loops the bench's own transmissions back to it: the port
remembers its last 64 payloads and drops their echoes (counted in
``own_echoes``), so they never appear as received frames.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import can

from hil.codec import Codec, Decoded
from hil.recorder import rx_frame_record, tx_frame_record
from hil.records import FrameRecord

log = logging.getLogger(__name__)

ECHO_MEMORY = 64  # own payloads remembered for echo filtering
MAX_STAMP_AGE_NS = 500_000_000  # kernel receive stamps further from now are not trusted


@dataclass(frozen=True)
class Sent:
    """A frame that went out and is not yet recorded (:meth:`FramePort.transmit`)."""

    name: str
    msg: can.Message
    wall_time_ns: int
    sim_time_s: float


@dataclass
class PortCounters:
    frames_rx: int = 0
    frames_tx: int = 0
    frames_dropped: int = 0  # sends that failed and receives that errored
    frames_invalid: int = 0  # received frames with a decode error
    own_echoes: int = 0
    kernel_stamps: int = 0  # received frames timed by the kernel's receive timestamp


class FramePort:
    """Send and receive frames on ``bus`` through ``codec`` (see the module docstring)."""

    def __init__(self, bus: can.BusABC, codec: Codec, clock: str | None = None, *,
                 sim_time_s: Callable[[int | None], float],
                 on_tx: Callable[[FrameRecord], None],
                 on_rx: Callable[[FrameRecord, Decoded], None],
                 clock_ns: Callable[[], int],
                 counters: PortCounters | None = None) -> None:
        self.bus, self.codec, self.clock_ns = bus, codec, clock_ns
        self._sim_time_s, self._on_tx, self._on_rx = sim_time_s, on_tx, on_rx
        self.counters = counters if counters is not None else PortCounters()
        self._recent_tx: deque[tuple[int, bytes]] = deque(maxlen=ECHO_MEMORY)
        self._last_clock: tuple[int, bytes] | None = None
        self.clock_id = codec.frame_id(clock) if clock is not None else -1

    def send(self, name: str, signals: Mapping[str, float]) -> bytes | None:
        """Encode and send one frame; its payload, or None when the send failed."""
        return self.send_encoded(name, signals, self.codec.encode(name, signals))

    def send_encoded(self, name: str, signals: Mapping[str, float],
                     msg: can.Message) -> bytes | None:
        """Send and record a frame encoded beforehand (``codec.encode(name, signals)``)."""
        sent = self.transmit(name, msg)
        return self.record_sent(sent, signals) if sent is not None else None

    def transmit(self, name: str, msg: can.Message) -> Sent | None:
        """Send a frame encoded beforehand, not yet recorded (None: the send failed).

        Every :class:`Sent` must be handed to :meth:`record_sent` before the port
        receives again.
        """
        wall_ns = self.clock_ns()
        try:
            self.bus.send(msg, timeout=0.0)
        except can.CanError as exc:
            self.counters.frames_dropped += 1
            log.warning("send %s failed: %s", name, exc)
            return None
        self.counters.frames_tx += 1
        key = (msg.arbitration_id, bytes(msg.data))
        self._recent_tx.append(key)
        if msg.arbitration_id == self.clock_id:
            self._last_clock = key
        return Sent(name, msg, wall_ns, self._sim_time_s(None))

    def record_sent(self, sent: Sent, signals: Mapping[str, float]) -> bytes:
        """Record a frame :meth:`transmit` sent; its payload."""
        rec = tx_frame_record(sent.name, signals, sent.msg, sent.sim_time_s,
                              sent.wall_time_ns, self.codec)
        self._on_tx(rec)
        return rec.data

    def clock_delivered(self) -> bool | None:
        """Has the bus looped the last clock frame back to the bench (so every node has it)?

        None when the bus loops nothing back (SocketCAN without
        ``receive_own_messages``: delivery cannot be seen from here).
        """
        if self.counters.own_echoes == 0 or self._last_clock is None:
            return None
        return self._last_clock not in self._recent_tx

    def poll(self, timeout_s: float | None) -> bool:
        """Receive one frame (waiting up to ``timeout_s``); False when none came."""
        try:
            msg = self.bus.recv(timeout=timeout_s)
        except can.CanError as exc:
            log.warning("receive failed: %s", exc)
            self.counters.frames_dropped += 1
            return False
        if msg is None:
            return False
        self._handle(msg)
        return True

    def drain(self) -> None:
        """Receive everything already queued, without waiting."""
        while self.poll(0.0):
            pass

    def _handle(self, msg: can.Message) -> None:
        data = bytes(msg.data)
        key = (msg.arbitration_id, data)
        if key in self._recent_tx and not msg.is_error_frame:
            self._recent_tx.remove(key)
            self.counters.own_echoes += 1
            return
        now_ns = self.clock_ns()
        wall_ns = self._received_at(msg, now_ns)
        self.counters.frames_rx += 1
        decoded = self.codec.decode(msg)
        if decoded.errors:
            self.counters.frames_invalid += 1
        self._on_rx(rx_frame_record(msg, decoded, self._sim_time_s(wall_ns), wall_ns), decoded)

    def _received_at(self, msg: can.Message, now_ns: int) -> int:
        """The frame's kernel receive time on the bench's clock, or ``now_ns`` without one.

        SocketCAN and udp_multicast stamp each frame in the kernel (``SO_TIMESTAMPNS``,
        the realtime clock); the offset to the bench's monotonic clock is refreshed
        with every frame, so clock steps cannot accumulate. A stamp more than
        ``MAX_STAMP_AGE_NS`` from now (or none) is not trusted.
        """
        ts = msg.timestamp
        if not ts:
            return now_ns
        offset = time.time_ns() - self.clock_ns()
        stamped = round(ts * 1e9) - offset
        if abs(now_ns - stamped) > MAX_STAMP_AGE_NS:
            return now_ns
        self.counters.kernel_stamps += 1
        return min(stamped, now_ns)
