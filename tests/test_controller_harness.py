"""Bench-side driver shared by the controller tests (this module holds no tests itself).

:class:`LockstepDriver` plays the bench's part of the ICD on a real python-can
bus: per 10 ms control period it sends ``BENCH_Wheel``, ``BENCH_Pedal``,
``BENCH_Motor`` (``BENCH_Battery`` every 10th period), then ``BENCH_Clock``, and
waits for the controller's ``MCU_Command``. Every MCU frame received is kept,
decoded by the driver's own codec (so its CRC and counter are checked too).
"""

from __future__ import annotations

import contextlib
import itertools
import threading
import time
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field

import can

from hil.codec import Codec, Decoded
from hil.controller.faults import ControllerOptions
from hil.controller.runtime import RunSummary, run_controller
from hil.plausibility import implied_wheel_kmh

RUN_IDLE, RUN_RUNNING, RUN_PAUSED, RUN_STOPPED = 0, 1, 2, 3
TIME_REALTIME, TIME_SCALED, TIME_LOCKSTEP = 0, 1, 2
INIT, ENABLED, CUTOFF, DERATE, FAULT = 0, 1, 2, 3, 4
FAULT_NONE, FAULT_SENSOR_TIMEOUT, FAULT_E2E_ERROR = 0, 1, 2
MCU_MESSAGES = ("MCU_Command", "MCU_Status")

_channels = itertools.count()


@dataclass
class Sensors:
    """The synthetic sensor values the driver sends (units in the names)."""

    speed_kmh: float = 15.0
    pedal_torque_nm: float = 10.0
    case_temp_c: float = 30.0
    cadence_rpm: float = 70.0
    motor_speed_rpm: float | None = None  # None: the speed's, through the gear (plausible)
    fault_ack: int = 0  # BENCH_HMI.FaultAck
    assist_level: int = 2  # BENCH_HMI (raw values): TOUR
    system_enable: int = 1
    walk_assist: int = 0
    brake_lever: int = 0
    profile: int = 0  # EU

    def motor_rpm(self) -> float:
        if self.motor_speed_rpm is not None:
            return self.motor_speed_rpm
        return self.speed_kmh / implied_wheel_kmh(1.0)


@dataclass
class Received:
    """One MCU frame as the driver saw it."""

    wall_s: float  # time.monotonic() when the driver picked it up
    decoded: Decoded
    bus_timestamp_s: float = 0.0  # the bus's timestamp (wall clock: when it was sent/received)

    @property
    def name(self) -> str | None:
        return self.decoded.message

    @property
    def signals(self) -> dict[str, float]:
        assert self.decoded.signals is not None
        return self.decoded.signals


