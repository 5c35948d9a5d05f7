"""The bench over real SocketCAN (vcan0), with third-party tools on the same bus.

Marked ``vcan``: `scripts/test` runs these through `scripts/with-vcan` (inside a
user-mode Linux kernel when this kernel has no CAN). Shown here:

- the reference controller PASSES ``reference_cycle`` over ``socketcan`` in LOCKSTEP,
  while ``candump -L vcan0`` records the whole run, and ``cantools decode`` with our
  DBC decodes every bench and controller frame of that log;
- a fault variant (``over-cap``) FAILS its gate there too;
- a controller DBC with its own sensor signals (``examples/customer_sensors``), bound on
  both sides, PASSES ``reference_cycle`` there, its frames decoded by cantools;
- the customer ICD of ``examples/customer_dbc`` (29-bit IDs, Motorola, short frames, a
  torque request, CRC-8 SAE J1850) PASSES there and its over-cap variant FAILS;
- ``cansend`` injects, during a run, a frame with a bad CRC, one with a wrong DLC and
  one with an unknown ID: the run goes on, and each shows in the bench's figures and in
  the MCAP.
"""

from __future__ import annotations

import json
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import cantools
import pytest
from conftest import FILES, REPO

pytestmark = pytest.mark.vcan

CONTROLLER = f"{sys.executable} -m hil.controller.main"
SHORT = str(FILES / "gates_descent.toml")


def needs(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        pytest.skip(f"needs {tool} from Debian's can-utils (scripts/bootstrap installs it)")
    return path


def run_argv(scenario: str, out: Path, fault: str | None = None) -> list[str]:
    controller = CONTROLLER + (f" --fault {fault}" if fault else "")
    return [sys.executable, "-m", "hil.cli.main", "run", "--scenario", scenario,
            "--controller", controller, "--interface", "socketcan", "--channel", "vcan0",
            "--time-mode", "lockstep", "--out", str(out), "--quiet", "--no-report",
            "--start-timeout", "180"]


def summary(out: Path) -> dict[str, Any]:
    return json.loads((out / "summary.json").read_text())


def run_recorded(argv: list[str], log_path: Path) -> subprocess.CompletedProcess[str]:
    """Run ``argv`` while ``candump -L vcan0`` records the bus into ``log_path``.

    candump gets an 8 MiB socket receive buffer (``-r``; it may force it as root): with
    the default one it was seen to lose 15 of 31 210 frames of a LOCKSTEP run (a burst
    of some 2,500 frames per second) on a loaded machine, the kernel dropping them at
    its socket.
    """
    candump = needs("candump")
    with open(log_path, "w") as log_file:
        dump = subprocess.Popen([candump, "-L", "-r", str(8 << 20), "vcan0"], stdout=log_file,
                                stderr=subprocess.PIPE)
        try:
            time.sleep(0.5)
            return subprocess.run(argv, capture_output=True, text=True, timeout=1800)
        finally:
            time.sleep(0.3)
            dump.send_signal(signal.SIGINT)
            dump.wait(timeout=10)


def test_reference_cycle_passes_on_vcan_and_candump_log_decodes(tmp_path: Path) -> None:
    log_path = tmp_path / "candump.log"
    proc = run_recorded(run_argv("reference_cycle", tmp_path / "run"), log_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    s = summary(tmp_path / "run")
    assert s["verdict"] == "PASS"

    lines = log_path.read_text().splitlines()
    ids = {int(m.group(1), 16) for line in lines
           if (m := re.search(r" vcan0 ([0-9A-F]{3})#", line))}
    assert {0x110, 0x111, 0x200, 0x201, 0x202, 0x203, 0x2F0} <= ids, sorted(map(hex, ids))
    # candump saw every frame the bench counted, both directions
    assert len(lines) >= s["bench"]["frames_rx"] + s["bench"]["frames_tx"]

    # every frame of the log, bench's and controller's, through cantools' own command line
    decoded = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line",
                              "--no-decode-choices", str(REPO / "dbc" / "ebike.dbc")],
                             input=log_path.read_text(), capture_output=True, text=True,
                             timeout=600)
    assert decoded.returncode == 0, decoded.stderr
    frames = [ln for ln in lines if re.search(r" vcan0 [0-9A-F]{3}#", ln)]
    ok = [ln for ln in decoded.stdout.splitlines() if " :: " in ln and "Unknown" not in ln]
    assert len(ok) == len(frames), (len(ok), len(frames))
    for name in ("MCU_Command(", "MCU_Status(", "BENCH_Wheel(", "BENCH_Pedal(", "BENCH_Motor(",
                 "BENCH_Battery(", "BENCH_Clock("):
        assert any(name in ln for ln in ok), name


def test_fault_variant_fails_on_vcan(tmp_path: Path) -> None:
    proc = subprocess.run(run_argv(SHORT, tmp_path, fault="over-cap"), capture_output=True,
                          text=True, timeout=1800)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    gates = summary(tmp_path)["gates"]
    assert gates["current_cap"]["verdict"] == "FAIL"
    assert gates["e2e_integrity"]["verdict"] == "PASS"


