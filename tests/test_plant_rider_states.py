"""The rider's states besides pedalling (legal.md): walking beside the bike, back-pedalling,
the brake. Each against an analytic cross-check on the plant's own force laws, and the
energy audit closing with the new terms (the walking rider's work, the brake's heat)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.audit import audit_table
from plant.params import PlantParams, default_params
from plant.realtime import PeriodStepper
from plant.rider import BACKPEDAL, RIDE, WALK
from plant.route import Route
from plant.state import initial_state
from plant.vehicle import equivalent_mass_kg, rotating_mass_kg
from plant.verify import coast_drag_n

pytestmark = pytest.mark.heavy  # JAX compilations: not in --fast

AMBIENT_K = 298.15
TICKS = 10
PERIOD_S = 0.010
CLOSURE_PCT = 0.05  # plant.md's audit tolerance


def _stepper(params: PlantParams, speed_mps: float = 0.0) -> PeriodStepper:
    return PeriodStepper(params, initial_state(params, speed_mps=speed_mps), TICKS)


def _run(stepper: PeriodStepper, seconds: float, *, target_mps: float = 0.0,
         mode: float = RIDE, brake_n: float = 0.0, iq_a: float = 0.0) -> np.ndarray:
    """One row per period (its last tick's outputs)."""
    iq = np.full(TICKS, iq_a)
    rows = [stepper.period(iq, AMBIENT_K, 0.0, target_mps, rider_mode=mode,
                           brake_force_n=brake_n)[-1].copy()
            for _ in range(round(seconds / PERIOD_S))]
    return np.array(rows)


def _audit(stepper: PeriodStepper, row: np.ndarray) -> dict[str, float]:
    return audit_table({k: float(row[i]) for k, i in stepper.index.items() if k.startswith("e_")})


def _closes(table: dict[str, float]) -> bool:
    """The residual within plant.md's 0.05 % of the energy that moved: the audit's own scale,
    or the stored change where nothing came in (a coast, a brake)."""
    scale = max(abs(table["energy_in_j"]), abs(table["stored_change_j"]), 1.0)
    return abs(table["residual_j"]) < CLOSURE_PCT / 100.0 * scale


def _walk_balance_mps(params: PlantParams) -> float:
    """Where the walking push equals the bike's own road load (its mass without the rider's),
    by bisection on the plant's force laws (as plant.verify's coast balance)."""
    rp, vp = params.rider, params.vehicle

    def net_n(v: float) -> float:
        push = rp.walk_push_n * (1.0 - v / rp.walk_push_zero_mps)
        return push - sum(coast_drag_n(params, v, vp.mass_kg - rp.mass_kg).values())

    lo, hi = 0.5, rp.walk_push_zero_mps
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if net_n(mid) > 0.0 else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.fixture(scope="module")
def flat() -> PlantParams:
    return default_params(Route.constant(0.0))


def test_walking_beside_the_bike_pushes_it_to_the_push_balance_without_crank_torque(
        flat: PlantParams) -> None:
    stepper = _stepper(flat)
    col = stepper.index
    rows = _run(stepper, 25.0, target_mps=15.0 / 3.6, mode=WALK)  # a target is ignored walking
    v_end = rows[-1, col["speed_mps"]]
    balance = _walk_balance_mps(flat)
    # about 4 km/h: 40 N fading to 0 at 5 km/h against 7.5 N of rolling (95 kg on the
    # wheels) and the motor's drag
    assert v_end == pytest.approx(balance, rel=1e-3)
    assert 3.5 < balance * 3.6 < 4.5
    # the first period: 40 N on the bike's own equivalent mass (the rider's 85 kg are off it)
    first = rows[0, col["speed_mps"]] / PERIOD_S
    m_bike = float(equivalent_mass_kg(flat)) - flat.rider.mass_kg
    assert first == pytest.approx(flat.rider.walk_push_n / m_bike, rel=0.02)
    for name in ("cadence_rpm", "pedal_torque_nm", "rider_power_w", "e_human_j"):
        assert np.all(rows[:, col[name]] == 0.0), name
    assert np.all(rows[:, col["rider_mode"]] == WALK)
    assert rows[-1, col["walk_push_n"]] == pytest.approx(
        flat.rider.walk_push_n * (1.0 - v_end / flat.rider.walk_push_zero_mps), rel=1e-6)
    table = _audit(stepper, rows[-1])
    assert table["walking_j"] > 0.0 and _closes(table)


def test_getting_off_at_speed_and_on_again_keeps_the_audit_closed(flat: PlantParams) -> None:
    """The rider's body keeps its energy when they get off: the stored terms stay those of
    the whole mass and the walking rider's work on their own body closes the balance."""
    stepper = _stepper(flat, speed_mps=15.0 / 3.6)
    col = stepper.index
    ride = _run(stepper, 2.0, target_mps=15.0 / 3.6)
    walk = _run(stepper, 6.0, mode=WALK)
    again = _run(stepper, 4.0, target_mps=12.0 / 3.6)
    # off at 15 km/h the walker holds the bike back (-40 N) down toward the push balance
    assert walk[0, col["walk_push_n"]] == pytest.approx(-flat.rider.walk_push_n)
    assert walk[-1, col["speed_kmh"]] < 6.0 < ride[-1, col["speed_kmh"]]
    assert again[-1, col["cadence_rpm"]] > 0.0 and again[-1, col["rider_power_w"]] > 0.0
    for rows in (ride, walk, again):
        assert _closes(_audit(stepper, rows[-1]))
    # the walking rider took the energy of their own body's deceleration: walking < 0
    assert _audit(stepper, walk[-1])["walking_j"] < 0.0


def test_walking_up_a_6_pct_climb_the_push_alone_cannot_hold_the_bike(
        ) -> None:
    """40 N is less than the bike's own 56 N of grade force on 6 %: the bike rolls back
    (what walk assist is for); the rider lifting their own body is their work."""
    params = default_params(Route.constant(0.06))
    stepper = _stepper(params)
    rows = _run(stepper, 3.0, mode=WALK)
    assert rows[-1, stepper.index["speed_mps"]] < 0.0
    grade_n = (params.vehicle.mass_kg - params.rider.mass_kg) * params.vehicle.gravity_mps2 \
        * math.sin(math.atan(0.06))
    assert grade_n > params.rider.walk_push_n
    assert _closes(_audit(stepper, rows[-1]))


def test_back_pedalling_reads_a_negative_crank_torque_and_drives_nothing(
        flat: PlantParams) -> None:
    back = _stepper(flat, speed_mps=20.0 / 3.6)
    coast = _stepper(flat, speed_mps=20.0 / 3.6)
    rows = _run(back, 3.0, target_mps=20.0 / 3.6, mode=BACKPEDAL)  # the target is ignored
    same = _run(coast, 3.0)
    col = back.index
    assert np.all(rows[:, col["pedal_torque_nm"]] == -flat.rider.backpedal_torque_nm)
    assert np.all(rows[:, col["cadence_rpm"]] == 0.0)  # sent as Cadence 0 (icd.md 1.1)
    assert np.all(rows[:, col["rider_power_w"]] == 0.0)
    # on its freewheel the crank drives nothing: the bike coasts exactly as not pedalling
    np.testing.assert_array_equal(rows[:, col["speed_mps"]], same[:, col["speed_mps"]])
    assert _closes(_audit(back, rows[-1]))


def test_the_brake_decelerates_as_its_force_says_and_its_heat_closes_the_audit(
        flat: PlantParams) -> None:
    brake_n = 120.0
    v0 = 20.0 / 3.6
    stepper = _stepper(flat, speed_mps=v0)
    col = stepper.index
    rows = _run(stepper, 2.0, brake_n=brake_n)
    # analytic cross-check: the same force laws by a fine RK4 in NumPy
    vp = flat.vehicle
    m_eq = float(vp.mass_kg + rotating_mass_kg(flat))

    # the coast drag tabulated once (smooth: interpolation adds under 1e-5 of it)
    grid = np.linspace(0.0, v0 + 0.1, 121)
    drag = np.array([sum(coast_drag_n(flat, float(g)).values()) for g in grid])

    def dv(v: float) -> float:
        resist = float(np.interp(v, grid, drag))
        return -(brake_n * math.tanh(v / vp.roll_speed_scale_mps) + resist) / m_eq

    v, h = v0, 1e-4
    for _ in range(round(2.0 / h)):
        k1 = dv(v)
        k2 = dv(v + 0.5 * h * k1)
        k3 = dv(v + 0.5 * h * k2)
        k4 = dv(v + h * k3)
        v += h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert rows[-1, col["speed_mps"]] == pytest.approx(v, rel=1e-4)
    # the road and the motor's drag add to the brake's deceleration, no more
    decel = (v0 - rows[-1, col["speed_mps"]]) / 2.0
    assert brake_n / m_eq < decel < (brake_n + drag[-1]) / m_eq
    assert np.all(rows[:, col["brake_force_n"]] == brake_n)
    table = _audit(stepper, rows[-1])
    assert _closes(table)
    # the brake took most of the kinetic energy the bike lost
    lost = -table["kinetic_translational_j"] - table["kinetic_rotational_j"]
    assert 0.7 * lost < table["brake_j"] < lost


def test_a_negative_or_non_finite_brake_force_is_no_brake(flat: PlantParams) -> None:
    stepper = _stepper(flat, speed_mps=5.0)
    rows = _run(stepper, 0.05, brake_n=-50.0)
    assert np.all(rows[:, stepper.index["brake_force_n"]] == 0.0)
    from plant.errors import TwinStepError

    with pytest.raises(TwinStepError, match="non-finite input"):
        stepper.period(np.zeros(TICKS), AMBIENT_K, 0.0, 0.0, brake_force_n=math.nan)
