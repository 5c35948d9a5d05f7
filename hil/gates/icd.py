"""The ICD facts the gates read: message ids, AssistState values, the control period.

Kept apart from the gate machinery because they are what a binding of another DBC
replaces (issue 11): the gates take them from here, never as literals of their own.
"""

from __future__ import annotations

import math

from hil.records import FrameRecord

# ICD message ids the gates read
MCU_COMMAND_ID = 0x110
MCU_STATUS_ID = 0x111
BENCH_WHEEL_ID = 0x200
BENCH_PEDAL_ID = 0x201
BENCH_MOTOR_ID = 0x202
BENCH_BATTERY_ID = 0x203
BENCH_CLOCK_ID = 0x2F0

# ICD AssistState values
ASSIST_INIT = 0
ASSIST_ENABLED = 1
ASSIST_CUTOFF = 2
ASSIST_DERATE = 3
ASSIST_FAULT = 4

CONTROL_PERIOD_S = 0.010  # the BENCH_Clock / MCU_Command cycle (ICD)

# decode errors that make a frame's signal values untrustworthy
VALUE_ERRORS = frozenset({"BAD_CRC", "WRONG_DLC", "OUT_OF_RANGE", "ERROR_FRAME", "REMOTE_FRAME",
                          "EXTENDED_ID", "UNKNOWN_ID"})


def command_values(rec: FrameRecord) -> tuple[int, float] | None:
    """(AssistState, IqRequest) of a command whose values can be trusted, else None."""
    sig = rec.signals
    if sig is None or any(e in VALUE_ERRORS for e in rec.errors):
        return None
    return int(sig.get("AssistState", -1)), float(sig.get("IqRequest", math.nan))
