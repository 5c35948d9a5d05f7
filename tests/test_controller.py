"""The reference controller's loop (hil.controller.runtime) over python-can ``virtual``.

Driven in lockstep (sensors + clock, then wait for the answer), so every
figure is deterministic. Currents are compared with the 0.01 A resolution of
``IqRequest`` as tolerance, the derate factor with its 0.005 resolution.
"""

from __future__ import annotations

import itertools
import statistics
import threading
import time
from collections.abc import Callable, Collection

import can
import numpy as np
import pytest
from can.interfaces.virtual import VirtualBus
from test_controller_harness import (
    CUTOFF,
    DERATE,
    ENABLED,
    FAULT,
    FAULT_E2E_ERROR,
    FAULT_NONE,
    FAULT_SENSOR_TIMEOUT,
    INIT,
    RUN_IDLE,
    RUN_PAUSED,
    RUN_RUNNING,
    TIME_REALTIME,
    TIME_SCALED,
    LockstepDriver,
    stop_and_join,
    virtual_controller,
)

from control.law import IQ_CAP_A, KT_NM_PER_A
from hil.codec import Codec
from hil.controller.faults import FIRMWARE_REFERENCE, ControllerOptions
from hil.controller.runtime import (
    MAX_CONSECUTIVE_RECV_ERRORS,
    SLAVED_POLL_NS,
    SLAVED_RECV_TIMEOUT_S,
    ControllerLoop,
)
from hil.errors import ControllerError

IQ_TOL_A = 0.006  # half the IqRequest resolution (0.01 A) plus float slack
DERATE_TOL = 0.0026  # half the DerateFactor resolution (0.005)
ASSIST_RATIO = 0.8  # LawParams default: motor Nm per crank Nm


def expected_iq_a(pedal_nm: float, speed_kmh: float = 15.0, derate: float = 1.0) -> float:
    """The reference law by hand: assist ratio, speed fade from 20 to 25 km/h, cap, derate."""
    fade = min(max(1.0 - 0.5 * (speed_kmh - 20.0) / 5.0, 0.5), 1.0)
    return min(ASSIST_RATIO * pedal_nm * fade / KT_NM_PER_A, IQ_CAP_A) * derate


def at_speed(driver: LockstepDriver, speed_kmh: float, periods: int = 1) -> dict[str, float]:
    driver.sensors.speed_kmh = speed_kmh
    return driver.run(periods)[-1]


def test_idle_answers_init_with_zero_current_and_status_carries_firmware() -> None:
    with virtual_controller() as (driver, result):
        driver.sensors.pedal_torque_nm = 40.0
        driver.start()
        for cmd in driver.run(20, RUN_IDLE):
            assert cmd["AssistState"] == INIT
            assert cmd["IqRequest"] == 0.0
        cmd = driver.period(RUN_RUNNING)
        assert cmd["AssistState"] == ENABLED
        assert cmd["IqRequest"] == pytest.approx(IQ_CAP_A, abs=IQ_TOL_A)
        summary = stop_and_join(driver, result)
    statuses = driver.statuses()
    assert statuses, "no MCU_Status received"
    assert all(s["FirmwareVersion"] == FIRMWARE_REFERENCE for s in statuses)
    assert all(s["FaultCode"] == FAULT_NONE for s in statuses)
    # one status per 10 steps (100 ms / 10 ms), counted from the first step
    assert summary.status_sent == (summary.steps + 9) // 10
    assert summary.commands_sent == summary.steps == summary.clocks


def test_exactly_one_command_per_clock_echoing_its_counter() -> None:
    with virtual_controller() as (driver, result):
        driver.start()
        first = len(driver.commands())
        for _ in range(40):  # period() asserts the echo of each clock's counter
            driver.period()
        extra = driver.drain(0.1)
        assert not [r for r in extra if r.name == "MCU_Command"], "commands without a clock"
        assert len(driver.commands()) - first == 40
        summary = stop_and_join(driver, result)
        assert not driver.drain(0.1), "controller sent frames after RunState STOPPED"
    assert summary.stop_reason == "stopped"
    assert summary.commands_sent == summary.clocks
    # the driver's codec checked every MCU frame's CRC and counter
    errors = [r.decoded.errors for r in driver.received if r.decoded.errors]
    assert errors == []


