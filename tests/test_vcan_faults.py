"""Fault injection over real SocketCAN (vcan0): a bad CRC, a dropped frame and a flood.

The reference controller PASSES ``fault_reaction`` and ``fault_tolerance`` on a scenario
with one ``crc``, one ``drop`` and one ``flood`` while ``candump -L vcan0`` records the
bus; what candump saw is exactly what the bench says it sent (``/can/tx`` in the MCAP):
30 frames of ``BENCH_Wheel`` with a bad CRC and every other one good, 20 frames of
``BENCH_Pedal`` missing, 4000 flood frames of ID 0x001 carrying their running number.
Two fault variants of the controller fail there on exactly their injection:
``ignores-crc`` on the ``crc``, ``ignore-sensor-timeout`` on the ``drop``. Marked ``vcan``
(``scripts/with-vcan``).
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import can
import pytest
from conftest import FILES
from test_bench_vcan import run_argv, run_recorded, summary

from hil.codec import Codec, FrameError
from hil.mcaplog.reader import read_run

pytestmark = pytest.mark.vcan

LINE = re.compile(r"^\(\d+\.\d+\) vcan0 ([0-9A-F]{3})#([0-9A-F]*)$")


def test_crc_drop_and_flood_over_vcan_match_candump(tmp_path: Path) -> None:
    log_path = tmp_path / "candump.log"
    proc = run_recorded(run_argv(str(FILES / "faults_vcan.toml"), tmp_path / "run"), log_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    s = summary(tmp_path / "run")
    assert s["verdict"] == "PASS"
    reaction = s["gates"]["fault_reaction"]["figures"]["injections"]
    tolerance = s["gates"]["fault_tolerance"]["figures"]["injections"]
    assert [(r["kind"], r["verdict"]) for r in reaction] == [("crc", "PASS"), ("drop", "PASS")]
    assert [(r["kind"], r["verdict"]) for r in tolerance] == [("flood", "PASS")]

    dumped: dict[int, list[bytes]] = {}
    for line in log_path.read_text().splitlines():
        m = LINE.match(line)
        if m:
            dumped.setdefault(int(m.group(1), 16), []).append(bytes.fromhex(m.group(2)))
    log = read_run(tmp_path / "run" / "faults_vcan.mcap")
    sent: dict[int, list[bytes]] = {}
    for f in log.frames:
        if f.direction == "tx":
            sent.setdefault(f.arbitration_id, []).append(f.data)
    for ident in (0x200, 0x201, 0x001):  # the bus carried exactly what the bench logged
        assert dumped[ident] == sent[ident], hex(ident)

    rx = Codec.load()
    bad_crc = [d for d in dumped[0x200] if FrameError.BAD_CRC in rx.decode(can.Message(
        arbitration_id=0x200, data=d, is_extended_id=False)).errors]
    assert len(bad_crc) == 30  # 0.3 s of 10 ms frames, every one of them
    periods = sum(1 for p in log.periods)
    pedal_running = [f for f in log.frames if f.direction == "tx" and f.arbitration_id == 0x201
                     and f.sim_time_s >= 0.0]
    assert len(pedal_running) == periods - 20  # 0.2 s withheld
    flood = dumped[0x001]
    assert len(flood) == 4000  # 2000 fps for 2 s of sim time
    assert [int.from_bytes(d, "little") for d in flood] == list(range(4000))


@pytest.mark.parametrize(("variant", "failing"), [
    ("ignores-crc", "crc BENCH_Wheel"), ("ignore-sensor-timeout", "drop BENCH_Pedal")])
def test_a_variant_fails_exactly_its_injection_over_vcan(tmp_path: Path, variant: str,
                                                         failing: str) -> None:
    proc = subprocess.run(run_argv(str(FILES / "faults_vcan.toml"), tmp_path, fault=variant),
                          capture_output=True, text=True, timeout=1800)
    assert (tmp_path / "summary.json").exists(), proc.stdout + proc.stderr
    s = summary(tmp_path)
    assert s["verdict"] == "FAIL"
    failed = [f"{r['kind']} {r['target']}" for g in ("fault_reaction", "fault_tolerance")
              for r in s["gates"][g]["figures"]["injections"] if r["verdict"] == "FAIL"]
    assert failed == [failing]
    assert {g for g, r in s["gates"].items() if r["verdict"] == "FAIL"} == {"fault_reaction"}
