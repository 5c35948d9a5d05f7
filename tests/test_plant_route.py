"""Route: the grade table convention (piecewise constant) and its validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.errors import TwinConfigError
from plant.route import Route, altitude_at, grade_at, sin_theta_at


def test_grade_holds_from_its_position_to_the_next() -> None:
    route = Route.from_table([0.0, 25.0, 90.0], [0.0, 0.06, -0.03])
    probes = {-5.0: 0.0, 0.0: 0.0, 24.999: 0.0, 25.0: 0.06, 60.0: 0.06, 89.999: 0.06,
              90.0: -0.03, 1e6: -0.03}
    for x, expected in probes.items():
        assert float(grade_at(route, x)) == pytest.approx(expected, abs=1e-15), x


def test_first_row_extends_backwards_and_offset_start() -> None:
    route = Route.from_table([100.0, 200.0], [0.02, 0.05])
    assert float(grade_at(route, 0.0)) == pytest.approx(0.02, abs=1e-15)
    assert float(grade_at(route, 150.0)) == pytest.approx(0.02, abs=1e-15)
    assert float(grade_at(route, 250.0)) == pytest.approx(0.05, abs=1e-15)


def test_altitude_is_the_exact_integral_and_continuous() -> None:
    route = Route.from_table([0.0, 25.0, 90.0], [0.0, 0.06, -0.03])
    s6, s3 = math.sin(math.atan(0.06)), math.sin(math.atan(-0.03))
    assert float(altitude_at(route, 25.0)) == pytest.approx(0.0, abs=1e-12)
    assert float(altitude_at(route, 90.0)) == pytest.approx(65.0 * s6, rel=1e-12)
    assert float(altitude_at(route, 190.0)) == pytest.approx(65.0 * s6 + 100.0 * s3, rel=1e-12)
    # continuity across each breakpoint (to 1 nm over a 1 um step)
    for x in (25.0, 90.0):
        jump = float(altitude_at(route, x + 1e-6)) - float(altitude_at(route, x - 1e-6))
        assert abs(jump) < 1e-7
    assert float(sin_theta_at(route, 50.0)) == pytest.approx(s6, rel=1e-14)


@pytest.mark.parametrize(
    ("positions", "grades", "fragment"),
    [
        ([], [], "empty"),
        ([0.0, 10.0], [0.01], "2 positions but 1 grades"),
        ([0.0, 10.0, 10.0], [0.0, 0.01, 0.02], "strictly increasing"),
        ([0.0, 5.0, 3.0], [0.0, 0.01, 0.02], "position_m[1] = 5.0"),
        ([0.0, float("nan")], [0.0, 0.01], "position_m[1] = nan is not finite"),
        ([0.0, 1.0], [0.0, float("inf")], "grade[1] = inf is not finite"),
        ([0.0, 1.0], [0.0, 1.5], "grade[1] = 1.5 exceeds"),
        (["a"], [0.0], "not numeric"),
    ],
)
def test_bad_tables_are_refused_with_the_offending_entry(
        positions: list, grades: list, fragment: str) -> None:
    with pytest.raises(TwinConfigError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        Route.from_table(positions, grades)


def test_table_is_copied_not_aliased() -> None:
    pos = np.array([0.0, 10.0])
    grd = np.array([0.0, 0.05])
    route = Route.from_table(pos, grd)
    grd[1] = 0.5
    assert float(grade_at(route, 20.0)) == pytest.approx(0.05, abs=1e-15)
