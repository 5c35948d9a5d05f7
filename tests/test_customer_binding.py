"""A controller DBC with its own sensor signals, bound on both sides (examples/customer_sensors).

The bench sends the plant through the binding (other signal names, scales, units, a
Motorola signal) and the reference controller, given the same binding, reads it back:
``reference_cycle`` PASSES, the late-cutoff variant FAILS its gate, and the frames on the
bus carry the plant's values in the bound units.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from bound_run import run_bound

from hil.mcaplog.reader import read_run

pytestmark = [pytest.mark.sealed, pytest.mark.heavy]

REPO = Path(__file__).resolve().parent.parent
BINDING = REPO / "examples" / "customer_sensors" / "customer.binding.toml"
GROUP = "239.74.163.11"


def _run(out: Path, fault: str | None = None) -> tuple[subprocess.CompletedProcess[str],
                                                       dict[str, Any]]:
    return run_bound(BINDING, out, GROUP, fault)


def test_the_reference_controller_bound_to_the_customer_dbc_passes(tmp_path: Path) -> None:
    proc, summary = _run(tmp_path / "run")
    assert proc.returncode == 0 and summary["verdict"] == "PASS", proc.stdout + proc.stderr
    log = read_run(summary["mcap"])
    assert log.metadata["binding"]["path"] == str(BINDING)
    assert log.attachments[BINDING.name] == BINDING.read_bytes()
    wheel = [f for f in log.frames if f.message == "BENCH_Wheel" and f.sim_time_s > 0]
    motor = [f for f in log.frames if f.message == "BENCH_Motor" and f.sim_time_s > 0]
    assert wheel and all("VehicleSpeed" in f.signals and "WheelSpeed" not in f.signals
                         for f in wheel)
    top_speed_kmh = max(p.speed_kmh for p in log.periods)
    sent_mps = max(f.signals["VehicleSpeed"] for f in wheel)
    assert sent_mps == pytest.approx(top_speed_kmh / 3.6, abs=0.002)  # 0.001 m/s per bit
    hottest_k = max(p.case_temp_k for p in log.periods)
    assert max(f.signals["MotorTempCase"] for f in motor) == pytest.approx(hottest_k, abs=0.1)
    # the controller computed its cutoff from the m/s signal: it cut assist at 25 km/h
    assert summary["gates"]["cutoff_command"]["verdict"] == "PASS"


def test_the_late_cutoff_variant_fails_its_gate(tmp_path: Path) -> None:
    proc, summary = _run(tmp_path / "late", fault="late-cutoff")
    assert proc.returncode == 1 and summary["verdict"] == "FAIL", proc.stdout + proc.stderr
    assert summary["gates"]["cutoff_command"]["verdict"] == "FAIL"
    assert summary["gates"]["e2e_integrity"]["verdict"] == "PASS"


def test_a_controller_without_the_binding_cannot_read_the_customer_frames(
        tmp_path: Path) -> None:
    """The bench bound, the controller not: its law's input signals are not on the bus."""
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli.main", "run", "--scenario", "reference_cycle",
         "--binding", str(BINDING), "--controller",
         f"{sys.executable} -m hil.controller.main --dbc {BINDING.parent / 'customer.dbc'}",
         "--interface", "udp_multicast", "--channel", GROUP, "--time-mode", "lockstep",
         "--out", str(tmp_path / "unbound"), "--quiet", "--no-report"],
        capture_output=True, text=True, timeout=900, stdin=subprocess.DEVNULL)
    assert proc.returncode != 0
    controller_log = (tmp_path / "unbound" / "controller.log").read_text()
    assert "customer.dbc has no signal BENCH_Wheel.WheelSpeed" in controller_log, controller_log
    assert "--binding FILE" in controller_log and "Traceback" not in controller_log
