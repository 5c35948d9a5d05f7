"""The reference controller's ICD 1.1 rider behaviours, over a bus, and the legal variants.

The controller's loop runs in a thread on a python-can ``virtual`` channel
(test_controller_harness); the driver sends the sensor frames and BENCH_HMI.
"""

from __future__ import annotations

import pytest
from test_controller_harness import LockstepDriver, virtual_controller

from control.law import KT_NM_PER_A
from hil.controller.faults import ControllerOptions

TOUR_IQ_A = 0.8 * 10.0 / KT_NM_PER_A  # 10 Nm at the crank, below the fade


def iq(driver: LockstepDriver, periods: int = 3) -> float:
    return driver.run(periods)[-1]["IqRequest"]


def options(*faults: str) -> ControllerOptions:
    return ControllerOptions.from_faults(list(faults))


def test_levels_and_the_system_switch() -> None:
    with virtual_controller() as (driver, _):
        driver.start()
        assert iq(driver) == pytest.approx(TOUR_IQ_A, abs=0.02)
        driver.sensors.assist_level = 1  # ECO
        assert iq(driver) == pytest.approx(TOUR_IQ_A / 2, abs=0.02)
        driver.sensors.assist_level = 0  # OFF
        assert iq(driver) == 0.0
        driver.sensors.assist_level, driver.sensors.system_enable = 2, 0
        assert iq(driver) == 0.0
        driver.sensors.system_enable = 1
        assert iq(driver) == pytest.approx(TOUR_IQ_A, abs=0.02)


def test_ignores_system_enable_assists_while_switched_off() -> None:
    with virtual_controller(options("ignores-system-enable")) as (driver, _):
        driver.start()
        driver.sensors.system_enable = 0
        assert iq(driver) == pytest.approx(TOUR_IQ_A, abs=0.02)


@pytest.mark.parametrize(("variant", "assists"), [("", False), ("ignores-brake", True)])
def test_a_pulled_brake_lever(variant: str, assists: bool) -> None:
    with virtual_controller(options(*([variant] if variant else []))) as (driver, _):
        driver.start()
        driver.sensors.brake_lever = 1
        assert (iq(driver) > 0.0) is assists


@pytest.mark.parametrize(("variant", "held_periods"), [("", 0), ("long-run-on", 100)])
def test_run_on_after_the_rider_stops_pedalling(variant: str, held_periods: int) -> None:
    with virtual_controller(options(*([variant] if variant else []))) as (driver, _):
        driver.start()
        assert iq(driver) > 0.0
        driver.sensors.pedal_torque_nm, driver.sensors.cadence_rpm = 0.0, 0.0
        iqs = [c["IqRequest"] for c in driver.run(120)]
    # in LOCKSTEP a period's command is made of that period's frames: the reference's first
    # command after the stop has no assist; long-run-on holds it 1 s (100 periods)
    assert sum(1 for x in iqs if x > 0.0) == held_periods
    assert all(x > 0.0 for x in iqs[:held_periods])
    assert iqs[-1] == 0.0


def test_walk_assist_pushes_a_walking_rider_and_not_a_pedalling_one() -> None:
    with virtual_controller() as (driver, _):
        driver.start()
        s = driver.sensors
        s.speed_kmh, s.pedal_torque_nm, s.cadence_rpm, s.walk_assist = 3.0, 0.0, 0.0, 1
        assert iq(driver) > 0.0
        s.speed_kmh = 5.6  # above its 5.5 km/h aim
        assert iq(driver) == 0.0
        s.walk_assist = 0
        s.speed_kmh = 3.0
        assert iq(driver) == 0.0


def test_the_profile_is_read_while_idle_only() -> None:
    with virtual_controller() as (driver, _):
        driver.sensors.profile = 1  # US1: 32.19 km/h
        driver.start()
        driver.sensors.speed_kmh = 28.0
        assert iq(driver) > 0.0  # EU would have cut off at 25
        driver.sensors.profile = 0  # changed while RUNNING: ignored
        assert iq(driver) > 0.0
        driver.sensors.speed_kmh = 32.2
        assert iq(driver) == 0.0
