"""ProcessLogSink (a real spawned writer process) and NullLogSink."""

from __future__ import annotations

import inspect
import math
import os
import shutil
import signal
import time
from pathlib import Path
from typing import Any

import pytest
from mcaplog_support import differences, frame, hand_made_run, period, run_end, run_info, same

from hil.errors import McapError
from hil.mcaplog.reader import read_run
from hil.mcaplog.recover import recover_file
from hil.mcaplog.sink import NullLogSink, ProcessLogSink
from hil.mcaplog.writer import RunLogWriter
from hil.records import FrameRecord, PeriodRecord

METADATA = {"scenario": {"name": "reference_cycle"}, "controller": {"command": "external"}}
ATTACHMENTS = [("scenario.toml", "application/toml", b"name = 'reference_cycle'\n")]


def feed(sink: ProcessLogSink | RunLogWriter,
         records: list[FrameRecord | PeriodRecord]) -> None:
    for rec in records:
        if isinstance(rec, FrameRecord):
            sink.write_frame(rec)
        else:
            sink.write_period(rec)


def test_sink_file_equals_writer_file_record_for_record(tmp_path: Path) -> None:
    records = hand_made_run(40)
    summary = {"verdict": "PASS", "figures": {"worst": math.nan}}
    for path, cls in ((tmp_path / "sink.mcap", ProcessLogSink),
                      (tmp_path / "writer.mcap", RunLogWriter)):
        sink = cls(path, metadata=METADATA, attachments=ATTACHMENTS)
        sink.start(run_info())
        for i in range(0, len(records), 7):
            feed(sink, records[i:i + 7])
            if isinstance(sink, ProcessLogSink):
                sink.flush()
        sink.write_gate_status(5, 0.02, {"cutoff_command": "RUNNING"})
        sink.write_gate_event(9, 0.05, "cutoff_command", "PASS", {"latency_ms": 11.0})
        sink.write_log(0.05, 20, "hil.executive", "cutoff seen")
        sink.finish(run_end(len(records), 0.4), summary)
    a, b = read_run(tmp_path / "sink.mcap"), read_run(tmp_path / "writer.mcap")
    assert not differences(list(a.records()), records)
    assert not differences(list(a.records()), list(b.records()))
    for attr in ("info", "metadata", "attachments", "end", "summary", "gate_status",
                 "gate_events", "logs"):
        assert same(getattr(a, attr), getattr(b, attr)), attr


def test_bad_path_fails_in_the_constructor(tmp_path: Path) -> None:
    t0 = time.monotonic()
    with pytest.raises(McapError, match="did not start: cannot create MCAP log"):
        ProcessLogSink(tmp_path / "no-dir" / "run.mcap", metadata={}, attachments=[])
    assert time.monotonic() - t0 < 30


def test_bad_metadata_fails_before_a_process_starts(tmp_path: Path) -> None:
    with pytest.raises(McapError, match="MCAP metadata values must be str"):
        ProcessLogSink(tmp_path / "run.mcap", metadata={"host": {"cpus": 2}},  # type: ignore[dict-item]
                       attachments=[])
    assert not (tmp_path / "run.mcap").exists()


