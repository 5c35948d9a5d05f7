"""The executive: one run's orchestrator (handshake, the time mode's pacer, the stop).

One tick is one plant step (default 1 kHz). Per control period (the
``BENCH_Clock`` cycle, 10 ms) the bench transmits the period's sensor frames
and the clock frame, in ICD order, encoded just in time with fresh counters
and CRCs; it applies the newest valid ``MCU_Command``'s ``IqRequest`` to the
plant, or 0 (the power stage's safe state) when no valid command has arrived
for more than ``command_timeout_s`` of sim time (:mod:`hil.command`).

The jobs live in their own modules: frame I/O and echo filtering
(:mod:`hil.frameport`), the period's frames (:mod:`hil.transmit`), records and
their order (:mod:`hil.recorder`), the
controller's commands and the safe state (:mod:`hil.command`), drop-outs
(:mod:`hil.dropouts`), log flushing and progress (:mod:`hil.housekeeping`), and
one pacer per time mode (:mod:`hil.pacers`). This module wires them together:

Before the run the bench sends the sensor frames and ``BENCH_Clock`` with
RunState IDLE every control period (wall clock) until the controller's first
``MCU_Command`` arrives; those frames are logged with negative sim times (the
wall time before the scenario clock started). Then the pacer runs the
scenario; RunState STOPPED (three clock frames, one period apart) ends it.

The names are those of the bench's own ICD: every message and signal comes from the
binding (:mod:`hil.binding`). A binding without a clock frame runs REALTIME only: the
IDLE phase sends the sensor frames alone, and the end is three silent periods.
"""

from __future__ import annotations

import gc
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import cast

import can
import numpy as np

from hil import handshake
from hil.binding import Binding
from hil.binding import default as default_binding
from hil.codec import Codec, Decoded
from hil.command import CommandTracker
from hil.dropouts import DropoutPlan
from hil.dutwatch import ControllerWatch
from hil.errors import ConfigError, PlantError
from hil.frameport import FramePort, PortCounters
from hil.hmi import HmiSignals, HmiState
from hil.housekeeping import Housekeeper, Snapshot
from hil.inject.apply import injector_for
from hil.inject.spec import FaultInjection
from hil.pacers.base import PeriodStepper, PlantInputs, SpanStepper, Stepper, TickStepper
from hil.pacers.lockstep import LockstepPacer
from hil.pacers.realtime import RealtimePacer, ScaledPacer
from hil.recorder import GateFeed, PeriodColumns, Recorder, RecordSink, period_record
from hil.records import FrameRecord, Injection, PeriodRecord, RunEnd, run_periods
from hil.sparecpu import SpareCpu
from hil.timeline import Event, Timeline
from hil.transmit import Prepared, Transmitter
from hil.transport import DropSampler
from hil.txschedule import ClockSignals, Schedule, SignalMapper

log = logging.getLogger(__name__)

__all__ = ["Counters", "ExecConfig", "Executive", "GateFeed", "PeriodStepper", "RecordSink",
           "Snapshot", "Stepper", "TickStepper"]


@dataclass
class ExecConfig:
    """How the executive runs (all times in seconds unless named otherwise)."""

    time_mode: str  # "REALTIME" | "SCALED" | "LOCKSTEP"
    duration_s: float
    time_scale: int = 1
    tick_s: float = 1e-3
    ambient_temp_k: float = 293.15
    wind_mps: float = 0.0
    target_speed_mps: float = 0.0
    injections: tuple[Injection, ...] = ()
    start_timeout_s: float = 60.0
    lockstep_timeout_s: float = 1.0
    degraded_wait_s: float = 0.02
    command_timeout_s: float = 0.050
    spin_ns: int = 300_000
    stop_on_fail: bool = False
    progress_interval_s: float = 0.5
    # hand records to the log writer every 2 ms of wall time (LOCKSTEP; paced runs: bench.py):
    # small batches keep the writer's work in slices shorter than the scheduler's, so it does
    # not hold a CPU the controller or the bench wants (reference_cycle sealed, 2-vCPU VM,
    # 2026-12-22: 50 ms 9.8-10.5x, 10 ms 8.2-8.6x, 5 ms 9.3-9.7x, 2 ms 12.3x twice, 1 ms 9.6-11.4x)
    flush_interval_ns: int = 2_000_000
    hmi: HmiState = field(default_factory=HmiState)  # what the rider's HMI says at the start
    state_every: int = 1  # log every n-th period's plant record (the gates get them all)
    faults: tuple[FaultInjection, ...] = ()  # the bench's own frames disturbed (hil.inject)
    events: tuple[Event, ...] = ()  # the rider's timeline (hil.timeline)


@dataclass
class Counters(PortCounters):
    """The port's frame counters plus what the run as a whole counts."""

    overruns: int = 0
    lockstep_timeouts: int = 0
    firmware_version: int | None = None


