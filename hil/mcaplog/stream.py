"""A run's MCAP read as a stream: its records one at a time, in ``seq`` order.

:func:`stream_run` opens a finalized (indexed) run log and returns a
:class:`RunStream`: the run info, metadata, attachments and raw frame counts
at once (from the summary section and the index), then
:meth:`RunStream.records`, one pass over the file that yields each
:class:`FrameRecord` and :class:`PeriodRecord` (the period's ``/bench/timing``
merged back) as it is decoded. What the pass meets besides records (the run
end, the stored summary, gate status and events, log lines) is kept on the
stream; they are small. So a reader holds one chunk of the file and what it
summarises, not the run: ``hil check`` and ``hil report`` stay in bounded
memory however long the run was (``docs/mcap.md``).

The bench writes records in ``seq`` order; the stream checks it, putting
records back in order within :data:`REORDER_WINDOW` and refusing a file whose
records stray further (:class:`McapError`).
"""

from __future__ import annotations

import contextlib
import heapq
import logging
import os
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError as LibMcapError
from mcap.reader import McapReader, make_reader
from mcap.records import Chunk
from mcap.stream_reader import CRCValidationError, get_chunk_data_stream
from mcap.summary import Summary

from hil.errors import McapError
from hil.mcaplog import layout
from hil.records import (
    FaultRecord,
    FrameRecord,
    PeriodRecord,
    RunEnd,
    RunInfo,
    RunRecord,
    TimelineRecord,
)

log = logging.getLogger(__name__)

REORDER_WINDOW = 4096  # records the stream may put back in seq order
_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_RECORD_LEN = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, offset_start, crc
_FOOTER_OPCODE = 0x02
_MESSAGE_OPCODE = 0x05
_RECORD_PREFIX_LEN = 9
_PREFIX = struct.Struct("<BQ")
_U16 = struct.Struct("<H")
_U64 = struct.Struct("<Q")

# string-typed fields (left alone when turning non-finite tokens back into floats)
_FRAME_STR_FIELDS = frozenset({"direction", "message", "errors", "data"})
_PERIOD_STR_FIELDS = frozenset({"suppressed"})
_INFO_STR_FIELDS = frozenset({"scenario", "time_mode", "required_gates", "injections"})
_END_STR_FIELDS = frozenset({"stop_reason"})
_EVENT_STR_FIELDS = frozenset({"gate", "verdict"})

Record = FrameRecord | PeriodRecord
AnyRecord = RunRecord


def hint(path: Path) -> str:
    return f"run `hil recover {path}` to rewrite it into a valid file"


