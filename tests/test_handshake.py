"""The IDLE handshake when the bench falls behind its wall-clock schedule (no bus: a
recording stand-in for the executive, so what is sent and read, in which order, shows).

Seen in CI on SocketCAN: a bench that fell behind in IDLE sent the missed periods in a
burst without reading between them; the controller answered each, and its 279 answers
queued at the bench's socket, one more than the socket's default receive buffer holds.
The lost frame was a skipped alive counter at sim time 0, an ``e2e_integrity`` FAIL.
"""

from __future__ import annotations

import logging
from collections import deque
from types import SimpleNamespace

import pytest

from hil.handshake import wait_for_controller

PERIOD_NS = 10_000_000
STALL_NS = 3_000_000_000  # the bench descheduled for 3 s after its STALL_AT-th period
STALL_AT = 10
SEND_NS = 100_000  # what sending a period's frames costs


class Port:
    """The bench's socket: frames queued until the bench reads them."""

    def __init__(self, bench: Bench) -> None:
        self.bench = bench
        self.queue: deque[str] = deque()

    def poll(self, timeout_s: float | None) -> bool:
        if self.queue:
            self.queue.popleft()
            self.bench.commands.got_any = True
            return True
        self.bench.now_ns += round((timeout_s or 0.0) * 1e9)
        return False

    def drain(self) -> None:
        while self.poll(0.0):
            pass


class Bench:
    """What :func:`wait_for_controller` uses of the executive. The bench is descheduled
    for ``stall_ns`` after its ``stall_at``-th period; the controller answers every
    period from the ``answer_from``-th on at once, with one command."""

    def __init__(self, *, stall_at: int, stall_ns: int, answer_from: int) -> None:
        self.stall_at, self.stall_ns, self.answer_from = stall_at, stall_ns, answer_from
        self.now_ns = 0
        self.port = Port(self)
        self.commands = SimpleNamespace(got_any=False)
        self.schedule = SimpleNamespace(control_period_ms=PERIOD_NS // 1_000_000)
        self.cfg = SimpleNamespace(start_timeout_s=60.0)
        self.pacer = None  # not LOCKSTEP: nothing to watch or settle
        self.logged: list[str] = []
        self.sink = SimpleNamespace(
            write_log=lambda _t, _level, _name, text: self.logged.append(text))
        self.idle_ms = 0
        self.idle_periods_held = 0
        self.idle_periods_skipped = 0
        self.stop_requested = False
        self.command_name = "MCU_Command"
        self.counters = SimpleNamespace(frames_tx=0, frames_rx=0)
        self.sent_at: list[int] = []  # when each IDLE period went out
        self.unread_at_send: list[int] = []  # answers waiting unread when it did

    def clock_ns(self) -> int:
        return self.now_ns

    def dut_alive(self) -> bool:
        return True

    def transmit_period(self, state: str) -> None:
        assert state == "IDLE"
        self.sent_at.append(self.now_ns)
        self.unread_at_send.append(len(self.port.queue))
        self.now_ns += SEND_NS
        if len(self.sent_at) == self.stall_at:
            self.now_ns += self.stall_ns
        if len(self.sent_at) >= self.answer_from:
            self.port.queue.append("MCU_Command")


def test_a_bench_that_fell_behind_in_idle_skips_the_missed_periods(
        caplog: pytest.LogCaptureFixture) -> None:
    bench = Bench(stall_at=STALL_AT, stall_ns=STALL_NS, answer_from=STALL_AT + 1)
    with caplog.at_level(logging.INFO, logger="hil.handshake"):
        wait_for_controller(bench)  # type: ignore[arg-type]
    # one period after the stall, answered and read before another was sent (the old
    # loop sent the 300 missed periods back to back, their answers unread)
    assert len(bench.sent_at) == STALL_AT + 1
    assert max(bench.unread_at_send) == 0
    assert bench.sent_at[-1] - bench.sent_at[-2] == STALL_NS + PERIOD_NS
    # the 300 periods the stall covered were skipped, and the run's log says so
    skipped = STALL_NS // PERIOD_NS
    assert bench.idle_periods_skipped == skipped
    assert bench.logged == [f"IDLE handshake: {skipped} periods skipped: the bench fell behind"]
    assert "periods skipped" in caplog.text
    assert bench.idle_ms == len(bench.sent_at) * bench.schedule.control_period_ms


def test_a_bench_on_schedule_skips_nothing_and_keeps_its_period() -> None:
    bench = Bench(stall_at=0, stall_ns=0, answer_from=25)
    wait_for_controller(bench)  # type: ignore[arg-type]
    assert bench.idle_periods_skipped == 0 and bench.logged == []
    assert len(bench.sent_at) == 25
    assert {b - a for a, b in zip(bench.sent_at, bench.sent_at[1:], strict=False)} == {PERIOD_NS}
