"""The recorder's deferred hand-off: numbered at once, handed on later, nothing reordered.

LOCKSTEP hands a period's records to the log and the gates while the controller works on
the next period (:meth:`hil.recorder.Recorder.defer` until
:meth:`~hil.recorder.Recorder.catch_up`). The sink and the gates must see exactly what an
immediate hand-off gives them: the same records with the same numbers, and the log lines
and jobs queued among them in their places.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from hil.recorder import Recorder
from hil.records import DIRECTION_TX, FrameRecord, RunRecord


class Calls:
    """A log sink and a gate feed that write down every call, in order."""

    def __init__(self) -> None:
        self.calls: list[tuple[Any, ...]] = []
        self.failed = False

    def write_frame(self, rec: FrameRecord) -> None:
        self.calls.append(("frame", rec.seq, rec.message))

    def write_period(self, rec: Any) -> None:
        self.calls.append(("period", rec.seq))

    def write_gate_event(self, seq: int, sim_time_s: float, gate: str, verdict: str,
                         detail: dict[str, Any]) -> None:
        self.calls.append(("gate_event", seq, gate))

    def write_gate_status(self, seq: int, sim_time_s: float, statuses: dict[str, str]) -> None:
        self.calls.append(("gate_status", seq))

    def write_log(self, sim_time_s: float, level: int, name: str, message: str) -> None:
        self.calls.append(("log", message))

    def write_fault_event(self, seq: int, sim_time_s: float, event: str,
                          injection: dict[str, Any]) -> None:
        self.calls.append(("fault", seq, event))

    def write_timeline_event(self, rec: Any) -> None:
        self.calls.append(("timeline", rec.seq))

    def flush(self) -> None:
        self.calls.append(("flush",))

    # the gate feed
    def on_record(self, rec: RunRecord) -> list[Any]:
        self.calls.append(("gates", rec.seq))
        return []

    def live(self) -> dict[str, Any]:
        return {}

    def status(self) -> dict[str, str]:
        return {}


def _frame(name: str) -> FrameRecord:
    return FrameRecord(seq=0, sim_time_s=0.01, wall_time_ns=0, direction=DIRECTION_TX,
                       arbitration_id=0x200, is_extended_id=False, is_error_frame=False,
                       is_remote_frame=False, dlc=8, data=bytes(8), message=name, signals={})


def _one_period(rec: Recorder, job: Callable[[], None]) -> None:
    """What a LOCKSTEP period does to the recorder between two catch-ups."""
    rec.frame(_frame("BENCH_Wheel"))
    rec.log(0.01, logging.INFO, "t", "between the frames")
    rec.fault(0.01, "start", {"label": "drop BENCH_Pedal"})
    rec.later(job)
    rec.timeline(0.01, "stop_pedalling", 1.0, {})
    rec.frame(_frame("BENCH_Clock"))


def _record(defer: bool) -> tuple[list[tuple[Any, ...]], list[tuple[Any, ...]]]:
    calls = Calls()
    rec = Recorder(calls, calls)
    rec.running = True
    if defer:
        rec.defer()
    # the job notes how many hand-offs went before it
    _one_period(rec, lambda: calls.calls.append(("job", len(calls.calls))))
    before_catch_up = list(calls.calls)
    rec.catch_up()
    return before_catch_up, calls.calls


def test_deferred_records_are_numbered_at_once_and_handed_on_in_the_same_order() -> None:
    immediate_before, immediate = _record(defer=False)
    deferred_before, deferred = _record(defer=True)
    assert deferred_before == []  # nothing reached the sink or the gates while deferred
    assert immediate_before == immediate  # catch_up without defer does nothing
    assert ("job", 5) in immediate  # in its turn: after the fault's hand-off
    assert deferred == immediate
    assert [c[0] for c in immediate] == [
        "frame", "gates", "log", "fault", "gates", "job", "timeline", "gates", "frame", "gates"]


def test_after_catch_up_records_go_at_once_again() -> None:
    calls = Calls()
    rec = Recorder(calls, calls)
    rec.running = True
    rec.defer()
    rec.frame(_frame("BENCH_Wheel"))
    rec.catch_up()
    rec.frame(_frame("BENCH_Clock"))
    assert calls.calls == [("frame", 1, "BENCH_Wheel"), ("gates", 1),
                           ("frame", 2, "BENCH_Clock"), ("gates", 2)]
    rec.catch_up()  # a second catch-up has nothing to do
    assert len(calls.calls) == 4
