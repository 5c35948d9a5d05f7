"""When a scripted thing starts: at a sim time (``at_s``) or once the plant has travelled a
distance (``at_m``). Fault injections (:mod:`hil.inject.apply`) and the rider's timeline
(:mod:`hil.timeline`) resolve their starts here, once per control period."""

from __future__ import annotations

EPS_S = 1e-9  # sim times are whole milliseconds; this absorbs float noise


def start_s(at_s: float | None, at_m: float | None, t_s: float,
            position_m: float) -> float | None:
    """The start of something scheduled ``at_s`` or ``at_m``, asked in the period at ``t_s``
    with the plant at ``position_m``: ``at_s`` once due, ``t_s`` once the position is
    reached (the period it was found in), None while neither."""
    if at_s is not None:
        return at_s if t_s >= at_s - EPS_S else None
    if at_m is not None and position_m >= at_m:
        return t_s
    return None
