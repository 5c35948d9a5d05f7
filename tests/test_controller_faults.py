"""Fault variants of the reference controller: option parsing, and each variant showing its fault.

The behaviour tests drive the real loop over python-can ``virtual`` in
lockstep (see ``test_controller_harness``); the reference shown next to a
variant is the same scenario without the fault.
"""

from __future__ import annotations

import itertools

import pytest
from test_controller_harness import (
    CUTOFF,
    ENABLED,
    FAULT,
    LockstepDriver,
    stop_and_join,
    virtual_controller,
)

from control.law import IQ_CAP_A, KT_NM_PER_A
from hil.controller.faults import (
    FAULTS,
    FIRMWARE_REFERENCE,
    ControllerOptions,
    FaultSpec,
    fault_names,
    firmware_version,
    parse_fault,
)
from hil.errors import ConfigError

IQ_TOL_A = 0.006


def options(*faults: str) -> ControllerOptions:
    return ControllerOptions.from_faults(list(faults))


def at_speed(driver: LockstepDriver, speed_kmh: float) -> dict[str, float]:
    driver.sensors.speed_kmh = speed_kmh
    return driver.period()


# --- parsing ----------------------------------------------------------------------------------

def test_every_issue_variant_is_registered() -> None:
    assert set(fault_names()) == {
        "late-cutoff", "slow-decay", "no-hysteresis", "no-derate", "over-cap", "bad-crc",
        "stuck-counter", "silent-after", "ignore-sensor-timeout", "ignores-crc", "ignores-counter",
        "overreacts", "recovers-early", "no-plausibility", "no-latch", "long-run-on",
        "walk-overspeed", "assist-without-pedalling", "ignores-system-enable", "ignores-brake",
        "eu-ratio-in-jp"}


def test_defaults_match_the_issue() -> None:
    assert options("late-cutoff").law.cutoff_kmh == pytest.approx(27.0, abs=1e-12)
    assert options("slow-decay").law.cutoff_ramp_s == pytest.approx(2.0, abs=1e-12)
    assert options("no-hysteresis").law.hysteresis_kmh == 0.0
    assert options("no-derate").law.derate_enabled is False
    assert options("over-cap").law.iq_cap_a == pytest.approx(35.0, abs=1e-12)
    assert options("bad-crc").bad_crc_every == 50
    assert options("stuck-counter").stuck_counter is True
    assert options("silent-after=2.5").silent_after_s == pytest.approx(2.5, abs=1e-12)
    assert options("ignore-sensor-timeout").ignore_sensor_timeout is True
    reference = ControllerOptions()
    assert reference.law.cutoff_kmh == pytest.approx(25.0, abs=1e-12)
    assert reference.bad_crc_every == 0 and not reference.stuck_counter
    assert reference.silent_after_s is None and not reference.ignore_sensor_timeout
    assert options("long-run-on").law.run_on_s == pytest.approx(1.0, abs=1e-12)
    assert options("walk-overspeed").law.walk_max_kmh == pytest.approx(9.0, abs=1e-12)
    assert options("assist-without-pedalling").law.start_torque_nm == pytest.approx(5.0)
    assert options("ignores-system-enable").law.obey_enable is False
    assert options("ignores-brake").law.obey_brake is False
    assert options("eu-ratio-in-jp").ratio_ceiling is False and reference.ratio_ceiling
    assert reference.law.run_on_s == 0.0 and reference.law.start_torque_nm == 0.0


def test_values_override_defaults() -> None:
    assert options("late-cutoff=26.5").law.cutoff_kmh == pytest.approx(26.5, abs=1e-12)
    assert options("over-cap=40").law.iq_cap_a == pytest.approx(40.0, abs=1e-12)
    assert options("bad-crc=10").bad_crc_every == 10
    assert parse_fault(" slow-decay=3 ") == FaultSpec("slow-decay", 3.0)


def test_unknown_fault_lists_the_valid_ones() -> None:
    with pytest.raises(ConfigError) as info:
        parse_fault("late-cutof")
    message = str(info.value)
    assert "late-cutof" in message
    for name in fault_names():
        assert name in message


