"""What all gates of one run share: the latest plant state, the command clock, bench faults.

:class:`RunContext` is updated by :class:`hil.gates.GateSet` from the records
themselves, before the gates see each record, so it holds nothing a gate
could not have computed on its own; sharing it only saves doing it eleven
times.

Bench faults (what makes a controller gate INCONCLUSIVE rather than FAIL):
a 10 ms period is marked faulty when

- it overran (``PeriodRecord.tick_overruns > 0``: in the paced modes a frame
  that opened it went out more than a tick late);
- the bench applied a command a tick after the one it arrived in
  (``commands_late``: it read the command late);
- the controller process the bench started waited more than 1 ms for a CPU
  during it (``controller_wait_ns``, from its ``schedstat``: the machine held
  it up, see :mod:`hil.dutwatch`);
- the kernel dropped frames at the bench's own sockets during it
  (``PeriodRecord.transport_drops > 0``, see :mod:`hil.transport`): a command
  or an echo the bench never read (drops at the controller's sockets,
  ``peer_drops``, are the controller not reading its bus: reported, not
  excused);
- the bench held the power stage in its safe state although a valid
  ``MCU_Command`` had arrived within the last ``SAFE_STATE_TIMEOUT_S`` (the
  bench, not the controller, caused the safe state);
- the bench did not transmit one of its frames of every period (the clock and
  the sensor frames whose cycle is the control period: ``BENCH_Wheel``,
  ``BENCH_Pedal``, ``BENCH_Motor``, ``BENCH_Clock`` in the bench's own ICD) in the period although
  no drop-out suppressed it (a failed send, see ``RunEnd.frames_dropped``);
  a frame counts as suppressed when the period record lists it in
  ``suppressed`` or a ``RunInfo.injections`` window covers the period's
  start, when the bench transmits).

The bench's transmissions of a period carry the period's start time and
come before its :class:`~hil.records.PeriodRecord` (stamped with the
period's end) in ``seq`` order; the check relies on that order.
"""

from __future__ import annotations

import bisect
import math
from typing import Any

from hil.gates.results import GateEvent, Verdict
from hil.gates.rider import RiderTrack
from hil.icdmap import PERIODIC, IcdMap
from hil.records import (
    DIRECTION_RX,
    DIRECTION_TX,
    FaultRecord,
    FrameRecord,
    PeriodRecord,
    RunInfo,
    TimelineRecord,
)

SAFE_STATE_TIMEOUT_S = 0.050  # gates.md: safe state after 50 ms without MCU_Command
FALSIFIED_AFTER_S = 0.5  # faults.md: gates on a falsified input are excused this long after
BUS_INPUT = "bus"  # what a flood falsifies: the bus's timing (command_timing's input)
# a controller the bench started that waited longer than this for a CPU within one period
# was held up by the machine, not by itself
CONTROLLER_WAIT_LIMIT_NS = 1_000_000


