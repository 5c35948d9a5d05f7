"""Unit constants the bench shares (the plant has its own: `plant/` imports nothing of `hil`)."""

from __future__ import annotations

ZERO_C_K = 273.15
"""0 degC in kelvin: ``temp_k = temp_c + ZERO_C_K``."""