@pytest.mark.parametrize("text, needle", [
    ("no-derate=1", "takes no value"),
    ("silent-after", "needs a value"),
    ("over-cap=lots", "not a number"),
    ("over-cap=-3", "positive"),
    ("slow-decay=nan", "positive"),
    ("bad-crc=2.5", "whole number"),
    ("late-cutoff=19", "fade start"),
])
def test_bad_fault_values_are_config_errors(text: str, needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        ControllerOptions.from_faults([text])


def test_a_fault_given_twice_is_an_error() -> None:
    with pytest.raises(ConfigError, match="more than once"):
        options("over-cap=30", "over-cap=40")


def test_firmware_versions_tell_every_variant_apart() -> None:
    singles = {firmware_version([parse_fault(
        k.name + ("=1" if k.value_required else ""))]) for k in FAULTS}
    assert len(singles) == len(FAULTS)
    assert FIRMWARE_REFERENCE not in singles
    combined = options("late-cutoff", "over-cap").firmware_version
    assert combined not in singles | {FIRMWARE_REFERENCE}
    assert all(0 <= v <= 0xFFFF for v in singles | {combined})


# --- behaviour --------------------------------------------------------------------------------

def test_late_cutoff_cuts_at_27_kmh() -> None:
    with virtual_controller(options("late-cutoff")) as (driver, _):
        driver.start()
        for speed_kmh in (25.0, 25.5, 26.99):
            cmd = at_speed(driver, speed_kmh)
            assert cmd["AssistState"] == ENABLED, speed_kmh
            assert cmd["IqRequest"] > 0.0
        cmd = at_speed(driver, 27.0)
        assert cmd["AssistState"] == CUTOFF
        assert cmd["IqRequest"] == 0.0
        driver.run(10)
        driver.drain(0.02)
    assert driver.statuses()[-1]["FirmwareVersion"] == options("late-cutoff").firmware_version


def test_slow_decay_ramps_the_current_down_over_2_s() -> None:
    with virtual_controller(options("slow-decay")) as (driver, _):
        driver.start()
        driver.sensors.speed_kmh = 25.2
        iq0_a = 0.8 * 10.0 * 0.5 / KT_NM_PER_A  # assist at the cutoff speed (fade 0.5)
        iq_a = [c["IqRequest"] for c in driver.run(205)]
        states = [c["AssistState"] for c in driver.run(1)]
    assert states == [CUTOFF]
    # a linear ramp: 0.5 % of the assist removed per 10 ms step
    for k in (1, 50, 100, 150):
        assert iq_a[k - 1] == pytest.approx(iq0_a * (1.0 - k / 200.0), abs=IQ_TOL_A), k
    assert iq_a[99] > 4.0  # still well above zero 1 s after the cutoff
    assert iq_a[199] == 0.0 and iq_a[204] == 0.0


def test_reference_cuts_at_once_where_slow_decay_ramps() -> None:
    with virtual_controller() as (driver, _):
        driver.start()
        driver.sensors.speed_kmh = 25.2
        assert [c["IqRequest"] for c in driver.run(3)] == [0.0, 0.0, 0.0]


def test_no_hysteresis_reengages_right_below_25() -> None:
    with virtual_controller(options("no-hysteresis")) as (driver, _):
        driver.start()
        assert at_speed(driver, 25.0)["AssistState"] == CUTOFF
        cmd = at_speed(driver, 24.99)
        assert cmd["AssistState"] == ENABLED
        assert cmd["IqRequest"] > 9.0


def test_no_derate_keeps_full_current_when_hot() -> None:
    with virtual_controller(options("no-derate")) as (driver, _):
        driver.sensors.pedal_torque_nm = 40.0
        driver.sensors.case_temp_c = 80.0  # 353.15 K: the reference allows 34 % of the cap
        driver.start()
        cmd = driver.run(2)[-1]
    assert cmd["IqRequest"] == pytest.approx(IQ_CAP_A, abs=IQ_TOL_A)
    assert cmd["DerateFactor"] == pytest.approx(1.0, abs=1e-9)
    assert cmd["AssistState"] == ENABLED


def test_over_cap_commands_35_a() -> None:
    with virtual_controller(options("over-cap")) as (driver, _):
        driver.sensors.pedal_torque_nm = 60.0
        driver.start()
        cmd = driver.run(2)[-1]
    assert cmd["IqRequest"] == pytest.approx(35.0, abs=IQ_TOL_A)


def test_bad_crc_corrupts_one_frame_in_50() -> None:
    with virtual_controller(options("bad-crc")) as (driver, result):
        driver.start()
        driver.run(150)
        summary = stop_and_join(driver, result)
        driver.drain(0.05)
    frames = driver.received
    bad = [i for i, r in enumerate(frames) if "BAD_CRC" in {e.name for e in r.decoded.errors}]
    total_tx = summary.commands_sent + summary.status_sent
    assert len(frames) == total_tx
    assert len(bad) == total_tx // 50 == summary.frames_corrupted
    assert bad == [49 + 50 * k for k in range(len(bad))]  # frames 50, 100, ... (1-based)


def test_stuck_counter_never_advances() -> None:
    with virtual_controller(options("stuck-counter")) as (driver, _):
        driver.start()
        driver.run(20)
    commands = driver.commands()
    assert {c.signals["MCU_Command_Counter"] for c in commands} == {0}
    repeated = [c for c in commands if "REPEATED_COUNTER" in {e.name for e in c.decoded.errors}]
    assert len(repeated) == len(commands) - 1


def test_reference_counter_advances_by_one() -> None:
    with virtual_controller() as (driver, _):
        driver.start()
        driver.run(20)
    counters = [int(c.signals["MCU_Command_Counter"]) for c in driver.commands()]
    assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters))


