"""The :class:`Gate` base class (results: :mod:`hil.gates.results`; ICD: :mod:`hil.gates.icd`).

A gate is a small state machine fed the records of one run in ``seq`` order
(:mod:`hil.records`): ``on_frame`` for the frames it subscribed to,
``on_period`` for every 10 ms plant record, ``close`` once with the
:class:`~hil.records.RunEnd`. It depends on nothing else (no wall clock, no
globals), so the live evaluation inside the bench and the offline one of
``hil check`` give the same verdict and the same figures.

Verdict of a gate (gates.md): FAIL when a violation was found that no bench
fault excuses; otherwise INCONCLUSIVE when a violation was found while the
bench itself was unhealthy (see :meth:`Gate.violate`); otherwise PASS when the
condition the gate watches arose, NOT_EXERCISED when it never did. A
violation is decided only from records already seen, and a FAIL is never
revised, so a gate that shows FAIL live ends FAIL.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

from hil.gates.results import MAX_LISTED, GateResult, Verdict
from hil.jsonvalues import json_clean
from hil.records import FaultRecord, FrameRecord, PeriodRecord, RunEnd, TimelineRecord

if TYPE_CHECKING:
    from hil.gates.context import RunContext
    from hil.profiles import Profile


class Gate:
    """Base class of every gate.

    Subclasses set ``name``, ``defaults`` (threshold name -> default value,
    units in the names), ``frames`` (the ``(direction, role)`` pairs whose
    records they want; roles are :mod:`hil.icdmap`'s: ``"command"``, ``"status"``,
    ``"clock"``, ``"sensors"``, ``"supervised"``, ``"periodic"``, resolved to frame IDs
    through the run's binding) and ``excuse_window_s`` (how far before a
    violation a bench fault excuses it; None: never, because no bench fault
    can produce that violation). They implement ``on_frame``/``on_period`` (and ``on_fault`` for the
    fault injections' starts and ends),
    optionally ``close``, and ``figures``.
    """

    name: ClassVar[str] = ""
    defaults: ClassVar[dict[str, float]] = {
    }
    frames: ClassVar[tuple[tuple[str, str], ...]] = ()
    all_frames: ClassVar[bool] = False
    excuse_window_s: ClassVar[float | None] = None
    # the bound sensor quantities (hil.binding) whose use by the controller the gate judges:
    # a violation while a fault injection falsifies one of them is excused (faults.md)
    inputs: ClassVar[tuple[str, ...]] = ()
    positive: ClassVar[frozenset[str]] = frozenset()
    non_negative: ClassVar[frozenset[str]] = frozenset()

    def __init__(self, ctx: RunContext, thresholds: Mapping[str, float], required: bool) -> None:
        self.ctx = ctx
        self.icd = ctx.icd
        self.th: dict[str, float] = {k: float(v) for k, v in thresholds.items()}
        self.required = required
        self.exercised = False
        self.violations: list[dict[str, Any]] = []
        self.excused: list[dict[str, Any]] = []
        self.violation_count = 0
        self.excused_count = 0

    # -------------------------------------------------------------- feeding
    def on_frame(self, rec: FrameRecord) -> None:  # pragma: no cover - overridden
        pass

    def on_period(self, rec: PeriodRecord) -> None:  # pragma: no cover - overridden
        pass

    def on_fault(self, rec: FaultRecord) -> None:  # pragma: no cover - overridden
        """The start or end of a fault injection (:mod:`hil.inject`)."""

    def on_timeline(self, rec: TimelineRecord) -> None:  # pragma: no cover - overridden
        """An event of the rider's timeline (:mod:`hil.timeline`), as applied."""

    def close(self, end: RunEnd) -> None:
        """Decide what is still open when the run ends (default: nothing)."""

    def figures(self) -> dict[str, Any]:  # pragma: no cover - overridden
        return {}

    # ------------------------------------------------------------- deciding
    def exercise(self, seq: int, sim_time_s: float, detail: dict[str, Any] | None = None) -> None:
        """The watched condition arose (first call emits an event)."""
        if self.exercised:
            return
        self.exercised = True
        if not self.violations and not self.excused:
            self.ctx.emit(seq, sim_time_s, self.name, Verdict.PASS,
                          {"event": "exercised", **(detail or {})})

    def violate(self, seq: int, sim_time_s: float, detail: dict[str, Any],
                window_s: float | None = None) -> bool:
        """Record a violation at ``sim_time_s``; returns True when it counts as a FAIL.

        It is excused (INCONCLUSIVE instead) when a bench fault (see
        :meth:`RunContext.bench_fault_in`) overlaps ``[t - window, t]``, where
        the window is ``window_s`` or the class's ``excuse_window_s``, or when a fault
        injection falsifies one of the gate's ``inputs`` at ``t`` (its span and 0.5 s
        after: :meth:`RunContext.falsified`; the fault gates judge that stretch).
        """
        self.exercised = True
        window = self.excuse_window_s if window_s is None else window_s
        fault = None
        if window is not None:
            fault = self.ctx.bench_fault_in(sim_time_s - window, sim_time_s)
        entry = {"sim_time_s": sim_time_s, **detail}
        falsified = self.ctx.falsified(self.inputs, sim_time_s) if self.inputs else None
        if fault is not None or falsified is not None:
            if fault is not None:
                entry["bench_fault"] = fault
            else:
                entry["falsified_by"] = falsified
            self.excused_count += 1
            if len(self.excused) < MAX_LISTED:
                self.excused.append(entry)
            if self.excused_count == 1 and not self.violations:
                self.ctx.emit(seq, sim_time_s, self.name, Verdict.INCONCLUSIVE, entry)
            return False
        self.violation_count += 1
        if len(self.violations) < MAX_LISTED:
            self.violations.append(entry)
        if self.violation_count == 1:
            self.ctx.emit(seq, sim_time_s, self.name, Verdict.FAIL, entry)
        return True

    def undecidable(self, seq: int, sim_time_s: float, detail: dict[str, Any]) -> None:
        """The run could not decide the requirement here (INCONCLUSIVE unless something FAILs)."""
        self.exercised = True
        entry = {"sim_time_s": sim_time_s, **detail}
        self.excused_count += 1
        if len(self.excused) < MAX_LISTED:
            self.excused.append(entry)
        if self.excused_count == 1 and not self.violations:
            self.ctx.emit(seq, sim_time_s, self.name, Verdict.INCONCLUSIVE, entry)

    @classmethod
    def profile_defaults(cls, profile: Profile) -> dict[str, float]:
        """Defaults the run's market profile sets (legal.md: the cutoff speed and the legal
        thresholds), over ``defaults`` and under the scenario's own values."""
        return {}

    @classmethod
    def check_thresholds(cls, thresholds: Mapping[str, float]) -> str | None:
        """A problem with these threshold values (None when they are fine)."""
        for key, value in thresholds.items():
            if not math.isfinite(value):
                return f"{key} = {value} is not a finite number"
            if key in cls.positive and value <= 0.0:
                return f"{key} = {value} must be > 0"
            if key in cls.non_negative and value < 0.0:
                return f"{key} = {value} must be >= 0"
        return None

    @property
    def failed(self) -> bool:
        return self.violation_count > 0

    def live_verdict(self) -> Verdict:
        if self.violation_count:
            return Verdict.FAIL
        if self.excused_count:
            return Verdict.INCONCLUSIVE
        return Verdict.PASS if self.exercised else Verdict.PENDING

    def final_verdict(self) -> Verdict:
        if self.violation_count:
            return Verdict.FAIL
        if self.excused_count:
            return Verdict.INCONCLUSIVE
        return Verdict.PASS if self.exercised else Verdict.NOT_EXERCISED

    def result(self) -> GateResult:
        verdict = self.final_verdict()
        failure: dict[str, Any] | None = None
        if verdict is Verdict.FAIL:
            failure = dict(self.violations[0])
        elif verdict is Verdict.INCONCLUSIVE:
            failure = dict(self.excused[0])
        figures = self.figures()
        figures["violations"] = self.violation_count
        figures["excused_violations"] = self.excused_count
        return GateResult(name=self.name, verdict=verdict, required=self.required,
                          figures=json_clean(figures), thresholds=dict(self.th),
                          failure=json_clean(failure))