def test_assist_follows_pedal_torque_through_the_shared_law() -> None:
    with virtual_controller() as (driver, _):
        driver.start()
        for pedal_nm, speed_kmh in ((5.0, 10.0), (10.0, 15.0), (10.0, 22.5), (20.0, 24.0)):
            driver.sensors.pedal_torque_nm = pedal_nm
            cmd = at_speed(driver, speed_kmh)
            assert cmd["IqRequest"] == pytest.approx(expected_iq_a(pedal_nm, speed_kmh),
                                                     abs=IQ_TOL_A)
            assert cmd["AssistState"] == ENABLED


def test_cutoff_at_25_kmh_and_reengage_only_below_23_92() -> None:
    with virtual_controller() as (driver, _):
        driver.start()
        for speed_kmh in (24.0, 24.9, 24.99):
            cmd = at_speed(driver, speed_kmh)
            assert cmd["AssistState"] == ENABLED, speed_kmh
            assert cmd["IqRequest"] == pytest.approx(expected_iq_a(10.0, speed_kmh),
                                                     abs=IQ_TOL_A)
            assert cmd["IqRequest"] > 9.0
        cmd = at_speed(driver, 25.0)
        assert cmd["AssistState"] == CUTOFF
        assert cmd["IqRequest"] == 0.0
        assert cmd["AssistTorqueRequest"] == 0.0
        # coming back down: still cut off inside the hysteresis band, including 23.92 itself
        for speed_kmh in (26.0, 25.0, 24.99, 24.5, 24.0, 23.93, 23.92):
            cmd = at_speed(driver, speed_kmh)
            assert cmd["AssistState"] == CUTOFF, speed_kmh
            assert cmd["IqRequest"] == 0.0, speed_kmh
        cmd = at_speed(driver, 23.91)
        assert cmd["AssistState"] == ENABLED
        assert cmd["IqRequest"] == pytest.approx(expected_iq_a(10.0, 23.91), abs=IQ_TOL_A)
        # and it cuts again on the next crossing
        assert at_speed(driver, 25.01)["AssistState"] == CUTOFF


@pytest.mark.parametrize("case_temp_c", [50.0, 66.8, 66.9, 70.0, 76.9, 80.0, 86.8, 86.9, 95.0])
def test_derating_envelope_from_340_to_360_k(case_temp_c: float) -> None:
    with virtual_controller() as (driver, _):
        driver.sensors.pedal_torque_nm = 40.0  # far above the cap: iq = cap * derate
        driver.sensors.case_temp_c = case_temp_c
        driver.start()
        cmd = driver.run(3)[-1]
    case_temp_k = case_temp_c + 273.15
    derate = min(max((360.0 - case_temp_k) / 20.0, 0.0), 1.0)
    assert cmd["DerateFactor"] == pytest.approx(derate, abs=DERATE_TOL)
    assert cmd["IqRequest"] == pytest.approx(IQ_CAP_A * derate, abs=IQ_TOL_A)
    assert cmd["IqRequest"] <= IQ_CAP_A * derate + IQ_TOL_A
    assert cmd["AssistState"] == (ENABLED if derate >= 1.0 else DERATE)


def test_current_never_exceeds_the_28_57_a_cap() -> None:
    with virtual_controller() as (driver, _):
        driver.start()
        peak_a = 0.0
        for pedal_nm in (0.0, 10.0, 15.0, 20.0, 50.0, 150.0, 300.0):
            driver.sensors.pedal_torque_nm = pedal_nm
            for speed_kmh in (0.0, 10.0, 19.0):
                cmd = at_speed(driver, speed_kmh)
                peak_a = max(peak_a, abs(cmd["IqRequest"]))
                assert abs(cmd["IqRequest"]) <= 28.57 + 1e-9
    assert peak_a == pytest.approx(28.57, abs=1e-9)  # the cap is reached, and held


def test_negative_pedal_torque_gives_no_assist() -> None:
    with virtual_controller() as (driver, _):
        driver.sensors.pedal_torque_nm = -20.0
        driver.start()
        cmd = driver.run(2)[-1]
    assert cmd["IqRequest"] == 0.0


def periods_until(driver: LockstepDriver, predicate: Callable[[dict[str, float]], bool],
                  limit: int = 200, skip: Collection[str] = ()) -> int:
    """Periods run (each without the ``skip`` frames) until ``predicate(command)`` holds."""
    for n in range(1, limit + 1):
        if predicate(driver.period(skip=skip)):
            return n
    raise AssertionError(f"condition not reached within {limit} periods")