def test_silent_after_stops_answering_after_that_sim_time() -> None:
    with virtual_controller(options("silent-after=0.5")) as (driver, result):
        driver.start()
        for _ in range(50):  # SimTime 0 .. 490 ms: answered
            driver.period()
        driver.period(expect_reply=False)  # SimTime 500 ms: silence
        driver.period(expect_reply=False)
        summary = stop_and_join(driver, result)
    assert summary.stop_reason == "stopped"
    assert summary.clocks > summary.commands_sent


def test_ignore_sensor_timeout_keeps_assisting_on_stale_values() -> None:
    with virtual_controller(options("ignore-sensor-timeout")) as (driver, _):
        driver.start()
        driver.run(5)
        driver.sensors.speed_kmh = 30.0  # never seen: the wheel frame is lost
        for _ in range(30):
            cmd = driver.period(skip=("BENCH_Wheel",))
            assert cmd["AssistState"] == ENABLED
            assert cmd["IqRequest"] > 0.0
        # E2E errors still fault this variant
        assert driver.period(bad_crc=("BENCH_Pedal",))["AssistState"] == FAULT


def test_combined_variants_show_both_faults() -> None:
    with virtual_controller(options("late-cutoff", "over-cap")) as (driver, _):
        driver.sensors.pedal_torque_nm = 60.0
        driver.start()
        assert at_speed(driver, 10.0)["IqRequest"] == pytest.approx(35.0, abs=IQ_TOL_A)
        assert at_speed(driver, 26.0)["AssistState"] == ENABLED


def test_fault_specs_are_checked_like_their_text() -> None:
    assert options_of(FaultSpec("late-cutoff")).law.cutoff_kmh == pytest.approx(27.0, abs=1e-12)
    exact = 26.123456789
    assert options_of(FaultSpec("late-cutoff", exact)).law.cutoff_kmh == pytest.approx(
        exact, abs=1e-12)  # not rounded on the way
    with pytest.raises(ConfigError, match="needs a value"):
        options_of(FaultSpec("silent-after"))
    with pytest.raises(ConfigError, match="takes no value"):
        options_of(FaultSpec("no-derate", 1.0))
    with pytest.raises(ConfigError, match="valid faults"):
        options_of(FaultSpec("made-up"))


def options_of(spec: FaultSpec) -> ControllerOptions:
    return ControllerOptions.from_faults([spec])
