"""Log sinks the executive writes to: a child-process MCAP writer, or nothing.

:class:`ProcessLogSink` keeps MCAP encoding and compression out of the bench
process. Each ``write_*`` call only appends a tuple to a list (well under a
microsecond); :meth:`ProcessLogSink.flush`, which the executive calls about
every 10 ms outside the tick's critical section, pickles the batch and
writes it to a pipe *without ever blocking*: the pipe's write end is
non-blocking and whatever the kernel does not take now stays queued in the
parent for the next flush. A child process started with the ``spawn``
context (the bench has JAX threads, so it must not fork) runs
:class:`hil.mcaplog.writer.RunLogWriter`: it decodes the batches, encodes
JSON and CDR, compresses zstd chunks and cuts a chunk at least every
``flush_interval_s`` (0.5 s by default) even when no new data arrives.
With ``live``, the same child also serves the run to Foxglove viewers
(:mod:`hil.live.server`): the live view costs the bench process nothing more.

If the bench dies without :meth:`finish` (SIGKILL, crash), the kernel closes
the pipe; the child sees end-of-file, finalizes the file (a valid, indexed
MCAP without a run end) and exits. If the child dies too (the whole process
group was killed), the file is truncated after its last complete chunk and
``hil recover`` restores it. The child ignores SIGINT and SIGTERM so that a
Ctrl-C on the terminal cannot interrupt it in the middle of a chunk; it
always finishes through end-of-file or :meth:`finish`.

Records are pickled at the next flush, not at the ``write_*`` call, so they
must not be mutated after being handed over. They are pickled as the tuple
of their fields (a per-pickler dispatch table): the default pickling of
slotted dataclasses costs about 4 us a record here, the tuple about 1 us.
"""

from __future__ import annotations

import atexit
import collections
import contextlib
import fcntl
import io
import logging
import multiprocessing
import multiprocessing.util  # registers its atexit handler first, so ours runs before it
import os
import pickle
import time
import weakref
from collections.abc import Collection
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from hil.errors import LiveError, McapError
from hil.live.address import LiveAddress
from hil.mcaplog import _child
from hil.mcaplog.metadata import Attachments, Metadata, check_attachments, check_metadata
from hil.mcaplog.writer import DEFAULT_CHUNK_SIZE, DEFAULT_FLUSH_INTERVAL_S
from hil.records import FrameRecord, PeriodRecord, RunEnd, RunInfo, TimelineRecord

log = logging.getLogger(__name__)

_PIPE_BYTES = 1 << 20  # F_SETPIPE_SZ request (the unprivileged maximum on Linux by default)
_F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)
_LIVE: weakref.WeakSet[ProcessLogSink] = weakref.WeakSet()
_DISPATCH: dict[type, Any] = {
    FrameRecord: lambda rec: (FrameRecord, _child.frame_values(rec)),
    PeriodRecord: lambda rec: (PeriodRecord, _child.period_values(rec)),
}


def _dumps(batch: list[tuple[Any, ...]]) -> bytes:
    """Pickle a batch, records as ``(class, field tuple)``."""
    buf = io.BytesIO()
    pickler = pickle.Pickler(buf, protocol=pickle.HIGHEST_PROTOCOL)
    pickler.dispatch_table = _DISPATCH
    pickler.dump(batch)
    return buf.getvalue()


class NullLogSink:
    """The sink of a ``--no-log`` run: same interface, writes nothing."""

    records_written = 0

    def start(self, info: RunInfo) -> None:
        pass

    def write_frame(self, rec: FrameRecord) -> None:
        pass

    def write_period(self, rec: PeriodRecord) -> None:
        pass

    def write_gate_status(self, seq: int, sim_time_s: float, statuses: dict[str, str]) -> None:
        pass

    def write_gate_event(self, seq: int, sim_time_s: float, gate: str, verdict: str,
                         detail: dict[str, Any]) -> None:
        pass

    def write_log(self, sim_time_s: float, level: int, name: str, message: str) -> None:
        pass

    def write_fault_event(self, seq: int, sim_time_s: float, event: str,
                          injection: dict[str, Any]) -> None:
        pass

    def write_timeline_event(self, rec: TimelineRecord) -> None:
        pass

    def flush(self) -> None:
        pass

    def finish(self, end: RunEnd, summary: dict[str, Any] | None = None) -> None:
        pass

    def abort(self) -> None:
        pass


