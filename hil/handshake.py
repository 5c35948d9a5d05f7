"""The IDLE handshake: clock and sensors every period until the controller's first command.

:func:`wait_for_controller` runs before the scenario clock starts (RunState IDLE):
the bench sends each period's frames on the wall clock and waits for the first
command; a controller that exits, a Ctrl-C or the start timeout end it with a
:class:`~hil.errors.ControllerError`.

In LOCKSTEP with a controller the bench started (one it can watch), the next
IDLE period is held while the controller is busy (a thread runnable, or
stopped): the frames of a controller that cannot read would pile up in its
socket until the kernel dropped some, and a controller that then sees a
sensor frame's counter repeat (16 frames lost) or a gap latches a sensor fault
that lasts 0.5 s into the scenario: the run would depend on how busy the
machine was during the handshake. Held periods are simply not sent, so the
frames it gets are contiguous, counters included; in IDLE a clock-slaved
controller counts clocks, not wall time, so nothing times out meanwhile.

A bench that falls behind its IDLE schedule (descheduled, or its period cost more
than a period) does not catch up: the missed periods are skipped, not sent in a burst.
IDLE has no sim time to keep, and a burst of clocks answered by a quick controller
is a burst of commands the bench does not read meanwhile: seen in CI on SocketCAN,
279 commands and statuses queued at the bench's socket, one more than its default
receive buffer holds, the lost one a skipped alive counter at sim time 0. What has
arrived is read before every period's frames are sent.

Before its first frame the garbage collector runs once and what survives is
frozen, so the run's own collections take microseconds.
"""

from __future__ import annotations

import gc
import logging
from typing import TYPE_CHECKING

from hil.errors import ControllerError
from hil.pacers.lockstep import LockstepPacer

if TYPE_CHECKING:
    from hil.executive import Executive

log = logging.getLogger(__name__)


def wait_for_controller(exe: Executive) -> None:
    """IDLE phase: clock + sensors every period until the first command arrives."""
    # the full collection (90-200 ms with JAX loaded, on this machine) before the first
    # frame, and what survives it frozen, so the one in run() takes microseconds: a
    # controller without a clock frame times its sensors on its own and would see a
    # gap between IDLE and RUNNING as a sensor loss
    gc.collect()
    gc.freeze()
    try:
        _idle_until_answered(exe)
    except BaseException:
        gc.unfreeze()
        raise


def _idle_until_answered(exe: Executive) -> None:
    period_ns = exe.schedule.control_period_ms * 1_000_000
    start = exe.clock_ns()
    due = start
    pacer = exe.pacer
    watch = pacer.watch if isinstance(pacer, LockstepPacer) else None
    while True:
        exe.port.drain()  # the answers to the periods sent so far, before any more
        if exe.commands.got_any:
            _answered(exe, pacer)
            return
        if watch is None or not watch.sample().busy:
            exe.transmit_period("IDLE")
            exe.idle_ms += exe.schedule.control_period_ms
        else:
            exe.idle_periods_held += 1
        due += period_ns
        behind = exe.clock_ns() - due
        if behind >= 0:  # the next period is due already: skip what was missed, no burst
            missed = behind // period_ns + 1
            exe.idle_periods_skipped += missed
            due += missed * period_ns
        while True:
            now = exe.clock_ns()
            if exe.commands.got_any:
                _answered(exe, pacer)
                return
            if now >= due:
                break
            exe.port.poll(max(0.0, (due - now) / 1e9))
        if exe.stop_requested:
            raise ControllerError("interrupted while waiting for the controller")
        if not exe.dut_alive():
            raise ControllerError(f"the controller exited before its first {exe.command_name}")
        if (exe.clock_ns() - start) / 1e9 > exe.cfg.start_timeout_s:
            raise ControllerError(
                f"no {exe.command_name} from the controller within "
                f"{exe.cfg.start_timeout_s:.0f} s "
                f"(sent {exe.counters.frames_tx} frames, received "
                f"{exe.counters.frames_rx}"
                + (f"; {exe.idle_periods_held} IDLE periods held while it was busy: it never "
                   "waited for a frame" if exe.idle_periods_held else "")
                + "); is it on the same bus and channel?")


def _answered(exe: Executive, pacer: object) -> None:
    """The first command is in: let the controller settle, and say what IDLE left out."""
    if isinstance(pacer, LockstepPacer):
        pacer.settle_handshake()
    notes = []
    if exe.idle_periods_held:
        notes.append(f"{exe.idle_periods_held} periods held while the controller was busy")
    if exe.idle_periods_skipped:
        notes.append(f"{exe.idle_periods_skipped} periods skipped: the bench fell behind")
    if notes:
        text = "IDLE handshake: " + "; ".join(notes)
        log.info("%s", text)
        exe.sink.write_log(0.0, logging.INFO, __name__, text)
