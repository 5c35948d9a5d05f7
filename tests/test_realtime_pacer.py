"""The REALTIME pacer's stepping when the bench has fallen behind (no bus, no plant: a
recording stepper and the loop's reference, so the order of what it does is visible).

A bench that reads commands late may read, in one drain, the late command of the period
whose record is about to close and the next period's command already. The plant must not
be stepped into the next period before that record is closed (its rows are the record's,
and its sim time the record's stamp: seen as records stamped 5.059 s under load); the
early command is kept and takes effect at its own tick.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from hil.pacers.base import PlantInputs
from hil.pacers.realtime import RealtimePacer

TICKS = 10


class Stepper:
    """Rows of (tick, iq); records the reference of every tick it was asked to step."""

    def __init__(self) -> None:
        self.index: dict[str, int] = {}
        self.next_tick = 0
        self.iq_by_tick: dict[int, float] = {}

    def advance(self, iq_request_a: np.ndarray, n: int, *_: float, commit: bool = True,
                **__: float) -> np.ndarray:
        rows = np.array([[self.next_tick + j, iq_request_a[j]] for j in range(n)])
        if commit:
            for j in range(n):
                self.iq_by_tick[self.next_tick + j] = float(iq_request_a[j])
            self.next_tick += n
        return rows

    def commit(self) -> None:  # pragma: no cover - not speculated in these tests
        raise AssertionError("no speculation here")

    def period(self, *_: Any, **__: Any) -> np.ndarray:  # pragma: no cover - LOCKSTEP's
        raise AssertionError


class Loop:
    """The services catch_up uses: the sim clock and the reference."""

    def __init__(self) -> None:
        self.sim_ms = 0
        self.iq_a = 0.0

    def reference(self) -> tuple[float, bool]:
        return self.iq_a, False

    def command(self, iq_a: float) -> Callable[[], None]:
        def apply() -> None:
            self.iq_a = iq_a
        return apply


def _pacer() -> tuple[RealtimePacer, Stepper, Loop]:
    loop, stepper = Loop(), Stepper()
    pacer = RealtimePacer(loop, stepper, PlantInputs(298.15, 0.0, 5.0),  # type: ignore[arg-type]
                          period_ticks=TICKS, tick_s=0.001, spin_ns=0, row_width=2,
                          clock_ns=lambda: 0)
    return pacer, stepper, loop


def test_a_command_of_the_next_period_waits_for_the_record_of_this_one() -> None:
    pacer, stepper, loop = _pacer()
    pacer.catch_up(TICKS - 1)  # the ticks that have ended before the frames are due
    pacer.on_command(TICKS - 1, loop.command(5.0))  # this period's command, read late
    pacer.on_command(2 * TICKS - 1, loop.command(7.0))  # the next period's, in the same drain
    pacer.catch_up(TICKS)
    # the record about to close holds ticks 0..9 and is stamped 10 ms
    assert pacer.done == TICKS and loop.sim_ms == TICKS
    assert [int(t) for t in pacer._rows[:, 0]] == list(range(TICKS))
    assert loop.iq_a == 5.0  # the early command is not the reference yet
    pacer.limit = 2 * TICKS  # the record is closed
    pacer.catch_up(2 * TICKS)
    assert stepper.iq_by_tick == {**dict.fromkeys(range(9), 0.0),
                                  **dict.fromkeys(range(9, 19), 5.0), 19: 7.0}
    assert pacer._commands_late == 0


def test_a_command_within_the_open_period_steps_the_plant_up_to_its_tick() -> None:
    pacer, stepper, loop = _pacer()
    pacer.on_command(4, loop.command(3.0))
    assert pacer.done == 4 and loop.iq_a == 3.0
    pacer.on_command(2, loop.command(6.0))  # read after tick 3 was stepped: late
    assert pacer._commands_late == 1
    pacer.catch_up(TICKS)
    assert stepper.iq_by_tick == {0: 0.0, 1: 0.0, 2: 0.0, 3: 0.0,
                                  **dict.fromkeys(range(4, 10), 6.0)}
