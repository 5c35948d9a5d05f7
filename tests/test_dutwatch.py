"""ControllerWatch reads real processes: idle, spinning, a spinning grandchild, gone."""

from __future__ import annotations

import subprocess
import sys
import time

from hil.dutwatch import BUSY_REFRESH, ControllerWatch

SPIN = "import time\nt = time.time()\nwhile time.time() - t < 30: pass\n"


def _start(code: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-c", code], start_new_session=True)


def _settle(watch: ControllerWatch, want_busy: bool, within_s: float = 10.0,
            looks: int = 5) -> bool:
    """``busy`` is ``want_busy`` for ``looks`` looks in a row, 20 ms apart (a starting
    python blocks now and then, e.g. reading its modules: one idle look is not idle)."""
    end = time.monotonic() + within_s
    streak = 0
    while time.monotonic() < end:
        streak = streak + 1 if watch.sample().busy is want_busy else 0
        if streak >= looks:
            return True
        time.sleep(0.02)
    return False


def test_a_sleeping_process_is_idle_and_uses_no_cpu():
    p = _start("import time\ntime.sleep(30)\n")
    try:
        w = ControllerWatch(p.pid)
        assert _settle(w, want_busy=False)
        a = w.sample()
        time.sleep(0.3)
        b = w.sample()
        assert a.alive and b.alive
        assert not b.busy
        assert b.cpu_ticks == a.cpu_ticks
    finally:
        p.kill()
        p.wait()


def test_a_spinning_process_is_busy_and_its_cpu_time_grows():
    p = _start(SPIN)
    try:
        w = ControllerWatch(p.pid)
        assert _settle(w, want_busy=True)
        a = w.sample()
        time.sleep(0.5)
        b = w.sample()
        assert b.cpu_ticks > a.cpu_ticks
    finally:
        p.kill()
        p.wait()


def test_a_wrapper_is_busy_when_its_child_spins():
    # a shell that waits for a spinning python: the shell sleeps, its child works
    p = subprocess.Popen(["/bin/sh", "-c", f"{sys.executable} -c '{SPIN}'; true"],
                         start_new_session=True)
    try:
        w = ControllerWatch(p.pid)
        end = time.monotonic() + 10
        while len(w._pids()) < 2 and time.monotonic() < end:
            time.sleep(0.02)
        assert len(w._pids()) >= 2  # the shell and the python it started
        time.sleep(0.5)  # the shell now sleeps in wait(): only its child can be busy
        assert all(w.sample().busy for _ in range(5))
        with open(f"/proc/{p.pid}/stat") as f:
            assert f.read().rsplit(")", 1)[1].split()[0] == "S"
    finally:
        subprocess.run(["pkill", "-KILL", "-s", str(p.pid)], check=False)
        p.wait()


def test_a_process_that_ended_is_not_alive():
    p = _start("pass")
    p.wait()
    s = ControllerWatch(p.pid).sample()
    assert not s.alive
    assert not s.busy


def _busy_within_refresh(watch: ControllerWatch, want: bool) -> bool:
    """busy() gives ``want`` within one refresh of its view of the tree."""
    return any(watch.busy() is want for _ in range(BUSY_REFRESH + 1))


def test_busy_reads_the_same_states_through_its_open_files_and_follows_the_tree():
    """busy() (the once-a-period look, kept-open stat files) agrees with sample(), and
    finds a process that joined the tree within ``BUSY_REFRESH`` calls."""
    # a shell whose first child sleeps, then a second child spins
    script = (f"{sys.executable} -c 'import time; time.sleep(1.5)'; "
              f"{sys.executable} -c '{SPIN}'; true")
    p = subprocess.Popen(["/bin/sh", "-c", script], start_new_session=True)
    w = ControllerWatch(p.pid)
    try:
        assert _settle(w, want_busy=False)  # the shell waits, its first child sleeps
        assert _busy_within_refresh(w, want=False)
        assert not w.busy()
        assert _settle(w, want_busy=True, within_s=15.0)  # the second child spins
        assert _busy_within_refresh(w, want=True)
        assert w.busy()
    finally:
        w.close()
        subprocess.run(["pkill", "-s", str(p.pid)], check=False)
        p.kill()
        p.wait()
