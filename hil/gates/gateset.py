"""``GateSet``: every gate of the registry, fed one run's records, and the run's verdict."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from hil.errors import ConfigError, HilError
from hil.gates.base import Gate
from hil.gates.context import RunContext
from hil.gates.registry import GATE_NAMES, gate_class
from hil.gates.results import GateEvent, GateResult, RunVerdict, Verdict
from hil.profiles import profile
from hil.records import (
    FaultRecord,
    FrameRecord,
    PeriodRecord,
    RunEnd,
    RunInfo,
    RunRecord,
    TimelineRecord,
)

BENCH_GATE = "bench_health"


def run_verdict(results: Mapping[str, GateResult]) -> Verdict:
    """gates.md: FAIL if any gate FAILs; otherwise INCONCLUSIVE if a required gate is
    NOT_EXERCISED or INCONCLUSIVE, or ``bench_health`` did not pass; otherwise PASS.

    ``bench_health`` is the bench's own gate, not the controller's: "a controller
    gate is never marked FAIL because of a bench fault". So a ``bench_health``
    FAIL alone makes the run INCONCLUSIVE (the bench could not vouch for the
    run), never FAIL; only the controller's and the plant's gates can fail it.
    Gates that are not required and were not exercised (or were
    inconclusive) do not change the verdict.
    """
    if any(r.verdict is Verdict.FAIL for name, r in results.items() if name != BENCH_GATE):
        return Verdict.FAIL
    if any(r.required and r.verdict in (Verdict.NOT_EXERCISED, Verdict.INCONCLUSIVE)
           for r in results.values()):
        return Verdict.INCONCLUSIVE
    bench = results.get(BENCH_GATE)
    if bench is None or bench.verdict is not Verdict.PASS:
        return Verdict.INCONCLUSIVE
    return Verdict.PASS


def resolve_thresholds(info: RunInfo) -> dict[str, dict[str, float]]:
    """Defaults merged with the scenario's overrides; ConfigError naming any bad name or value."""
    for g in info.required_gates:
        if g not in GATE_NAMES:
            raise ConfigError(f"required gate {g!r} is unknown; valid gates: "
                              f"{', '.join(GATE_NAMES)}")
    for g in info.thresholds:
        if g not in GATE_NAMES:
            raise ConfigError(f"thresholds given for unknown gate {g!r}; valid gates: "
                              f"{', '.join(GATE_NAMES)}")
    merged: dict[str, dict[str, float]] = {}
    market = profile(str((info.hmi or {}).get("profile", "EU")))
    for name in GATE_NAMES:
        cls = gate_class(name)
        th = dict(cls.defaults)
        th.update(cls.profile_defaults(market))
        for key, value in info.thresholds.get(name, {}).items():
            if key not in cls.defaults:
                raise ConfigError(f"gate {name!r} has no threshold {key!r}; valid: "
                                  f"{', '.join(cls.defaults) or '(none)'}")
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"threshold {name}.{key} must be a number, got {value!r}")
            th[key] = float(value)
        problem = cls.check_thresholds(th)
        if problem is not None:
            raise ConfigError(f"threshold of gate {name!r}: {problem}")
        merged[name] = th
    return merged


