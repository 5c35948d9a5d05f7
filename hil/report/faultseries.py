"""What the report's fault strip plots draw: every command and the disturbed signal, around
each injection, at full resolution.

:class:`FaultWindows` is fed the run's records in ``seq`` order (with the
:class:`~hil.records.FaultRecord` starts and ends). From each injection's start to
``AFTER_S`` past its end it keeps every ``MCU_Command`` (time, assist state, current) and,
for a signal kind, every value of the disturbed signal as sent; the ``BEFORE_S`` before
the start come from a short ring of the latest commands. Memory: a few thousand numbers
per injection, at most :data:`MAX_WINDOWS` of them.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

from hil.icdmap import IcdMap
from hil.records import (
    DIRECTION_RX,
    DIRECTION_TX,
    FaultRecord,
    FrameRecord,
    RunRecord,
)

BEFORE_S = 0.5
AFTER_S = 2.0  # covers faults.md's recover_max_s (1.5 s) after the injection
MAX_WINDOWS = 60  # strip plots in one report (a long campaign run keeps the first ones)


@dataclass
class FaultWindow:
    """One injection and what happened around it."""

    injection: dict[str, Any]
    t0_s: float
    t1_s: float
    command_t_s: list[float] = field(default_factory=list)
    assist_state: list[int] = field(default_factory=list)
    iq_request_a: list[float] = field(default_factory=list)
    signal_t_s: list[float] = field(default_factory=list)
    signal_value: list[float] = field(default_factory=list)

    @property
    def start_s(self) -> float:
        return float(self.injection["start_s"])

    @property
    def end_s(self) -> float:
        return self.start_s + float(self.injection["duration_s"])


class FaultWindows:
    """Collects a :class:`FaultWindow` per injection (see the module docstring)."""

    def __init__(self, icd: IcdMap) -> None:
        self.icd = icd
        self.windows: list[FaultWindow] = []
        self._open: list[FaultWindow] = []
        self._recent: deque[tuple[float, int, float]] = deque(
            maxlen=round(BEFORE_S / icd.control_period_s) + 1)
        self.skipped = 0  # injections past MAX_WINDOWS

    def add(self, rec: RunRecord) -> None:
        if isinstance(rec, FaultRecord):
            if rec.event == "start":
                self._start(rec)
        elif isinstance(rec, FrameRecord):
            self._frame(rec)

    def _start(self, rec: FaultRecord) -> None:
        if len(self.windows) >= MAX_WINDOWS:
            self.skipped += 1
            return
        start = float(rec.injection["start_s"])
        w = FaultWindow(rec.injection, start - BEFORE_S,
                        start + float(rec.injection["duration_s"]) + AFTER_S)
        for t, state, iq in self._recent:
            if t >= w.t0_s:
                w.command_t_s.append(t)
                w.assist_state.append(state)
                w.iq_request_a.append(iq)
        self.windows.append(w)
        self._open.append(w)

    def _frame(self, rec: FrameRecord) -> None:
        t = rec.sim_time_s
        if self._open and t > min(w.t1_s for w in self._open):
            self._open = [w for w in self._open if t <= w.t1_s]
        if rec.direction == DIRECTION_RX:
            if rec.arbitration_id != self.icd.command.frame_id:
                return
            v = self.icd.command_values(rec.signals, rec.errors)
            if v is None:
                return
            command = (t, v[0], v[1])
            self._recent.append(command)
            for w in self._open:
                w.command_t_s.append(t)
                w.assist_state.append(v[0])
                w.iq_request_a.append(v[1])
        elif rec.direction == DIRECTION_TX and rec.signals is not None:
            for w in self._open:
                signal = w.injection.get("signal")
                if signal and rec.message == w.injection["message"] and signal in rec.signals:
                    w.signal_t_s.append(t)
                    w.signal_value.append(float(rec.signals[signal]))
