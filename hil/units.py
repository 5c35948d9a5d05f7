"""The units the bench converts between: plant quantities to the units a DBC's signals use.

Each unit is a dimension and an affine map to that dimension's base unit
(``base = value * scale + offset``); :func:`conversion` composes two of them. A binding
(``hil/binding.py``) names the unit each signal is in; the plant's outputs are in the
units their names end in. The plant keeps its own constants (``plant/`` imports
nothing of ``hil``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

ZERO_C_K = 273.15
"""0 degC in kelvin: ``temp_k = temp_c + ZERO_C_K``."""


class Unit(NamedTuple):
    dimension: str
    scale: float   # base = value * scale + offset
    offset: float


UNITS: dict[str, Unit] = {
    "km/h": Unit("speed", 1.0 / 3.6, 0.0),
    "m/s": Unit("speed", 1.0, 0.0),
    "mph": Unit("speed", 0.44704, 0.0),
    "rpm": Unit("angular speed", 2.0 * math.pi / 60.0, 0.0),
    "rad/s": Unit("angular speed", 1.0, 0.0),
    "K": Unit("temperature", 1.0, 0.0),
    "degC": Unit("temperature", 1.0, ZERO_C_K),
    "A": Unit("current", 1.0, 0.0),
    "mA": Unit("current", 1e-3, 0.0),
    "Nm": Unit("torque", 1.0, 0.0),
    "V": Unit("voltage", 1.0, 0.0),
    "mV": Unit("voltage", 1e-3, 0.0),
    "%": Unit("ratio", 0.01, 0.0),
    "1": Unit("ratio", 1.0, 0.0),
    "s": Unit("time", 1.0, 0.0),
    "ms": Unit("time", 1e-3, 0.0),
    "count": Unit("count", 1.0, 0.0),
}
"""The units a binding may name, by their spelling in the binding."""

ALIASES = {"kph": "km/h", "°C": "degC", "C": "degC", "degK": "K", "N.m": "Nm", "N*m": "Nm",
           "pct": "%", "": "count", "x": "count"}
"""Other spellings a DBC uses for the same units (a DBC's ``unit`` strings are free text)."""


def canonical(name: str) -> str | None:
    """The :data:`UNITS` key a unit string means, or None if it is not one the bench knows."""
    text = name.strip()
    text = ALIASES.get(text, text)
    return text if text in UNITS else None


def conversion(source: str, target: str) -> tuple[float, float]:
    """``(scale, offset)`` with ``value_in_target = value_in_source * scale + offset``.

    Exactly ``(1.0, 0.0)`` for the same unit, so an identity conversion changes no bit.
    Both must be :data:`UNITS` keys of one dimension (``ValueError`` otherwise).
    """
    a, b = UNITS[source], UNITS[target]
    if a.dimension != b.dimension:
        raise ValueError(f"{source!r} is a {a.dimension}, {target!r} a {b.dimension}")
    if source == target:
        return 1.0, 0.0
    return a.scale / b.scale, (a.offset - b.offset) / b.scale