class ProcessLogSink:
    """Writes a run log to ``path`` from a child process (see the module docstring).

    The constructor starts the child and waits until it has created the file
    (``start_timeout_s``), so a bad path fails here, before the run starts.
    The child lowers its priority by ``nice`` (logging yields to the tick loop
    when the cores are contended; if it falls behind, records queue in the
    bench process and :meth:`finish` waits for them) and, with ``cpus``, pins
    itself to those CPUs (e.g. the ones the tick loop does not use).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Metadata,
        attachments: Attachments,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        start_timeout_s: float = 60.0,
        nice: int = 10,
        cpus: Collection[int] | None = None,
        live: LiveAddress | None = None,
        live_netns: str | None = None,
    ) -> None:
        self.path = Path(path)
        meta = check_metadata(metadata)
        atts = check_attachments(attachments)
        if not flush_interval_s > 0:
            raise McapError(f"flush_interval_s must be > 0, got {flush_interval_s}")
        ctx = multiprocessing.get_context("spawn")
        data_r, data_w = ctx.Pipe(duplex=False)
        status_r, status_w = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(
            target=_child.main, name=f"mcap-writer:{self.path.name}",
            args=(data_r, status_w, str(self.path), meta, atts, chunk_size, flush_interval_s,
                  nice, None if cpus is None else sorted(cpus), live, live_netns))
        self._proc.start()
        data_r.close()
        status_w.close()
        self._data: Connection | None = data_w
        self._status = status_r
        self._fd = data_w.fileno()
        with contextlib.suppress(OSError):
            fcntl.fcntl(self._fd, _F_SETPIPE_SZ, _PIPE_BYTES)
        os.set_blocking(self._fd, False)
        self._buf: list[tuple[Any, ...]] = []
        self._pending: collections.deque[memoryview] = collections.deque()
        self._pending_bytes = 0
        self._state = "created"
        self._child_error: str | None = None
        self.records_written = 0
        self.batches_sent = 0
        self.bytes_sent = 0
        self.max_backlog_bytes = 0
        self.child_stats: dict[str, Any] = {}
        self.live_url: str | None = None
        _LIVE.add(self)
        self._await_ready(start_timeout_s)

    # --- the write_* calls: append only -------------------------------------------------

    def start(self, info: RunInfo) -> None:
        self._require("created", "start")
        self._state = "started"
        self._buf.append((_child.OP_START, info))
        self.flush()

    def write_frame(self, rec: FrameRecord) -> None:
        self._buf.append((_child.OP_FRAME, rec))

    def write_period(self, rec: PeriodRecord) -> None:
        self._buf.append((_child.OP_PERIOD, rec, time.monotonic_ns()))

    def write_gate_status(self, seq: int, sim_time_s: float, statuses: dict[str, str]) -> None:
        self._buf.append((_child.OP_GATE_STATUS, seq, sim_time_s, statuses, time.monotonic_ns()))

    def write_gate_event(self, seq: int, sim_time_s: float, gate: str, verdict: str,
                         detail: dict[str, Any]) -> None:
        self._buf.append((_child.OP_GATE_EVENT, seq, sim_time_s, gate, verdict, detail,
                          time.monotonic_ns()))

    def write_log(self, sim_time_s: float, level: int, name: str, message: str) -> None:
        self._buf.append((_child.OP_LOG, sim_time_s, level, name, message, time.monotonic_ns()))

    def write_fault_event(self, seq: int, sim_time_s: float, event: str,
                          injection: dict[str, Any]) -> None:
        self._buf.append((_child.OP_FAULT, seq, sim_time_s, event, injection,
                          time.monotonic_ns()))

    def write_timeline_event(self, rec: TimelineRecord) -> None:
        self._buf.append((_child.OP_TIMELINE, rec.to_json(), time.monotonic_ns()))

    # --- shipping ---------------------------------------------------------------------------

    def flush(self) -> None:
        """Ship the batch to the child; never blocks (the rest waits for the next flush).

        Raises :class:`McapError` if the writer process has died.
        """
        if self._buf:
            batch, self._buf = self._buf, []
            self.records_written += len(batch)
            try:
                data = _dumps(batch)
            except (pickle.PicklingError, TypeError, AttributeError) as exc:
                raise McapError(f"{self.path}: a record cannot be sent to the log writer: "
                                f"{exc}") from exc
            frame = memoryview(len(data).to_bytes(4, "little") + data)
            self._pending.append(frame)
            self._pending_bytes += len(frame)
            self.batches_sent += 1
        if self._pending:
            self._send_some()

    def _send_some(self) -> None:
        """Write queued batches until the pipe is full (a partly written one stays first)."""
        pending = self._pending
        while pending:
            head = pending[0]
            try:
                n = os.write(self._fd, head)
            except BlockingIOError:
                break
            except OSError as exc:  # BrokenPipeError: the child is gone
                self._state = "failed"
                raise McapError(f"{self.path}: the log writer process died: "
                                f"{self._collect_error()}") from exc
            self.bytes_sent += n
            self._pending_bytes -= n
            if n < len(head):
                pending[0] = head[n:]
                break
            pending.popleft()
        if self._pending_bytes > self.max_backlog_bytes:
            self.max_backlog_bytes = self._pending_bytes

    @property
    def backlog_bytes(self) -> int:
        """Bytes queued in this process because the pipe was full (0 when keeping up)."""
        return self._pending_bytes

    # --- end of the run ---------------------------------------------------------------------

    def finish(self, end: RunEnd, summary: dict[str, Any] | None = None,
               timeout_s: float = 300.0) -> None:
        """Send the run end, wait for the child to finalize the file; McapError if it failed."""
        if self._state == "failed":  # say why, not just that the sink is unusable
            self._close_data()
            self._state = "finished"
            self._join(timeout_s)
            raise McapError(f"{self.path}: the log writer had failed before finish()")
        self._require("started", "finish")
        self._buf.append((_child.OP_FINISH, end, summary))
        self.flush()
        self._drain(timeout_s)
        self._close_data()
        self._state = "finished"
        self._join(timeout_s)

    def abort(self) -> None:
        """Stop without a run end: ship what is queued, close the pipe; the child finalizes
        the file as incomplete. Never raises (used on error paths and at exit)."""
        if self._state in ("finished", "aborted"):
            return
        try:
            if self._state != "failed":
                self.flush()
                self._drain(30.0)
        except McapError as exc:
            log.warning("%s", exc)
        self._close_data()
        self._state = "aborted"
        try:
            self._join(60.0)
        except McapError as exc:
            log.warning("%s", exc)

    # --- internals --------------------------------------------------------------------------

    def _require(self, state: str, what: str) -> None:
        if self._state != state:
            raise McapError(f"{self.path}: {what}() called on a {self._state} log sink")

    def _await_ready(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._status.poll(0.05):
                try:
                    kind, payload = self._status.recv()
                except EOFError:
                    break
                if kind == "ready":
                    self.child_pid = int(payload["pid"])
                    self.live_url = payload["live_url"]
                    return
                self._child_error = str(payload)
                if kind == "live_error":
                    self._proc.join(5.0)
                    self._state = "failed"
                    self._close_data()
                    raise LiveError(self._child_error)
                break
            if not self._proc.is_alive():
                break
        self._close_data()
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(5.0)
        self._state = "failed"
        raise McapError(f"{self.path}: the log writer process did not start: "
                        f"{self._collect_error() or 'timed out'}")

    def _drain(self, timeout_s: float) -> None:
        """Send the whole backlog, waiting for the pipe (end of run only)."""
        deadline = time.monotonic() + timeout_s
        while self._pending:
            self._send_some()
            if self._pending:
                if time.monotonic() > deadline:
                    raise McapError(f"{self.path}: the log writer did not take "
                                    f"{self._pending_bytes} bytes within {timeout_s} s")
                time.sleep(0.002)

    def _close_data(self) -> None:
        if self._data is not None:
            self._data.close()
            self._data = None
        _LIVE.discard(self)

    def _join(self, timeout_s: float) -> None:
        self._proc.join(timeout_s)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(5.0)
            raise McapError(f"{self.path}: the log writer did not finish within {timeout_s} s")
        error = self._collect_error()
        self._status.close()
        if error or self._proc.exitcode != 0:
            raise McapError(f"{self.path}: the log writer failed (exit code "
                            f"{self._proc.exitcode}): {error or 'no message'}")

    def _collect_error(self) -> str:
        """Read what the child reported on the status pipe (its stats or its error)."""
        try:
            while not self._status.closed and self._status.poll(0.2):
                kind, payload = self._status.recv()
                if kind == "error":
                    self._child_error = str(payload)
                elif kind == "done":
                    self.child_stats = dict(payload)
        except (EOFError, OSError):
            pass
        if self._child_error is None and not self._proc.is_alive() and self._proc.exitcode:
            return f"exit code {self._proc.exitcode}"
        return self._child_error or ""


@atexit.register
def _abort_live_sinks() -> None:
    """At interpreter exit, let every unfinished sink's child finalize its file.

    Runs before multiprocessing's own exit handler (which joins the children)."""
    for sink in list(_LIVE):
        sink.abort()