def test_child_failure_is_raised_by_finish_and_keeps_the_earlier_records(
        tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sink = ProcessLogSink(path, metadata={}, attachments=[])
    sink.start(run_info())
    records = hand_made_run(5)
    feed(sink, records)
    sink.write_gate_event(99, 0.05, "cutoff_command", "PASS", {"not json": {1, 2}})
    with pytest.raises(McapError, match="cannot be written as JSON"):
        sink.flush()
        time.sleep(0.5)  # let the child fail on it
        sink.write_frame(frame(100, 0.06))
        sink.finish(run_end(101))
    log = read_run(path)  # the child finalized what it had
    assert not differences(list(log.records()), records)
    assert any("log writer failed" in line["message"] for line in log.logs)


def test_flush_never_blocks_on_a_stalled_child(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sink = ProcessLogSink(path, metadata={}, attachments=[])
    sink.start(run_info())
    os.kill(sink.child_pid, signal.SIGSTOP)
    records: list[FrameRecord | PeriodRecord] = []
    worst_s = 0.0
    try:
        seq = 0
        for k in range(1500):  # 15 s of a run, far more than the pipe can hold
            batch: list[FrameRecord | PeriodRecord] = []
            for _ in range(20):
                batch.append(frame(seq, k * 0.01))
                seq += 1
            batch.append(period(seq, k * 0.01))
            seq += 1
            feed(sink, batch)
            records += batch
            t = time.perf_counter()
            sink.flush()
            worst_s = max(worst_s, time.perf_counter() - t)
        # more than the pipe can hold is waiting here: every flush returned although the
        # stopped child read nothing (a blocking write would have hung at the first
        # full pipe, and the test with it; no wall-clock bound needed on a shared machine)
        assert sink.backlog_bytes > 1 << 20
    finally:
        os.kill(sink.child_pid, signal.SIGCONT)
    print(f"worst flush with the child stopped: {worst_s * 1e6:.0f} us, "
          f"backlog {sink.max_backlog_bytes} bytes")
    sink.finish(run_end(seq))
    assert sink.backlog_bytes == 0
    assert not differences(list(read_run(path).records()), records)


def test_child_flushes_on_time_without_new_data(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sink = ProcessLogSink(path, metadata={}, attachments=[], flush_interval_s=0.3)
    sink.start(run_info())
    records = hand_made_run(10)
    feed(sink, records)
    sink.flush()
    # nothing more is written: only the child's timer (0.3 s) can cut the chunk. Looked at
    # every 0.2 s up to 60 s, since a loaded machine may start the child late; without the
    # timer the records never reach the file and the loop ends empty-handed
    snapshot = tmp_path / "snapshot.mcap"
    deadline = time.monotonic() + 60.0
    got: list[Any] = []
    stats = None
    while time.monotonic() < deadline:
        time.sleep(0.2)
        shutil.copyfile(path, snapshot)  # the file as a SIGKILL would leave it now
        try:
            stats = recover_file(snapshot, tmp_path / "recovered.mcap")
        except McapError:  # not even the header written yet
            continue
        got = list(read_run(tmp_path / "recovered.mcap").records())
        if len(got) == len(records):
            break
    assert stats is not None and not differences(got, records)
    assert not stats.complete
    sink.finish(run_end(len(records)))


def test_abort_lets_the_child_finalize_an_incomplete_run(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sink = ProcessLogSink(path, metadata=METADATA, attachments=[])
    sink.start(run_info())
    records = hand_made_run(3)
    feed(sink, records)
    sink.abort()  # ships the queued records first
    sink.abort()  # idempotent
    log = read_run(path)
    assert log.end is None
    assert not differences(list(log.records()), records)


def test_flush_after_the_child_died_raises(tmp_path: Path) -> None:
    sink = ProcessLogSink(tmp_path / "run.mcap", metadata={}, attachments=[])
    sink.start(run_info())
    os.kill(sink.child_pid, signal.SIGKILL)
    deadline = time.monotonic() + 10
    with pytest.raises(McapError, match="log writer process died"):
        while time.monotonic() < deadline:
            sink.write_frame(frame(0, 0.0))
            sink.flush()
            time.sleep(0.01)
    with pytest.raises(McapError, match="exit code -9"):
        sink.finish(run_end(1))


def test_lifecycle_misuse(tmp_path: Path) -> None:
    sink = ProcessLogSink(tmp_path / "run.mcap", metadata={}, attachments=[])
    with pytest.raises(McapError, match=r"finish\(\) called on a created log sink"):
        sink.finish(run_end(0))
    sink.start(run_info())
    with pytest.raises(McapError, match=r"start\(\) called on a started log sink"):
        sink.start(run_info())
    sink.finish(run_end(0))
    assert sink.child_stats["finished"] is True


def test_null_sink_has_the_same_interface_and_writes_nothing(tmp_path: Path) -> None:
    public = {name for name, _ in inspect.getmembers(ProcessLogSink, inspect.isfunction)
              if not name.startswith("_")}
    null = NullLogSink()
    assert public <= {name for name in dir(null) if not name.startswith("_")}
    for name in public:
        ours = inspect.signature(getattr(ProcessLogSink, name)).parameters
        theirs = inspect.signature(getattr(NullLogSink, name)).parameters
        assert list(theirs) == [p for p in ours if p != "timeout_s"], name
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        null.start(run_info())
        feed(null, hand_made_run(2))  # type: ignore[arg-type]
        null.write_gate_status(0, 0.0, {})
        null.write_gate_event(0, 0.0, "g", "PASS", {})
        null.write_log(0.0, 20, "n", "m")
        null.flush()
        null.finish(run_end(0))
    finally:
        os.chdir(cwd)
    assert list(tmp_path.iterdir()) == []


def test_child_priority_and_cpus(tmp_path: Path) -> None:
    sink = ProcessLogSink(tmp_path / "run.mcap", metadata={}, attachments=[], nice=7, cpus={0})
    try:
        with open(f"/proc/{sink.child_pid}/stat") as f:
            nice = int(f.read().rsplit(")", 1)[1].split()[16])  # field 19 of stat
        assert nice == os.getpriority(os.PRIO_PROCESS, 0) + 7
        assert os.sched_getaffinity(sink.child_pid) == {0}
    finally:
        sink.abort()


def test_a_dropped_sink_still_leaves_a_valid_file(tmp_path: Path) -> None:
    import gc

    path = tmp_path / "run.mcap"
    sink = ProcessLogSink(path, metadata={}, attachments=[])
    sink.start(run_info())
    records = hand_made_run(3)
    feed(sink, records)
    sink.flush()
    proc = sink._proc
    del sink  # no finish(), no abort(): the pipe closes with the object
    gc.collect()
    proc.join(30)
    assert proc.exitcode == 0
    log = read_run(path)
    assert log.end is None
    assert not differences(list(log.records()), records)
