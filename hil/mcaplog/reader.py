"""Read a run back from its MCAP file: the very records the bench emitted.

``read_run(path)`` opens a finalized (indexed) run log with the ``mcap``
library and returns a :class:`RunLog`: the run info, metadata, attachments,
every :class:`FrameRecord` and :class:`PeriodRecord` (timing merged back into
its period), gate status and events, log lines, run end and summary.
``log.records()`` yields frames and periods merged in ``seq`` order, which is
what the gates consume live, so ``hil check`` can replay a run exactly.

A truncated file (a killed run) has no footer; ``read_run`` refuses it with
an :class:`McapError` that says to run ``hil recover`` first.
"""

from __future__ import annotations

import heapq
import logging
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError as LibMcapError
from mcap.reader import McapReader, make_reader
from mcap.records import Chunk
from mcap.stream_reader import CRCValidationError, get_chunk_data_stream
from mcap.summary import Summary

from hil.errors import HilError, McapError
from hil.mcaplog import layout
from hil.records import FrameRecord, PeriodRecord, RunEnd, RunInfo

log = logging.getLogger(__name__)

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


@dataclass
class RunLog:
    """A run read back from MCAP (see the module docstring)."""

    path: Path
    info: RunInfo
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    attachment_media_types: dict[str, str]
    frames: list[FrameRecord]
    periods: list[PeriodRecord]
    end: RunEnd | None
    summary: dict[str, Any] | None
    gate_status: list[dict[str, Any]] = field(default_factory=list)
    gate_events: list[dict[str, Any]] = field(default_factory=list)
    logs: list[dict[str, Any]] = field(default_factory=list)
    raw_counts: dict[str, int] = field(default_factory=dict)

    def records(self) -> Iterator[FrameRecord | PeriodRecord]:
        """Frames and periods merged in ``seq`` order (ties: frames first, stable)."""
        merged: Iterator[FrameRecord | PeriodRecord] = heapq.merge(
            self.frames, self.periods, key=lambda r: r.seq)
        return merged

    def frame_counts(self) -> dict[str, int]:
        """Decoded frames per direction: ``{"rx": n, "tx": n}``."""
        counts = {"rx": 0, "tx": 0}
        for rec in self.frames:
            counts[rec.direction] = counts.get(rec.direction, 0) + 1
        return counts

    def raw_frame_counts(self) -> dict[str, int]:
        """Raw ``can_msgs/msg/Frame`` messages per direction, from the file's statistics."""
        return dict(self.raw_counts)


def _hint(path: Path) -> str:
    return f"run `hil recover {path}` to rewrite it into a valid file"