def check_complete(path: Path) -> None:
    """Refuse a file without the trailing footer and magic (truncated by a killed run)."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(len(_MAGIC))
            if head != _MAGIC:
                raise McapError(f"{path}: not an MCAP file (bad magic {head[:8]!r})")
            if size < 2 * len(_MAGIC) + _FOOTER_RECORD_LEN:
                raise McapError(f"{path}: truncated MCAP ({size} bytes, no footer); {hint(path)}")
            f.seek(size - len(_MAGIC) - _FOOTER_RECORD_LEN)
            tail = f.read()
    except FileNotFoundError as exc:
        raise McapError(f"{path}: no such file") from exc
    except IsADirectoryError as exc:
        raise McapError(f"{path}: is a directory, not an MCAP file") from exc
    except OSError as exc:
        raise McapError(f"{path}: cannot read: {exc.strerror}") from exc
    opcode, length = struct.unpack_from("<BQ", tail)
    if tail[-len(_MAGIC):] != _MAGIC or opcode != _FOOTER_OPCODE or length != 20:
        raise McapError(f"{path}: truncated MCAP (no footer at the end: the writer did not "
                        f"finish, e.g. the run was killed); {hint(path)}")


_LIBRARY_ERRORS = (LibMcapError, CRCValidationError, zstandard.ZstdError, struct.error,
                   ValueError, KeyError, IndexError, EOFError, RuntimeError, UnicodeDecodeError)


@contextlib.contextmanager
def _reading(path: Path) -> Iterator[None]:
    """What the mcap library, zstandard or the OS raise while reading ``path``, as McapError."""
    try:
        yield
    except McapError:
        raise
    except _LIBRARY_ERRORS as exc:
        raise McapError(f"{path}: corrupt MCAP ({exc}); {hint(path)}") from exc
    except OSError as exc:
        raise McapError(f"{path}: cannot read: {exc}") from exc


class RunStream:
    """One finalized run log, read as a stream (see the module docstring).

    After :meth:`records` is exhausted: ``end`` (None when the run was killed),
    ``summary`` (the one the bench stored, if any), ``gate_events`` (in ``seq``
    order); with ``keep_all`` also every ``/gates/status`` message (one a
    simulated second) and every ``/log`` line (:func:`hil.mcaplog.reader.read_run`
    keeps them), else only the last of each, so that a long run's pass stays
    bounded. A new call of :meth:`records` starts a new pass and resets them;
    run one pass at a time.
    """

    def __init__(self, path: Path, *, fast: bool = True, keep_all: bool = False) -> None:
        check_complete(path)
        self.path = path
        self._fast = fast
        self._keep_all = keep_all
        self.end: RunEnd | None = None
        self.summary: dict[str, Any] | None = None
        self.gate_status: list[dict[str, Any]] = []
        self.gate_events: list[dict[str, Any]] = []
        self.fault_events: list[dict[str, Any]] = []  # /bench/faults, in file order
        self.timeline: list[TimelineRecord] = []  # /bench/timeline, in file order
        self.logs: list[dict[str, Any]] = []
        self.frame_counts = {"rx": 0, "tx": 0}  # decoded frames per direction (after a pass)
        self.periods_read = 0
        with _reading(path), open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            self._summary = reader.get_summary()
            self.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            self.attachments: dict[str, bytes] = {}
            self.attachment_media_types: dict[str, str] = {}
            for a in reader.iter_attachments():
                self.attachments[a.name] = a.data
                self.attachment_media_types[a.name] = a.media_type
            self.raw_counts = {"rx": 0, "tx": 0}
            self._can_ids: dict[int, str] = {}
            self._topics: list[str] | None = None
            if self._summary is not None:
                self._can_ids = {c.id: c.topic for c in self._summary.channels.values()
                                 if c.topic in layout.TOPIC_CAN.values()}
                if self._summary.statistics is not None:
                    counts = self._summary.statistics.channel_message_counts
                    for cid, topic in self._can_ids.items():
                        self.raw_counts[topic.rsplit("/", 1)[1]] = counts.get(cid, 0)
                self._topics = [c.topic for c in self._summary.channels.values()
                                if c.id not in self._can_ids]
            info = None
            for _s, _c, message in reader.iter_messages(topics=[layout.TOPIC_RUN_INFO]):
                d = layout.untokenize_fields(layout.loads(message.data), _INFO_STR_FIELDS)
                info = RunInfo.from_json(d)
                break
        if info is None:
            raise McapError(f"{path}: no {layout.TOPIC_RUN_INFO} record: not a run log of "
                            "this bench")
        self.info: RunInfo = info

    # --- the pass ---------------------------------------------------------------------------

    def records(self) -> Iterator[Record]:
        """Frames and periods in ``seq`` order, decoded one at a time."""
        for rec in self.all_records():
            if isinstance(rec, FrameRecord | PeriodRecord):
                yield rec

    def all_records(self) -> Iterator[AnyRecord]:
        """Frames, periods, the fault injections' starts and ends and the timeline's events
        (what the gates are fed), in ``seq`` order. (A file written before the fault records
        were numbered has its ``/bench/faults`` in ``fault_events`` only.)"""
        self.end, self.summary = None, None
        self.gate_status, self.gate_events, self.logs = [], [], []
        self.fault_events = []
        self.timeline = []
        self.frame_counts = {"rx": 0, "tx": 0}
        self.periods_read = 0
        self._last_seq: int | None = None
        heap: list[tuple[int, int, AnyRecord]] = []
        order = 0  # ties in seq: first read, first out
        with _reading(self.path), open(self.path, "rb") as f:
            for rec in self._records_in_file_order(f):
                order += 1
                heapq.heappush(heap, (rec.seq, order, rec))
                if len(heap) > REORDER_WINDOW:
                    yield self._release(heapq.heappop(heap)[2])
        while heap:
            yield self._release(heapq.heappop(heap)[2])
        self.gate_events.sort(key=lambda e: e["seq"])
        decoded = self.frame_counts
        if self._summary is not None and any(decoded.get(k, 0) != v
                                             for k, v in self.raw_counts.items()):
            log.warning("%s: raw frame counts %s differ from decoded frame counts %s",
                        self.path, self.raw_counts, decoded)

    def _release(self, rec: AnyRecord) -> AnyRecord:
        """The next record out of the reorder buffer, counted; refused if out of order."""
        if self._last_seq is not None and rec.seq < self._last_seq:
            raise McapError(f"{self.path}: record seq {rec.seq} after seq {self._last_seq}: "
                            f"the records are out of order by more than {REORDER_WINDOW}")
        if isinstance(rec, FrameRecord):
            self.frame_counts[rec.direction] = self.frame_counts.get(rec.direction, 0) + 1
        elif isinstance(rec, PeriodRecord):
            self.periods_read += 1
        self._last_seq = rec.seq
        return rec

    def _messages(self, f: IO[bytes]) -> Iterator[tuple[str, int, bytes]]:
        reader = make_reader(f, validate_crcs=True)
        if self._summary is not None and self._summary.chunk_indexes and self._fast:
            return _scan_chunks(f, self._summary, set(self._can_ids))
        return _library_messages(reader, self._topics)

    def _records_in_file_order(self, f: IO[bytes]) -> Iterator[AnyRecord]:
        states: dict[int, dict[str, Any]] = {}  # plant states waiting for their timing
        missing = orphans = 0
        for topic, log_time, data in self._messages(f):
            try:
                d = layout.loads(data)
                plain = not layout.has_tokens(data)
                if topic.startswith(layout.FRAMES_PREFIX):
                    yield FrameRecord.from_json(
                        d if plain else layout.untokenize_fields(d, _FRAME_STR_FIELDS))
                elif topic == layout.TOPIC_PLANT_STATE:
                    for seq in [s for s in states if s < d["seq"]]:  # its timing never came
                        missing += 1
                        yield _period(states.pop(seq), None)
                    states[d["seq"]] = d if plain else layout.untokenize_fields(
                        d, _PERIOD_STR_FIELDS)
                elif topic == layout.TOPIC_FAULTS:
                    event = d if plain else layout.untokenize_fields(
                        d, frozenset({"event", "injection"}))
                    self.fault_events.append(event)
                    if "seq" in event:
                        yield FaultRecord.from_json(event)
                elif topic == layout.TOPIC_TIMELINE:
                    event = TimelineRecord.from_json(d if plain else layout.untokenize_fields(
                        d, frozenset({"kind", "detail"})))
                    self.timeline.append(event)
                    yield event
                elif topic == layout.TOPIC_TIMING:
                    state = states.pop(d["seq"], None)
                    if state is None:
                        orphans += 1
                    else:
                        yield _period(state, d)
                else:
                    self._other(topic, d, plain)
            except (ValueError, KeyError, TypeError) as exc:
                raise McapError(f"{self.path}: bad record on {topic} (log time "
                                f"{log_time} ns): {exc!r}") from exc
        for seq in sorted(states):
            missing += 1
            yield _period(states.pop(seq), None)
        if missing:
            log.warning("%s: %d plant-state records without their /bench/timing record",
                        self.path, missing)
        if orphans:
            log.warning("%s: %d /bench/timing records without a plant-state record",
                        self.path, orphans)

    def _other(self, topic: str, d: Any, plain: bool) -> None:
        """A message that is not a record: kept on the stream (all small)."""
        if topic == layout.TOPIC_GATE_STATUS:
            if not self._keep_all:
                self.gate_status.clear()
            self.gate_status.append(d if plain else layout.untokenize_fields(
                d, frozenset({"statuses"})))
        elif topic == layout.TOPIC_GATE_EVENTS:
            self.gate_events.append(d if plain else layout.untokenize_fields(
                d, _EVENT_STR_FIELDS))
        elif topic == layout.TOPIC_LOG:
            if not self._keep_all:
                self.logs.clear()
            self.logs.append({"sim_time_s": layout.untokenize(d["sim_time_s"]),
                              "level": d["python_level"], "name": d["name"],
                              "message": d["message"], "foxglove_level": d["level"]})
        elif topic == layout.TOPIC_RUN_END:
            self.end = RunEnd.from_json(d if plain else layout.untokenize_fields(
                d, _END_STR_FIELDS))
        elif topic == layout.TOPIC_SUMMARY:
            self.summary = d if plain else layout.untokenize(d)
        elif topic not in (layout.TOPIC_RUN_INFO, layout.TOPIC_LIMITS):
            log.debug("%s: ignoring unknown topic %s", self.path, topic)


def _period(state: dict[str, Any], timing: dict[str, Any] | None) -> PeriodRecord:
    if timing is None:
        return PeriodRecord.from_json({**state, "tick_lateness_ns": [], "tick_overruns": 0})
    # fields absent from files written before they were measured keep their defaults
    return PeriodRecord.from_json({
        **state, "tick_lateness_ns": timing["tick_lateness_ns"],
        "tick_overruns": timing["tick_overruns"],
        **{k: timing[k] for k in layout.TIMING_FIELDS[2:] if k in timing}})


def stream_run(path: str | os.PathLike[str], *, fast: bool = True,
               keep_all: bool = False) -> RunStream:
    """Open a finalized run log for streaming; :class:`McapError` for a missing, truncated or
    corrupt file. ``fast=False`` reads the messages through ``mcap``'s own iterator (the
    reference the fast chunk scan is tested against); ``keep_all``: see
    :class:`RunStream`."""
    return RunStream(Path(path), fast=fast, keep_all=keep_all)


def _library_messages(reader: McapReader, topics: list[str] | None
                      ) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time, payload) of the JSON messages, in file order, through ``mcap``."""
    for _schema, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
        if channel.topic not in layout.TOPIC_CAN.values():
            yield channel.topic, message.log_time, message.data


