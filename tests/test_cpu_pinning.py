"""The bench's loop and the controller it started run on separate CPUs, in every time mode.

A LOCKSTEP run hands each period back and forth between the two processes; the
bench pins its loop thread to the last CPU and the controller (and the log writer)
to the others (:func:`hil.bench._pin_apart`), and gives its thread its CPUs back
when the run ends, so a run inside a longer-lived process (a test, a benchmark)
leaves that process as it was.
"""

from __future__ import annotations

import os
import sys
import threading
from pathlib import Path

import pytest
from bound_run import cut_reference_cycle

from hil import rtsetup
from hil.bench import _pin_apart
from hil.cli.main import main
from hil.dut import ControllerProcess
from hil.mcaplog.reader import read_run

GROUP = "239.74.163.17"


def _plan() -> rtsetup.CpuPlan:
    plan = rtsetup.plan_cpus()
    if plan is None:
        pytest.skip("a single CPU: nothing to pin apart")
    return plan


def test_the_loop_thread_and_the_controller_go_to_separate_cpus(tmp_path: Path) -> None:
    plan = _plan()
    dut = ControllerProcess(f"{sys.executable} -c 'import time; time.sleep(60)'", {},
                            tmp_path / "controller.log")
    seen: dict[str, object] = {}

    def loop_thread() -> None:  # pinning 0 pins the calling thread: not pytest's own
        seen["granted"] = _pin_apart(plan, dut)
        seen["loop"] = os.sched_getaffinity(0)

    try:
        t = threading.Thread(target=loop_thread)
        t.start()
        t.join()
        controller = os.sched_getaffinity(dut.pid)
    finally:
        dut.stop()
    assert seen["loop"] == plan.loop_cpus
    assert controller == plan.other_cpus
    assert not plan.loop_cpus & plan.other_cpus
    assert seen["granted"] == {
        "loop_affinity": f"granted: CPUs {sorted(plan.loop_cpus)}",
        "controller_affinity": f"granted: CPUs {sorted(plan.other_cpus)}"}
    assert plan.pinned


def test_a_single_cpu_is_reported_not_pinned() -> None:
    assert _pin_apart(None, None) == {"loop_affinity": "not attempted: a single CPU"}


@pytest.mark.sealed
def test_a_lockstep_run_pins_apart_says_so_and_gives_the_cpus_back(tmp_path: Path) -> None:
    plan = _plan()
    before = os.sched_getaffinity(0)
    scenario = cut_reference_cycle(tmp_path, 2.0)
    out = tmp_path / "run"
    main(["run", "--scenario", str(scenario), "--controller", "hil-controller",
          "--interface", "udp_multicast", "--channel", GROUP, "--time-mode", "lockstep",
          "--out", str(out), "--quiet", "--no-report"])
    assert (out / "summary.json").exists()
    assert os.sched_getaffinity(0) == before  # this process is as it was
    logs = [(line["name"], line["message"]) for line in read_run(out / "reference_cycle.mcap").logs]
    assert ("hil.rtsetup", f"loop_affinity: granted: CPUs {sorted(plan.loop_cpus)}") in logs
    assert ("hil.rtsetup",
            f"controller_affinity: granted: CPUs {sorted(plan.other_cpus)}") in logs
