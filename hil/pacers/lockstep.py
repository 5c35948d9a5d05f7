"""LOCKSTEP: per period, send, wait for the echoing command, then step all its ticks at once.

A period's record (and the next period's records up to its clock frame) go to
the log and the gates once the next period's frames are out, while the
controller works (:meth:`hil.recorder.Recorder.defer`): the same records in
the same order, off the round trip; not with ``defer_records=False`` (the
executive's choice with ``--stop-on-fail``, whose gates must have judged a period
before the next one is sent).

After sending a period's clock frame the pacer waits for the ``MCU_Command``
echoing that clock's counter, then runs the period's ticks in one plant
dispatch. The machine's load must not decide a verdict, so how long the
controller takes in wall time never does:

- with a controller process to watch (:class:`hil.dutwatch.ControllerWatch`:
  one the bench started), the pacer waits as long as the controller is busy
  (a thread runnable: it has the frame and has not finished, or it is starved
  of CPU) and, on ``udp_multicast``, as long as the clock frame has not been
  delivered (the bench has not yet seen its own loop-back copy). Once the
  controller has been idle for ``idle_samples`` consecutive looks (one every
  ``slice_s``) without answering, the clock was *skipped*: the period runs
  without a new command, and the gates judge that in sim time (the safe state
  after 50 ms, ``command_timing``). A controller that burns ``cpu_limit_s``
  of its own CPU time without answering has had its chance too. After a
  skip, the next clock is looked at sooner (``degraded_slice_s``), so a
  silent controller costs a few milliseconds of wall time per period.
  Only a controller that stays runnable without getting ``cpu_limit_s`` of
  CPU for ``stall_limit_s`` of wall time ends the run, as a bench fault
  (``bench_starved``: the machine cannot run the test, an INCONCLUSIVE run).
- without one (``--controller external``: a hardware ECU), the bench cannot
  see inside: a missing answer is waited for ``timeout_s`` (wall), then only
  ``degraded_wait_s`` per period until answers come back.

The first ``spin_s`` of the wait for an answer spin (poll without sleeping)
while ``spare_cpu()`` says no runnable task waits for a CPU
(:class:`hil.sparecpu.SpareCpu`), then block: a blocked bench lets its CPU
halt, and waking it again is what made the controller's send and the bench's
reading of the answer slow on a virtual machine. Only when frames are read
changes, never what is read or in what order.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import numpy as np

from hil.dutwatch import CLOCK_TICKS_PER_S, ControllerWatch
from hil.errors import BenchStarvedError, PlantError
from hil.pacers.base import PeriodStepper, PlantInputs, RunLoop

log = logging.getLogger(__name__)

SLICE_S = 0.010  # how often a waiting pacer looks at the controller
DEGRADED_SLICE_S = 0.002  # ... right after a skipped clock
IDLE_SAMPLES = 3  # consecutive idle looks that make a clock skipped
UNANSWERED_SAMPLES = 30  # ... that end the IDLE handshake when its newest clock went unanswered
CPU_LIMIT_S = 2.0  # controller CPU time without an answer that makes a clock skipped
STALL_LIMIT_S = 600.0  # wall time a runnable controller may go without CPU before the run ends
SETTLE_POLL_S = 0.0001  # after the answer, how often the pacer looks whether the controller sleeps
SETTLE_CPU_S = 0.05  # controller CPU after an answer that shows it never sleeps between clocks
SETTLE_CPU_EVERY = 20  # looks at whether it sleeps per look at its CPU time
SPIN_S = 0.001  # the first part of the wait for an answer spun, while a CPU is to spare


class LockstepPacer:
    """Runs ``n_periods`` LOCKSTEP periods (see the module docstring)."""

    def __init__(self, loop: RunLoop, stepper: PeriodStepper, inputs: PlantInputs, *,
                 period_ticks: int, tick_ms: float, timeout_s: float, degraded_wait_s: float,
                 watch: ControllerWatch | None = None, defer_records: bool = True,
                 clock_ns: Callable[[], int] = time.perf_counter_ns,
                 spare_cpu: Callable[[], bool] | None = None, spin_s: float = SPIN_S) -> None:
        self.loop, self.stepper, self.inputs = loop, stepper, inputs
        self.period_ticks, self.tick_ms = period_ticks, tick_ms
        self.timeout_s, self.degraded_wait_s = timeout_s, degraded_wait_s
        self.watch = watch
        self.defer_records = defer_records
        self.clock_ns = clock_ns
        self.spare_cpu = spare_cpu
        self.spin_ns = round(spin_s * 1e9) if spare_cpu is not None else 0
        self.spun = 0  # answers waited for spinning
        self.timeouts = 0  # clocks that went unanswered (skipped, or timed out without a watch)
        self.waits_beyond_slice = 0  # answers that took longer than one look
        self.stop_reason: str | None = None
        self._recently_answered = True
        self._settles = True  # the controller sleeps between clocks (see _await_rest_of_answer)
        self._why = ""

    def run(self, n_periods: int, t0_ns: int = 0) -> None:
        """Run ``n_periods`` periods (``t0_ns``, sim time 0 on the wall clock, is unused)."""
        loop, ticks, tick_ms = self.loop, self.period_ticks, self.tick_ms
        iq = np.zeros(ticks)
        inputs = self.inputs
        for _ in range(n_periods):
            if loop.stop_requested:
                break
            loop.transmit_period("RUNNING")
            # the last period's records go to the log and the gates while the controller
            # works on this one
            loop.recorder.catch_up()
            try:
                self._await_echo()
            except BenchStarvedError as exc:
                log.error("%s", exc)
                loop.warn(str(exc))
                self.stop_reason = "bench_starved"
                return
            start_ms = loop.sim_ms
            safe = False
            for j in range(ticks):
                loop.sim_ms = round(start_ms + j * tick_ms)
                iq[j], safe = loop.reference()
            try:
                rows = self.stepper.period(iq, inputs.ambient_temp_k, inputs.wind_mps,
                                           inputs.target_speed_mps,
                                           rider_mode=inputs.rider_mode,
                                           brake_force_n=inputs.brake_force_n)
            except PlantError as exc:
                loop.sim_ms = start_ms
                loop.plant_failed(exc)
                return
            loop.sim_ms = start_ms
            self._await_rest_of_answer()  # mostly done while the plant stepped
            loop.sim_ms = round(start_ms + ticks * tick_ms)
            if self.defer_records:
                loop.recorder.defer()
            loop.finish_period(rows, safe, [0] * ticks, 0)
            loop.housekeeping()
            if loop.stop_on_fail():
                break

    def command_arrived(self, wall_ns: int, apply: Callable[[], None]) -> None:
        """A command received while running: the reference at once (the plant is not
        stepping while the pacer waits for it)."""
        apply()

    def frame_sim_ms(self, received_ns: int) -> None:
        """A frame's sim time is the current one (the plant stands still between periods)."""
        return None

    def settle_handshake(self) -> None:
        """Before RUNNING: let the controller answer every IDLE clock it still holds.

        A controller that was slow during the IDLE handshake (starting up, or
        starved) answers a backlog of IDLE clocks; the first answer ends the
        handshake, and without this wait the rest would arrive after the
        scenario clock started, as commands at sim time 0 that depend on how
        busy the machine was. Echo counters repeat every 16 clocks, so the
        answer to the newest clock cannot be told from an older one's: with a
        controller to watch, the bench drains until the controller has stayed
        idle for ``IDLE_SAMPLES`` looks with nothing more arriving, its own
        newest clock delivered (on ``udp_multicast``: looped back to it) and
        that clock's echo in, or for ``UNANSWERED_SAMPLES`` idle looks should
        either never come (a loop-back copy lost too); without one, it waits
        ``timeout_s`` for the newest clock's echo.

        The last two conditions are for a loaded machine: the kernel may hand a
        datagram's delivery to its softirq thread, which waits for a CPU like
        any task, so a controller can sleep with the newest clock not yet in
        its socket, or with its answer sent but not yet in the bench's (seen in
        CI once: an IDLE echo read at sim time 0).
        """
        port = self.loop.port
        if self.watch is None:
            self._wait(round(self.timeout_s * 1e9))
            port.drain()
            return
        commands = self.loop.commands
        idle = 0
        start = self.clock_ns()
        while self.loop.dut_alive():
            if port.poll(SLICE_S):
                idle = 0
                port.drain()
                continue
            idle = 0 if self.watch.sample().busy else idle + 1
            settled = (idle >= IDLE_SAMPLES and commands.echo_seen
                       and port.clock_delivered() is not False)
            if settled or idle >= UNANSWERED_SAMPLES:
                break
            if (self.clock_ns() - start) / 1e9 > STALL_LIMIT_S:
                raise BenchStarvedError("LOCKSTEP: the controller never settled after the "
                                        f"IDLE handshake ({STALL_LIMIT_S:.0f} s)")
        port.drain()

    # ----------------------------------------------------------------- waiting
    def _wait(self, wait_ns: int, spin: bool = False) -> bool:
        """Poll until the echo arrives or ``wait_ns`` passed; True when it arrived.

        With ``spin``, the first ``spin_ns`` poll without sleeping if a CPU is to spare.
        """
        port, commands = self.loop.port, self.loop.commands
        now = self.clock_ns()
        deadline = now + wait_ns
        if spin and self.spin_ns and self.spare_cpu is not None and self.spare_cpu():
            self.spun += 1
            spin_end = min(deadline, now + self.spin_ns)
            while not commands.echo_seen and self.clock_ns() < spin_end:
                port.poll(0.0)
        while not commands.echo_seen:
            remaining = deadline - self.clock_ns()
            if remaining <= 0:
                return False
            port.poll(remaining / 1e9)
        return True

    def _await_echo(self) -> None:
        if self.watch is None:
            answered = self._await_echo_timed()
        else:
            answered = self._await_echo_watched(self.watch)
        self.loop.port.drain()
        if answered:
            self._recently_answered = True
            return
        self.timeouts += 1
        if self._recently_answered:
            commands = self.loop.commands
            log.warning("LOCKSTEP: no %s echoing clock %d at %.2f s (%s)",
                        commands.icd.command.name, commands.awaiting_echo,
                        self.loop.sim_ms / 1000.0, self._why)
            self.loop.warn(f"lockstep: no answer to clock {commands.awaiting_echo} ({self._why})")
        self._recently_answered = False

    def _await_echo_watched(self, watch: ControllerWatch) -> bool:
        loop = self.loop
        slice_ns = round((SLICE_S if self._recently_answered else DEGRADED_SLICE_S) * 1e9)
        if self._wait(slice_ns, spin=True):
            return True
        self.waits_beyond_slice += 1
        start = self.clock_ns()
        first_cpu: int | None = None
        idle = 0
        while True:
            if not loop.dut_alive():
                self._why = "the controller exited"
                return False
            s = watch.sample()
            first_cpu = s.cpu_ticks if first_cpu is None else first_cpu
            delivered = loop.port.clock_delivered()
            idle = 0 if (s.busy or delivered is False) else idle + 1
            if idle >= IDLE_SAMPLES:
                self._why = f"the controller stayed idle for {idle} looks"
                return False
            cpu_s = (s.cpu_ticks - first_cpu) / CLOCK_TICKS_PER_S
            if cpu_s >= CPU_LIMIT_S:
                self._why = f"the controller used {cpu_s:.1f} s of CPU without answering"
                return False
            if (self.clock_ns() - start) / 1e9 > STALL_LIMIT_S:
                raise BenchStarvedError(
                    f"LOCKSTEP: the controller stayed runnable for {STALL_LIMIT_S:.0f} s "
                    f"without getting {CPU_LIMIT_S} s of CPU: the machine is too loaded")
            if self._wait(slice_ns):
                return True

    def _await_rest_of_answer(self) -> None:
        """Read until the controller sleeps again: what it sends with its command (its
        ``MCU_Status``) belongs to this period, however busy the machine is.

        Without this the status raced the period's end: read in this period or the
        next, it was stamped 10 ms apart (a fault code's reaction time with it) and
        numbered before or after the period's record. A controller that keeps its
        CPU busy after answering (``SETTLE_CPU_S`` of CPU time) never sleeps between
        clocks: its frames are then stamped as they come. Without a process to watch
        (``external``) the frames are read as they come, too.
        """
        watch, port = self.watch, self.loop.port
        if watch is None or not self._settles:
            return
        first_cpu: int | None = None
        start = self.clock_ns()
        looks = 0
        while self.loop.dut_alive() and (self.clock_ns() - start) / 1e9 < STALL_LIMIT_S:
            if not watch.busy():  # mostly at once: it finished while the plant stepped
                port.drain()
                return
            port.poll(SETTLE_POLL_S)
            looks += 1
            if looks % SETTLE_CPU_EVERY:
                continue
            s = watch.sample()  # the CPU time, now and then
            first_cpu = s.cpu_ticks if first_cpu is None else first_cpu
            if (s.cpu_ticks - first_cpu) / CLOCK_TICKS_PER_S >= SETTLE_CPU_S:
                self._settles = False
                what = (f"the controller stays busy after its answers ({SETTLE_CPU_S} s of "
                        "CPU): its frames after a command are stamped when they arrive")
                log.warning("LOCKSTEP: %s", what)
                self.loop.warn(f"lockstep: {what}")
                return

    def _await_echo_timed(self) -> bool:
        """Without a process to watch: wait ``timeout_s`` (wall), degraded after a timeout."""
        wait_s = self.timeout_s
        if self.timeouts and not self._recently_answered:
            wait_s = self.degraded_wait_s
        if not self.loop.dut_alive():
            wait_s = 0.0
        self._why = f"none within {wait_s:.3f} s"
        return self._wait(round(wait_s * 1e9), spin=True)
