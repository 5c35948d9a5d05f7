"""Timed sensor drop-outs: which bench frames a scenario withholds, and when.

A drop-out suppresses ``message`` for ``from_s <= t < to_s`` of sim time; the
bench decides at each period's start, when it transmits, and the period's
record lists what was withheld (``PeriodRecord.suppressed``).
"""

from __future__ import annotations

from hil.records import Injection


class DropoutPlan:
    """The scenario's ``[[dropout]]`` windows."""

    def __init__(self, injections: tuple[Injection, ...]) -> None:
        self.injections = injections

    def suppressed(self, message: str, t_s: float) -> bool:
        return any(i.message == message and i.from_s <= t_s < i.to_s for i in self.injections)

    def active(self, t_s: float) -> tuple[str, ...]:
        """Every message withheld at ``t_s``, sorted."""
        return tuple(sorted({i.message for i in self.injections if i.from_s <= t_s < i.to_s}))