@pytest.mark.parametrize("lost", ["BENCH_Wheel", "BENCH_Pedal", "BENCH_Motor"])
def test_sensor_loss_faults_within_100_ms_and_recovers_after_0_5_s(lost: str) -> None:
    with virtual_controller() as (driver, _):
        driver.start()
        driver.run(20)
        # frame missing for 10..50 ms: no fault yet; missing > 50 ms: FAULT, zero current
        n = periods_until(driver, lambda c: c["AssistState"] == FAULT, skip=(lost,))
        reaction_ms = n * 10 - 10  # the first skipped frame was due with the first period
        assert reaction_ms == 50
        assert reaction_ms <= 100
        cmd = driver.period(skip=(lost,))
        assert cmd["IqRequest"] == 0.0
        assert cmd["AssistTorqueRequest"] == 0.0
        statuses_before = len(driver.statuses())
        # the frame comes back: FAULT is held until 0.5 s of valid frames without a gap
        n = periods_until(driver, lambda c: c["AssistState"] != FAULT)
        assert n == 51  # valid at t0 .. t0 + 500 ms
        assert driver.period()["IqRequest"] > 0.0
        driver.run(10)  # MCU_Status comes every 10th period
        driver.drain(0.02)
        fault_codes = [s["FaultCode"] for s in driver.statuses()[statuses_before:]]
    assert FAULT_SENSOR_TIMEOUT in fault_codes
    assert fault_codes[-1] == FAULT_NONE


def test_a_gap_during_recovery_restarts_the_half_second() -> None:
    with virtual_controller() as (driver, _):
        driver.start()
        driver.run(5)
        periods_until(driver, lambda c: c["AssistState"] == FAULT, skip=("BENCH_Pedal",))
        driver.run(30)  # 300 ms valid
        cmd = driver.period(skip=("BENCH_Pedal",))  # one missing frame: a gap
        assert cmd["AssistState"] == FAULT
        n = periods_until(driver, lambda c: c["AssistState"] != FAULT)
        assert n == 51  # the full 0.5 s again, counted from after the gap


@pytest.mark.parametrize("corruption", ["bad_crc", "repeat_counter"])
def test_bad_crc_or_stale_counter_faults_at_once(corruption: str) -> None:
    with virtual_controller() as (driver, _):
        driver.start()
        driver.run(10)
        driver.drain(0.02)  # the status that follows the last command
        before = len(driver.statuses())
        if corruption == "bad_crc":
            cmd = driver.period(bad_crc=("BENCH_Wheel",))
        else:
            cmd = driver.period(repeat_counter=("BENCH_Wheel",))
        # reacted in the very period of the bad frame (10 ms, within the 100 ms)
        assert cmd["AssistState"] == FAULT
        assert cmd["IqRequest"] == 0.0
        driver.run(10)
        codes = [s["FaultCode"] for s in driver.statuses()[before:]]
    assert codes and all(c == FAULT_E2E_ERROR for c in codes)


def test_fault_during_idle_is_reported_and_assist_waits_for_recovery() -> None:
    with virtual_controller() as (driver, _):
        driver.start()
        for _ in range(10):
            cmd = driver.period(RUN_IDLE, skip=("BENCH_Motor",))
            assert cmd["AssistState"] == INIT
        cmd = driver.period(RUN_RUNNING)
        assert cmd["AssistState"] == FAULT
        assert driver.statuses()[-1]["FaultCode"] == FAULT_SENSOR_TIMEOUT


def test_paused_commands_no_current_and_resumes() -> None:
    with virtual_controller() as (driver, _):
        driver.start()
        assert driver.run(3)[-1]["IqRequest"] > 0.0
        for cmd in driver.run(5, RUN_PAUSED):
            assert cmd["IqRequest"] == 0.0
        assert driver.run(1)[-1]["IqRequest"] > 0.0


def test_scaled_mode_is_clock_slaved_like_lockstep() -> None:
    with virtual_controller(time_mode=TIME_SCALED) as (driver, _):
        driver.start()
        assert driver.run(5)[-1]["AssistState"] == ENABLED
        n = periods_until(driver, lambda c: c["AssistState"] == FAULT, skip=("BENCH_Wheel",))
        assert n == 6


