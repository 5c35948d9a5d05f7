"""What the OS grants the bench's loop, and only that.

- CPU affinity (every time mode): on a machine with two or more CPUs the loop's
  thread is pinned to the last CPU it may use, and the controller process the
  bench started and the log writer process to the others, so that neither
  preempts a tick and, in LOCKSTEP, bench and controller are never queued on one
  CPU while the other idles (``hil.bench._pin_apart``). In REALTIME and SCALED
  the loop then spins to each deadline instead of sleeping (waking from a sleep
  is where most lateness comes from). The loop's thread gets its CPUs back when
  the run ends.
- mlockall(MCL_CURRENT), REALTIME and SCALED: the pages resident once the plant is
  compiled stay in RAM (no page fault inside a tick). Refused without CAP_IPC_LOCK: reported.
- SCHED_FIFO is deliberately not requested: with a loop that spins, the
  kernel's RT throttling (95 % of each second by default) stalls the task for
  about 50 ms every second, far worse than the normal scheduler.

Every step reports what was granted or refused; the bench logs it.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

_MCL_CURRENT = 1


@dataclass
class CpuPlan:
    """Which CPUs the tick loop gets, and which the other processes get."""

    loop_cpus: set[int]
    other_cpus: set[int]
    granted: dict[str, str] = field(default_factory=dict)

    @property
    def pinned(self) -> bool:
        return self.granted.get("loop_affinity", "").startswith("granted")


def plan_cpus() -> CpuPlan | None:
    """Last allowed CPU for the loop, the rest for the others; None on a single CPU."""
    try:
        allowed = set(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return None
    if len(allowed) < 2:
        return None
    loop = {max(allowed)}
    return CpuPlan(loop_cpus=loop, other_cpus=allowed - loop)


def pin(pid: int, cpus: set[int]) -> str:
    """Pin ``pid`` (0: the calling thread) to ``cpus``; the outcome as a sentence."""
    try:
        os.sched_setaffinity(pid, cpus)
    except (AttributeError, OSError) as exc:
        return f"refused: {exc}"
    return f"granted: CPUs {sorted(cpus)}"


def lock_memory() -> str:
    """mlockall(MCL_CURRENT); the outcome as a sentence."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        rc = libc.mlockall(_MCL_CURRENT)
    except (OSError, AttributeError) as exc:
        return f"unavailable: {exc}"
    if rc != 0:
        return f"refused: {os.strerror(ctypes.get_errno())}"
    return "granted: current pages locked"


def unlock_memory() -> None:
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).munlockall()