def _scan_chunks(f: IO[bytes], summary: Summary, skip_channels: set[int]
                 ) -> Iterator[tuple[str, int, bytes]]:
    """The same as :func:`_library_messages`, three times faster.

    ``mcap``'s chunk parser reads every field of every message through Python
    calls (70 % of a read here); this walks the chunks of the summary's chunk
    index and slices the message records of the MCAP spec (opcode u8, length
    u64; channel id u16, sequence u32, log time u64, publish time u64, data)
    out of the decompressed chunk, skipping the raw ``/can/*`` messages
    without copying them. ``tests/test_mcaplog_reader.py`` checks that both
    give the same records.
    """
    topics = {cid: c.topic for cid, c in summary.channels.items()}
    for index in sorted(summary.chunk_indexes, key=lambda ci: ci.chunk_start_offset):
        f.seek(index.chunk_start_offset + _RECORD_PREFIX_LEN)
        chunk = Chunk.read(ReadDataStream(f))
        if chunk.compression == "zstd":
            data = zstandard.ZstdDecompressor().decompress(
                chunk.data, max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "":
            data = chunk.data
        else:  # lz4: not written by this bench; let the library handle it
            stream, _ = get_chunk_data_stream(chunk)
            data = stream.read(chunk.uncompressed_size)
        if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
            raise ValueError(f"chunk at offset {index.chunk_start_offset}: CRC mismatch")
        pos, end = 0, len(data)
        while pos < end:
            opcode, length = _PREFIX.unpack_from(data, pos)
            pos += _RECORD_PREFIX_LEN
            if opcode == _MESSAGE_OPCODE:
                (channel_id,) = _U16.unpack_from(data, pos)
                if channel_id not in skip_channels:
                    (log_time,) = _U64.unpack_from(data, pos + 6)
                    yield topics[channel_id], log_time, data[pos + 22:pos + length]
            pos += length
