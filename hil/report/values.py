"""Formatting of gate figures and thresholds for people (HTML, JUnit messages).

Figures are JSON values: numbers, strings, booleans, None, lists and dicts.
Floats show 6 significant digits (the exact values stay in summary.json);
NaN and None show as an em dash; long lists are cut with a count.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

MAX_LIST_ITEMS = 24
DASH = "\u2014"


def format_value(value: Any) -> str:
    """One JSON value as short text."""
    if value is None:
        return DASH
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return DASH
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return f"{value:.6g}"
    if isinstance(value, str):
        return value
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k}: {format_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list | tuple):
        items = [format_value(v) for v in value[:MAX_LIST_ITEMS]]
        if len(value) > MAX_LIST_ITEMS:
            items.append(f"... ({len(value) - MAX_LIST_ITEMS} more)")
        return "[" + ", ".join(items) + "]"
    return str(value)


def format_mapping(values: Mapping[str, Any] | None) -> list[tuple[str, str]]:
    """``(key, text)`` pairs of a figures or thresholds dict, in its own order."""
    if not values:
        return []
    return [(str(k), format_value(v)) for k, v in values.items()]


def one_line(values: Mapping[str, Any] | None) -> str:
    """A figures dict on one line: ``key=value; key=value``."""
    return "; ".join(f"{k}={v}" for k, v in format_mapping(values))
