"""Which frames an injection disturbs, counted in the frames the bench sends.

One table for both sides: the injector (:mod:`hil.inject.apply`) makes the
disturbed frames by it, the fault gates (:mod:`hil.gates.injection`) start a
reaction's clock at the first of them. ``n`` is 1-based, counting every frame of
the message sent inside the injection (a copy of ``duplicate`` or
``counter_repeat`` counts: the copy is the disturbed one).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


def crc_every(params: Mapping[str, Any]) -> int:
    """``crc``: every how many frames one carries a wrong CRC."""
    return int(params.get("every", 1))


def disturbed(kind: str, n: int, params: Mapping[str, Any]) -> bool:
    """Whether the ``n``-th frame sent inside an injection of ``kind`` differs from what the
    codec alone would have sent (``counter_freeze``: the first frame carries its own
    counter; ``counter_repeat``: the one copy; ``duplicate``: every second frame, the copy;
    every other kind, ``drop`` and ``delay`` aside, disturbs each frame)."""
    if kind == "crc":
        return n % crc_every(params) == 0
    if kind == "counter_freeze":
        return n >= 2
    if kind == "counter_repeat":
        return n == 2
    if kind == "duplicate":
        return n % 2 == 0
    return True


def onset_frame(kind: str, params: Mapping[str, Any]) -> int:
    """The first frame (1-based) of the injection that :func:`disturbed` marks."""
    n = 1
    while not disturbed(kind, n, params):
        n += 1
    return n
