"""A controller team's own ICD end to end (examples/customer_dbc), over udp_multicast sealed.

The bench and the reference controller both read ``drive.binding.toml``: 29-bit IDs,
Motorola signals, frames of 4 to 8 bytes, a torque request in Nm, a CRC-8 SAE J1850 in
byte 7 on the command and the clock only, enum names of its own. ``reference_cycle``
PASSES; a controller over the cap FAILS ``current_cap``; one with bad CRCs FAILS
``e2e_integrity``; ``hil check`` judges the MCAP with the binding stored in it.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from bound_run import clockless_customer, cut_reference_cycle, run_bound

from hil.binding import load
from hil.mcaplog.reader import read_run

pytestmark = [pytest.mark.sealed, pytest.mark.heavy]

REPO = Path(__file__).resolve().parent.parent
BINDING = REPO / "examples" / "customer_dbc" / "drive.binding.toml"
GROUP = "239.74.163.12"


def _run(out: Path, fault: str | None = None) -> tuple[subprocess.CompletedProcess[str],
                                                       dict[str, Any]]:
    return run_bound(BINDING, out, GROUP, fault)


def test_the_reference_controller_bound_to_the_customer_icd_passes(tmp_path: Path) -> None:
    proc, summary = _run(tmp_path / "run")
    assert proc.returncode == 0 and summary["verdict"] == "PASS", proc.stdout + proc.stderr
    for gate in ("cutoff_command", "cutoff_torque", "current_cap", "e2e_integrity",
                 "command_timing", "energy_audit", "bench_health"):
        assert summary["gates"][gate]["verdict"] == "PASS", gate
    log = read_run(summary["mcap"])
    assert log.info.icd == load(BINDING).icd  # the map the gates ran with, in the MCAP
    commands = [f for f in log.frames if f.message == "DU_TorqueCmd"]
    sync = [f for f in log.frames if f.message == "HIL_Sync"]
    speed = [f for f in log.frames if f.message == "HIL_Speed"]
    assert commands and all(f.is_extended_id and f.arbitration_id == 0x18FF1001
                            and f.dlc == 8 for f in commands)
    assert speed and all(f.dlc == 4 and not f.is_extended_id for f in speed)
    # the bench's records of what it sent carry the bound E2E fields, not the ICD's
    assert all("SyncCtr" in f.signals and "Crc" in f.signals for f in sync)
    assert not any("HIL_Speed_CRC" in f.signals for f in speed)
    assert [int(f.signals["SyncCtr"]) for f in sync[:17]] == [*range(16), 0]
    assert summary["gates"]["command_timing"]["figures"]["responses"] > 5000  # echo latency
    assert not any(f.errors for f in commands if f.sim_time_s >= 0)
    # the controller answered every clock with its counter in SyncEcho
    running = [f for f in commands if f.sim_time_s > 0]
    assert {int(f.signals["SyncEcho"]) for f in running} == set(range(16))
    assert summary["gates"]["command_timing"]["figures"]["commands"] == len(
        [f for f in sync if f.sim_time_s >= 0 and f.signals["Phase"] == 1.0])
    # the torque request is the law's current times 0.42 Nm/A: the cap shows up at 12 Nm
    peak_nm = max(abs(f.signals["TorqueReq"]) for f in running)
    assert peak_nm == pytest.approx(28.57 * 0.42, abs=0.001)
    assert summary["gates"]["current_cap"]["figures"]["peak_iq_request_abs_a"] == \
        pytest.approx(peak_nm / 0.42, abs=1e-3)
    # hil check judges the MCAP alone (the binding stored in it) and agrees
    check = subprocess.run([sys.executable, "-m", "hil.cli.main", "check", summary["mcap"]],
                           capture_output=True, text=True, timeout=600)
    assert check.returncode == 0, check.stdout + check.stderr
    assert "stored summary reproduced" in check.stdout


def test_a_controller_over_the_cap_fails_current_cap(tmp_path: Path) -> None:
    proc, summary = _run(tmp_path / "over", fault="over-cap")
    assert proc.returncode == 1 and summary["verdict"] == "FAIL", proc.stdout + proc.stderr
    assert summary["gates"]["current_cap"]["verdict"] == "FAIL"
    assert summary["gates"]["e2e_integrity"]["verdict"] == "PASS"


def test_bad_crcs_in_byte_7_fail_e2e_integrity(tmp_path: Path) -> None:
    proc, summary = _run(tmp_path / "crc", fault="bad-crc=50")
    assert proc.returncode == 1 and summary["verdict"] == "FAIL", proc.stdout + proc.stderr
    e2e = summary["gates"]["e2e_integrity"]
    assert e2e["verdict"] == "FAIL" and e2e["figures"]["bad_crc"] > 0
    assert set(e2e["figures"]["by_message"]) == {"DU_TorqueCmd.bad_crc"}  # DU_State has none


def test_a_controller_without_a_clock_frame_runs_realtime_only(tmp_path: Path) -> None:
    """No HIL_Sync in the DBC: the bench refuses LOCKSTEP (exit 3, before any process
    starts) and runs REALTIME, the reference controller on its own timer from the first
    sensor frame. A loaded machine may make the run INCONCLUSIVE (bench_health), never a
    controller FAIL."""
    binding = clockless_customer(tmp_path)
    refused = subprocess.run(
        [sys.executable, "-m", "hil.cli.main", "run", "--scenario", "reference_cycle",
         "--binding", str(binding), "--controller", "hil-controller", "--time-mode",
         "lockstep", "--out", str(tmp_path / "refused")], capture_output=True, text=True,
        timeout=120)
    assert refused.returncode == 3
    assert "clock: none: its controller runs REALTIME only, not LOCKSTEP" in refused.stderr
    assert not (tmp_path / "refused").exists()
    # REALTIME costs its sim time in wall time: the cycle cut to 25 s still crosses the cutoff
    scenario = cut_reference_cycle(tmp_path, 25.0)
    proc, summary = run_bound(binding, tmp_path / "rt", GROUP, time_mode="realtime",
                              scenario=str(scenario))
    assert proc.returncode in (0, 2), proc.stdout + proc.stderr
    assert summary["time_mode"] == "REALTIME" and summary["verdict"] in ("PASS", "INCONCLUSIVE")
    gates = summary["gates"]
    assert not [g for g, r in gates.items() if r["verdict"] == "FAIL" and g != "bench_health"]
    assert gates["cutoff_command"]["verdict"] in ("PASS", "INCONCLUSIVE")
    assert gates["cutoff_command"]["figures"]["crossing_count"] == 1
    assert gates["command_timing"]["figures"]["commands"] > 2000  # of 2500 periods
    log = (tmp_path / "rt" / "controller.log").read_text()
    assert "no clock frame in the binding: REALTIME" in log
