"""When a scripted thing starts: at a sim time (``at_s``), once the plant has travelled a
distance (``at_m``), or (fault injections) once a condition on a plant output holds. Fault
injections (:mod:`hil.inject.apply`) and the rider's timeline (:mod:`hil.timeline`)
resolve their starts here, once per control period."""

from __future__ import annotations

EPS_S = 1e-9  # sim times are whole milliseconds; this absorbs float noise


def start_s(at_s: float | None, at_m: float | None, t_s: float, position_m: float,
            condition_met: bool = False) -> float | None:
    """The start of something scheduled ``at_s``, ``at_m`` or on a condition, asked in the
    period at ``t_s`` with the plant at ``position_m`` (``condition_met``: its condition
    holds on the plant's latest outputs): ``at_s`` once due, ``t_s`` once the position is
    reached or the condition holds (the period it was found in), None while neither."""
    if at_s is not None:
        return at_s if t_s >= at_s - EPS_S else None
    if at_m is not None:
        return t_s if position_m >= at_m else None
    return t_s if condition_met else None