def test_cansend_injections_are_counted_and_logged(tmp_path: Path) -> None:
    """Bad CRC, wrong DLC and unknown ID from a third node: counted, logged, run goes on."""
    from hil.mcaplog.reader import read_run

    cansend = needs("cansend")
    candump = needs("candump")
    out = tmp_path / "run"
    bench = subprocess.Popen(run_argv(SHORT, out), stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    try:
        # wait until the controller is answering (an MCU_Command on the bus)
        watch = subprocess.run([candump, "-n", "1", "vcan0,110:7FF"], capture_output=True,
                               text=True, timeout=300)
        assert watch.returncode == 0, watch.stderr
        time.sleep(1.0)
        injected = [
            "111#0011000000000000",  # MCU_Status with a wrong CRC byte
            "202#0102",              # BENCH_Motor with DLC 2 (wrong DLC)
            "7A5#DEADBEEF",          # an ID the DBC does not know
        ]
        for frame in injected:
            subprocess.run([cansend, "vcan0", frame], check=True, timeout=30)
        stdout, _ = bench.communicate(timeout=1800)
    finally:
        if bench.poll() is None:
            bench.kill()
    assert bench.returncode in (0, 1, 2), stdout
    s = summary(out)
    assert s["stop_reason"] == "completed"
    by_error = s["bench"]["frames_invalid_by_error"]
    assert by_error.get("UNKNOWN_ID", 0) >= 1
    assert by_error.get("WRONG_DLC", 0) >= 1
    assert by_error.get("BAD_CRC", 0) >= 1
    log = read_run(Path(s["mcap"]))
    seen = {(f.arbitration_id, e) for f in log.frames if f.direction == "rx" for e in f.errors}
    assert (0x7A5, "UNKNOWN_ID") in seen
    assert (0x202, "WRONG_DLC") in seen
    assert (0x111, "BAD_CRC") in seen


def test_a_customer_binding_passes_over_vcan(tmp_path: Path) -> None:
    """examples/customer_sensors over real SocketCAN: both sides bound, the frames on vcan0
    carry the customer's signals (candump's log decoded by cantools with customer.dbc)."""
    binding = REPO / "examples" / "customer_sensors" / "customer.binding.toml"
    argv = run_argv("reference_cycle", tmp_path / "run")
    argv[argv.index("--controller") + 1] = f"{CONTROLLER} --binding {binding}"
    argv += ["--binding", str(binding)]
    log_path = tmp_path / "candump.log"
    proc = run_recorded(argv, log_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert summary(tmp_path / "run")["verdict"] == "PASS"
    db = cantools.database.load_file(str(binding.parent / "customer.dbc"))
    wheel = [line for line in log_path.read_text().splitlines() if " vcan0 200#" in line]
    assert len(wheel) > 5000
    frame = bytes.fromhex(wheel[len(wheel) // 2].split("#")[1])
    decoded = db.decode_message(0x200, frame)
    assert "VehicleSpeed" in decoded and 0.0 < decoded["VehicleSpeed"] < 12.0  # m/s


def test_a_customer_icd_passes_and_its_fault_variant_fails_over_vcan(tmp_path: Path) -> None:
    """examples/customer_dbc over real SocketCAN: 29-bit command frames on vcan0 with a
    CRC-8 SAE J1850 in byte 7 (checked here against crccheck), 4-byte sensor frames; the
    over-cap variant FAILS current_cap."""
    from crccheck.crc import Crc8SaeJ1850

    binding = REPO / "examples" / "customer_dbc" / "drive.binding.toml"

    def argv(out: Path, fault: str = "") -> list[str]:
        a = run_argv("reference_cycle", out)
        a[a.index("--controller") + 1] = (f"{CONTROLLER} --binding {binding}"
                                          + (f" --fault {fault}" if fault else ""))
        return [*a, "--binding", str(binding)]

    log_path = tmp_path / "candump.log"
    proc = run_recorded(argv(tmp_path / "run"), log_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert summary(tmp_path / "run")["verdict"] == "PASS"
    lines = log_path.read_text().splitlines()
    commands = [bytes.fromhex(x.split("#")[1]) for x in lines if " vcan0 18FF1001#" in x]
    speeds = [bytes.fromhex(x.split("#")[1]) for x in lines if " vcan0 300#" in x]
    assert len(commands) > 5000 and len(speeds) > 5000
    assert all(len(f) == 8 and f[7] == Crc8SaeJ1850.calc(f[:7] + b"\x5a") for f in commands)
    assert all(len(f) == 4 for f in speeds)
    db = cantools.database.load_file(str(binding.parent / "drive.dbc"))
    decoded = db.decode_message(0x18FF1001, commands[len(commands) // 2])
    assert {"TorqueReq", "AssistMode", "SyncEcho"} <= set(decoded)
    proc = subprocess.run(argv(tmp_path / "over", "over-cap"), capture_output=True,
                          text=True, timeout=1800)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    result = summary(tmp_path / "over")
    assert result["verdict"] == "FAIL" and result["gates"]["current_cap"]["verdict"] == "FAIL"