class RunContext:
    """Shared, record-derived state of one run (see the module docstring)."""

    def __init__(self, info: RunInfo) -> None:
        self.info = info
        self.icd: IcdMap = info.icd if info.icd is not None else _default_icd()
        # the bench's frames of every period, by ID (the clock and the 10 ms sensors)
        self._periodic = {m.frame_id: m.name for m in self.icd.messages(PERIODIC)}
        self._command_id = self.icd.command.frame_id
        self.events: list[GateEvent] = []
        self.rider = RiderTrack(info)  # the rider as scripted (the timeline's records)
        self.last_period: PeriodRecord | None = None
        self.period_start_s = math.nan  # start of the period the latest PeriodRecord covers
        self.speed_kmh = math.nan  # true plant speed at the end of the latest period
        self.last_valid_command_s = -math.inf
        self.periods = 0
        self._fault_starts: list[float] = []
        self._fault_ends: list[float] = []
        self._fault_info: list[dict[str, Any]] = []
        self._tx_seen: set[int] = set()
        # (quantity, from_s, to_s, label): the stretches a fault injection falsifies an input
        self._falsified: list[tuple[str, float, float, str]] = []
        self._by_signal = {sig: q for q, sig in self.icd.sensor_signals.items()}

    # ---------------------------------------------------------------- events
    def emit(self, seq: int, sim_time_s: float, gate: str, verdict: Verdict,
             detail: dict[str, Any]) -> None:
        from hil.jsonvalues import json_clean

        self.events.append(GateEvent(seq=seq, sim_time_s=sim_time_s, gate=gate, verdict=verdict,
                                     detail=json_clean(detail)))

    # ---------------------------------------------------------------- update
    def after_frame(self, rec: FrameRecord) -> None:
        if rec.direction == DIRECTION_TX:
            if rec.arbitration_id in self._periodic:
                self._tx_seen.add(rec.arbitration_id)
        elif (rec.direction == DIRECTION_RX and rec.arbitration_id == self._command_id
              and rec.signals is not None and not rec.errors and rec.sim_time_s >= 0.0):
            self.last_valid_command_s = rec.sim_time_s

    def on_fault(self, rec: FaultRecord) -> None:
        """An injection starts: the inputs it falsifies, for its span and 0.5 s after."""
        if rec.event != "start":
            return
        inj = rec.injection
        start = float(inj["start_s"])
        stop = start + float(inj["duration_s"]) + FALSIFIED_AFTER_S
        label = str(inj.get("label", inj["kind"]))
        for quantity in self._falsifies(inj):
            self._falsified.append((quantity, start, stop, label))

    def _falsifies(self, inj: dict[str, Any]) -> list[str]:
        kind, message = inj["kind"], inj["message"]
        if kind == "flood":
            return [BUS_INPUT]
        if kind.startswith("signal_") and inj.get("signal"):
            q = self._by_signal.get(f"{message}.{inj['signal']}")
            return [q] if q is not None else []
        if kind in ("drop", "delay"):
            return [q for q, sig in self.icd.sensor_signals.items()
                    if sig.split(".", 1)[0] == message]
        return []

    def on_timeline(self, rec: TimelineRecord) -> None:
        """A timeline event as applied: the rider's state, before the gates see it."""
        self.rider.on_timeline(rec)

    def falsified(self, inputs: tuple[str, ...], t_s: float) -> str | None:
        """The label of an injection falsifying one of ``inputs`` at ``t_s``, or None."""
        for quantity, start, stop, label in self._falsified:
            if quantity in inputs and start - 1e-9 <= t_s <= stop + 1e-9:
                return label
        return None

    def before_period(self, rec: PeriodRecord) -> None:
        """Update from a period record before the gates see it (marks bench faults)."""
        start_s = (self.last_period.sim_time_s if self.last_period is not None
                   else rec.sim_time_s - self.icd.control_period_s)
        reasons: list[str] = []
        if rec.tick_overruns > 0:
            what = "frame" if rec.frame_lateness_ns else "tick"
            reasons.append(f"{rec.tick_overruns} {what} overrun(s)")
        if rec.commands_late > 0:
            reasons.append(f"{rec.commands_late} command(s) applied a tick after they arrived "
                           "(the bench read them late)")
        if rec.controller_wait_ns > CONTROLLER_WAIT_LIMIT_NS:
            reasons.append(f"the controller waited {rec.controller_wait_ns / 1e6:.1f} ms for a "
                           "CPU of the bench's machine")
        if rec.transport_drops > 0:
            reasons.append(f"{rec.transport_drops} frame(s) dropped by the kernel at the "
                           "bench's socket (UDP receive buffer full)")
        since_cmd_s = rec.sim_time_s - self.last_valid_command_s
        if rec.safe_state and since_cmd_s <= SAFE_STATE_TIMEOUT_S:
            reasons.append(f"safe state with a valid command {since_cmd_s * 1e3:.1f} ms earlier")
        missing = [name for i, name in self._periodic.items()
                   if i not in self._tx_seen and name not in rec.suppressed
                   and not self._injected(name, start_s)]
        if missing:
            reasons.append("not transmitted: " + ", ".join(missing))
        if reasons:
            self._fault_starts.append(start_s)
            self._fault_ends.append(rec.sim_time_s)
            self._fault_info.append({"from_s": start_s, "to_s": rec.sim_time_s,
                                     "reason": "; ".join(reasons)})
        self._tx_seen.clear()
        self.period_start_s = start_s
        self.last_period = rec
        self.speed_kmh = rec.speed_kmh
        self.periods += 1

    def _injected(self, message: str, t_s: float) -> bool:
        """A drop-out suppresses ``message`` at ``t_s`` (the period's transmit time)."""
        return any(i.message == message and i.from_s <= t_s + 1e-9 and t_s < i.to_s - 1e-9
                   for i in self.info.injections)

    # ---------------------------------------------------------------- queries
    def bench_fault_in(self, t0_s: float, t1_s: float) -> dict[str, Any] | None:
        """The first bench fault whose period overlaps ``[t0_s, t1_s]``, or None."""
        i = bisect.bisect_left(self._fault_ends, t0_s)
        if i < len(self._fault_ends) and self._fault_starts[i] <= t1_s:
            return dict(self._fault_info[i])
        return None

    @property
    def bench_fault_count(self) -> int:
        return len(self._fault_info)


def _default_icd() -> IcdMap:
    """The bench's own ICD (``dbc/ebike.binding.toml``): for runs that carry no map."""
    from hil.binding import default

    return default().icd
