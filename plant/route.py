"""The route: road grade as a function of position along it, from a table.

Convention (piecewise constant): ``grade[i]`` holds from ``position_m[i]`` up to
``position_m[i + 1]``; the last entry extends to +infinity and the first entry
also extends backwards to -infinity (a bike that rolls back past the start
stays on the first grade). Grade is the slope ``tan(theta)`` (0.06 = 6 %).

Altitude is the exact integral of ``sin(atan(grade))`` over position, so it is
continuous and piecewise linear:
``altitude_m(x) = alt[i] + sin(atan(grade[i])) (x - position_m[i])``
with ``alt[0] = 0`` at ``position_m[0]``. The energy audit uses it for the
potential energy ``m g altitude_m(x)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from plant._jax import jax
from plant.errors import TwinConfigError
from plant.table import row_values


@jax.tree_util.register_dataclass
@dataclass(frozen=True, eq=False)
class Route:
    """Grade table of a route (a PyTree of three float64 arrays of equal length n >= 1).

    ``position_m``: breakpoints along the route (m), strictly increasing.
    ``grade``: slope tan(theta) (dimensionless) from ``position_m[i]`` to ``position_m[i+1]``.
    ``altitude_m``: altitude (m) at each breakpoint, 0 at ``position_m[0]``.
    ``sin_theta``: sin(atan(grade)) of each row (precomputed: no trigonometry per substep).
    Build it with :meth:`from_table` (which validates), not the constructor.
    """

    position_m: Any
    grade: Any
    altitude_m: Any
    sin_theta: Any

    @classmethod
    def from_table(cls, position_m: Sequence[float] | np.ndarray,
                   grade: Sequence[float] | np.ndarray) -> Route:
        """Validate a grade table and precompute the altitude at each breakpoint.

        Raises :class:`plant.errors.TwinConfigError` (naming the offending index and value)
        when the table is empty, the lengths differ, a value is not finite, the
        positions are not strictly increasing, or a grade exceeds +-100 % (45 deg).
        """
        try:
            pos = np.array(position_m, dtype=np.float64).reshape(-1)  # copies
            grd = np.array(grade, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise TwinConfigError(f"route table is not numeric: {exc}") from exc
        if pos.size == 0:
            raise TwinConfigError("route table is empty: give at least one (position_m, grade) row")
        if pos.size != grd.size:
            raise TwinConfigError(
                f"route table: {pos.size} positions but {grd.size} grades (must be equal)")
        for name, arr in (("position_m", pos), ("grade", grd)):
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise TwinConfigError(
                    f"route table: {name}[{bad[0]}] = {float(arr[bad[0]])} is not finite")
        steps = np.diff(pos)
        if np.any(steps <= 0.0):
            i = int(np.flatnonzero(steps <= 0.0)[0])
            raise TwinConfigError(
                f"route table: position_m must be strictly increasing, but "
                f"position_m[{i}] = {pos[i]} and position_m[{i + 1}] = {pos[i + 1]}")
        steep = np.flatnonzero(np.abs(grd) > 1.0)
        if steep.size:
            i = int(steep[0])
            raise TwinConfigError(
                f"route table: grade[{i}] = {grd[i]} exceeds the +-1.0 (45 deg) limit")
        sin_theta = np.sin(np.arctan(grd))
        alt = np.concatenate([[0.0], np.cumsum(sin_theta[:-1] * steps)])
        return cls(position_m=pos, grade=grd, altitude_m=alt, sin_theta=sin_theta)

    @classmethod
    def flat(cls) -> Route:
        """A level road everywhere."""
        return cls.from_table([0.0], [0.0])

    @classmethod
    def constant(cls, grade: float) -> Route:
        """One grade everywhere (e.g. 0.06 for the soak, -0.03 for the coast)."""
        if not math.isfinite(grade):
            raise TwinConfigError(f"route grade {grade!r} is not finite")
        return cls.from_table([0.0], [grade])


def grade_at(route: Route, position_m: Any) -> Any:
    """Slope tan(theta) at ``position_m`` (piecewise constant, see the module docstring)."""
    (grade,) = row_values(position_m, route.position_m, route.grade)
    return grade


def sin_theta_at(route: Route, position_m: Any) -> Any:
    """sin(atan(grade)) at ``position_m`` (the gravity component along the road)."""
    (sin_theta,) = row_values(position_m, route.position_m, route.sin_theta)
    return sin_theta


def altitude_at(route: Route, position_m: Any) -> Any:
    """Altitude (m) at ``position_m``: the integral of sin(atan(grade)) from ``position_m[0]``."""
    start_m, altitude_m, sin_theta = row_values(
        position_m, route.position_m, route.position_m, route.altitude_m, route.sin_theta)
    return altitude_m + sin_theta * (position_m - start_m)
