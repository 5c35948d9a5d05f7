"""The log-writer child process of :class:`hil.mcaplog.sink.ProcessLogSink`.

Started with the ``spawn`` context. Reads length-prefixed pickled batches of
operations from the data pipe, applies them to a :class:`RunLogWriter`, and
cuts a chunk when the oldest unflushed message is ``flush_interval_s`` old,
waking up for it even when no data arrives. End-of-file on the data pipe
without a finish operation means the bench died: the file is finalized as
incomplete. Reports ``ready``, then ``done`` (stats) or ``error`` on the
status pipe (``live_error`` when the live server could not start).
"""

from __future__ import annotations

import logging
import os
import pickle
import select
import signal
import sys
import time
from dataclasses import fields
from multiprocessing.connection import Connection
from operator import attrgetter
from typing import TYPE_CHECKING, Any

from hil import netns
from hil.errors import HilError, LiveError
from hil.live.address import LiveAddress
from hil.mcaplog.writer import RunLogWriter
from hil.records import FrameRecord, PeriodRecord, TimelineRecord

if TYPE_CHECKING:
    from hil.live.server import LiveServer

log = logging.getLogger(__name__)

OP_START = 0
OP_FRAME = 1
OP_PERIOD = 2
OP_GATE_STATUS = 3
OP_GATE_EVENT = 4
OP_LOG = 5
OP_FINISH = 6
OP_FAULT = 7
OP_TIMELINE = 8

_READ_BYTES = 1 << 20
LIVE_LINGER_S = 0.5  # the live server outlives the file by this much (the last messages)

# A record travels pickled as (class, tuple of its fields in constructor order), see sink.py.
frame_values = attrgetter(*(f.name for f in fields(FrameRecord)))
period_values = attrgetter(*(f.name for f in fields(PeriodRecord)))


def _apply(writer: RunLogWriter, op: tuple[Any, ...]) -> bool:
    """Apply one operation; True when it was the finish operation."""
    kind = op[0]
    if kind == OP_FRAME:
        writer.write_frame(op[1])
    elif kind == OP_PERIOD:
        writer.write_period(op[1], publish_ns=op[2])
    elif kind == OP_GATE_STATUS:
        writer.write_gate_status(op[1], op[2], op[3], publish_ns=op[4])
    elif kind == OP_GATE_EVENT:
        writer.write_gate_event(op[1], op[2], op[3], op[4], op[5], publish_ns=op[6])
    elif kind == OP_LOG:
        writer.write_log(op[1], op[2], op[3], op[4], publish_ns=op[5])
    elif kind == OP_FAULT:
        writer.write_fault_event(op[1], op[2], op[3], op[4], publish_ns=op[5])
    elif kind == OP_TIMELINE:
        writer.write_timeline_event(TimelineRecord.from_json(op[1]), publish_ns=op[2])
    elif kind == OP_START:
        writer.start(op[1])
    elif kind == OP_FINISH:
        writer.finish(op[1], op[2])
        return True
    else:
        raise HilError(f"unknown log operation {kind!r}")
    return False


def _serve(writer: RunLogWriter, fd: int) -> dict[str, Any]:
    buf = bytearray()
    batches = 0
    while True:
        timeout = writer.seconds_until_flush()
        ready, _, _ = select.select([fd], [], [], timeout)
        if ready:
            data = os.read(fd, _READ_BYTES)
            if not data:
                if writer.closed:
                    break
                writer.finish_incomplete("the bench process ended without finish() "
                                         f"({len(buf)} bytes of a partial batch dropped)")
                return {"finished": False, "batches": batches,
                        "messages": writer.messages_written}
            buf += data
            while len(buf) >= 4:
                n = int.from_bytes(buf[:4], "little")
                if len(buf) < 4 + n:
                    break
                batch = pickle.loads(buf[4:4 + n])
                del buf[:4 + n]
                batches += 1
                for op in batch:
                    if _apply(writer, op):
                        return {"finished": True, "batches": batches,
                                "messages": writer.messages_written}
        writer.flush_if_due()
    return {"finished": writer.closed, "batches": batches, "messages": writer.messages_written}


def main(data_conn: Connection, status_conn: Connection, path: str,
         metadata: dict[str, dict[str, str]], attachments: list[tuple[str, str, bytes]],
         chunk_size: int, flush_interval_s: float, nice: int = 0,
         cpus: list[int] | None = None, live: LiveAddress | None = None,
         live_netns: str | None = None) -> None:
    """Child entry point (the target of the spawned process).

    With ``live``, a :class:`hil.live.server.LiveServer` mirrors the file (see
    :mod:`hil.mcaplog.writer`); ``live_netns`` is the network namespace to
    serve it from (the host's, for a sealed run), entered before the server starts.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        if nice:
            os.nice(nice)
        if cpus:
            os.sched_setaffinity(0, cpus)
    except OSError as exc:  # not fatal: the log is still written
        log.warning("log writer: could not set nice %d / CPUs %s: %s", nice, cpus, exc)
    server: LiveServer | None = None
    try:
        if live is not None:
            from hil.live.server import LiveServer  # foxglove-sdk, only for a live run

            if live_netns is not None:
                netns.enter(live_netns)
            server = LiveServer(live, name=f"ebike-hil {os.path.basename(path)}")
        writer = RunLogWriter(path, metadata=metadata, attachments=attachments,
                              chunk_size=chunk_size, flush_interval_s=flush_interval_s,
                              live=server)
    except HilError as exc:
        if server is not None:
            server.close()
        _report(status_conn, "live_error" if isinstance(exc, LiveError) else "error", str(exc))
        sys.exit(1)
    _report(status_conn, "ready", {"pid": os.getpid(),
                                   "live_url": server.url if server is not None else None})
    try:
        stats = _serve(writer, data_conn.fileno())
    except Exception as exc:  # report any failure to the parent, keep what was written
        message = f"{type(exc).__name__}: {exc}"
        try:
            writer.finish_incomplete(f"log writer failed: {message}")
        except Exception as exc2:  # the file may be unusable (disk full): say so
            message += f"; finalizing failed too: {exc2}"
            writer.abort()
        if server is not None:
            server.close()
        _report(status_conn, "error", message)
        sys.exit(1)
    if server is None:
        _report(status_conn, "done", stats)
        return
    stats["live_messages"] = server.messages_published
    _report(status_conn, "done", stats)
    time.sleep(LIVE_LINGER_S)  # let the viewers' queues drain before the server goes
    server.close()


def _report(status_conn: Connection, kind: str, payload: Any) -> None:
    """Tell the parent; it may be gone (killed, or it dropped the sink), which is fine."""
    try:
        status_conn.send((kind, payload))
    except OSError:
        log.debug("log writer: parent gone, %s not reported", kind)
