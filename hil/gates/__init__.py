"""The acceptance gates of gates.md, evaluated live by the bench and offline by ``hil check``.

Usage (both places run exactly this code on exactly the same records)::

    gs = GateSet(info)                 # RunInfo: thresholds merged, required gates checked
    for rec in records:                # FrameRecord / PeriodRecord in seq order
        events = gs.on_record(rec)     # GateEvents to log
    result = gs.finish(end)            # RunVerdict(verdict, gates: {name: GateResult})

Each gate lives in its own module (see :mod:`hil.gates.registry`); the
docstring of each gate class states exactly how its requirement is applied.
"""

from hil.gates.gateset import GateSet, evaluate, run_verdict
from hil.gates.registry import GATE_NAMES, GATES, default_thresholds, gate_class
from hil.gates.results import GateEvent, GateResult, RunVerdict, Verdict

__all__ = [
    "GATES",
    "GATE_NAMES",
    "GateEvent",
    "GateResult",
    "GateSet",
    "RunVerdict",
    "Verdict",
    "default_thresholds",
    "evaluate",
    "gate_class",
    "run_verdict",
]
