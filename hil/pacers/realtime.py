"""REALTIME and SCALED: paced where the controller can see it, at the frames.

The controller observes the plant only through frames, so the deadlines that
matter are the frames' due times and the instants commands take effect; the
1 kHz tick stays the plant's time base and the gates' resolution, but a tick
need not run at its own instant. Tick ``k`` covers wall time
``[t0 + k * tick_ns, t0 + (k + 1) * tick_ns)`` (SCALED, N x: ``tick_ns`` / N).
Per control period the pacer:

1. waits, receiving frames as they come (a blocking ``recv`` with the time
   left as its timeout: no busy loop, nothing else on the CPU);
2. on each ``MCU_Command``: catches the plant up to the tick in which the
   command arrived (the kernel's receive timestamp where the bus gives one)
   in one dispatch, then applies the command from that tick on; a command that
   arrived in a period whose predecessor's record is not closed yet (a bench
   that has fallen behind reads the next period's command early) is kept and
   applied when the plant reaches its tick, so a period's record holds that
   period's ticks and no others;
3. one tick before the period's frames are due: steps the ticks that have
   ended (a command arriving now can only touch the last one);
4. ``PREPARE_NS`` before the due time: steps the last tick as if no command
   came in it, uncommitted, and encodes the period's frames from it (fresh
   counters and CRCs): the slow work, done ahead;
5. at the due time (sleeping most of the wait, spinning the last
   ``spin_ns``): adopts the last tick (or, if a command did come in it, steps
   it again and re-encodes the frames with the same counters), sends the
   frames and measures each one's lateness against its due time (a frame more
   than a tick late, 1 ms in REALTIME, is an overrun; the period these frames
   open carries their figures);
6. after the frames: closes the previous period's record (gates, log) and
   does the housekeeping, all off the frame path.

On the 2-vCPU VM this was built on, the first send after any wait is the
floor: 2.8 us hot, 161 us p50 / 464 us p99 after a 5 ms sleep, and no better
after spinning (145 us after 300 us of spin, 227 us after 2 ms): the code
paths go cold within a period whatever the loop does meanwhile, so each
period's first frame pays for it (``benchmarks/bench_realtime.py``).

A bench that falls behind catches up by itself (the deadlines are absolute;
overdue periods run back to back, their frames counted late) and says so in
the log, when it falls behind and when it has caught up.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from functools import partial

import numpy as np

from hil.errors import PlantError
from hil.pacers.base import PlantInputs, RunLoop, SpanStepper

log = logging.getLogger(__name__)

PREPARE_NS = 700_000  # how long before its due time a period's frames are prepared
BEHIND_NS = 10_000_000  # a frame this late (wall) means the bench has fallen behind


class RealtimePacer:
    """Runs ``n_periods`` periods on wall-clock deadlines (see the module docstring)."""

    def __init__(self, loop: RunLoop, stepper: SpanStepper, inputs: PlantInputs, *,
                 period_ticks: int, tick_s: float, spin_ns: int, row_width: int,
                 scale: int = 1, clock_ns: Callable[[], int] = time.perf_counter_ns) -> None:
        self.loop, self.stepper, self.inputs = loop, stepper, inputs
        self.period_ticks, self.tick_s, self.spin_ns = period_ticks, tick_s, spin_ns
        self.tick_ms = tick_s * 1000.0
        self.tick_ns = max(1, round(tick_s * 1e9) // max(1, scale))
        self.clock_ns = clock_ns
        self.t0_ns = 0
        self.done = 0  # ticks stepped so far
        self._rows = np.empty((period_ticks, row_width))
        self._iq = np.zeros(period_ticks)
        self._safe = False
        self._tick_late: list[int] = []
        self._commands_late = 0
        self._behind_since: float | None = None
        self._failed = False
        self._frame_late: list[int] = []  # lateness of the frames that opened this period
        self._spec_rows: np.ndarray | None = None  # the last tick, stepped ahead uncommitted
        self._spec_safe = False
        self.prepare_ns = PREPARE_NS
        # the plant may be stepped up to this tick: the end of the period whose record is
        # the next to close (a period's rows are a ring of period_ticks, see catch_up)
        self.limit = period_ticks
        # commands that arrived after ``limit``: (arrival tick, apply), in arrival order
        self._deferred: deque[tuple[int, Callable[[], None]]] = deque()

    # ------------------------------------------------------------- time maps
    def tick_at(self, wall_ns: int) -> int:
        """The tick whose wall-clock interval holds ``wall_ns`` (negative before the run)."""
        return (wall_ns - self.t0_ns) // self.tick_ns

    def sim_ms_of(self, tick: int) -> int:
        return round(tick * self.tick_ms)

    # ------------------------------------------------------------- stepping
    def catch_up(self, upto: int) -> None:
        """Step the plant through tick ``upto - 1`` (within the current period)."""
        loop = self.loop
        first = self.done
        end = min(upto, self.limit, (first // self.period_ticks + 1) * self.period_ticks)
        n = end - first
        if n <= 0 or self._failed:
            return
        base = first % self.period_ticks
        if self._spec_rows is not None:
            # the speculative step is this very tick under the same reference
            self.stepper.commit()
            self._rows[base] = self._spec_rows[0]
            self._safe = self._spec_safe
            self._spec_rows = None
            self._tick_done(first, first + 1)
            if n == 1:
                return
            first, base, n = first + 1, base + 1, n - 1
        iq = self._iq
        for j in range(n):
            self._apply_kept(first + j)
            loop.sim_ms = self.sim_ms_of(first + j)
            iq[j], self._safe = loop.reference()
        inputs = self.inputs
        try:
            rows = self.stepper.advance(iq, n, inputs.ambient_temp_k, inputs.wind_mps,
                                        inputs.target_speed_mps, rider_mode=inputs.rider_mode,
                                        brake_force_n=inputs.brake_force_n)
        except PlantError as exc:
            loop.sim_ms = self.sim_ms_of(first)
            self._failed = True
            loop.plant_failed(exc)
            return
        self._rows[base:base + n] = rows
        self._tick_done(first, end)

    def _tick_done(self, first: int, end: int) -> None:
        self.done = end
        self.loop.sim_ms = self.sim_ms_of(end)
        now = self.clock_ns()
        self._tick_late.extend(now - (self.t0_ns + (k + 1) * self.tick_ns)
                               for k in range(first, end))

    def _apply_kept(self, tick: int) -> None:
        """Apply the kept commands that arrived by ``tick`` (they take effect from it)."""
        deferred = self._deferred
        while deferred and deferred[0][0] <= tick:
            deferred.popleft()[1]()

    def command_arrived(self, wall_ns: int, apply: Callable[[], None]) -> None:
        """A command received at ``wall_ns``: the plant runs on the old one up to its tick."""
        self.on_command(self.tick_at(wall_ns), apply)

    def frame_sim_ms(self, received_ns: int) -> int:
        """The sim time of the tick a frame received at ``received_ns`` arrived in."""
        return self.sim_ms_of(self.tick_at(received_ns))

    def on_command(self, arrival_tick: int, apply: Callable[[], None]) -> None:
        """A command arrived in ``arrival_tick``: the ticks before it run on the old one,
        then ``apply`` makes it the reference.

        A command that arrived after ``limit`` (in a period after the one whose
        record is the next to close) is kept and applied when the plant gets there.
        """
        if arrival_tick < 0:
            apply()  # it arrived before the run started (a pre-run frame)
            return
        if arrival_tick > self.limit or self._deferred:
            self._deferred.append((arrival_tick, apply))
            return
        if arrival_tick < self.done:
            self._commands_late += 1  # read too late for its own tick: applied from the next
        if self._spec_rows is not None and arrival_tick <= self.done:
            self._spec_rows = None  # the speculative last tick ran on the old command
        self.catch_up(arrival_tick)
        apply()

    # ------------------------------------------------------------- waiting
    def _wait_until(self, due_ns: int, spin: bool) -> None:
        """Receive frames until ``due_ns`` (the last ``spin_ns`` spinning when ``spin``)."""
        port, clock_ns, spin_ns = self.loop.port, self.clock_ns, self.spin_ns
        while True:
            remaining = due_ns - clock_ns()
            if remaining <= (spin_ns if spin else 0):
                break
            port.poll((remaining - (spin_ns if spin else 0)) / 1e9)
        if spin:
            while clock_ns() < due_ns:
                pass

    # ------------------------------------------------------------- the loop
    def run(self, n_periods: int, t0_ns: int) -> None:
        """Run from ``t0_ns`` (the bench clock's instant of sim time 0)."""
        loop, ticks = self.loop, self.period_ticks
        self.t0_ns = t0_ns
        for p in range(n_periods + 1):
            start_tick = p * ticks
            due = self.t0_ns + start_tick * self.tick_ns
            last = p == n_periods
            if p > 0:
                # the ticks that have ended; then, ahead of the due time, the last tick as
                # if no command came in it (kept only if none does) and its frames
                self._wait_until(due - self.tick_ns, spin=False)
                self.catch_up(start_tick - 1)
                self._wait_until(due - self.prepare_ns, spin=False)
                loop.port.drain()
                self.catch_up(start_tick - 1)
                self._speculate(start_tick - 1)
            prepared = None
            if not (last or loop.stop_requested):
                row = self._spec_rows[-1] if self._spec_rows is not None else None
                loop.sim_ms = self.sim_ms_of(start_tick)  # the frames carry the period's start
                prepared = loop.prepare_period("RUNNING", row)
                loop.sim_ms = self.sim_ms_of(self.done)
            self._wait_until(due, spin=True)
            loop.port.drain()
            speculated = self._spec_rows is not None
            self.catch_up(start_tick)
            if self._failed:
                return
            if prepared is not None and p > 0 and not speculated:
                # a command came in the last tick: its frames anew, same counters
                prepared = loop.reprepare(prepared, self._rows[-1])
            frame_late: list[int] = []
            if prepared is not None:
                loop.recorder.hold()  # the frame path waits for no gate or log
                loop.send_prepared(prepared, on_sent=partial(self._sent, frame_late, due))
            if p > 0:
                self._close_period(due)
            self.limit = start_tick + ticks  # the next record to close is this period's
            if prepared is not None:
                loop.recorder.release()  # after the record closed meanwhile
            self._frame_late = frame_late
            self._watch_drift(frame_late, p)
            loop.housekeeping()
            if prepared is None or loop.stop_on_fail():
                return

    def _speculate(self, tick: int) -> None:
        """Step ``tick`` (the last before a frame) ahead of time, uncommitted."""
        if self._failed or self.done != tick:
            return
        loop = self.loop
        self._apply_kept(tick)
        loop.sim_ms = self.sim_ms_of(tick)
        iq, safe = loop.reference()
        self._iq[0] = iq
        inputs = self.inputs
        try:
            self._spec_rows = self.stepper.advance(
                self._iq, 1, inputs.ambient_temp_k, inputs.wind_mps, inputs.target_speed_mps,
                rider_mode=inputs.rider_mode, brake_force_n=inputs.brake_force_n, commit=False)
        except PlantError:
            self._spec_rows = None  # stepped again for real, where the error is handled
            return
        self._spec_safe = safe

    def _sent(self, lateness: list[int], due_ns: int) -> None:
        lateness.append(self.clock_ns() - due_ns)

    def _close_period(self, due_ns: int) -> None:
        """The record of the period ending at ``due_ns``: its own frames (sent at its start)."""
        frame_late = self._frame_late
        overruns = sum(1 for late in frame_late if late > self.tick_ns)
        drift = self.clock_ns() - due_ns
        self.loop.finish_period(self._rows, self._safe, self._tick_late, overruns,
                                frame_lateness_ns=frame_late, commands_late=self._commands_late,
                                drift_ns=drift)
        self._tick_late = []
        self._commands_late = 0

    def _watch_drift(self, frame_late: list[int], p: int) -> None:
        """Say when the bench falls behind and when it has caught up again."""
        worst = max(frame_late, default=0)
        t_s = p * self.period_ticks * self.tick_ms / 1000.0
        if worst > BEHIND_NS and self._behind_since is None:
            self._behind_since = t_s
            msg = f"the bench fell behind: frames {worst / 1e6:.1f} ms late at {t_s:.2f} s"
            log.warning("%s", msg)
            self.loop.warn(msg)
        elif worst <= self.tick_ns and self._behind_since is not None:
            msg = (f"the bench caught up at {t_s:.2f} s "
                   f"(behind since {self._behind_since:.2f} s)")
            log.warning("%s", msg)
            self.loop.warn(msg)
            self._behind_since = None


class ScaledPacer(RealtimePacer):
    """SCALED (N x): REALTIME with every wall-clock interval divided by ``scale``."""
