"""Bus behaviour of the controller: ``e2e_integrity`` and ``command_timing``."""

from __future__ import annotations

from collections import deque
from typing import Any, ClassVar

from hil.gates.base import Gate
from hil.gates.context import BUS_INPUT
from hil.gates.results import MAX_LISTED
from hil.gates.sample import Sample
from hil.icdmap import CLOCK, COMMAND, STATUS
from hil.records import (
    DIRECTION_RX,
    DIRECTION_TX,
    FrameRecord,
    PeriodRecord,
    RunEnd,
    run_periods,
)

# decode errors that break E2E protection, and the figure each one is counted in
E2E_ERRORS = {"BAD_CRC": "bad_crc", "REPEATED_COUNTER": "repeated_counter",
              "SKIPPED_COUNTER": "skipped_counter", "WRONG_DLC": "wrong_dlc"}
EPS_S = 1e-9  # sim times are whole milliseconds; this absorbs float noise in differences


class E2EIntegrity(Gate):
    """Every MCU frame has a valid CRC and an alive counter that advances by exactly 1.

    Every received ``MCU_Command`` and ``MCU_Status`` frame counts, those of
    the IDLE phase before the run included. The verdict counts frames whose
    decode errors (``hil.codec.FrameError`` names) include BAD_CRC,
    REPEATED_COUNTER, SKIPPED_COUNTER or WRONG_DLC; each count may be at
    most its ``max_*`` threshold (default 0). ``skipped_counter_values`` sums
    how many counter values were skipped. A skipped counter within 20 ms
    after a bench fault is excused (the bench may have lost the frame); a bad
    CRC or a repeated counter never is. The codec does not take the counter
    of a frame with a bad CRC (or wrong DLC), so the next good frame of that
    ID shows SKIPPED_COUNTER by exactly the number of such frames: that skip
    is the same fault seen twice and is counted in ``skips_after_bad_frames``
    only. OUT_OF_RANGE frames are reported, not judged. NOT_EXERCISED: no
    MCU frame arrived.
    """

    name = "e2e_integrity"
    defaults: ClassVar[dict[str, float]] = {
        "max_bad_crc": 0.0,
        "max_repeated_counter": 0.0,
        "max_skipped_counter": 0.0,
        "max_wrong_dlc": 0.0,
    }
    non_negative = frozenset(defaults)
    frames = ((DIRECTION_RX, COMMAND), (DIRECTION_RX, STATUS))

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.frames_checked = 0
        self.counts = dict.fromkeys(E2E_ERRORS.values(), 0)
        self.skipped_values = 0
        self.out_of_range = 0
        self.by_message: dict[str, int] = {}
        self.unchecked: dict[int, int] = {}  # per ID: bad-CRC/DLC frames since a checked one
        self.skips_after_bad_frames = 0

    def on_frame(self, rec: FrameRecord) -> None:
        self.frames_checked += 1
        self.exercise(rec.seq, rec.sim_time_s)
        unchecked = self.unchecked.get(rec.arbitration_id, 0)
        if "BAD_CRC" in rec.errors or "WRONG_DLC" in rec.errors:
            self.unchecked[rec.arbitration_id] = unchecked + 1
        elif unchecked:
            self.unchecked[rec.arbitration_id] = 0
        if not rec.errors:
            return
        if "OUT_OF_RANGE" in rec.errors:
            self.out_of_range += 1
        for err in rec.errors:
            key = E2E_ERRORS.get(err)
            if key is None:
                continue
            if key == "skipped_counter" and 0 < rec.counter_skipped <= unchecked:
                # the skipped values are the counters of the bad frames just counted
                self.skips_after_bad_frames += 1
                continue
            self.counts[key] += 1
            msg = rec.message or f"0x{rec.arbitration_id:03X}"
            self.by_message[f"{msg}.{key}"] = self.by_message.get(f"{msg}.{key}", 0) + 1
            if key == "skipped_counter":
                self.skipped_values += rec.counter_skipped
            if self.counts[key] > self.th[f"max_{key}"]:
                self.violate(rec.seq, rec.sim_time_s, {
                    "error": err, "message": msg, "count": self.counts[key],
                    "data": rec.data.hex(), "counter_skipped": rec.counter_skipped},
                    window_s=0.02 if key == "skipped_counter" else None)

    def figures(self) -> dict[str, Any]:
        return {"frames_checked": self.frames_checked, **self.counts,
                "skipped_counter_values": self.skipped_values,
                "skips_after_bad_frames": self.skips_after_bad_frames,
                "out_of_range": self.out_of_range, "by_message": dict(self.by_message)}