def test_bad_and_foreign_frames_are_counted_never_raised() -> None:
    with virtual_controller() as (driver, result):
        driver.start()
        driver.run(3)
        junk = [
            can.Message(arbitration_id=0x7FF, data=b"\x00" * 8, is_extended_id=False),
            can.Message(arbitration_id=0x1ABCDEF, data=b"\x01\x02", is_extended_id=True),
            can.Message(arbitration_id=0x2F0, data=b"\x00\x01", is_extended_id=False),  # DLC 2
            can.Message(is_error_frame=True),
            can.Message(arbitration_id=0x200, is_remote_frame=True, is_extended_id=False),
        ]
        for msg in junk:
            driver.bus.send(msg)
        # a clock with a bad CRC is not answered
        bad_clock = driver.codec.encode("BENCH_Clock", {"RunState": RUN_RUNNING, "SimTime": 0,
                                                         "TimeMode": 2, "TimeScale": 1},
                                        crc_override=0x00)
        if driver.codec.decode(bad_clock).ok:  # 0x00 happened to be right: flip it
            bad_clock.data[0] ^= 0xFF
        driver.bus.send(bad_clock)
        assert driver.wait_command(0.1) is None
        assert driver.run(3)[-1]["AssistState"] == ENABLED
        summary = stop_and_join(driver, result)
    assert summary.bad_clocks == 2  # the short clock frame and the bad-CRC one
    assert summary.foreign_frames == 3  # unknown ID, extended, error frame


def test_stop_event_ends_a_silent_bus_without_a_clock() -> None:
    with virtual_controller() as (driver, result):
        assert driver.drain(0.1) == []  # starts up quietly: nothing before the first clock
    assert result["summary"].stop_reason == "stop_event"
    assert result["summary"].commands_sent == 0


def test_realtime_mode_runs_its_own_10_ms_timer() -> None:
    with virtual_controller(time_mode=TIME_REALTIME) as (driver, result):
        sent: list[tuple[float, int]] = []
        t0 = time.monotonic()
        next_clock = t0
        while time.monotonic() - t0 < 0.6:
            driver.send_sensors()
            if time.monotonic() >= next_clock:  # clocks only every 50 ms
                sent.append((time.time(), driver.send_clock(RUN_RUNNING)))
                next_clock += 0.05
            driver.periods += 1
            driver.drain(0.01)
        summary = stop_and_join(driver, result)
    commands = driver.commands()
    assert commands
    # the virtual bus stamps every send with time.time(): these are the controller's send times
    intervals_ms = [(b.bus_timestamp_s - a.bus_timestamp_s) * 1e3
                    for a, b in itertools.pairwise(commands)]
    # own timer: about 10 ms per command although clocks come every 50 ms
    assert 40 <= len(commands) <= 70
    assert statistics.median(intervals_ms) == pytest.approx(10.0, abs=2.0)
    assert summary.clocks == len(sent)
    # every command echoes the newest clock counter (or the one before, if sent just now)
    counters = [c for _, c in sent]
    for cmd in commands:
        newest = [c for t, c in sent if t <= cmd.bus_timestamp_s]
        assert newest, "a command before the first clock"
        assert cmd.signals["ClockCounterEcho"] in newest[-2:]
    assert set(int(c.signals["ClockCounterEcho"]) for c in commands) <= set(counters)
    # the law runs on the own timer too (sensor timeouts may hit a starved test thread)
    assert any(c.signals["AssistState"] == ENABLED and c.signals["IqRequest"] > 0.0
               for c in commands)


def test_realtime_sensor_timeout_on_the_wall_clock() -> None:
    with virtual_controller(time_mode=TIME_REALTIME) as (driver, _):
        t0 = time.monotonic()
        last_sensor_s = time.time()
        while time.monotonic() - t0 < 0.2:
            last_sensor_s = time.time()  # the virtual bus stamps sends with time.time()
            driver.send_sensors()
            driver.send_clock(RUN_RUNNING)
            driver.drain(0.01)
        assert driver.commands()[-1].signals["AssistState"] == ENABLED
        driver.send_clock(RUN_RUNNING)  # clocks go on, sensors stop
        first_fault = None
        command_times_s = [last_sensor_s]
        while time.time() - last_sensor_s < 5.0 and first_fault is None:
            for rec in driver.drain(0.01):
                if rec.name == "MCU_Command":
                    command_times_s.append(rec.bus_timestamp_s)
                    if rec.signals["AssistState"] == FAULT:
                        first_fault = rec
                        break
    assert first_fault is not None
    # from the last sensor frame sent to the first FAULT command sent (bus timestamps)
    reaction_ms = (first_fault.bus_timestamp_s - last_sensor_s) * 1e3
    assert first_fault.signals["IqRequest"] == 0.0
    assert reaction_ms >= 50.0  # never before the timeout
    # within 100 ms when the controller's 10 ms loop runs on time; a loaded machine that
    # held its thread back (seen in the fast lane: the gap between two of its commands
    # beyond its 10 ms period) delays the reaction by as much, which is not the controller's
    held_back_ms = max(0.0, max(np.diff(command_times_s)) * 1e3 - 10.0)
    assert reaction_ms <= 100.0 + held_back_ms, (reaction_ms, held_back_ms)