class GateSet:
    """One instance of every registered gate for one run.

    Feed it the run's records in ``seq`` order with :meth:`on_record`
    (``RunInfo`` was given to the constructor; ``RunEnd`` goes to
    :meth:`finish`). Records are routed by direction and frame ID (the IDs of
    the roles each gate subscribed to, from the run's binding) to the gates,
    so a call costs a few microseconds.
    """

    def __init__(self, info: RunInfo) -> None:
        self.info = info
        self.thresholds = resolve_thresholds(info)
        self.ctx = RunContext(info)
        required = set(info.required_gates)
        self.gates: dict[str, Gate] = {
            name: gate_class(name)(self.ctx, self.thresholds[name], name in required)
            for name in GATE_NAMES}
        self._routes: dict[tuple[str, int, bool], list[Callable[[FrameRecord], None]]] = {}
        self._all_frames: list[Callable[[FrameRecord], None]] = []
        self._periods: list[Callable[[PeriodRecord], None]] = []
        self._faults: list[Callable[[FaultRecord], None]] = []
        self._timeline: list[Callable[[TimelineRecord], None]] = []
        for gate in self.gates.values():
            for direction, role in gate.frames:
                for m in self.ctx.icd.messages(role):
                    self._routes.setdefault((direction, m.frame_id, m.extended), []).append(
                        gate.on_frame)
            if gate.all_frames:
                self._all_frames.append(gate.on_frame)
            if type(gate).on_period is not Gate.on_period:
                self._periods.append(gate.on_period)
            if type(gate).on_fault is not Gate.on_fault:
                self._faults.append(gate.on_fault)
            if type(gate).on_timeline is not Gate.on_timeline:
                self._timeline.append(gate.on_timeline)
        self._last_seq = -math.inf
        self._finished: RunVerdict | None = None

    def on_record(self, rec: RunRecord) -> list[GateEvent]:
        """Feed one record; returns the gate events it caused (usually none)."""
        if self._finished is not None:
            raise HilError(f"record seq {rec.seq} fed after the run was finished")
        if rec.seq <= self._last_seq:
            raise HilError(f"record seq {rec.seq} after seq {self._last_seq}: the gates must "
                           "be fed in seq order")
        self._last_seq = rec.seq
        if isinstance(rec, PeriodRecord):
            self.ctx.before_period(rec)
            for on_period in self._periods:
                on_period(rec)
        elif isinstance(rec, FrameRecord):
            for on_frame in self._routes.get(
                    (rec.direction, rec.arbitration_id, rec.is_extended_id), ()):
                on_frame(rec)
            for on_frame in self._all_frames:
                on_frame(rec)
            self.ctx.after_frame(rec)
        elif isinstance(rec, FaultRecord):
            self.ctx.on_fault(rec)
            for on_fault in self._faults:
                on_fault(rec)
        elif isinstance(rec, TimelineRecord):
            self.ctx.on_timeline(rec)
            for on_timeline in self._timeline:
                on_timeline(rec)
        else:
            raise HilError(f"not a run record: {type(rec).__name__}")
        return self.drain_events()

    def drain_events(self) -> list[GateEvent]:
        """Events not yet returned (``finish`` leaves the end-of-run ones here)."""
        if not self.ctx.events:
            return []
        events, self.ctx.events = self.ctx.events, []
        return events

    def live(self) -> dict[str, Verdict]:
        """Each gate's state so far: PENDING, PASS (so far), INCONCLUSIVE (so far) or FAIL."""
        if self._finished is not None:
            return {n: r.verdict for n, r in self._finished.gates.items()}
        return {name: gate.live_verdict() for name, gate in self.gates.items()}

    @property
    def failed(self) -> bool:
        """True once any gate has FAILed (for ``--stop-on-fail``); never reverts."""
        return any(g.violation_count for g in self.gates.values())

    def finish(self, end: RunEnd) -> RunVerdict:
        """Close every gate with the run's end record and return the run's verdict."""
        if self._finished is not None:
            return self._finished
        for gate in self.gates.values():
            gate.close(end)
        results = {name: gate.result() for name, gate in self.gates.items()}
        self._finished = RunVerdict(verdict=run_verdict(results), gates=results)
        return self._finished

    def status(self) -> dict[str, str]:
        """``live()`` as plain strings (for ``write_gate_status``)."""
        return {k: str(v) for k, v in self.live().items()}


def evaluate(info: RunInfo, records: Any, end: RunEnd) -> RunVerdict:
    """Offline evaluation: a fresh GateSet fed ``records`` (seq order), then ``end``."""
    gs = GateSet(info)
    for rec in records:
        gs.on_record(rec)
    return gs.finish(end)
