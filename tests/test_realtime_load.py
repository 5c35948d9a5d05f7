"""REALTIME on a loaded machine: a compliant controller is never FAILed for the bench's lateness.

Both cores carry CPU hogs (two per core) while a REALTIME run of an 8 s
scenario goes on over sealed udp_multicast, against the reference controller:

- started by the bench (it pins it and watches how long it waits for a CPU);
- ``--controller external``: started by the test on its own 10 ms timer, at the
  highest priority (``nice -20``: a compliant controller gets the CPU it needs,
  as a hardware ECU has its own), the bench seeing only its frames.

However late the bench's frames go out, no controller gate may FAIL: the
periods the bench was unhealthy in are excused (INCONCLUSIVE is the honest
answer), and bench_health says what went wrong.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

pytestmark = [pytest.mark.sealed, pytest.mark.heavy]

SCENARIO = str(Path(__file__).parent / "files" / "gates_descent.toml")
CONTROLLER_GATES = ("cutoff_command", "cutoff_torque", "reengage_hysteresis", "current_cap",
                    "derating", "winding_limit", "sensor_timeout_reaction", "e2e_integrity",
                    "command_timing")


@pytest.fixture
def hogs() -> Iterator[None]:
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
             for _ in range(2 * (os.cpu_count() or 2))]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


def _run(out: Path, group: str, controller: str) -> dict:
    argv = [sys.executable, "-m", "hil.cli.main", "run", "--scenario", SCENARIO,
            "--controller", controller, "--interface", "udp_multicast", "--channel", group,
            "--time-mode", "realtime", "--out", str(out), "--quiet", "--no-report"]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=600,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode in (0, 2), proc.stdout + proc.stderr  # PASS or INCONCLUSIVE
    return json.loads((out / "summary.json").read_text())


def _no_controller_fail(s: dict) -> None:
    fails = {g: s["gates"][g] for g in CONTROLLER_GATES if s["gates"][g]["verdict"] == "FAIL"}
    assert not fails, json.dumps(fails, indent=1)[:4000]
    assert s["verdict"] in ("PASS", "INCONCLUSIVE")
    b = s["gates"]["bench_health"]["figures"]
    assert b["frames_paced"] > 3000  # 800 periods of 4 frames (5 every 10th)
    if s["verdict"] == "INCONCLUSIVE":  # and when it is, the bench says why
        reasons = [g for g, v in s["gates"].items()
                   if v["verdict"] in ("INCONCLUSIVE", "FAIL")]
        assert reasons


def test_bench_started_controller_under_load(tmp_path: Path, hogs: None) -> None:
    s = _run(tmp_path, "239.74.163.21", f"{sys.executable} -m hil.controller.main")
    _no_controller_fail(s)


def test_external_controller_on_its_own_timer_under_load(tmp_path: Path, hogs: None) -> None:
    group = "239.74.163.22"
    env = {**os.environ, "CAN_INTERFACE": "udp_multicast", "CAN_CHANNEL": group}
    ecu = subprocess.Popen(["nice", "-n", "-20", sys.executable, "-m", "hil.controller.main"],
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        s = _run(tmp_path, group, "external")
    finally:
        ecu.terminate()
        ecu.wait(timeout=10)
    assert s["dut"]["command"] == "external"
    _no_controller_fail(s)
