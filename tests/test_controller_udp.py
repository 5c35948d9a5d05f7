"""``hil-controller`` as a separate process over python-can ``udp_multicast``.

Two real processes on a real kernel bus: this test process plays the bench
(``LockstepDriver``), the controller is ``hil-controller`` started with
``CAN_INTERFACE=udp_multicast`` and ``CAN_CHANNEL=239.74.163.2``, exactly as the
bench starts a controller. Every test is ``sealed``: it runs only inside a
private network namespace that has nothing but loopback, so no frame can leave
the machine. Run with::

    unshare -n sh -c 'ip link set lo up; ip route add 224.0.0.0/4 dev lo; \\
        exec /work/venv/bin/pytest tests/test_controller_udp.py'
"""

from __future__ import annotations

import contextlib
import itertools
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import can
import pytest
from test_controller_harness import (
    CUTOFF,
    DERATE,
    ENABLED,
    FAULT,
    FAULT_E2E_ERROR,
    FAULT_SENSOR_TIMEOUT,
    RUN_IDLE,
    RUN_STOPPED,
    LockstepDriver,
)

from control.law import IQ_CAP_A
from hil import netns
from hil.controller.faults import FIRMWARE_REFERENCE, ControllerOptions

pytestmark = [pytest.mark.sealed, pytest.mark.heavy]

GROUP = netns.SEALED_GROUP_IPV4  # 239.74.163.2
EXE = shutil.which("hil-controller", path=str(Path(sys.executable).parent)) or "hil-controller"
IQ_TOL_A = 0.006


@contextlib.contextmanager
def controller_process(*faults: str) -> Iterator[tuple[LockstepDriver, subprocess.Popen[str]]]:
    """``hil-controller`` in a child process and a driver on the same udp_multicast group."""
    assert netns.is_sealed(), "udp_multicast only inside a sealed loopback-only namespace"
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    env.update(CAN_INTERFACE="udp_multicast", CAN_CHANNEL=GROUP)
    bus = can.Bus(interface="udp_multicast", channel=GROUP)
    proc = subprocess.Popen([EXE, "--log-level", "WARNING", *(f"--fault={f}" for f in faults)],
                            env=env, stderr=subprocess.PIPE, text=True)
    try:
        driver = LockstepDriver(bus)
        driver.start(timeout_s=30.0)  # IDLE clocks until the first answer, as the bench does
        yield driver, proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if proc.stderr is not None:
            proc.stderr.close()
        bus.shutdown()


def stop(driver: LockstepDriver, proc: subprocess.Popen[str]) -> int:
    """RunState STOPPED: the controller process must end by itself with exit code 0."""
    driver.send_clock(RUN_STOPPED)
    rc = proc.wait(timeout=5)
    assert proc.stderr is not None
    stderr = proc.stderr.read()
    assert "Traceback" not in stderr, stderr
    return rc


def test_cutoff_hysteresis_and_one_echoed_command_per_clock() -> None:
    with controller_process() as (driver, proc):
        first = len(driver.commands())
        for speed_kmh, state in ((20.0, ENABLED), (24.99, ENABLED), (25.0, CUTOFF),
                                 (26.0, CUTOFF), (23.92, CUTOFF), (23.91, ENABLED)):
            driver.sensors.speed_kmh = speed_kmh
            cmd = driver.period()  # asserts the echo of this period's clock counter
            assert cmd["AssistState"] == state, speed_kmh
            assert (cmd["IqRequest"] == 0.0) == (state == CUTOFF), speed_kmh
        driver.run(30)
        assert len(driver.commands()) - first == 36
        extra = driver.drain(0.1)
        assert not [r for r in extra if r.name == "MCU_Command"], "commands without a clock"
        assert stop(driver, proc) == 0
        assert driver.drain(0.1) == [], "frames after RunState STOPPED"
    # every MCU frame crossed the process boundary with a valid CRC and counter
    assert [r.decoded.errors for r in driver.received if r.decoded.errors] == []
    statuses = driver.statuses()
    assert statuses and all(s["FirmwareVersion"] == FIRMWARE_REFERENCE for s in statuses)


def test_cap_and_derating_envelope() -> None:
    with controller_process() as (driver, proc):
        driver.sensors.pedal_torque_nm = 60.0
        assert driver.period()["IqRequest"] == pytest.approx(IQ_CAP_A, abs=IQ_TOL_A)
        for case_temp_c in (66.8, 76.9, 86.9):
            derate = min(max((360.0 - (case_temp_c + 273.15)) / 20.0, 0.0), 1.0)
            driver.sensors.case_temp_c = case_temp_c
            cmd = driver.period()
            assert cmd["IqRequest"] == pytest.approx(IQ_CAP_A * derate, abs=IQ_TOL_A)
            assert cmd["IqRequest"] <= 28.57
            assert cmd["AssistState"] == (ENABLED if derate >= 1.0 else DERATE)
        assert stop(driver, proc) == 0


