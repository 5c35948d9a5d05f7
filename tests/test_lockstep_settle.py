"""The end of the IDLE handshake in LOCKSTEP when the kernel is slow to deliver a datagram.

:meth:`hil.pacers.lockstep.LockstepPacer.settle_handshake` runs after the
controller's first command: it reads the rest of the IDLE answers before the
scenario clock starts. On a loaded machine the kernel may hand a datagram's
delivery to its softirq thread, which waits for a CPU like any task, so the
controller can sleep (look idle) while the bench's newest clock is not yet in its
socket, or while its answer is not yet in the bench's. Seen once in CI
(``test_lockstep_load``): an IDLE echo read at sim time 0, a record the quiet run
did not have. That delay cannot be made on demand, so a stand-in of the bench's
port plays it on a simulated clock: what arrives when, what the bench has looped
back, and a controller that sleeps throughout.
"""

from __future__ import annotations

from types import SimpleNamespace

from hil.dutwatch import Sample
from hil.pacers.lockstep import IDLE_SAMPLES, SLICE_S, UNANSWERED_SAMPLES, LockstepPacer

MS = 1_000_000


class Port:
    """The bench's socket on a simulated clock.

    ``answer_at_ns``: when the controller's answer to the newest clock reaches the bench
    (None: never); ``looped_back_at_ns``: when the bench's own copy of that clock does.
    """

    def __init__(self, answer_at_ns: int | None, looped_back_at_ns: int) -> None:
        self.now_ns = 0
        self.answer_at_ns = answer_at_ns
        self.looped_back_at_ns = looped_back_at_ns
        self.commands = SimpleNamespace(echo_seen=False)
        self.answer_read_at_ns: int | None = None

    def poll(self, timeout_s: float | None) -> bool:
        due = self.answer_at_ns
        end = self.now_ns + round((timeout_s or 0.0) * 1e9)
        if due is not None and self.answer_read_at_ns is None and due <= end:
            self.now_ns = max(self.now_ns, due)
            self.answer_read_at_ns = self.now_ns
            self.commands.echo_seen = True
            return True
        self.now_ns = end
        return False

    def drain(self) -> None:
        while self.poll(0.0):
            pass

    def clock_delivered(self) -> bool:
        return self.now_ns >= self.looped_back_at_ns


class SleepingController:
    """A controller that has read everything it got and sleeps: never busy."""

    def sample(self) -> Sample:
        return Sample(busy=False, cpu_ticks=0, alive=True)


def _settle(port: Port) -> int:
    """Run settle_handshake; the simulated time it returned at (ns)."""
    loop = SimpleNamespace(port=port, commands=port.commands, dut_alive=lambda: True)
    pacer = LockstepPacer(loop, None, None, period_ticks=10, tick_ms=1.0,  # type: ignore[arg-type]
                          timeout_s=1.0, degraded_wait_s=0.01,
                          watch=SleepingController(),  # type: ignore[arg-type]
                          clock_ns=lambda: port.now_ns)
    pacer.settle_handshake()
    return port.now_ns


def test_an_answered_and_delivered_handshake_settles_after_the_idle_looks() -> None:
    port = Port(answer_at_ns=0, looped_back_at_ns=0)
    port.poll(0.0)  # the first answer, read by the handshake itself
    assert port.commands.echo_seen
    assert _settle(port) == round(IDLE_SAMPLES * SLICE_S * 1e9)


def test_an_answer_held_by_the_kernel_is_read_before_the_scenario_starts() -> None:
    # the controller has answered the newest clock and sleeps; its answer reaches the
    # bench 120 ms later, four times the idle looks that used to end the wait
    held_ns = 120 * MS
    assert held_ns > IDLE_SAMPLES * SLICE_S * 1e9
    port = Port(answer_at_ns=held_ns, looped_back_at_ns=0)
    end_ns = _settle(port)
    assert port.answer_read_at_ns == held_ns
    assert end_ns >= held_ns + round(IDLE_SAMPLES * SLICE_S * 1e9)


def test_a_clock_not_yet_delivered_keeps_the_bench_waiting() -> None:
    # the newest clock reaches the controller (and the bench's loop-back) 200 ms late;
    # the controller answers 5 ms later
    port = Port(answer_at_ns=205 * MS, looped_back_at_ns=200 * MS)
    port.commands.echo_seen = False
    _settle(port)
    assert port.answer_read_at_ns == 205 * MS


def test_a_newest_clock_that_is_never_answered_ends_the_wait_in_bounded_time() -> None:
    port = Port(answer_at_ns=None, looped_back_at_ns=0)
    end_ns = _settle(port)
    assert port.answer_read_at_ns is None
    assert end_ns == round(UNANSWERED_SAMPLES * SLICE_S * 1e9)


def test_a_lost_loop_back_copy_ends_the_wait_in_bounded_time() -> None:
    # the bench's own copy of its newest clock never comes back (lost at its socket): the
    # controller answered and sleeps; the wait ends after the unanswered looks, not never
    port = Port(answer_at_ns=0, looped_back_at_ns=10**18)
    port.poll(0.0)
    assert port.commands.echo_seen and not port.clock_delivered()
    assert _settle(port) == round(UNANSWERED_SAMPLES * SLICE_S * 1e9)
