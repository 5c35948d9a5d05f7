"""What the gates know of the ICD: canonical assist codes; the rest comes from the run's binding.

Message IDs, signal names and enum raw values are the binding's (:class:`hil.icdmap.IcdMap`,
in ``RunInfo.icd`` and so in the MCAP); a gate reads them from ``self.ctx.icd``, never
as literals of its own. The assist states are named here by their canonical codes (the
index in :data:`hil.icdmap.ASSIST_STATES`); :meth:`IcdMap.command_values` maps a
command's raw AssistState onto them.
"""

from __future__ import annotations

from hil.icdmap import ASSIST_STATES, VALUE_ERRORS, IcdMap
from hil.records import FrameRecord

ASSIST_INIT = ASSIST_STATES.index("INIT")
ASSIST_ENABLED = ASSIST_STATES.index("ENABLED")
ASSIST_CUTOFF = ASSIST_STATES.index("CUTOFF")
ASSIST_DERATE = ASSIST_STATES.index("DERATE")
ASSIST_FAULT = ASSIST_STATES.index("FAULT")

__all__ = ["ASSIST_CUTOFF", "ASSIST_DERATE", "ASSIST_ENABLED", "ASSIST_FAULT", "ASSIST_INIT",
           "VALUE_ERRORS", "command_values"]


def command_values(icd: IcdMap, rec: FrameRecord) -> tuple[int, float] | None:
    """(canonical AssistState, current request in A) of a trustworthy command, else None."""
    return icd.command_values(rec.signals, rec.errors)
