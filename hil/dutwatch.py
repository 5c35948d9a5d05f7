"""Is the controller working on it, or has it had its chance? Read from ``/proc``, not a stopwatch.

In LOCKSTEP the bench waits for the answer to each clock. How long an answer
takes in wall time depends on how busy the machine is, so a wall-clock timeout
would let the machine's load decide a verdict. The kernel knows better: a
process that has work to do (a frame in its socket, a step half done) is
*runnable* (state ``R``, or ``D`` in uninterruptible I/O) until it has done it,
however long the scheduler keeps it waiting (and a stopped one, ``T``, has not
had its chance either); one that has read everything and
chose not to answer sleeps (``S``) and uses no CPU.

:class:`ControllerWatch` samples the controller's process group (the process
the bench started and its descendants, every thread) from
``/proc/<pid>/task/<tid>/stat``: whether any thread is runnable and the CPU
time all of them used (utime + stime, in clock ticks). The LOCKSTEP pacer
keeps waiting while the controller is busy, and judges a clock *skipped* (in
sim time, by the gates) once the controller has stayed idle over several
samples. A controller that stays busy for ``cpu_limit_s`` of its own CPU time
without answering is judged too (it had its chance, whatever the load).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

CLOCK_TICKS_PER_S = os.sysconf("SC_CLK_TCK")
# states of a thread that has not had its chance: running or runnable, uninterruptible
# (disk, page fault), stopped (SIGSTOP, a debugger): only S (and idle kernel states) is idle
BUSY_STATES = frozenset("RDTt")
BUSY_REFRESH = 100  # ControllerWatch.busy() calls between two looks at the process tree


@dataclass(frozen=True, slots=True)
class Sample:
    busy: bool  # some thread is runnable (or in uninterruptible sleep)
    cpu_ticks: int  # utime + stime over every thread of every process, clock ticks
    alive: bool  # the top process still exists


def _stat_fields(text: str) -> list[str]:
    """The fields after ``comm`` (which may hold spaces and parentheses): state is [0]."""
    return text[text.rindex(")") + 2:].split()


class ControllerWatch:
    """Samples the process tree under ``pid`` (see the module docstring)."""

    def __init__(self, pid: int, proc: str = "/proc") -> None:
        self.pid = pid
        self.proc = proc
        self._stat_fds: list[int] = []  # busy(): each thread's stat, kept open
        self._busy_calls = 0

    def busy(self) -> bool:
        """Whether some thread of the tree is runnable, cheaply: one ``pread`` per thread.

        The threads' ``stat`` files stay open (procfs makes each read afresh); the
        tree is looked up again every ``BUSY_REFRESH`` calls and when a thread ended,
        so a thread or process that joined it is seen within ``BUSY_REFRESH`` calls.
        For the once-a-period question "has the controller gone back to sleep" (its
        tree does not change once it runs); :meth:`sample` looks the whole tree up
        every time.
        """
        self._busy_calls += 1
        if not self._stat_fds or self._busy_calls % BUSY_REFRESH == 0:
            self._reopen()
        for fd in self._stat_fds:
            try:
                if _stat_fields(os.pread(fd, 1024, 0).decode())[0] in BUSY_STATES:
                    return True
            except (OSError, ValueError):
                self._reopen()  # a thread ended: the next call sees the tree as it is now
                return self.sample().busy
        return False

    def close(self) -> None:
        for fd in self._stat_fds:
            os.close(fd)
        self._stat_fds = []

    def _reopen(self) -> None:
        self.close()
        for path in self._thread_files("stat"):
            try:
                self._stat_fds.append(os.open(path, os.O_RDONLY))
            except OSError:
                continue

    def _pids(self) -> list[int]:
        """``pid`` and its descendants (through ``task/*/children``)."""
        out, todo = [], [self.pid]
        while todo:
            p = todo.pop()
            out.append(p)
            try:
                tids = os.listdir(f"{self.proc}/{p}/task")
            except OSError:
                continue
            for tid in tids:
                try:
                    with open(f"{self.proc}/{p}/task/{tid}/children") as f:
                        todo.extend(int(c) for c in f.read().split())
                except OSError:
                    continue
        return out

    def _thread_files(self, name: str) -> list[str]:
        """``/proc/<pid>/task/<tid>/<name>`` of every thread of the tree."""
        paths: list[str] = []
        for p in self._pids():
            try:
                tids = os.listdir(f"{self.proc}/{p}/task")
            except OSError:
                continue
            paths.extend(f"{self.proc}/{p}/task/{tid}/{name}" for tid in tids)
        return paths

    def sample(self) -> Sample:
        busy = False
        cpu = 0
        alive = os.path.exists(f"{self.proc}/{self.pid}/stat")
        for path in self._thread_files("stat"):
            try:
                with open(path) as f:
                    fields = _stat_fields(f.read())
            except (OSError, ValueError):
                continue  # the thread ended meanwhile
            # fields[0] is state (stat field 3); utime, stime are stat fields 14, 15
            if fields[0] in BUSY_STATES:
                busy = True
            cpu += int(fields[11]) + int(fields[12])
        return Sample(busy=busy, cpu_ticks=cpu, alive=alive)

    def run_queue_wait_ns(self) -> int:
        """Time every thread of the tree has spent runnable but waiting for a CPU, so far.

        The second field of ``/proc/<pid>/task/<tid>/schedstat`` (ns). Threads that
        ended take their share with them, so compare successive readings only
        while the thread set is stable (a controller's is).
        """
        total = 0
        for path in self._thread_files("schedstat"):
            try:
                with open(path) as f:
                    total += int(f.read().split()[1])
            except (OSError, ValueError, IndexError):
                continue
        return total
