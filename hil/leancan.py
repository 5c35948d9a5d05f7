"""python-can without its MF4 support, for the processes that never write MF4.

``import can`` imports ``asammdf`` at once (``can.io.mf4``, for ``MF4Reader`` and
``MF4Writer``), installed here for ``hil export --format mf4``: that import was 0.5 to 0.7 s
of every bench run's and every controller's start (``import can`` 0.69 to 0.83 s with
it, 0.17 to 0.19 s without, measured 2026-12-22; python-can's own issue #935 is about its
import time). A bench run (``hil run``) and the reference controller never write MF4, so
their entry points call :func:`skip_mf4` before anything imports ``can``; ``hil export``
and every other process import python-can whole.
"""

from __future__ import annotations

import sys


def skip_mf4() -> bool:
    """Keep ``asammdf`` out of this process (python-can then has no MF4 support here).

    Returns whether it did: not when ``can`` or ``asammdf`` is already imported (too late,
    or already paid for). A ``None`` in ``sys.modules`` is Python's documented way to make
    an import fail (``ModuleNotFoundError``), which python-can's ``can.io.mf4`` catches.
    """
    if "can" in sys.modules or "asammdf" in sys.modules:
        return False
    sys.modules["asammdf"] = None  # type: ignore[assignment]
    return True
