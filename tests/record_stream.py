"""A LOCKSTEP run's MCAP as the sequence of what it recorded, for exact run-to-run comparison.

LOCKSTEP is deterministic: two runs of one scenario must record the same frames, plant
records, gate events and statuses in the same order, whatever the
machine's load. Left out: what is on the wall clock by design (wall times; the IDLE
handshake's frames, stamped before sim time 0, whose number depends on how fast the
controller starts, and with them the ``seq`` numbers and the frames' alive counters,
CRCs and payloads, which run on from the handshake's), the
raw ``/can/*`` frames (wall-clock stamps; their content is in ``/frames/*``), the log
lines and the run's info, end and summary (compared through ``summary.json``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

WALL_FIELDS = frozenset({"seq", "wall_time_ns", "controller_wait_ns", "frame_lateness_ns",
                         "tick_lateness_ns", "drift_ns"})
# alive counters run on from the handshake's frames, and the CRCs (and payloads) with them
E2E_FIELDS = frozenset({"data"})
E2E_SIGNALS = ("_Counter", "_CRC")
NOT_COMPARED = frozenset({"/log", "/can/rx", "/can/tx", "/bench/summary", "/bench/run_info",
                          "/bench/run_end"})


def record_stream(mcap: Path) -> list[tuple[str, Any]]:
    """(topic, message without its wall-clock fields) for every compared message, in file
    order."""
    out: list[tuple[str, Any]] = []
    with mcap.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.topic in NOT_COMPARED:
                continue
            body = json.loads(message.data)
            if isinstance(body.get("sim_time_s"), float) and body["sim_time_s"] < 0:
                continue  # the IDLE handshake's: how many periods it takes is wall-clock
            kept = {k: v for k, v in body.items() if k not in WALL_FIELDS | E2E_FIELDS}
            if isinstance(kept.get("signals"), dict):
                kept["signals"] = {k: v for k, v in kept["signals"].items()
                                   if not k.endswith(E2E_SIGNALS)}
            out.append((channel.topic, kept))
    return out


def first_difference(a: list[tuple[str, Any]], b: list[tuple[str, Any]]) -> str | None:
    """Where two record streams first differ (None: they are the same)."""
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        if x != y:
            return f"message {i}: {x} != {y}"
    if len(a) != len(b):
        return f"{len(a)} messages != {len(b)}"
    return None