def test_sensor_loss_and_bad_crc_fault_within_100_ms() -> None:
    with controller_process() as (driver, proc):
        driver.run(10)
        # loss of BENCH_Wheel: FAULT after more than 50 ms, i.e. in the 6th period without it
        states = [driver.period(skip=("BENCH_Wheel",))["AssistState"] for _ in range(6)]
        assert states == [ENABLED] * 5 + [FAULT]
        driver.run(60)  # 0.5 s of valid frames: recovered
        assert driver.period()["AssistState"] == ENABLED
        cmd = driver.period(bad_crc=("BENCH_Motor",))
        assert cmd["AssistState"] == FAULT and cmd["IqRequest"] == 0.0
        driver.run(10)
        driver.drain(0.05)
        codes = [s["FaultCode"] for s in driver.statuses()]
        assert FAULT_SENSOR_TIMEOUT in codes and codes[-1] == FAULT_E2E_ERROR
        assert stop(driver, proc) == 0


def show_over_cap(driver: LockstepDriver) -> None:
    driver.sensors.pedal_torque_nm = 60.0
    assert driver.period()["IqRequest"] == pytest.approx(35.0, abs=IQ_TOL_A)


def show_late_cutoff(driver: LockstepDriver) -> None:
    driver.sensors.speed_kmh = 26.0
    assert driver.period()["AssistState"] == ENABLED
    driver.sensors.speed_kmh = 27.0
    assert driver.period()["AssistState"] == CUTOFF


def show_slow_decay(driver: LockstepDriver) -> None:
    driver.sensors.speed_kmh = 25.2
    iq_a = [c["IqRequest"] for c in driver.run(100)]
    assert all(a > b > 0.0 for a, b in itertools.pairwise(iq_a))  # ramping, not cut


def show_no_hysteresis(driver: LockstepDriver) -> None:
    driver.sensors.speed_kmh = 25.0
    assert driver.period()["AssistState"] == CUTOFF
    driver.sensors.speed_kmh = 24.99
    assert driver.period()["AssistState"] == ENABLED


def show_no_derate(driver: LockstepDriver) -> None:
    driver.sensors.pedal_torque_nm = 60.0
    driver.sensors.case_temp_c = 85.0
    assert driver.period()["IqRequest"] == pytest.approx(IQ_CAP_A, abs=IQ_TOL_A)


def show_bad_crc(driver: LockstepDriver) -> None:
    driver.run(60)
    driver.drain(0.05)
    bad = [r for r in driver.received if "BAD_CRC" in {e.name for e in r.decoded.errors}]
    assert len(bad) == len(driver.received) // 50 >= 1


def show_stuck_counter(driver: LockstepDriver) -> None:
    driver.run(10)
    commands = driver.commands()
    assert {c.signals["MCU_Command_Counter"] for c in commands} == {0}
    assert sum("REPEATED_COUNTER" in {e.name for e in c.decoded.errors}
               for c in commands) == len(commands) - 1


def show_ignore_sensor_timeout(driver: LockstepDriver) -> None:
    for _ in range(20):
        cmd = driver.period(skip=("BENCH_Wheel",))
        assert cmd["AssistState"] == ENABLED and cmd["IqRequest"] > 0.0


VARIANTS = {
    "over-cap": show_over_cap,
    "late-cutoff": show_late_cutoff,
    "slow-decay": show_slow_decay,
    "no-hysteresis": show_no_hysteresis,
    "no-derate": show_no_derate,
    "bad-crc": show_bad_crc,
    "stuck-counter": show_stuck_counter,
    "ignore-sensor-timeout": show_ignore_sensor_timeout,
}


@pytest.mark.parametrize("fault", sorted(VARIANTS))
def test_fault_variant_shows_its_fault_across_processes(fault: str) -> None:
    with controller_process(fault) as (driver, proc):
        VARIANTS[fault](driver)
        driver.run(10)
        driver.drain(0.05)
        assert stop(driver, proc) == 0
    version = ControllerOptions.from_faults([fault]).firmware_version
    assert {s["FirmwareVersion"] for s in driver.statuses()} == {version}


def test_silent_after_goes_quiet_in_the_child() -> None:
    with controller_process("silent-after=0.2") as (driver, proc):
        for _ in range(20):
            driver.period()
        driver.period(expect_reply=False)
        assert stop(driver, proc) == 0


def test_sigterm_while_idle_exits_0() -> None:
    with controller_process() as (driver, proc):
        driver.run(3, RUN_IDLE)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=5) == 0