class Executive:
    """Runs one scenario in closed loop: plant ticks, CAN I/O, records to gates and log."""

    def __init__(
        self,
        bus: can.BusABC,
        codec: Codec,
        stepper: Stepper,
        initial_row: np.ndarray,
        config: ExecConfig,
        sink: RecordSink,
        gates: GateFeed,
        *,
        progress: Callable[[Snapshot], None] | None = None,
        dut_alive: Callable[[], bool] = lambda: True,
        clock_ns: Callable[[], int] = time.perf_counter_ns,
        transport_drops: Callable[[], tuple[int, int]] | None = None,
        dut_pid: int | None = None,
        binding: Binding | None = None,
    ) -> None:
        needs = "period" if config.time_mode == "LOCKSTEP" else "advance"
        if not callable(getattr(stepper, needs, None)):
            article = "an" if needs[0] in "aeiou" else "a"
            raise ConfigError(f"{config.time_mode} needs a plant stepper with {article} "
                              f"{needs}() method; {type(stepper).__name__} has none")
        self.codec, self.stepper, self.cfg = codec, stepper, config
        self.sink, self.gates, self.dut_alive = sink, gates, dut_alive
        self.clock_ns = clock_ns
        self.dut_pid = dut_pid  # the controller process the bench started (None: external)
        # frames the kernel dropped in each period (hil.transport)
        self.drops = DropSampler(transport_drops)
        bound = binding if binding is not None else default_binding()
        if bound.clock is None and config.time_mode != "REALTIME":
            raise ConfigError(f"binding {bound.path} has no [clock]: its controller runs "
                              f"REALTIME only, not {config.time_mode}")
        self.binding = bound
        self.command_name = bound.command_message
        self._status = bound.status_message
        version = bound.status.get("firmware_version")
        self._version_signal = version.signal if version is not None else None
        self.schedule = Schedule.from_codec(codec, config.tick_s, bound)
        # None: a controller without a clock frame (REALTIME only); it keeps its own time
        self.clock = ClockSignals(codec, bound) if bound.clock is not None else None
        hmi = HmiSignals(codec, bound) if bound.hmi is not None else None
        self.mapper = SignalMapper(codec, stepper.index, bound)
        self.columns = PeriodColumns(stepper.index)
        self.counters = Counters()
        self.recorder = Recorder(sink, gates, state_every=config.state_every)
        self.commands = CommandTracker(config.command_timeout_s, bound.icd)
        self.dropouts = DropoutPlan(config.injections)
        self.watch = ControllerWatch(dut_pid) if dut_pid is not None else None
        # whether LOCKSTEP may spin for an answer (no other mode waits for one)
        self._spare = SpareCpu() if config.time_mode == "LOCKSTEP" else None
        self._wait_seen_ns = 0
        self.port = FramePort(bus, codec, bound.clock_message, sim_time_s=self._frame_time_s,
                              on_tx=self.recorder.frame, on_rx=self._on_rx,
                              clock_ns=clock_ns, counters=self.counters)
        # the plant inputs the pacer steps with; the timeline's events change the rider's
        self.plant_inputs = PlantInputs(config.ambient_temp_k, config.wind_mps,
                                        config.target_speed_mps)
        self.timeline = Timeline(config.events, config.hmi,
                                 pedalling=config.target_speed_mps > 0.0,
                                 target_speed_mps=config.target_speed_mps)
        self.transmitter = Transmitter(codec, self.port, self.schedule, self.mapper, self.clock,
                                       self.dropouts, self.commands,
                                       time_mode=config.time_mode, time_scale=config.time_scale,
                                       hmi=hmi, hmi_state=config.hmi,
                                       injector=injector_for(config.faults, codec, self.recorder),
                                       columns=stepper.index,
                                       timeline=self.timeline if config.events else None,
                                       plant_inputs=self.plant_inputs,
                                       on_event=self.recorder.timeline_event)
        self.housekeeper = Housekeeper(
            sink, gates, duration_s=config.duration_s,
            flush_interval_ns=config.flush_interval_ns,
            progress_interval_s=config.progress_interval_s, progress=progress,
            clock_ns=clock_ns, counters=self.counters)
        self.stop_requested = False
        self.stop_reason = "completed"
        self._row = np.asarray(initial_row, dtype=np.float64)
        self._period_ticks = round(self.schedule.control_period_ms / self.schedule.tick_ms)
        self._sim_ms = 0
        self.idle_ms = 0
        self.idle_periods_held = 0  # IDLE periods not sent: the controller was busy
        self.idle_periods_skipped = 0  # IDLE periods not sent: the bench fell behind
        self._last_record: PeriodRecord | None = None
        self._period_suppressed: tuple[str, ...] = ()
        self.pacer = self._make_pacer()

    # ------------------------------------------------------------------ time
    @property
    def sim_ms(self) -> int:
        return self._sim_ms

    @sim_ms.setter
    def sim_ms(self, value: int) -> None:
        self._sim_ms = value

    @property
    def seq(self) -> int:
        """The newest record's sequence number."""
        return self.recorder.seq

    def _sim_time_s(self) -> float:
        return self._sim_ms / 1000.0

    def _frame_time_s(self, received_ns: int | None) -> float:
        """A frame's sim time: NaN in the IDLE handshake; while running the current tick's
        (a sent frame's, and any in LOCKSTEP) or, paced, the tick it arrived in."""
        if not self.recorder.running:
            return math.nan
        at_ms = self.pacer.frame_sim_ms(received_ns) if received_ns is not None else None
        return self._sim_time_s() if at_ms is None else at_ms / 1000.0

    # ---------------------------------------------------------------- frames
    def transmit_period(self, run_state: str,
                        on_sent: Callable[[], None] | None = None) -> None:
        """Send everything due at the current sim time (sensor frames, then the clock).

        Drop-outs are decided here, at the period's start, and the period's
        record lists what was withheld (``PeriodRecord.suppressed``).
        """
        self.send_prepared(self.prepare_period(run_state, self._row), on_sent)

    def prepare_period(self, run_state: str, row: np.ndarray | None) -> list[Prepared]:
        """Encode (counters and CRCs included) the frames due at the current sim time.

        ``row``: the plant outputs the sensor frames carry (None: the latest period's).
        """
        running = self.recorder.running
        prepared = self.transmitter.prepare(run_state, self._sim_ms if running else self.idle_ms,
                                            self._sim_ms, self._row if row is None else row,
                                            running)
        if running:  # withheld on purpose (a drop-out, a fault's drop): not a bench fault
            self._period_suppressed = self.transmitter.withheld(self._sim_time_s())
        return prepared

    def reprepare(self, prepared: list[Prepared], row: np.ndarray) -> list[Prepared]:
        return self.transmitter.reprepare(prepared, row)

    def send_prepared(self, prepared: list[Prepared],
                      on_sent: Callable[[], None] | None = None) -> None:
        self.transmitter.send(prepared, on_sent)

    def _on_rx(self, rec: FrameRecord, decoded: Decoded) -> None:
        self.recorder.frame(rec)
        if decoded.signals is None:
            return
        if decoded.message == self.command_name:
            in_run = self.recorder.running and rec.sim_time_s >= 0.0
            at_s = rec.sim_time_s if in_run else 0.0  # 0: the handshake's, or stamped before
            apply = partial(self.commands.on_command, decoded.signals, not decoded.errors, at_s)
            if in_run:  # paced, the plant runs on the old command up to this one's tick
                self.pacer.command_arrived(rec.wall_time_ns, apply)
            else:
                apply()
        elif (decoded.message == self._status and not decoded.errors
              and self._version_signal is not None):
            self.counters.firmware_version = int(decoded.signals[self._version_signal])

    # ---------------------------------------------------------- RunLoop services
    def reference(self) -> tuple[float, bool]:
        return self.commands.reference(self._sim_time_s())

    def plant_failed(self, exc: PlantError) -> None:
        self.stop_reason = "plant_error"
        log.error("%s", exc)
        self.recorder.log(self._sim_time_s(), logging.ERROR, "plant", str(exc))

    def warn(self, message: str) -> None:
        self.recorder.log(self._sim_time_s(), logging.WARNING, "hil.executive", message)

    def housekeeping(self) -> None:
        self.recorder.later(lambda: self.housekeeper.maybe_run(self._last_record))

    def stop_on_fail(self) -> bool:
        if self.gates.failed and self.cfg.stop_on_fail:
            self.stop_reason = "stop_on_fail"
            return True
        return False

    def finish_period(self, rows: np.ndarray, safe: bool, lateness_ns: list[int],
                      overruns: int, *, frame_lateness_ns: list[int] | None = None,
                      commands_late: int = 0, drift_ns: int = 0) -> None:
        self._row = np.array(rows[-1], copy=True)
        self.counters.overruns += overruns
        own_drops, peer_drops = self.drops.sample()
        make = partial(
            period_record, self.columns, rows, seq=self.recorder.next_seq(),
            sim_time_s=self._sim_time_s(), safe_state=safe, suppressed=self._period_suppressed,
            tick_lateness_ns=tuple(lateness_ns), tick_overruns=overruns,
            transport_drops=own_drops, peer_drops=peer_drops,
            frame_lateness_ns=tuple(frame_lateness_ns or ()), commands_late=commands_late,
            drift_ns=drift_ns,
            controller_wait_ns=self._controller_wait_ns() if frame_lateness_ns is not None else 0)
        self.recorder.later(partial(self._emit_period, make))  # made and handed on in turn

    def _emit_period(self, make: Callable[[], PeriodRecord]) -> None:
        self._last_record = rec = make()
        self.recorder.emit(rec)

    def _controller_wait_ns(self) -> int:
        """How long the controller waited for a CPU since the last call (0: not watched)."""
        if self.watch is None:
            return 0
        total = self.watch.run_queue_wait_ns()
        new, self._wait_seen_ns = max(0, total - self._wait_seen_ns), total
        return new

    # ------------------------------------------------------------------ phases
    def wait_for_controller(self) -> None:
        """IDLE phase: clock + sensors every period until the first command arrives
        (:func:`hil.handshake.wait_for_controller`)."""
        handshake.wait_for_controller(self)

    def run(self) -> RunEnd:
        """The whole run after :meth:`wait_for_controller`; returns the bench's counters."""
        n_periods = run_periods(self.cfg.duration_s, self.schedule.control_period_ms)
        gc.collect()  # before the clock starts (short: wait_for_controller froze the heap)
        gc.freeze()
        gc.disable()
        try:
            self.drops.start_run()  # the bench's own drops in the handshake count too
            # but not the handshake's frames: a controller answering a backlog of IDLE
            # clocks in one burst can overflow the bench's receive buffer on a loaded machine,
            # so each message's alive counter is taken afresh from its first frame of the run
            self.port.codec.reset_rx()
            if self.watch is not None:
                self._wait_seen_ns = self.watch.run_queue_wait_ns()
            wall_start_ns = self.clock_ns()
            self.housekeeper.wall_start_ns = wall_start_ns
            self.recorder.start_clock(wall_start_ns)
            self.commands.last_valid_s = 0.0
            self.pacer.run(n_periods, wall_start_ns)
            if isinstance(self.pacer, LockstepPacer) and self.pacer.stop_reason is not None:
                self.stop_reason = self.pacer.stop_reason
            if self.stop_requested and self.stop_reason == "completed":
                self.stop_reason = "interrupted"
        finally:
            self.recorder.catch_up()
            gc.enable()
            gc.unfreeze()
            self._stop()
        wall_s = (self.clock_ns() - wall_start_ns) / 1e9
        self.transmitter.finish(self._sim_time_s(), self.warn)
        return RunEnd(
            seq=self.recorder.next_seq(), sim_time_s=self._sim_time_s(), wall_duration_s=wall_s,
            frames_rx=self.counters.frames_rx, frames_tx=self.counters.frames_tx,
            frames_dropped=self.counters.frames_dropped, overruns=self.counters.overruns,
            stop_reason=self.stop_reason)

    def _make_pacer(self) -> LockstepPacer | RealtimePacer:
        cfg = self.cfg
        inputs = self.plant_inputs
        if cfg.time_mode == "LOCKSTEP":
            return LockstepPacer(
                self, cast(PeriodStepper, self.stepper), inputs,  # checked in __init__
                period_ticks=self._period_ticks, tick_ms=self.schedule.tick_ms,
                timeout_s=cfg.lockstep_timeout_s, degraded_wait_s=cfg.degraded_wait_s,
                watch=self.watch,
                # --stop-on-fail: the gates must have judged a period before the next is sent
                defer_records=not cfg.stop_on_fail,
                clock_ns=self.clock_ns, spare_cpu=self._spare.probe if self._spare else None)
        span = cast(SpanStepper, self.stepper)  # checked in __init__
        pacer_cls = ScaledPacer if cfg.time_mode == "SCALED" else RealtimePacer
        return pacer_cls(self, span, inputs, period_ticks=self._period_ticks, tick_s=cfg.tick_s,
                         spin_ns=cfg.spin_ns, row_width=self._row.shape[0],
                         scale=cfg.time_scale if cfg.time_mode == "SCALED" else 1,
                         clock_ns=self.clock_ns)

    def _stop(self) -> None:
        """RunState STOPPED (three clock frames, one period apart), then drain the bus.

        Without a clock frame the bench just stops sending and drains for three periods.
        """
        self.commands.clock_sent(None)
        if isinstance(self.pacer, LockstepPacer):
            self.counters.lockstep_timeouts = self.pacer.timeouts
            log.info("LOCKSTEP: %d answers waited for spinning", self.pacer.spun)
        for _ in range(3):
            if self.clock is not None:
                self.port.send(self.clock.message, self.clock.signals(
                    "STOPPED", self._sim_ms, self.cfg.time_mode, self.cfg.time_scale))
            end = self.clock_ns() + self.schedule.control_period_ms * 1_000_000
            while self.clock_ns() < end:
                self.port.poll(max(0.0, (end - self.clock_ns()) / 1e9))
        for probe in (self.watch, self._spare):
            if probe is not None:
                probe.close()
        self.sink.flush()
