"""Recovery of truncated MCAP files: SIGKILLed writers, cut files, corrupt chunks, `hil recover`."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from mcaplog_support import differences, hand_made_run, run_end, run_info

from hil.cli.main import main as hil_main
from hil.errors import McapError
from hil.mcaplog.reader import RunLog, read_run
from hil.mcaplog.recover import recover_file
from hil.mcaplog.writer import RunLogWriter
from hil.records import FrameRecord, PeriodRecord

pytestmark = pytest.mark.heavy  # JAX compilations or real runs: not in --fast

FILES = Path(__file__).resolve().parent / "files"
STEADY_WRITER = FILES / "mcaplog_steady_writer.py"
MAX_LOSS_S = 1.0  # bench.md: a run killed with SIGKILL loses at most the last second


def write_file(path: Path, records: list[FrameRecord | PeriodRecord], *, finish: bool = True,
               chunk_size: int = 1 << 20) -> None:
    w = RunLogWriter(path, metadata={"scenario": {"name": "x"}},
                     attachments=[("scenario.toml", "application/toml", b"x = 1\n")],
                     chunk_size=chunk_size)
    w.start(run_info())
    for rec in records:
        if isinstance(rec, FrameRecord):
            w.write_frame(rec)
        else:
            w.write_period(rec)
    if finish:
        w.finish(run_end(len(records)))
    else:
        w.flush()
        w.abort()


# --- a real writer process killed in the middle ------------------------------------------------

def start_steady_writer(out: Path) -> tuple[subprocess.Popen[str], dict[str, Any]]:
    proc = subprocess.Popen([sys.executable, str(STEADY_WRITER), str(out), "--seconds", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # its own process group, for killpg
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], 60.0)
    if not ready:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        pytest.fail("the steady writer did not start within 60 s")
    line = proc.stdout.readline()
    if not line:
        proc.wait()
        pytest.fail(f"the steady writer failed: {proc.stderr.read() if proc.stderr else ''}")
    return proc, json.loads(line)


def pid_gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"  # a zombie has exited
    except FileNotFoundError:
        return True


def wait_gone(pid: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not pid_gone(pid):
        if time.monotonic() > deadline:
            pytest.fail(f"process {pid} still running {timeout_s} s after the kill")
        time.sleep(0.02)


def check_prefix(log: RunLog, t0_ns: int, kill_ns: int) -> float:
    """Every record up to MAX_LOSS_S before the kill is there, gap-free and intact.

    Returns the seconds of records lost before the kill."""
    records = list(log.records())
    assert records, "nothing recovered"
    assert [r.seq for r in records] == list(range(len(records))), "a gap in the records"
    for r in records:
        if isinstance(r, FrameRecord):
            assert r.data == r.seq.to_bytes(8, "little")
            assert r.signals == {"Value": float(r.seq)}
        else:
            assert r.speed_kmh == float(r.seq)
    kill_s = (kill_ns - t0_ns) / 1e9
    last_s = max(r.sim_time_s for r in records)
    lost_s = kill_s - last_s
    assert lost_s <= MAX_LOSS_S, f"lost {lost_s:.3f} s of records before the kill"
    assert last_s <= kill_s
    return lost_s


def test_sigkill_of_the_whole_process_group_loses_at_most_a_second(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    proc, info = start_steady_writer(out)
    time.sleep(3.3)
    kill_ns = time.monotonic_ns()
    os.killpg(proc.pid, signal.SIGKILL)  # the bench and its log writer child, at once
    proc.wait()
    wait_gone(info["child_pid"], 10.0)
    with pytest.raises(McapError, match="hil recover"):
        read_run(out)

    stats = recover_file(out, tmp_path / "recovered.mcap")
    assert not stats.complete and stats.chunks >= 5
    log = read_run(tmp_path / "recovered.mcap")
    lost_s = check_prefix(log, info["t0_ns"], kill_ns)
    print(f"SIGKILL of the process group: recovered {len(log.frames)} frames, "
          f"{len(log.periods)} periods; lost the last {lost_s * 1e3:.0f} ms before the kill")
    assert log.end is None
    assert log.info.scenario == "steady"
    assert log.metadata == {"scenario": {"name": "steady"}}
    assert log.attachments == {"scenario.toml": b"name='steady'\n"}
    assert log.raw_frame_counts() == log.frame_counts()  # raw CDR and decoded JSON agree


def test_sigkill_of_the_bench_alone_lets_the_child_finalize(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    proc, info = start_steady_writer(out)
    time.sleep(2.2)
    os.kill(proc.pid, signal.SIGKILL)  # only the bench: its log writer sees the pipe close
    # taken after the kill: a record stamped between a stamp taken before it and the kill
    # itself is not a loss (CI saw one 185 us after such a stamp)
    kill_ns = time.monotonic_ns()
    proc.wait()
    try:
        wait_gone(info["child_pid"], 20.0)
    finally:
        if not pid_gone(info["child_pid"]):
            os.kill(info["child_pid"], signal.SIGKILL)
    log = read_run(out)  # valid and indexed as it is: no recovery needed
    lost_s = check_prefix(log, info["t0_ns"], kill_ns)
    print(f"SIGKILL of the bench alone: child finalized {len(log.frames)} frames; "
          f"lost the last {lost_s * 1e3:.0f} ms before the kill")
    assert lost_s < 0.5  # only what was still queued in the dead process
    assert log.end is None
    assert any("finalized without a run end" in line["message"] for line in log.logs)


# --- cut and corrupt files ---------------------------------------------------------------------

def test_every_cut_point_recovers_a_prefix(tmp_path: Path) -> None:
    records = hand_made_run(60)
    good = tmp_path / "good.mcap"
    write_file(good, records, chunk_size=4000)
    data = good.read_bytes()
    kept_before = -1
    cut_file, out = tmp_path / "cut.mcap", tmp_path / "out.mcap"
    for cut in range(400, len(data), max(1, len(data) // 40)):
        cut_file.write_bytes(data[:cut])
        stats = recover_file(cut_file, out)
        with open(out, "rb") as f:  # valid and indexed: the seeking reader uses the summary
            summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == stats.messages
        assert (len(summary.chunk_indexes) > 0) == (stats.messages > 0)
        n = stats.topic_counts.get("/bench/run_info", 0)
        if n:
            log = read_run(out)
            got = list(log.records())
            assert not differences(got, records[:len(got)])  # a prefix, record for record
            assert len(got) >= kept_before
            kept_before = len(got)
            assert log.attachments == {"scenario.toml": b"x = 1\n"}
    assert kept_before > len(records) * 0.8


def test_complete_file_is_copied_whole(tmp_path: Path) -> None:
    records = hand_made_run(20)
    good = tmp_path / "good.mcap"
    write_file(good, records)
    stats = recover_file(good, tmp_path / "copy.mcap")
    assert stats.complete and stats.stop_reason == "data section complete"
    log = read_run(tmp_path / "copy.mcap")
    assert not differences(list(log.records()), records)
    assert log.end is not None


def test_corrupt_chunk_stops_recovery_there_and_keeps_the_earlier_ones(tmp_path: Path) -> None:
    records = hand_made_run(60)
    path = tmp_path / "run.mcap"
    write_file(path, records, finish=False, chunk_size=4000)
    data = bytearray(path.read_bytes())
    third = [i for i in range(len(data)) if data.startswith(b"zstd", i)][2]
    data[third + 60:third + 80] = bytes(20)
    path.write_bytes(bytes(data))
    stats = recover_file(path, tmp_path / "out.mcap")
    assert stats.stop_reason.startswith("corrupt chunk at offset")
    assert stats.chunks == 2
    got = list(read_run(tmp_path / "out.mcap").records())
    assert 0 < len(got) < len(records)
    assert not differences(got, records[:len(got)])


def test_bad_inputs(tmp_path: Path) -> None:
    with pytest.raises(McapError, match="no such file"):
        recover_file(tmp_path / "nope.mcap", tmp_path / "out.mcap")
    text = tmp_path / "text.mcap"
    text.write_text("hello\n")
    with pytest.raises(McapError, match="not an MCAP file"):
        recover_file(text, tmp_path / "out.mcap")
    magic_only = tmp_path / "magic.mcap"
    magic_only.write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(McapError, match="no MCAP header record"):
        recover_file(magic_only, tmp_path / "out.mcap")
    good = tmp_path / "good.mcap"
    write_file(good, hand_made_run(3))
    before = good.read_bytes()
    with pytest.raises(McapError, match="must not be the file being recovered"):
        recover_file(good, good)
    assert good.read_bytes() == before
    with pytest.raises(McapError, match="cannot write"):
        recover_file(good, tmp_path / "no-dir" / "out.mcap")
    assert not list(tmp_path.glob("**/*.part"))


# --- the `hil recover` verb ---------------------------------------------------------------------

def test_hil_recover_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "run.mcap"
    write_file(path, hand_made_run(30), finish=False, chunk_size=4000)
    assert hil_main(["recover", str(path)]) == 0
    out = capsys.readouterr().out
    assert "truncated" in out and "/frames/tx/BENCH_Wheel:" in out
    assert "run: scenario 'reference_cycle', LOCKSTEP" in out and "run end: missing" in out
    recovered = tmp_path / "run.recovered.mcap"
    assert read_run(recovered).periods

    assert hil_main(["recover", str(path)]) == 3  # refuses to overwrite
    assert "exists; pass --force" in capsys.readouterr().err
    assert hil_main(["recover", str(path), "--force", "-o", str(tmp_path / "b.mcap")]) == 0
    assert (tmp_path / "b.mcap").is_file()
    capsys.readouterr()
    assert hil_main(["recover", str(tmp_path / "missing.mcap")]) == 3
    assert "no such file" in capsys.readouterr().err
