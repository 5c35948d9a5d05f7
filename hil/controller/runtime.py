"""The reference controller's receive/step/transmit loop on a python-can bus.

The frames are the binding's (:mod:`hil.controller.wire`); the names below are those
of the bench's own ICD.

One thread, no python-can Notifier: the loop calls ``bus.recv`` itself.

- Clock-slaved modes (``TimeMode`` SCALED or LOCKSTEP): blocking ``recv``; every
  valid ``BENCH_Clock`` runs one control step and sends one ``MCU_Command``
  echoing its ``BENCH_Clock_Counter``. After a sensor frame the period's clock is
  on its way (the bench sends it last, within about 100 us), so the loop polls
  for up to ``SLAVED_POLL_NS`` before it blocks again: a sender that has to wake
  a receiver blocked in ``recv`` pays for the wake-up in its ``send``.
  The time base is SimTime (ms); while
  SimTime does not advance (IDLE, PAUSED) each clock counts as one clock cycle
  (``GenMsgCycleTime`` of ``BENCH_Clock``), so sensor supervision runs before
  the scenario clock starts too.
- No clock frame in the binding: REALTIME (below) and RUNNING from the first valid
  sensor frame, echoing nothing; the loop ends on ``stop_event`` (or SIGTERM).
- REALTIME: the loop runs its own absolute-deadline timer in integer
  nanoseconds (``due += period``), period = ``GenMsgCycleTime`` of
  ``MCU_Command``; ``recv`` waits until the next deadline; each step echoes the
  newest clock counter seen. Time base: the injected monotonic clock.

The loop starts quietly (nothing is sent before the first valid clock frame),
sends ``MCU_Status`` on every n-th step (n = status cycle / command cycle),
stops sending and returns at RunState STOPPED, and returns when ``stop_event``
is set. A bad frame is counted and logged, never raised; a failed send is
counted and logged and the loop carries on.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import can

from hil.binding import Binding
from hil.binding import default as default_binding
from hil.codec import Codec, Decoded
from hil.controller.core import (
    RUN_IDLE,
    RUN_RUNNING,
    RUN_STOPPED,
    ControllerCore,
    FrameCounts,
)
from hil.controller.faults import ControllerOptions
from hil.controller.sender import FrameSender
from hil.controller.wire import ControllerWire
from hil.errors import ConfigError, ControllerError

logger = logging.getLogger(__name__)

TIME_REALTIME = 0
TIME_SCALED = 1
TIME_LOCKSTEP = 2
TIME_MODE_NAMES = {TIME_REALTIME: "REALTIME", TIME_SCALED: "SCALED", TIME_LOCKSTEP: "LOCKSTEP"}

# errors that make a clock frame unusable (a repeated or skipped counter is still answered)
CLOCK_REJECT = frozenset({"BAD_CRC", "WRONG_DLC", "UNKNOWN_ID", "EXTENDED_ID", "ERROR_FRAME",
                          "REMOTE_FRAME"})

SLAVED_RECV_TIMEOUT_S = 0.05  # how often a blocked loop looks at stop_event
SLAVED_POLL_NS = 300_000  # after a sensor frame, poll this long for the clock before blocking
MAX_CONSECUTIVE_RECV_ERRORS = 1000
MAX_DRAIN_FRAMES = 64  # frames handled before a due REALTIME step, at most
MAX_TIMESTAMP_AGE_S = 0.5  # older bus receive timestamps are not trusted


@dataclass
class RunSummary:
    """What one controller run did (returned by :func:`run_controller`)."""

    stop_reason: str = ""  # "stopped" (RunState STOPPED) | "stop_event"
    clocks: int = 0  # valid BENCH_Clock frames received
    bad_clocks: int = 0  # BENCH_Clock frames rejected (bad CRC, wrong DLC)
    steps: int = 0
    commands_sent: int = 0
    status_sent: int = 0
    frames_corrupted: int = 0  # bad-crc fault variant
    send_errors: int = 0
    recv_errors: int = 0
    overruns: int = 0  # REALTIME deadlines missed by more than a period
    foreign_frames: int = 0  # unknown IDs, extended, error and remote frames
    sensors: FrameCounts = field(default_factory=FrameCounts)


@dataclass
class _Clock:
    counter: int = 0
    run_state: int = RUN_IDLE
    sim_time_ms: int = 0
    time_mode: int | None = None


class ControllerLoop:
    """The loop behind :func:`run_controller` (one instance per run)."""

    def __init__(
        self,
        bus: can.BusABC,
        options: ControllerOptions,
        stop_event: threading.Event,
        codec: Codec,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        binding: Binding | None = None,
    ) -> None:
        self.bus = bus
        self.options = options
        self.stop_event = stop_event
        self.codec = codec
        self.clock_ns = clock_ns
        bound = binding if binding is not None else default_binding()
        self.wire = wire = ControllerWire(bound, codec)
        self.command_name, self.status_name = wire.command_message, wire.status_message
        self.clock_name = wire.clock_message
        self.period_ns = codec.cycle_time_ms(self.command_name) * 1_000_000
        self.clock_cycle_ms = float(codec.cycle_time_ms(self.clock_name or self.command_name))
        self.status_every = max(1, codec.cycle_time_ms(self.status_name)
                                // codec.cycle_time_ms(self.command_name))
        sensor_cycle_ms = float(max(codec.cycle_time_ms(m) for m in wire.sensor_messages))
        self.core = ControllerCore(options, sensor_cycle_ms=sensor_cycle_ms, binding=bound)
        for r in self.core.inputs:  # a DBC without the law's inputs: say so before any frame
            try:
                codec.db.get_message_by_name(r.message).get_signal_by_name(r.signal)
            except KeyError:
                raise ConfigError(
                    f"{codec.path.name} has no signal {r.message}.{r.signal} (the law's "
                    f"{r.attribute}): give the binding of this DBC (--binding FILE)") from None
        self.summary = RunSummary(sensors=self.core.counts)
        self.clock = _Clock()
        self.seen_clock = False
        self.realtime = False
        self.due_ns = 0
        self.silent = False
        self._slaved_ms = 0.0
        self._recv_errors_in_a_row = 0
        self._clock_coming = False  # slaved: a sensor frame came, the period's clock not yet
        self._last_sim_ms: int | None = None
        self.sender = FrameSender(bus, codec, (self.command_name, self.status_name),
                                  self.summary, stuck_counter=options.stuck_counter,
                                  bad_crc_every=options.bad_crc_every)
        # its own frames come back on udp_multicast: dropped by ID, before the decode
        self._own_keys = frozenset((codec.frame_id(n), codec.is_extended(n))
                                   for n in (self.command_name, self.status_name))

    # --- the loop -----------------------------------------------------------------------

    def run(self) -> RunSummary:
        while not self.stop_event.is_set():
            if self.realtime:
                now_ns = self.clock_ns()
                if now_ns >= self.due_ns:
                    # frames that arrived while the loop was not looking count first
                    if self._receive(0.0, max_frames=MAX_DRAIN_FRAMES):
                        return self._stopped()
                    self.step_realtime(self.clock_ns())
                    continue
                timeout_s = (self.due_ns - now_ns) / 1e9
            else:
                timeout_s = SLAVED_RECV_TIMEOUT_S
                if self._clock_coming and self._poll_for_clock():
                    return self._stopped()
            if self._receive(timeout_s):
                return self._stopped()
        self.summary.stop_reason = "stop_event"
        return self.summary

    def _stopped(self) -> RunSummary:
        self.summary.stop_reason = "stopped"
        logger.info("RunState STOPPED after %d clocks: controller stops", self.summary.clocks)
        return self.summary

    def _poll_for_clock(self) -> bool:
        """Slaved: poll for up to ``SLAVED_POLL_NS`` (wall) while the period's clock is on
        its way; True on RunState STOPPED. The frames handled are the same as a
        blocking ``recv`` would give: only when they are read changes."""
        end_ns = time.perf_counter_ns() + SLAVED_POLL_NS
        while self._clock_coming and not self.realtime and time.perf_counter_ns() < end_ns:
            if self._receive(0.0):
                return True
        self._clock_coming = False
        return False

    def _receive(self, timeout_s: float, max_frames: int = 1) -> bool:
        """Receive and handle up to ``max_frames`` frames; True on RunState STOPPED."""
        for i in range(max_frames):
            try:
                msg = self.bus.recv(timeout_s if i == 0 else 0.0)
                self._recv_errors_in_a_row = 0
            except can.CanError as exc:
                self.summary.recv_errors += 1
                self._recv_errors_in_a_row += 1
                if self._recv_errors_in_a_row in (1, 10) or self._recv_errors_in_a_row % 100 == 0:
                    logger.warning("receive failed (%d in a row): %s",
                                   self._recv_errors_in_a_row, exc)
                if self._recv_errors_in_a_row >= MAX_CONSECUTIVE_RECV_ERRORS:
                    raise ControllerError(f"the bus failed {self._recv_errors_in_a_row} "
                                          f"receives in a row: {exc}") from exc
                return False
            if msg is None:
                return False
            if self.handle_frame(msg):
                return True
        return False

    def step_realtime(self, now_ns: int) -> None:
        """One REALTIME control step at ``now_ns`` and the next deadline (absolute)."""
        late_ns = now_ns - self.due_ns
        self._step(now_ns / 1e6)
        self.due_ns += self.period_ns
        if self.due_ns <= now_ns:  # a whole period behind: resynchronise, do not burst
            self.summary.overruns += 1
            logger.debug("REALTIME step %.3f ms late: deadline resynchronised", late_ns / 1e6)
            self.due_ns = now_ns + self.period_ns

    # --- receive ------------------------------------------------------------------------

    def handle_frame(self, msg: can.Message) -> bool:
        """Handle one received frame; True when the run is over (RunState STOPPED)."""
        if (msg.arbitration_id, msg.is_extended_id) in self._own_keys:
            return False  # our own frames (looped back): not used
        decoded = self.codec.decode(msg)
        name = decoded.message
        errors = tuple(e.name for e in decoded.errors)
        if name in self.core.accepted:
            if self.clock_name is None and not self.seen_clock and not errors:
                self._start_clockless()
            stamp_ms = self._arrival_ms(msg) if self.realtime else None
            self.core.on_sensor(name, decoded.signals, errors, stamp_ms)
            self._clock_coming = not self.realtime
            if errors:
                logger.debug("sensor frame %s: %s", name, ", ".join(errors))
            return False
        if name == self.clock_name:
            return self._on_clock(decoded, errors)
        if name is None:
            self.summary.foreign_frames += 1
            logger.debug("ignored frame 0x%X: %s", decoded.arbitration_id, ", ".join(errors))
        return False  # BENCH_Battery: not used

    def _start_clockless(self) -> None:
        """A binding without a clock frame: REALTIME and RUNNING from the first sensor frame."""
        logger.warning("no clock frame in the binding: REALTIME on the controller's own timer, "
                       "from the first sensor frame")
        self.seen_clock = True
        self.clock.run_state = RUN_RUNNING
        self._switch_mode(TIME_REALTIME)

    def _arrival_ms(self, msg: can.Message) -> float:
        """When ``msg`` arrived, on the REALTIME time base (the injected monotonic clock).

        The bus's receive timestamp (kernel time for socketcan and udp_multicast,
        wall time) gives the true arrival even when the loop picks the frame up
        late; a missing or implausible timestamp falls back to now.
        """
        now_ms = self.clock_ns() / 1e6
        age_s = time.time() - msg.timestamp
        if 0.0 <= age_s <= MAX_TIMESTAMP_AGE_S:
            return now_ms - age_s * 1e3
        return now_ms

    def _on_clock(self, decoded: Decoded, errors: tuple[str, ...]) -> bool:
        self._clock_coming = False
        rejected = CLOCK_REJECT.intersection(errors)
        if rejected or decoded.signals is None:
            self.summary.bad_clocks += 1
            logger.warning("%s rejected: %s", self.clock_name,
                           ", ".join(sorted(rejected)) or "no data")
            return False
        clock = self.wire.clock(decoded.signals)
        run_state = clock.run_state
        if run_state == RUN_STOPPED:
            return True
        self.summary.clocks += 1
        sim_time_ms = clock.sim_time_ms
        time_mode = clock.time_mode
        if time_mode != self.clock.time_mode:
            self._switch_mode(time_mode)
        self.clock.counter = clock.counter
        self.clock.run_state = run_state
        self.clock.sim_time_ms = sim_time_ms
        self.seen_clock = True
        if not self.realtime:
            self._step(self._slaved_time_ms(sim_time_ms))
        return False

    def _switch_mode(self, time_mode: int) -> None:
        label = TIME_MODE_NAMES.get(time_mode, f"unknown ({time_mode}), run clock-slaved")
        logger.info("TimeMode %s", label)
        was_known = self.clock.time_mode is not None
        self.clock.time_mode = time_mode
        now_ns = self.clock_ns()
        if time_mode == TIME_REALTIME:
            self.realtime = True
            self.due_ns = now_ns  # first step right away, then every period
            if was_known:
                self.core.rebase(now_ns / 1e6)
        else:
            self.realtime = False
            self._last_sim_ms = None
            if was_known:
                self.core.rebase(self._slaved_ms)

    def _slaved_time_ms(self, sim_time_ms: int) -> float:
        """SimTime as a monotonic time base; one clock cycle per clock while it stands still."""
        if self._last_sim_ms is None:
            if not self.core.monitor.started:
                self._slaved_ms = float(sim_time_ms)
        elif sim_time_ms > self._last_sim_ms:
            self._slaved_ms += sim_time_ms - self._last_sim_ms
        else:
            self._slaved_ms += self.clock_cycle_ms
        self._last_sim_ms = sim_time_ms
        return self._slaved_ms

    # --- step and transmit --------------------------------------------------------------

    def _step(self, now_ms: float) -> None:
        if not self.seen_clock:
            return
        command = self.core.step(now_ms, self.clock.run_state, self.clock.counter)
        silent_after_s = self.options.silent_after_s
        if (not self.silent and silent_after_s is not None
                and self.clock.run_state == RUN_RUNNING
                and self.clock.sim_time_ms >= silent_after_s * 1000.0):
            self.silent = True
            logger.warning("fault silent-after: no more frames after %.3f s of RUNNING",
                           self.clock.sim_time_ms / 1000.0)
        if self._send(self.command_name, self.wire.command(command)):
            self.summary.commands_sent += 1
        if self.summary.steps % self.status_every == 0 and self._send(
                self.status_name, self.wire.status(self.core)):
            self.summary.status_sent += 1
        self.summary.steps += 1

    def _send(self, name: str, signals: Mapping[str, float]) -> bool:
        return not self.silent and self.sender.send(name, signals)


def run_controller(
    bus: can.BusABC,
    options: ControllerOptions | None = None,
    stop_event: threading.Event | None = None,
    *,
    codec: Codec | None = None,
    clock_ns: Callable[[], int] = time.monotonic_ns,
    binding: Binding | None = None,
) -> RunSummary:
    """Run the reference controller on ``bus`` until RunState STOPPED or ``stop_event``.

    ``codec`` defaults to a fresh :meth:`Codec.load` of the binding's DBC (the controller
    needs its own: a Codec keeps per-message counters and is not thread-safe);
    ``binding`` (default: the bench's own ICD) says where the law's inputs are.
    """
    if codec is None:
        codec = Codec.load(binding.dbc_path, binding.protections) if binding is not None \
            else Codec.load()
    loop = ControllerLoop(bus, options or ControllerOptions(), stop_event or threading.Event(),
                          codec, clock_ns, binding)
    summary = loop.run()
    logger.info("controller done (%s): %d clocks, %d commands, %d status, bad sensor frames %s",
                summary.stop_reason, summary.clocks, summary.commands_sent, summary.status_sent,
                summary.sensors.bad or "none")
    return summary