def _check_complete(path: Path) -> None:
    """Refuse a file without the trailing footer and magic (truncated by a killed run)."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(len(_MAGIC))
            if head != _MAGIC:
                raise McapError(f"{path}: not an MCAP file (bad magic {head[:8]!r})")
            if size < 2 * len(_MAGIC) + _FOOTER_RECORD_LEN:
                raise McapError(f"{path}: truncated MCAP ({size} bytes, no footer); {_hint(path)}")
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
                        f"finish, e.g. the run was killed); {_hint(path)}")


class _Collector:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.info: RunInfo | None = None
        self.frames: list[FrameRecord] = []
        self.states: list[dict[str, Any]] = []
        self.timing: dict[int, dict[str, Any]] = {}
        self.end: RunEnd | None = None
        self.summary: dict[str, Any] | None = None
        self.gate_status: list[dict[str, Any]] = []
        self.gate_events: list[dict[str, Any]] = []
        self.logs: list[dict[str, Any]] = []

    def add(self, topic: str, data: bytes) -> None:
        d = layout.loads(data)
        if not layout.has_tokens(data):
            self._add_plain(topic, d)
        elif topic.startswith(layout.FRAMES_PREFIX):
            self.frames.append(FrameRecord.from_json(
                layout.untokenize_fields(d, _FRAME_STR_FIELDS)))
        elif topic == layout.TOPIC_PLANT_STATE:
            self.states.append(layout.untokenize_fields(d, _PERIOD_STR_FIELDS))
        elif topic == layout.TOPIC_TIMING:
            self.timing[d["seq"]] = d
        elif topic == layout.TOPIC_GATE_STATUS:
            self.gate_status.append(layout.untokenize_fields(d, frozenset({"statuses"})))
        elif topic == layout.TOPIC_GATE_EVENTS:
            self.gate_events.append(layout.untokenize_fields(d, _EVENT_STR_FIELDS))
        elif topic == layout.TOPIC_LOG:
            self.logs.append({"sim_time_s": layout.untokenize(d["sim_time_s"]),
                              "level": d["python_level"], "name": d["name"],
                              "message": d["message"], "foxglove_level": d["level"]})
        elif topic == layout.TOPIC_RUN_INFO:
            self.info = RunInfo.from_json(layout.untokenize_fields(d, _INFO_STR_FIELDS))
        elif topic == layout.TOPIC_RUN_END:
            self.end = RunEnd.from_json(layout.untokenize_fields(d, _END_STR_FIELDS))
        elif topic == layout.TOPIC_SUMMARY:
            self.summary = layout.untokenize(d)
        else:
            log.debug("%s: ignoring unknown topic %s", self.path, topic)

    def _add_plain(self, topic: str, d: Any) -> None:
        """:meth:`add` for a record without non-finite tokens (the common, fast case)."""
        if topic.startswith(layout.FRAMES_PREFIX):
            self.frames.append(FrameRecord.from_json(d))
        elif topic == layout.TOPIC_PLANT_STATE:
            self.states.append(d)
        elif topic == layout.TOPIC_TIMING:
            self.timing[d["seq"]] = d
        elif topic == layout.TOPIC_GATE_STATUS:
            self.gate_status.append(d)
        elif topic == layout.TOPIC_GATE_EVENTS:
            self.gate_events.append(d)
        elif topic == layout.TOPIC_LOG:
            self.logs.append({"sim_time_s": d["sim_time_s"], "level": d["python_level"],
                              "name": d["name"], "message": d["message"],
                              "foxglove_level": d["level"]})
        elif topic == layout.TOPIC_RUN_INFO:
            self.info = RunInfo.from_json(d)
        elif topic == layout.TOPIC_RUN_END:
            self.end = RunEnd.from_json(d)
        elif topic == layout.TOPIC_SUMMARY:
            self.summary = d
        else:
            log.debug("%s: ignoring unknown topic %s", self.path, topic)

    def periods(self) -> list[PeriodRecord]:
        out = []
        missing = 0
        for state in self.states:
            timing = self.timing.pop(state["seq"], None)
            if timing is None:
                missing += 1
                state = {**state, "tick_lateness_ns": [], "tick_overruns": 0}
            else:
                # fields absent from files written before they were measured keep defaults
                state = {**state, "tick_lateness_ns": timing["tick_lateness_ns"],
                         "tick_overruns": timing["tick_overruns"],
                         **{k: timing[k] for k in layout.TIMING_FIELDS[2:] if k in timing}}
            out.append(PeriodRecord.from_json(state))
        if missing:
            log.warning("%s: %d plant-state records without their /bench/timing record",
                        self.path, missing)
        if self.timing:
            log.warning("%s: %d /bench/timing records without a plant-state record",
                        self.path, len(self.timing))
        out.sort(key=lambda r: r.seq)
        return out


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


def read_run(path: str | os.PathLike[str], *, fast: bool = True) -> RunLog:
    """Read a finalized run log; :class:`McapError` for a missing, truncated or corrupt file.

    ``fast=False`` reads the messages through ``mcap``'s own iterator (the
    reference the fast chunk scan is tested against)."""
    p = Path(path)
    _check_complete(p)
    col = _Collector(p)
    try:
        with open(p, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            attachments: dict[str, bytes] = {}
            media_types: dict[str, str] = {}
            for a in reader.iter_attachments():
                attachments[a.name] = a.data
                media_types[a.name] = a.media_type
            raw_counts = {"rx": 0, "tx": 0}
            topics = None
            can_ids: dict[int, str] = {}
            if summary is not None:
                can_ids = {c.id: c.topic for c in summary.channels.values()
                           if c.topic in layout.TOPIC_CAN.values()}
                if summary.statistics is not None:
                    for cid, topic in can_ids.items():
                        raw_counts[topic.rsplit("/", 1)[1]] = \
                            summary.statistics.channel_message_counts.get(cid, 0)
                topics = [c.topic for c in summary.channels.values() if c.id not in can_ids]
            if summary is not None and summary.chunk_indexes and fast:
                messages = _scan_chunks(f, summary, set(can_ids))
            else:
                messages = _library_messages(reader, topics)
            for topic, log_time, data in messages:
                try:
                    col.add(topic, data)
                except (ValueError, KeyError, TypeError) as exc:
                    raise McapError(f"{p}: bad record on {topic} (log time "
                                    f"{log_time} ns): {exc!r}") from exc
    except McapError:
        raise
    except (LibMcapError, CRCValidationError, zstandard.ZstdError, struct.error, ValueError,
            KeyError, IndexError, EOFError, RuntimeError, UnicodeDecodeError) as exc:
        raise McapError(f"{p}: corrupt MCAP ({exc}); {_hint(p)}") from exc
    except OSError as exc:
        raise McapError(f"{p}: cannot read: {exc}") from exc
    if col.info is None:
        raise McapError(f"{p}: no {layout.TOPIC_RUN_INFO} record: not a run log of this bench")
    frames = sorted(col.frames, key=lambda r: r.seq)
    run = RunLog(path=p, info=col.info, metadata=metadata, attachments=attachments,
                 attachment_media_types=media_types, frames=frames, periods=col.periods(),
                 end=col.end, summary=col.summary, gate_status=col.gate_status,
                 gate_events=sorted(col.gate_events, key=lambda e: e["seq"]), logs=col.logs,
                 raw_counts=raw_counts)
    decoded = run.frame_counts()
    if summary is not None and any(decoded.get(k, 0) != v for k, v in raw_counts.items()):
        log.warning("%s: raw frame counts %s differ from decoded frame counts %s",
                    p, raw_counts, decoded)
    return run


def read_finished_run(path: str | os.PathLike[str]) -> RunLog:
    """:func:`read_run` for a run that ended (``hil check``, ``hil report``).

    Any failure to read is a :class:`McapError`; so is a file without its
    run-end record (a killed run, or one rewritten by ``hil recover``), since
    its gates cannot be decided.
    """
    try:
        log = read_run(path)
    except HilError:
        raise
    except Exception as exc:  # the mcap library raises its own error types
        raise McapError(f"{path}: cannot be read as a run's MCAP: {exc}") from exc
    if log.end is None:
        raise McapError(f"{path}: no run-end record (a killed run, or one recovered with "
                        "`hil recover` from a truncated log): there is no finished run to "
                        "evaluate")
    return log
