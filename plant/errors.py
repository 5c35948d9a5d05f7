"""The twin's own errors: ``plant/`` imports nothing of the bench.

The bench meets them in one place, ``hil/plant_adapter.py``, which turns a
:class:`TwinConfigError` into the bench's ``ConfigError`` and a :class:`TwinStepError`
into its ``PlantError``, so that the bench keeps one error tree (``hil/errors.py``).
"""

from __future__ import annotations

from typing import Any


class TwinError(Exception):
    """Base of every error ``plant/`` raises on purpose."""


class TwinConfigError(TwinError, ValueError):
    """A parameter, route, state, schedule or stepper argument the twin cannot use."""


class TwinStepError(TwinError):
    """A tick reported an error value (``TickOutputs.error``); the stepper kept its state.

    ``outputs``: the failing tick's output row (column i = ``OUTPUT_FIELDS[i]``);
    ``error_bits``: the error value as an integer (``plant.realtime.describe_error``).
    """

    def __init__(self, message: str, outputs: Any = None, error_bits: int = 0) -> None:
        super().__init__(message)
        self.outputs = outputs
        self.error_bits = error_bits


class TwinAuditError(TwinError):
    """The energy accumulators handed to the audit are incomplete or not finite."""
