"""Whether a CPU of this machine would sit idle right now: the kernel's count of runnable tasks.

A LOCKSTEP bench waiting for the controller's answer can block (``select``) or spin
(poll without sleeping). Blocking lets the CPU halt, and on a virtual machine waking
a halted CPU is dear: in a profile of a run in which the bench blocked, the
controller's ``sendto`` of a frame cost 97 us a call, while the bench's own sends, to a
controller that mostly polls for them, cost 13 us on average (the 2-vCPU Firecracker VM,
2026-12-22), and the bench itself wakes later. Spinning is free only when no other task
waits for a CPU, so the bench spins only then (:class:`SpareCpu`) and blocks otherwise.
The count is a snapshot, so a loaded machine still sees a few spins, each at most
``hil.pacers.lockstep.SPIN_S``: of the 6000 periods of ``reference_cycle``, 641 were
waited for spinning with CPU hogs on both cores, about 3400 on the quiet machine.

``/proc/loadavg``'s fourth field is ``running/total``: ``running`` is the number of
tasks runnable at this instant on the whole machine, the reader included. While it
is at most the number of CPUs this process may use, every runnable task has a CPU. The
executive makes its probe after the bench pinned its loop to one CPU (``hil.rtsetup``), so
on a machine of several CPUs the count is then 1 and the bench spins only while it is the
only runnable task (measured 2026-12-25, pinned, with that count or the machine's two: no
difference in LOCKSTEP's speed that showed through the noise).
"""

from __future__ import annotations

import logging
import os

log = logging.getLogger(__name__)

LOADAVG = "/proc/loadavg"


class SpareCpu:
    """``probe()``: True while no runnable task waits for a CPU (see the module docstring).

    One ``pread`` of an open ``/proc/loadavg`` a call (2.7 us measured). Where the file
    cannot be read the answer is always False: the bench then blocks, as it always did.
    """

    def __init__(self, path: str = LOADAVG, cpus: int | None = None) -> None:
        self.cpus = cpus if cpus is not None else len(os.sched_getaffinity(0))
        self._fd: int | None = None
        try:
            self._fd = os.open(path, os.O_RDONLY)
            self._running()
        except (OSError, ValueError, IndexError) as exc:
            log.info("no spinning while waiting for the controller: %s: %s", path, exc)
            self.close()

    def _running(self) -> int:
        assert self._fd is not None
        return int(os.pread(self._fd, 256, 0).split()[3].split(b"/")[0])

    def probe(self) -> bool:
        if self._fd is None:
            return False
        try:
            return self._running() <= self.cpus
        except (OSError, ValueError, IndexError):
            return False

    def close(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)
