"""Read a run back from its MCAP file: the very records the bench emitted, all at once.

``read_run(path)`` returns a :class:`RunLog`: the run info, metadata,
attachments, every :class:`FrameRecord` and :class:`PeriodRecord` (timing
merged back into its period), gate status and events, log lines, run end and
summary. ``log.records()`` yields frames and periods merged in ``seq`` order,
which is what the gates consume live. It holds the whole run in memory
(about 1.5 kB a record): for tests and short runs. ``hil check`` and
``hil report`` read long runs through :func:`hil.mcaplog.stream.stream_run`,
one record at a time, which is also what this module is built on.

A truncated file (a killed run) has no footer; ``read_run`` refuses it with
an :class:`McapError` that says to run ``hil recover`` first.
"""

from __future__ import annotations

import heapq
import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.errors import HilError, McapError
from hil.mcaplog.stream import RunStream, stream_run
from hil.records import FrameRecord, PeriodRecord, RunEnd, RunInfo, TimelineRecord

log = logging.getLogger(__name__)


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
    fault_events: list[dict[str, Any]] = field(default_factory=list)  # /bench/faults
    timeline: list[TimelineRecord] = field(default_factory=list)  # /bench/timeline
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


def read_run(path: str | os.PathLike[str], *, fast: bool = True) -> RunLog:
    """Read a finalized run log; :class:`McapError` for a missing, truncated or corrupt file.

    ``fast=False`` reads the messages through ``mcap``'s own iterator (the
    reference the fast chunk scan is tested against)."""
    stream = stream_run(path, fast=fast, keep_all=True)
    frames: list[FrameRecord] = []
    periods: list[PeriodRecord] = []
    for rec in stream.records():
        if isinstance(rec, FrameRecord):
            frames.append(rec)
        else:
            periods.append(rec)
    return _run_log(stream, frames, periods)


def _run_log(stream: RunStream, frames: list[FrameRecord], periods: list[PeriodRecord]
             ) -> RunLog:
    return RunLog(path=stream.path, info=stream.info, metadata=stream.metadata,
                  attachments=stream.attachments,
                  attachment_media_types=stream.attachment_media_types, frames=frames,
                  periods=periods, end=stream.end, summary=stream.summary,
                  gate_status=stream.gate_status, gate_events=stream.gate_events,
                  fault_events=stream.fault_events, timeline=stream.timeline,
                  logs=stream.logs, raw_counts=dict(stream.raw_counts))


def stream_finished_run(path: str | os.PathLike[str]) -> RunStream:
    """:func:`~hil.mcaplog.stream.stream_run` for a run that ended (``hil check``,
    ``hil report``); after the pass, :func:`require_end` says whether it did."""
    try:
        return stream_run(path)
    except HilError:
        raise
    except Exception as exc:  # the mcap library raises its own error types
        raise McapError(f"{path}: cannot be read as a run's MCAP: {exc}") from exc


def require_end(path: str | os.PathLike[str], end: RunEnd | None) -> RunEnd:
    """The run end, or the :class:`McapError` of a run that has none."""
    if end is None:
        raise McapError(f"{path}: no run-end record (a killed run, or one recovered with "
                        "`hil recover` from a truncated log): there is no finished run to "
                        "evaluate")
    return end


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
    require_end(path, log.end)
    return log
