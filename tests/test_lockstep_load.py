"""LOCKSTEP verdicts do not depend on the machine: a starved or loaded run equals a quiet one.

The same scenario runs three times against the real reference controller over
sealed udp_multicast: on a quiet machine; with the controller stopped
(SIGSTOP) for 2 s early and 3 s mid-run, longer than any wall-clock timeout would
allow, the extreme of a controller starved of CPU; and with CPU hogs on both cores. The
three ``summary.json`` must agree in every verdict and figure, wall-clock
figures aside (:mod:`hil.summary_diff`), and the MCAPs must hold the same records in
the same order (:mod:`record_stream`), the controller's statuses included.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from record_stream import first_difference, record_stream

from hil.mcaplog.reader import read_run
from hil.summary_diff import differences

pytestmark = [pytest.mark.sealed, pytest.mark.heavy]

GROUP = "239.74.163.7"
SCENARIO = "reference_cycle"  # 60 s of sim time, several seconds of wall time


def _differences(a: dict, b: dict) -> list[str]:
    a, b = dict(a), dict(b)
    a["mcap"] = b["mcap"] = None  # each run's own folder
    a["dut"] = b["dut"] = None  # the command line names each run's own pid file
    # the frame counts of the IDLE handshake (on the wall clock by design, icd.md: how many
    # IDLE periods pass before the controller's first command depends on how fast it
    # starts) are left out by differences (hil.summary_diff.HANDSHAKE_KEYS)
    return differences(a, b)


def _bench(out: Path, pidfile: Path, program: str = "-m hil.controller.main"
           ) -> subprocess.Popen[str]:
    # the wrapper writes the controller's pid, then becomes it (exec keeps the pid)
    controller = f"/bin/sh -c 'echo $$ > {pidfile}; exec {sys.executable} {program}'"
    argv = [sys.executable, "-m", "hil.cli.main", "run", "--scenario", SCENARIO,
            "--controller", controller, "--interface", "udp_multicast", "--channel", GROUP,
            "--time-mode", "lockstep", "--out", str(out), "--quiet", "--no-report"]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            stdin=subprocess.DEVNULL)


def _finish(proc: subprocess.Popen[str], out: Path) -> dict:
    """The run's summary, with its MCAP's path under ``"mcap"``."""
    output, _ = proc.communicate(timeout=600)
    assert (out / "summary.json").exists(), output
    return {**json.loads((out / "summary.json").read_text()), "mcap": out / f"{SCENARIO}.mcap"}


def _same_records(a: dict, b: dict) -> str | None:
    return first_difference(record_stream(a["mcap"]), record_stream(b["mcap"]))


def _pid(pidfile: Path) -> int:
    end = time.monotonic() + 60
    while time.monotonic() < end:
        if pidfile.exists() and pidfile.read_text().strip():
            return int(pidfile.read_text())
        time.sleep(0.05)
    raise AssertionError("the controller never wrote its pid")


@pytest.fixture(scope="module")
def quiet(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("quiet")
    return _finish(_bench(out, out / "pid"), out)


def test_quiet_run_is_what_the_others_are_compared_with(quiet: dict) -> None:
    assert quiet["verdict"] == "PASS", quiet["gates"]
    assert quiet["gates"]["command_timing"]["figures"]["responses"] == 6000


def _stop(pid: int, for_s: float) -> None:
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(for_s)
    finally:
        os.kill(pid, signal.SIGCONT)


def test_a_controller_stopped_for_seconds_changes_nothing(quiet: dict, tmp_path: Path) -> None:
    proc = _bench(tmp_path, tmp_path / "pid")
    pid = _pid(tmp_path / "pid")
    time.sleep(1.0)  # early: in the IDLE handshake or the first periods
    _stop(pid, 2.0)
    time.sleep(3.0)  # well into the run
    _stop(pid, 3.0)
    stopped = _finish(proc, tmp_path)
    assert stopped["wall_duration_s"] > 3.0  # the bench really waited through the stop
    assert _differences(quiet, stopped) == []
    assert _same_records(quiet, stopped) is None


def _state(pid: int) -> str:
    text = Path(f"/proc/{pid}/stat").read_text()
    return text[text.rindex(")") + 2]


def test_a_controller_stopped_with_its_socket_open_during_the_handshake_changes_nothing(
        quiet: dict, tmp_path: Path) -> None:
    """Stopped after opening its bus, before reading it: the IDLE frames must not pile up.

    Sent on regardless, 2 s of IDLE periods (1000 datagrams) overflow its socket; the
    frames the kernel drops can make a sensor counter repeat (a 16th of the time for
    each message), and the fault that the controller then latches lasts 0.5 s into
    the scenario. The bench holds the IDLE periods while the controller is busy.
    """
    program = str(Path(__file__).parent / "files" / "controller_stops_after_bus.py")
    proc = _bench(tmp_path, tmp_path / "pid", program)
    pid = _pid(tmp_path / "pid")
    end = time.monotonic() + 60
    while _state(pid) != "T":  # it stops itself once its socket is open
        assert time.monotonic() < end and proc.poll() is None, "the controller never stopped"
        time.sleep(0.01)
    time.sleep(2.0)
    os.kill(pid, signal.SIGCONT)
    stopped = _finish(proc, tmp_path)
    assert _differences(quiet, stopped) == []
    assert _same_records(quiet, stopped) is None
    logs = [line["message"] for line in read_run(tmp_path / f"{SCENARIO}.mcap").logs]
    held = [m for m in logs if m.startswith("IDLE handshake:")]
    assert held, logs  # the bench saw the stop and held its frames
    assert int(held[0].split()[2]) >= 150  # about 2 s of 10 ms periods


def test_cpu_hogs_on_both_cores_change_nothing(quiet: dict, tmp_path: Path) -> None:
    n = 2 * (os.cpu_count() or 2)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        loaded = _finish(_bench(tmp_path, tmp_path / "pid"), tmp_path)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert _differences(quiet, loaded) == []
    assert _same_records(quiet, loaded) is None
