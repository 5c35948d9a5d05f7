"""Plain JSON values for what the bench writes for people and tools: summaries, reports.

One policy everywhere a gate's figures, a summary or a report's embedded data become
JSON: NaN and infinities become ``null`` (strict JSON: ``json.dumps(...,
allow_nan=False)`` accepts the result), tuples become lists, numpy scalars Python
numbers, and anything else is a ``TypeError`` naming it (a figure that is not a number,
a string, a list or a mapping is a bug in the gate that produced it).

The MCAP log is the one place with another policy, on purpose: its records must read
back exactly, so ``hil/mcaplog/layout.py`` writes non-finite floats as the strings
``"NaN"``, ``"Infinity"`` and ``"-Infinity"`` and turns them back into floats.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any


def json_clean(value: Any) -> Any:
    """``value`` as plain JSON: NaN/inf -> None, tuples -> lists, numpy scalars -> Python."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): json_clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_clean(v) for v in value]
    if hasattr(value, "item"):  # numpy scalar
        return json_clean(value.item())
    raise TypeError(f"value {value!r} of type {type(value).__name__} is not JSON")
