"""Write one run to an MCAP file, in the layout of :mod:`hil.mcaplog.layout`.

:class:`RunLogWriter` has an explicit lifecycle like ``mcap.writer.Writer``::

    w = RunLogWriter(path, metadata={...}, attachments=[...])   # opens the file
    w.start(info)                                              # header, metadata, attachments
    w.write_frame(rec); w.write_period(rec); ...               # any order, seq order preferred
    w.finish(end, summary)                                     # run end, summary, index; closes

It encodes in the calling thread; the bench does not call it on its hot path
but through :class:`hil.mcaplog.sink.ProcessLogSink`, which runs this writer
in a child process. Chunks are zstd-compressed and cut by size
(``chunk_size``) and by age: no message waits in memory longer than
``flush_interval_s`` once a later write or :meth:`flush_if_due` comes along,
so a killed run loses at most that much (see ``docs/mcap.md``).

With a ``live`` tap (:class:`hil.live.server.LiveServer`), every channel the
file gets is also advertised there and every message published there as it
is written: same topic, schema, encoding, payload and log time. The file is
the record; a tap that fails is dropped with one warning and the file goes on.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any, Protocol

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap.writer import Writer as McapWriter

from hil import __version__
from hil.errors import McapError
from hil.mcaplog import layout, limits
from hil.mcaplog.canframe import can_frame_encoder
from hil.mcaplog.metadata import Attachments, Metadata, check_attachments, check_metadata
from hil.records import FrameRecord, PeriodRecord, RunEnd, RunInfo, TimelineRecord

log = logging.getLogger(__name__)

DEFAULT_CHUNK_SIZE = 1 << 20  # uncompressed bytes per chunk, at most (plus one message)
DEFAULT_FLUSH_INTERVAL_S = 0.5  # well inside bench.md's "at most the last second is lost"

_MAX_LOG_NS = 2**64 - 1  # MCAP timestamps are uint64
_MESSAGE_OVERHEAD_BYTES = 31  # a message record's opcode, length and fixed fields


class LiveTap(Protocol):
    """Where the writer mirrors its channels and messages (``hil.live.server.LiveServer``)."""

    def add_channel(self, channel_id: int, topic: str, message_encoding: str, *,
                    schema_name: str, schema_encoding: str, schema_data: bytes,
                    metadata: Mapping[str, str] | None = None) -> None: ...
    def publish(self, channel_id: int, log_time_ns: int, data: bytes) -> None: ...
    def broadcast_time(self, time_ns: int) -> None: ...


class RunLogWriter:
    """Writes the records of one run to ``path`` (see the module docstring)."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Metadata,
        attachments: Attachments,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        live: LiveTap | None = None,
    ) -> None:
        if not flush_interval_s > 0:
            raise McapError(f"flush_interval_s must be > 0, got {flush_interval_s}")
        self._metadata = check_metadata(metadata)
        self._attachments = check_attachments(attachments)
        self.path = Path(path)
        self._clock_ns = clock_ns
        self._flush_interval_ns = int(flush_interval_s * 1e9)
        try:
            self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 (closed by finish)
        except OSError as exc:
            raise McapError(f"cannot create MCAP log {self.path}: {exc.strerror}") from exc
        # mcap's own size cut could fall between the two messages of one record, so it is
        # disabled; _cut_if_due() cuts by size and age between records instead
        self._mcap = McapWriter(self._file, chunk_size=1 << 62, compression=CompressionType.ZSTD)
        self._chunk_size = chunk_size
        self._chunk_bytes = 0
        self._state = "created"
        self._schemas: dict[str, tuple[int, str, bytes]] = {}  # name -> (id, encoding, data)
        self._live = live
        self._limits: dict[str, float] = {}
        self._limits_second: float | None = None
        self._channels: dict[str, int] = {}
        self._frame_channels: dict[tuple[str, str | None], int] = {}
        self._can_encode: Callable[[FrameRecord], bytes] | None = None
        self._last_log_ns = 0
        self._flush_due_ns: int | None = None
        self._warned_long_payload = False
        self.messages_written = 0
        self.chunks_flushed = 0

    # --- lifecycle ------------------------------------------------------------------------

    def start(self, info: RunInfo) -> None:
        """Write header, schemas, metadata, attachments and the run info; flush them to disk."""
        self._require("created", "start")
        try:
            self._mcap.start(profile=layout.PROFILE,
                             library=f"ebike-hil/{__version__} {LIBRARY_IDENTIFIER}")
            self._register_schema(layout.CAN_FRAME_SCHEMA_NAME, SchemaEncoding.ROS2,
                                  layout.CAN_FRAME_MSGDEF.encode())
            self._can_encode = can_frame_encoder()
            for direction, topic in layout.TOPIC_CAN.items():
                self._register_channel(topic, MessageEncoding.CDR, layout.CAN_FRAME_SCHEMA_NAME,
                                       {"direction": direction})
            for name in layout.JSON_SCHEMAS:
                self._register_schema(name, SchemaEncoding.JSONSchema, layout.schema_bytes(name))
            mono_ns, unix_ns = time.monotonic_ns(), time.time_ns()
            clock_meta = {"layout_version": layout.LAYOUT_VERSION,
                          "publish_time": "time.monotonic_ns() of the bench process",
                          "unix_minus_monotonic_ns": str(unix_ns - mono_ns)}
            for topic, schema in layout.TOPIC_SCHEMAS.items():
                meta = clock_meta if topic == layout.TOPIC_RUN_INFO else {}
                self._register_channel(topic, MessageEncoding.JSON, schema, meta)
            self._limits = limits.limit_lines(info.thresholds)
            for name, record in self._metadata.items():
                self._mcap.add_metadata(name, record)
            for name, media_type, data in self._attachments:
                self._mcap.add_attachment(create_time=unix_ns, log_time=0, name=name,
                                          media_type=media_type, data=data)
            self._state = "started"
            self._write_record("start", layout.TOPIC_RUN_INFO, 0, 0.0, info.to_json())
            self.flush()
        except OSError as exc:
            raise McapError(f"writing {self.path} failed: {exc}") from exc

    def finish(self, end: RunEnd, summary: dict[str, Any] | None = None) -> None:
        """Write the run end (and the summary), the index and the footer; close the file."""
        self._write_record("finish", layout.TOPIC_RUN_END, end.seq, end.sim_time_s, end.to_json())
        if summary is not None:
            self._write_record("finish", layout.TOPIC_SUMMARY, end.seq, end.sim_time_s, summary)
        self._close()

    def finish_incomplete(self, reason: str) -> None:
        """Finalize a run that ended without :meth:`finish` (the bench died): a valid,
        indexed file without ``/bench/run_end``; a ``/log`` line says why."""
        if self._state == "created":
            self.start_empty()
        if self._state != "started":
            return
        self.write_log(self._last_log_ns / 1e9, logging.ERROR, __name__,
                       f"run log finalized without a run end: {reason}")
        self._close()

    def start_empty(self) -> None:
        """Start a file whose run info never arrived (only for :meth:`finish_incomplete`)."""
        self._require("created", "start_empty")
        info = RunInfo(scenario="", time_mode="", time_scale=0, tick_hz=0.0, duration_s=0.0,
                       required_gates=(), thresholds={})
        self.start(info)

    def abort(self) -> None:
        """Close the file without finalizing it (it is then a truncated MCAP)."""
        if self._state != "closed":
            self._state = "closed"
            self._file.close()

    @property
    def closed(self) -> bool:
        return self._state == "closed"

    def __enter__(self) -> RunLogWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if self._state != "closed":
            self.finish_incomplete(f"writer context left by {exc_type!r}" if exc_type
                                   else "writer context left without finish()")

    # --- records --------------------------------------------------------------------------

    def write_frame(self, rec: FrameRecord) -> None:
        """One frame: raw ``can_msgs/msg/Frame`` on ``/can/<dir>`` and its JSON on
        ``/frames/<dir>/<Message>``."""
        self._require("started", "write_frame")
        key = (rec.direction, rec.message)
        channel = self._frame_channels.get(key)
        if channel is None:
            channel = self._register_frame_channel(rec.direction, rec.message)
        topic = layout.TOPIC_CAN.get(rec.direction)
        raw = self._encode_raw(rec) if topic is not None else None
        decoded = self._encode(layout.frame_json(rec), rec.seq, rec.sim_time_s)
        log_ns = self._log_time_ns(rec.sim_time_s)
        if topic is not None and raw is not None:
            self._add_bytes(self._channels[topic], log_ns, rec.seq, raw, rec.wall_time_ns)
        self._add_bytes(channel, log_ns, rec.seq, decoded, rec.wall_time_ns)
        self._cut_if_due()

    def write_period(self, rec: PeriodRecord, publish_ns: int | None = None) -> None:
        """Plant state on ``/plant/state``, its tick timing on ``/bench/timing``."""
        self._require("started", "write_period")
        state = layout.period_json(rec)
        timing_fields = {name: state.pop(name) for name in layout.TIMING_FIELDS}
        lateness = timing_fields["tick_lateness_ns"]
        now_ns = self._clock_ns() if publish_ns is None else publish_ns
        timing = {"seq": rec.seq, "sim_time_s": rec.sim_time_s, **timing_fields,
                  "tick_lateness_max_us": max(lateness) / 1e3 if lateness else None}
        state_bytes = self._encode(state, rec.seq, rec.sim_time_s)
        timing_bytes = self._encode(timing, rec.seq, rec.sim_time_s)
        log_ns = self._log_time_ns(rec.sim_time_s)
        self._add_bytes(self._channels[layout.TOPIC_PLANT_STATE], log_ns, rec.seq, state_bytes,
                        now_ns)
        self._add_bytes(self._channels[layout.TOPIC_TIMING], log_ns, rec.seq, timing_bytes,
                        now_ns)
        second = math.floor(rec.sim_time_s) if math.isfinite(rec.sim_time_s) else None
        if second is not None and (self._limits_second is None or second > self._limits_second):
            self._limits_second = second
            self._add_bytes(self._channels[layout.TOPIC_LIMITS], log_ns, rec.seq,
                            layout.dumps({"seq": rec.seq, "sim_time_s": rec.sim_time_s,
                                          **self._limits}), now_ns)
        self._tap("broadcast_time", log_ns)
        self._cut_if_due()

    def write_gate_status(self, seq: int, sim_time_s: float, statuses: dict[str, str],
                          publish_ns: int | None = None) -> None:
        self._write_record("write_gate_status", layout.TOPIC_GATE_STATUS, seq, sim_time_s,
                           {"seq": seq, "sim_time_s": sim_time_s, "statuses": statuses},
                           publish_ns)

    def write_gate_event(self, seq: int, sim_time_s: float, gate: str, verdict: str,
                         detail: dict[str, Any], publish_ns: int | None = None) -> None:
        self._write_record("write_gate_event", layout.TOPIC_GATE_EVENTS, seq, sim_time_s,
                           {"seq": seq, "sim_time_s": sim_time_s, "gate": gate,
                            "verdict": verdict, "detail": detail}, publish_ns)

    def write_fault_event(self, seq: int, sim_time_s: float, event: str,
                          injection: dict[str, Any], publish_ns: int | None = None) -> None:
        """The start or end of a fault injection on ``/bench/faults`` (a numbered record:
        :class:`~hil.records.FaultRecord`)."""
        self._write_record("write_fault_event", layout.TOPIC_FAULTS, seq, sim_time_s,
                           {"seq": seq, "sim_time_s": sim_time_s, "event": event,
                            "injection": injection}, publish_ns)

    def write_timeline_event(self, rec: TimelineRecord, publish_ns: int | None = None) -> None:
        """An event of the rider's timeline on ``/bench/timeline`` (a numbered record:
        :class:`~hil.records.TimelineRecord`)."""
        self._write_record("write_timeline_event", layout.TOPIC_TIMELINE, rec.seq,
                           rec.sim_time_s, rec.to_json(), publish_ns)

    def write_log(self, sim_time_s: float, level: int, name: str, message: str,
                  publish_ns: int | None = None) -> None:
        """A log line in ``foxglove.Log`` shape (timestamp = sim time); ``python_level``
        keeps the :mod:`logging` level."""
        self._require("started", "write_log")  # before the log time can move on
        t_ns = self._log_time_ns(sim_time_s)
        line = {"timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
                "level": layout.foxglove_level(level), "message": message, "name": name,
                "file": "", "line": 0, "sim_time_s": sim_time_s, "python_level": level}
        self._write_record("write_log", layout.TOPIC_LOG, 0, sim_time_s, line, publish_ns)

    # --- flushing -------------------------------------------------------------------------

    def flush(self) -> None:
        """Cut the chunk in progress and hand everything to the OS (no fsync)."""
        if self._state != "started":
            return
        try:
            self._mcap.flush()
        except OSError as exc:
            raise McapError(f"writing {self.path} failed: {exc}") from exc
        if self._flush_due_ns is not None:
            self.chunks_flushed += 1
        self._flush_due_ns = None
        self._chunk_bytes = 0

    def seconds_until_flush(self) -> float | None:
        """Time until the oldest unflushed message is due on disk; None if none is waiting."""
        if self._flush_due_ns is None:
            return None
        return max(0.0, (self._flush_due_ns - self._clock_ns()) / 1e9)

    def flush_if_due(self) -> None:
        if self._flush_due_ns is not None and self._clock_ns() >= self._flush_due_ns:
            self.flush()

    # --- internals ------------------------------------------------------------------------

    def _require(self, state: str, what: str) -> None:
        if self._state != state:
            raise McapError(f"{self.path}: {what}() called on a {self._state} writer")

    def _register_schema(self, name: str, encoding: str, data: bytes) -> None:
        self._schemas[name] = (self._mcap.register_schema(name, encoding, data), encoding, data)

    def _register_channel(self, topic: str, message_encoding: str, schema_name: str,
                          metadata: dict[str, str]) -> int:
        """A channel in the file (and on the live tap, if any); its id."""
        schema_id, schema_encoding, schema_data = self._schemas[schema_name]
        channel = self._mcap.register_channel(topic, message_encoding, schema_id, metadata)
        self._channels[topic] = channel
        self._tap("add_channel", channel, topic, message_encoding, schema_name=schema_name,
                  schema_encoding=schema_encoding, schema_data=schema_data, metadata=metadata)
        return channel

    def _tap(self, method: str, *args: Any, **kwargs: Any) -> None:
        """Call the live tap, if any; if it fails, say so once and write the file without it."""
        if self._live is None:
            return
        try:
            getattr(self._live, method)(*args, **kwargs)
        except Exception as exc:  # the file must not depend on the viewer
            log.warning("live view stopped (the MCAP goes on): %s: %s", type(exc).__name__, exc)
            self._live = None

    def _register_frame_channel(self, direction: str, message: str | None) -> int:
        topic = layout.frames_topic(direction, message)
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._register_channel(topic, MessageEncoding.JSON, "hil.FrameRecord",
                                             {"direction": direction, "message": message or ""})
        self._frame_channels[(direction, message)] = channel
        return channel

    def _log_time_ns(self, sim_time_s: float) -> int:
        t = sim_time_s * 1e9
        t_ns = min(round(t), _MAX_LOG_NS) if math.isfinite(t) else self._last_log_ns
        if t_ns > self._last_log_ns:
            self._last_log_ns = t_ns
        return self._last_log_ns

    def _encode_raw(self, rec: FrameRecord) -> bytes:
        data = rec.data
        if len(data) > layout.CAN_FRAME_DATA_BYTES and not self._warned_long_payload:
            self._warned_long_payload = True
            log.warning("frame 0x%X has %d data bytes; can_msgs/msg/Frame holds 8, so /can/%s "
                        "keeps the first 8 and /frames/* the whole payload",
                        rec.arbitration_id, len(data), rec.direction)
        assert self._can_encode is not None
        try:
            payload = self._can_encode(rec)
        except (ValueError, TypeError, OverflowError) as exc:
            raise McapError(f"frame seq {rec.seq} id 0x{rec.arbitration_id:X} cannot be "
                            f"encoded as {layout.CAN_FRAME_SCHEMA_NAME}: {exc}") from exc
        return payload

    @staticmethod
    def _encode(obj: Any, seq: int, sim_time_s: float) -> bytes:
        try:
            return layout.dumps(obj)
        except (TypeError, ValueError) as exc:
            raise McapError(f"record seq {seq} at t={sim_time_s} s cannot be written as JSON: "
                            f"{exc}") from exc

    def _write_record(self, what: str, topic: str, seq: int, sim_time_s: float,
                      obj: dict[str, Any], publish_ns: int | None = None) -> None:
        """One single-message JSON record on ``topic`` for the method ``what`` (a started
        writer only): encode it, add it, then cut the chunk if it is due."""
        self._require("started", what)
        payload = self._encode(obj, seq, sim_time_s)
        self._add_bytes(self._channels[topic], self._log_time_ns(sim_time_s), seq, payload,
                        self._clock_ns() if publish_ns is None else publish_ns)
        self._cut_if_due()

    def _cut_if_due(self) -> None:
        """Cut the chunk by size or age, only between records (a frame's raw and decoded
        messages, a period's state and timing, always share a chunk)."""
        if self._chunk_bytes >= self._chunk_size or (
                self._flush_due_ns is not None and self._clock_ns() >= self._flush_due_ns):
            self.flush()

    def _add_bytes(self, channel: int, log_ns: int, seq: int, payload: bytes,
                   publish_ns: int) -> None:
        try:
            self._mcap.add_message(channel_id=channel, log_time=log_ns, data=payload,
                                   publish_time=max(0, publish_ns), sequence=seq & 0xFFFFFFFF)
        except OSError as exc:
            raise McapError(f"writing {self.path} failed: {exc}") from exc
        self.messages_written += 1
        self._tap("publish", channel, log_ns, payload)
        self._chunk_bytes += len(payload) + _MESSAGE_OVERHEAD_BYTES
        if self._flush_due_ns is None:
            self._flush_due_ns = self._clock_ns() + self._flush_interval_ns

    def _close(self) -> None:
        try:
            self._mcap.finish()
            self._file.close()
        except OSError as exc:
            raise McapError(f"finalizing {self.path} failed: {exc}") from exc
        finally:
            self._state = "closed"
            if not self._file.closed:
                self._file.close()
