"""The reference controller, stopped (SIGSTOP to itself) once its bus holds a frame.

It opens its bus, waits (``select``, reading nothing) until the bench's IDLE handshake
has queued a frame in its socket, and stops: the socket then exists but nobody reads
it, and the handshake's frames would pile up there until the kernel dropped some.
``tests/test_lockstep_load.py`` resumes it (SIGCONT) seconds later and checks that
the run equals a quiet one.
"""

import os
import select
import signal
import sys

import hil.bus
from hil.controller.main import main

_open_bus = hil.bus.open_bus


def _open_and_stop(*args, **kwargs):  # type: ignore[no-untyped-def]
    bus = _open_bus(*args, **kwargs)
    select.select([bus.fileno()], [], [], 60.0)
    os.kill(os.getpid(), signal.SIGSTOP)
    return bus


hil.bus.open_bus = _open_and_stop  # main() imports it when it runs
sys.exit(main())