class CommandTiming(Gate):
    """``MCU_Command`` every 10 ms +- 3 ms for >= 99 % of periods; no gap > 50 ms.

    A command period is the sim-time difference between consecutive
    received ``MCU_Command`` frames of the run (sim time >= 0; in LOCKSTEP
    that is the sim time at which the bench got each command). Periods out
    of tolerance that overlap a bench fault are excused and left out of the
    fraction (a period too short, after a command that came late, is that
    lateness's other half: excused by a bench fault in it or in the period
    before); whether a period overlaps one is decided once the plant record of
    the period the command arrived in is in (it carries the bench's timing and
    the controller's wait for a CPU in that period), so live and offline agree. A gap
    longer than ``max_gap_s`` is a violation as soon as a
    plant record shows it (the controller need not come back for it to be
    seen; the first gap is measured from the run's start at sim time 0), and
    so is a run that ended ``controller_lost``; a gap overlapping
    a bench fault is excused (a gap closed by a command stamped later than the newest
    plant record, as when the bench fell behind, is judged once the plant records up to
    that command are in, so the bench's faults in it are known). The fraction rule
    fails live once the out-of-tolerance count exceeds the allowance for the whole scenario
    duration, otherwise at the end. DUT response latency: wall time from the
    bench's ``BENCH_Clock`` to the first command echoing its counter in
    ``ClockCounterEcho``. Commands received after the run's last control period (in
    REALTIME a controller on its own timer goes on until it reads RunState STOPPED) are
    not judged: no period record says how the bench was doing then
    (``commands_after_end`` counts them). NOT_EXERCISED: fewer than two commands.
    """

    name = "command_timing"
    inputs = (BUS_INPUT,)  # a flood excuses it: fault_tolerance judges that stretch
    defaults: ClassVar[dict[str, float]] = {
        "period_s": 0.010,
        "tolerance_s": 0.003,
        "min_in_tolerance_fraction": 0.99,
        "max_gap_s": 0.050,
    }
    positive = frozenset({"period_s", "max_gap_s"})
    non_negative = frozenset({"tolerance_s", "min_in_tolerance_fraction"})
    frames = ((DIRECTION_RX, COMMAND), (DIRECTION_TX, CLOCK))

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # a value per command: kept in a Sample (exact percentiles, bounded memory)
        self.periods = Sample()
        self.latencies_us = Sample()
        self.commands = 0
        self.out_of_tolerance = 0
        self.excused_periods = 0
        self.flooded_periods = 0  # out of tolerance while a flood ran (not counted)
        self.last_s: float | None = None
        self.gap_open = False
        self.gaps: list[dict[str, Any]] = []
        self.gap_count = 0
        self.fraction_failed = False
        self.clock_wall_ns: dict[int, int] = {}
        self.clocks_sent = 0
        self.trailing_s: float | None = None
        # (seq, excused_from_s, to_s): a period out of tolerance ending at to_s, and where
        # a bench fault must start to excuse it
        self.pending: deque[tuple[int, float, float]] = deque()
        self.previous_from_s: float | None = None  # the start of the period before the last
        # gaps closed by a command stamped later than the newest plant record: judged
        # once the plant records of the gap are in (a bench that fell behind reads a
        # command before it has closed the periods the command's time lies in)
        self.pending_gaps: deque[tuple[float, float]] = deque()
        expected = self.ctx.info.duration_s / self.th["period_s"]
        # the end of the run's last control period (the bench runs whole periods)
        control_s = self.icd.control_period_s
        self.end_s = run_periods(self.ctx.info.duration_s, control_s * 1000.0) * control_s
        self.after_end = 0  # commands received after it: not judged
        icd = self.icd
        self.clock_counter = icd.clock_counter_signal or ""
        self.run_state = icd.run_state_signal or ""
        self.running = float(icd.run_state_raw.get("RUNNING", -1))
        self.clock_echo = icd.clock_echo_signal or ""
        self.allowance = (1.0 - self.th["min_in_tolerance_fraction"]) * expected

    def on_frame(self, rec: FrameRecord) -> None:
        t = rec.sim_time_s
        if t < 0.0 or rec.signals is None:
            return
        if t > self.end_s + EPS_S:
            # after the run's last period: the plant no longer runs, and no period record
            # says how the bench or the machine was doing (in REALTIME a controller on its
            # own timer goes on commanding until it reads RunState STOPPED)
            self.after_end += rec.direction == DIRECTION_RX
            return
        if rec.direction == DIRECTION_TX:
            counter = rec.signals.get(self.clock_counter)
            if counter is not None and rec.signals.get(self.run_state) == self.running:
                self.clock_wall_ns[int(counter)] = rec.wall_time_ns
                self.clocks_sent += 1
            return
        self.commands += 1
        echo = rec.signals.get(self.clock_echo)
        if echo is not None:
            sent_ns = self.clock_wall_ns.pop(int(echo), None)
            if sent_ns is not None:
                self.latencies_us.append((rec.wall_time_ns - sent_ns) / 1e3)
        last = self.last_s
        self.last_s = t
        if last is None:
            if self.gap_open:  # the first command came after a gap from the run's start
                self._gap(rec.seq, 0.0, t, closed=True)
            return
        dt = t - last
        before, self.previous_from_s = self.previous_from_s, last
        self.periods.append(dt)
        self.exercise(rec.seq, t)
        if dt > self.th["max_gap_s"] + EPS_S:
            newest = self.ctx.last_period
            if self.gap_open or (newest is not None and newest.sim_time_s >= t - EPS_S):
                self._gap(rec.seq, last, t, closed=True)
            else:
                self.pending_gaps.append((last, t))
        if abs(dt - self.th["period_s"]) > self.th["tolerance_s"] + EPS_S:
            # judged once the plant record of the period it arrived in is in: that record
            # says whether the bench (or the machine, for the controller) was unhealthy then;
            # a short period after a late command is that lateness's other half (a
            # controller on absolute deadlines sends the next one on time): a bench fault
            # in the period before excuses it too
            excused_from = before if dt < self.th["period_s"] and before is not None else last
            self.pending.append((rec.seq, excused_from, t))

    def _judge(self, upto_s: float) -> None:
        """Decide the out-of-tolerance periods that ended by ``upto_s`` (a closed period)."""
        while self.pending and self.pending[0][2] <= upto_s + EPS_S:
            seq, excused_from, t = self.pending.popleft()
            if self.ctx.bench_fault_in(excused_from, t) is not None:
                self.excused_periods += 1
                continue
            if self.ctx.falsified(self.inputs, t) is not None:  # a flood's: fault_tolerance's
                self.flooded_periods += 1
                continue
            self.out_of_tolerance += 1
            if not self.fraction_failed and self.out_of_tolerance > self.allowance:
                self.fraction_failed = True
                self.violate(seq, t, {
                    "problem": "too many command periods out of tolerance",
                    "out_of_tolerance": self.out_of_tolerance,
                    "allowed_for_the_run": self.allowance}, window_s=None)

    def _gap(self, seq: int, from_s: float, to_s: float, *, closed: bool) -> None:
        if self.gap_open:
            if closed:
                self.gap_open = False
                if self.gaps and self.gaps[-1]["from_s"] == from_s:
                    self.gaps[-1]["to_s"] = to_s
                    self.gaps[-1]["gap_s"] = to_s - from_s
            return
        self.gap_open = not closed
        self.gap_count += 1
        entry = {"from_s": from_s, "to_s": to_s if closed else None, "gap_s": to_s - from_s}
        if len(self.gaps) < MAX_LISTED:
            self.gaps.append(entry)
        self.violate(seq, to_s, {"problem": f"no {self.icd.command.name} for longer than "
                                            "max_gap_s",
                                 "last_command_s": from_s, "gap_s": to_s - from_s,
                                 "max_gap_s": self.th["max_gap_s"]},
                     window_s=to_s - from_s)

    def on_period(self, rec: PeriodRecord) -> None:
        self._judge(rec.sim_time_s)
        while self.pending_gaps and self.pending_gaps[0][1] <= rec.sim_time_s + EPS_S:
            last_s, to_s = self.pending_gaps.popleft()
            self._gap(rec.seq, last_s, to_s, closed=True)
        last = 0.0 if self.last_s is None else self.last_s  # the run starts at sim time 0
        if not self.gap_open and rec.sim_time_s - last > self.th["max_gap_s"] + EPS_S:
            self._gap(rec.seq, last, rec.sim_time_s, closed=False)

    def close(self, end: RunEnd) -> None:
        self._judge(float("inf"))
        while self.pending_gaps:
            last_s, to_s = self.pending_gaps.popleft()
            self._gap(end.seq, last_s, to_s, closed=True)
        if self.last_s is not None:
            self.trailing_s = max(0.0, end.sim_time_s - self.last_s)
            if not self.gap_open and self.trailing_s > self.th["max_gap_s"] + EPS_S:
                self._gap(end.seq, self.last_s, end.sim_time_s, closed=False)
        if end.stop_reason == "controller_lost" and not self.gap_open:
            self.violate(end.seq, end.sim_time_s, {
                "problem": "the run ended because the controller stopped answering",
                "last_command_s": self.last_s}, window_s=None)
        counted = len(self.periods) - self.excused_periods - self.flooded_periods
        if counted > 0 and not self.fraction_failed:
            frac = (counted - self.out_of_tolerance) / counted
            if frac < self.th["min_in_tolerance_fraction"]:
                self.fraction_failed = True
                self.violate(end.seq, end.sim_time_s, {
                    "problem": "too many command periods out of tolerance",
                    "in_tolerance_fraction": frac,
                    "min_in_tolerance_fraction": self.th["min_in_tolerance_fraction"]},
                    window_s=None)

    def figures(self) -> dict[str, Any]:
        p50, p99, pmax = self.periods.percentiles([50.0, 99.0, 100.0])
        l50, l99, lmax = self.latencies_us.percentiles([50.0, 99.0, 100.0])
        counted = len(self.periods) - self.excused_periods - self.flooded_periods
        longest = [x for x in (pmax, self.trailing_s) if x is not None]
        return {
            "commands": self.commands,
            "periods": len(self.periods),
            "period_p50_s": p50, "period_p99_s": p99, "period_max_s": pmax,
            "period_min_s": self.periods.min(),
            "out_of_tolerance": self.out_of_tolerance,
            "excused_periods": self.excused_periods,
            "flooded_periods": self.flooded_periods,
            "in_tolerance_fraction": ((counted - self.out_of_tolerance) / counted
                                      if counted > 0 else None),
            "gap_count": self.gap_count,
            "max_gap_s": max(longest) if longest else None,
            "trailing_silence_s": self.trailing_s,
            "gaps": self.gaps,
            "response_latency_us": {"p50": l50, "p99": l99, "max": lmax},
            "responses": len(self.latencies_us),
            "clocks_sent": self.clocks_sent,
            "commands_after_end": self.after_end,
        }