@dataclass
class LockstepDriver:
    """Drives a controller over ``bus`` one control period at a time (see module docstring)."""

    bus: can.BusABC
    codec: Codec = field(default_factory=Codec.load)
    time_mode: int = TIME_LOCKSTEP
    reply_timeout_s: float = 2.0
    sensors: Sensors = field(default_factory=Sensors)
    sim_time_ms: int = 0
    periods: int = 0
    clock_counter: int = 0
    received: list[Received] = field(default_factory=list)
    last_counter: dict[str, int] = field(default_factory=dict)

    # --- sending ------------------------------------------------------------------------

    def send_sensors(self, *, skip: Collection[str] = (), bad_crc: Collection[str] = (),
                     repeat_counter: Collection[str] = ()) -> None:
        s = self.sensors
        frames = {
            "BENCH_Wheel": {"WheelSpeed": s.speed_kmh, "WheelPulseCount": self.periods % 65536},
            "BENCH_Pedal": {"PedalTorque": s.pedal_torque_nm, "Cadence": s.cadence_rpm},
            "BENCH_Motor": {"MotorSpeed": round(s.motor_rpm() * 2) / 2, "IqMeasured": 0.0,
                            "MotorCaseTemp": s.case_temp_c},
        }
        if self.periods % 10 == 0:
            frames["BENCH_Battery"] = {"PackVoltage": 36.0, "PackCurrent": 1.0, "SOC": 80.0,
                                       "PackTemp": 25.0}
        if self.periods % 2 == 0:  # ICD 1.1: the rider's HMI every 20 ms
            frames["BENCH_HMI"] = {"AssistLevel": float(s.assist_level),
                                   "SystemEnable": float(s.system_enable),
                                   "WalkAssist": float(s.walk_assist),
                                   "FaultAck": float(s.fault_ack),
                                   "BrakeLever": float(s.brake_lever),
                                   "Profile": float(s.profile)}
        for name, signals in frames.items():
            if name in skip:
                continue
            if name in repeat_counter:
                # the counter of the previous frame again: a stale frame
                msg = self.codec.encode(name, signals, counter=self.last_counter[name])
            else:
                msg = self.codec.encode(name, signals)
            if name in bad_crc:
                msg = self.codec.encode(name, signals, counter=msg.data[1] & 0x0F,
                                        crc_override=msg.data[0] ^ 0x5A)
            self.last_counter[name] = msg.data[1] & 0x0F
            self.bus.send(msg)

    def send_clock(self, run_state: int = RUN_RUNNING, *, time_mode: int | None = None) -> int:
        """Send one ``BENCH_Clock`` (counter = clocks sent so far, mod 16); return its counter."""
        counter = self.clock_counter % 16
        self.clock_counter += 1
        mode = self.time_mode if time_mode is None else time_mode
        self.bus.send(self.codec.encode("BENCH_Clock", {
            "RunState": run_state, "SimTime": self.sim_time_ms, "TimeMode": mode,
            "TimeScale": 1}, counter=counter))
        return counter

    # --- receiving ----------------------------------------------------------------------

    def _recv(self, timeout_s: float) -> Received | None:
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            msg = self.bus.recv(remaining)
            if msg is None:
                return None
            decoded = self.codec.decode(msg)
            if decoded.message in MCU_MESSAGES:  # udp_multicast loops our own frames back
                rec = Received(time.monotonic(), decoded, msg.timestamp)
                self.received.append(rec)
                return rec

    def wait_command(self, timeout_s: float | None = None) -> Received | None:
        """The next ``MCU_Command`` (statuses on the way are kept), or None on timeout."""
        deadline = time.monotonic() + (self.reply_timeout_s if timeout_s is None else timeout_s)
        while (remaining := deadline - time.monotonic()) > 0:
            rec = self._recv(remaining)
            if rec is not None and rec.name == "MCU_Command":
                return rec
        return None

    def drain(self, duration_s: float) -> list[Received]:
        """Everything the controller sends during ``duration_s``."""
        got: list[Received] = []
        deadline = time.monotonic() + duration_s
        while (remaining := deadline - time.monotonic()) > 0:
            rec = self._recv(remaining)
            if rec is not None:
                got.append(rec)
        return got

    # --- one control period -------------------------------------------------------------

    def period(self, run_state: int = RUN_RUNNING, *, expect_reply: bool = True,
               skip: Collection[str] = (), bad_crc: Collection[str] = (),
               repeat_counter: Collection[str] = ()) -> dict[str, float]:
        """Sensors + clock for one period; return the answering command's signals.

        The command must echo this period's clock counter and carry a valid CRC
        (the driver's codec decodes it). ``expect_reply=False``: assert nothing comes.
        """
        self.send_sensors(skip=skip, bad_crc=bad_crc, repeat_counter=repeat_counter)
        counter = self.send_clock(run_state)
        rec = self.wait_command(None if expect_reply else 0.05)
        self.periods += 1
        if run_state == RUN_RUNNING:
            self.sim_time_ms += 10
        if not expect_reply:
            assert rec is None, f"controller answered period {self.periods}: {rec}"
            return {}
        assert rec is not None, f"no MCU_Command for clock counter {counter}"
        assert rec.signals["ClockCounterEcho"] == counter, rec.signals
        return rec.signals

    def run(self, periods: int, run_state: int = RUN_RUNNING) -> list[dict[str, float]]:
        return [self.period(run_state) for _ in range(periods)]

    def start(self, timeout_s: float = 30.0) -> None:
        """IDLE clocks every 10 ms until the controller's first answer (it may start slowly)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.send_sensors()
            self.send_clock(RUN_IDLE)
            self.periods += 1
            rec = self.wait_command(0.01)
            if rec is not None:
                assert rec.signals["AssistState"] == INIT
                assert rec.signals["IqRequest"] == 0.0
                # let the answers to earlier clocks arrive, then go on in lockstep
                self.drain(0.05)
                return
        raise AssertionError(f"controller did not answer an IDLE clock within {timeout_s} s")

    def statuses(self) -> list[dict[str, float]]:
        return [r.signals for r in self.received if r.name == "MCU_Status"]

    def commands(self) -> list[Received]:
        return [r for r in self.received if r.name == "MCU_Command"]


@contextlib.contextmanager
def virtual_controller(
    options: ControllerOptions | None = None, *, time_mode: int = TIME_LOCKSTEP,
) -> Iterator[tuple[LockstepDriver, dict[str, RunSummary]]]:
    """The controller's loop in a thread on a fresh python-can ``virtual`` channel.

    Yields the driver and a dict that holds the loop's :class:`RunSummary` under
    ``"summary"`` once the thread has ended; the thread is always joined.
    """
    channel = f"ctrl-test-{next(_channels)}"
    controller_bus = can.Bus(interface="virtual", channel=channel)
    bench_bus = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()
    result: dict[str, RunSummary] = {}
    errors: list[BaseException] = []

    def target() -> None:
        try:
            result["summary"] = run_controller(controller_bus, options, stop)
        except BaseException as exc:  # surfaced in the test below
            errors.append(exc)

    thread = threading.Thread(target=target, name="controller-under-test")
    thread.start()
    try:
        yield LockstepDriver(bench_bus, time_mode=time_mode), result
    finally:
        stop.set()
        thread.join(timeout=5.0)
        controller_bus.shutdown()
        bench_bus.shutdown()
    assert not thread.is_alive(), "controller thread did not stop"
    assert not errors, f"controller loop raised: {errors[0]!r}"


def stop_and_join(driver: LockstepDriver, result: dict[str, RunSummary],
                  timeout_s: float = 2.0) -> RunSummary:
    """Send RunState STOPPED and wait until the loop has returned."""
    driver.send_clock(RUN_STOPPED)
    deadline = time.monotonic() + timeout_s
    while "summary" not in result and time.monotonic() < deadline:
        time.sleep(0.005)
    assert "summary" in result, "controller did not stop on RunState STOPPED"
    return result["summary"]