def test_default_options_are_the_reference() -> None:
    assert ControllerOptions().firmware_version == FIRMWARE_REFERENCE


def test_a_closed_bus_fails_sends_and_receives_without_crashing_the_step() -> None:
    bus = can.Bus(interface="virtual", channel="ctrl-closed")
    loop = ControllerLoop(bus, ControllerOptions(), threading.Event(), Codec.load())
    bus.shutdown()  # python-can now raises CanOperationError on send and recv
    clock = Codec.load().encode("BENCH_Clock", {"RunState": RUN_RUNNING, "SimTime": 0,
                                                 "TimeMode": 2, "TimeScale": 1})
    assert loop.handle_frame(clock) is False  # the step runs; both sends fail, counted
    assert loop.summary.steps == 1
    assert loop.summary.send_errors == 2 and loop.summary.commands_sent == 0
    with pytest.raises(ControllerError, match="in a row"):
        loop.run()
    assert loop.summary.recv_errors == MAX_CONSECUTIVE_RECV_ERRORS


class RecvSpyBus(VirtualBus):
    """python-can's ``virtual`` bus, noting the timeout of every ``recv``."""

    def __init__(self, channel: str) -> None:
        super().__init__(channel=channel)
        self.timeouts: list[float | None] = []

    def recv(self, timeout: float | None = None) -> can.Message | None:
        self.timeouts.append(timeout)
        return super().recv(timeout)


def test_after_a_sensor_frame_the_slaved_loop_polls_for_the_clock_then_blocks() -> None:
    """The bench sends the clock last, right after the sensor frames: the loop polls for it
    (so the bench's sends need not wake a sleeping receiver) and blocks again once it came,
    or once ``SLAVED_POLL_NS`` passed without it."""
    channel = "ctrl-poll"
    spy = RecvSpyBus(channel)
    bench = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()
    loop = ControllerLoop(spy, ControllerOptions(), stop, Codec.load())
    thread = threading.Thread(target=loop.run, name="controller-poll")
    thread.start()
    try:
        driver = LockstepDriver(bench)
        driver.start()
        driver.run(3)
        spy.timeouts.clear()
        driver.period()
        time.sleep(0.01)  # the loop is back to waiting for the next period
        polls = [t for t in spy.timeouts if t == 0.0]
        assert polls, spy.timeouts  # between the first sensor frame and the clock
        assert spy.timeouts[-1] == SLAVED_RECV_TIMEOUT_S  # and blocks again after the clock
        assert loop.summary.commands_sent >= 4
        spy.timeouts.clear()
        driver.send_sensors()  # a period whose clock never comes
        time.sleep(SLAVED_POLL_NS / 1e9 + 0.05)
        assert 0.0 in spy.timeouts
        assert spy.timeouts[-1] == SLAVED_RECV_TIMEOUT_S, spy.timeouts[-5:]
        assert loop.summary.clocks == driver.clock_counter  # every clock was handled
    finally:
        stop.set()
        thread.join(timeout=5.0)
        spy.shutdown()
        bench.shutdown()
    assert not thread.is_alive()


def test_its_own_frames_looped_back_are_dropped_before_decoding(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """udp_multicast hands the controller a copy of every frame it sends: known by ID,
    they are dropped before the decode (most of what a frame costs), and counted nowhere."""
    codec = Codec.load()
    bus = can.Bus(interface="virtual", channel="own-echo", receive_own_messages=False)
    try:
        loop = ControllerLoop(bus, ControllerOptions(), threading.Event(), codec)
        decoded: list[int] = []
        decode = codec.decode
        monkeypatch.setattr(codec, "decode",
                            lambda msg: decoded.append(msg.arbitration_id) or decode(msg))
        for name in ("MCU_Command", "MCU_Status", "BENCH_Battery"):
            spec = codec.db.get_message_by_name(name)
            msg = can.Message(arbitration_id=spec.frame_id, data=bytes(spec.length),
                              is_extended_id=False)
            assert loop.handle_frame(msg) is False
        battery = codec.db.get_message_by_name("BENCH_Battery").frame_id
        assert decoded == [battery]  # the bench's frame is decoded, the two of ours are not
        assert loop.summary.foreign_frames == 0
    finally:
        bus.shutdown()
