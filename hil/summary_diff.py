"""Do two runs' ``summary.json`` agree, wall-clock figures aside? (LOCKSTEP is deterministic.)

Two LOCKSTEP runs of one scenario must give the same verdicts and figures,
however loaded the machine was. :func:`differences` lists every difference
except the figures that are wall time by nature (run wall time, generation
time, response latencies, paths); numbers differ when they are not equal
(``rel_tol`` allows last-ulp noise when comparing across code versions).

The frame counts that include the IDLE handshake's frames (``HANDSHAKE_KEYS``)
are on the wall clock too: the bench sends its clock and sensors every period
until the controller's first command (icd.md), so how many it sent, and how many
answers came back, depends on how fast the controller process started. They are
left out unless ``handshake=True``; the run's own figures (the gates' judgments,
``frames_paced``, the e2e gate's counter and CRC findings, which start afresh at
sim time 0) are compared.
"""

from __future__ import annotations

import math
from typing import Any

WALL_KEYS = {"generated_utc", "wall_duration_s", "response_latency_us", "mcap", "path",
             "started_utc", "wall_s", "realtime_factor"}
# counts that include the IDLE handshake's frames (how long the controller took to start)
HANDSHAKE_KEYS = {"frames_rx", "frames_tx", "rx_records", "tx_records", "frames_checked",
                  "frames_invalid", "frames_invalid_by_error", "rx_invalid",
                  "rx_invalid_by_error"}


def _walk(a: Any, b: Any, path: str, out: list[str], rel_tol: float,
          skip: frozenset[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k in skip:
                continue
            if k not in a or k not in b:
                out.append(f"{path}/{k}: only in {'A' if k in a else 'B'}")
                continue
            _walk(a[k], b[k], f"{path}/{k}", out, rel_tol, skip)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _walk(x, y, f"{path}[{i}]", out, rel_tol, skip)
    elif (isinstance(a, (int, float)) and isinstance(b, (int, float))
          and not isinstance(a, bool) and not isinstance(b, bool)):
        if a == b or (math.isnan(float(a)) and math.isnan(float(b))):
            return
        rel = abs(a - b) / max(abs(a), abs(b))
        if rel > rel_tol:
            out.append(f"{path}: {a!r} != {b!r} (rel {rel:.2e})")
    elif a != b:
        out.append(f"{path}: {a!r} != {b!r}")


def differences(a: Any, b: Any, *, rel_tol: float = 0.0, handshake: bool = False) -> list[str]:
    """Every difference between summaries ``a`` and ``b`` but their wall-clock figures (and
    the counts that include the handshake's frames, unless ``handshake``)."""
    skip = frozenset(WALL_KEYS if handshake else WALL_KEYS | HANDSHAKE_KEYS)
    out: list[str] = []
    _walk(a, b, "", out, rel_tol, skip)
    return out
