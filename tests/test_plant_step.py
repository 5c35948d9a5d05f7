"""The tick: one compiled call, reproducible bits, exact crossings, error values, physics."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from plant._jax import jax
from plant.audit import audit_table
from plant.params import PlantParams, default_params
from plant.route import Route
from plant.state import PlantState, initial_state
from plant.step import (
    ERROR_BAD_INPUT,
    ERROR_BATTERY_INFEASIBLE,
    ERROR_NONFINITE_STATE,
    TickInputs,
    TickOutputs,
    step,
)

pytestmark = pytest.mark.heavy  # JAX compilations or real runs: not in --fast

TRACES: list[int] = []
AMBIENT_K = 298.15


def _counted_step(params: PlantParams, state: PlantState, inputs: TickInputs) -> Any:
    TRACES.append(1)  # runs only while JAX traces
    return step(params, state, inputs)


JIT_STEP = jax.jit(_counted_step)


def run_ticks(params: PlantParams, state: PlantState, n: int, inputs: TickInputs,
              until: str | None = None) -> tuple[PlantState, list[TickOutputs]]:
    outs = []
    for _ in range(n):
        state, out = JIT_STEP(params, state, inputs)
        outs.append(out)
        if until is not None and float(getattr(out, until)) > 0.5:
            break
    return state, outs


def test_one_tick_is_one_compiled_call_without_retracing() -> None:
    params = default_params(Route.constant(0.02))
    state = initial_state(params)
    TRACES.clear()
    for k in range(40):
        inputs = TickInputs(float(k % 7), AMBIENT_K + k, 0.1 * k, 3.0)
        # new parameter VALUES (same structure) must not retrace either
        params_k = replace(params, route=Route.constant(0.02 + 0.001 * k))
        state, out = JIT_STEP(params_k, state, inputs)
    assert len(TRACES) == 1
    assert float(out.time_s) == pytest.approx(0.040, abs=1e-12)


def test_ticks_are_bit_for_bit_reproducible() -> None:
    params = default_params(Route.constant(0.06))
    inputs = TickInputs(25.0, AMBIENT_K, 1.0, 4.0)
    runs = []
    for _ in range(2):
        _, outs = run_ticks(params, initial_state(params, speed_mps=2.0), 150, inputs)
        runs.append(np.array([np.stack([np.asarray(x) for x in o]) for o in outs]))
    np.testing.assert_array_equal(runs[0], runs[1])  # NaN == NaN here, bits otherwise


def _first_crossing(tick_s: float, direction: str) -> tuple[float, float]:
    """Speed just off 25 km/h on a 10 % slope, so that 25.000 km/h is crossed in ~0.1 s."""
    grade, start_kmh = (-0.10, 24.9) if direction == "up" else (0.10, 25.1)
    params = replace(default_params(Route.constant(grade)), tick_s=tick_s)
    state = initial_state(params, speed_mps=start_kmh / 3.6)
    _, outs = run_ticks(params, state, round(1.0 / tick_s), TickInputs(0.0, AMBIENT_K, 0, 0),
                        until=f"cross_{direction}")
    out = outs[-1]
    assert float(getattr(out, f"cross_{direction}")) == 1.0, "no crossing within 1 s"
    t_cross = float(getattr(out, f"cross_{direction}_time_s"))
    # the crossing lies inside the tick that reported it
    assert float(out.time_s) - tick_s <= t_cross <= float(out.time_s)
    return t_cross, float(getattr(out, f"cross_{direction}_speed_kmh"))


@pytest.mark.parametrize("direction", ["up", "down"])
def test_crossing_is_localized_exactly(direction: str) -> None:
    t_1ms, v_1ms = _first_crossing(1e-3, direction)
    t_half, v_half = _first_crossing(0.5e-3, direction)
    assert abs(v_1ms - 25.0) < 1e-6
    assert abs(v_half - 25.0) < 1e-6
    substep_s = 1e-3 / 10
    assert abs(t_1ms - t_half) <= substep_s
    # and far better than a substep in fact: the localization is not sample-and-hold
    assert abs(t_1ms - t_half) < 1e-7


def test_no_crossing_reports_nan() -> None:
    params = default_params(Route.constant(0.0))
    _, outs = run_ticks(params, initial_state(params, speed_mps=3.0), 5,
                        TickInputs(0.0, AMBIENT_K, 0, 0))
    out = outs[-1]
    assert float(out.cross_up) == 0.0 and float(out.cross_down) == 0.0
    assert math.isnan(float(out.cross_up_time_s)) and math.isnan(float(out.cross_down_speed_kmh))


def test_non_finite_input_is_an_error_value_and_is_replaced() -> None:
    params = default_params(Route.constant(0.0))
    state0 = initial_state(params, speed_mps=3.0)
    state, out = JIT_STEP(params, state0, TickInputs(float("nan"), AMBIENT_K, 0.0, 0.0))
    assert int(float(out.error)) == ERROR_BAD_INPUT
    assert float(out.iq_ref_a) == 0.0
    assert math.isfinite(float(state.speed_mps))
    _, out = JIT_STEP(params, state0, TickInputs(0.0, float("inf"), 0.0, 0.0))
    assert int(float(out.error)) == ERROR_BAD_INPUT
    assert float(out.ambient_temp_k) == AMBIENT_K


def test_non_finite_state_is_an_error_value() -> None:
    params = default_params(Route.constant(0.0))
    state = replace(initial_state(params), winding_temp_k=jax.numpy.asarray(float("nan")))
    _, out = JIT_STEP(params, state, TickInputs(10.0, AMBIENT_K, 0.0, 0.0))
    assert int(float(out.error)) & ERROR_NONFINITE_STATE


def test_pack_that_cannot_deliver_is_an_error_value() -> None:
    base = default_params(Route.constant(0.0))
    params = replace(base, battery=replace(base.battery, r0_ohm=100.0))
    _, outs = run_ticks(params, initial_state(params), 20, TickInputs(40.0, AMBIENT_K, 0, 0))
    assert int(float(outs[-1].error)) & ERROR_BATTERY_INFEASIBLE


def test_current_loop_is_a_first_order_lag() -> None:
    params = default_params(Route.constant(0.0))
    tau_s = params.power_stage.current_tau_s
    # held at standstill by a 100 % grade? no: a heavy tow force against the motor keeps
    # speed (and back-EMF) negligible over 5 ms; the lag is what we measure.
    _, outs = run_ticks(params, initial_state(params), round(tau_s / params.tick_s),
                        TickInputs(20.0, AMBIENT_K, 0.0, 0.0))
    expected = 20.0 * (1.0 - math.exp(-1.0))
    assert float(outs[-1].iq_a) == pytest.approx(expected, rel=0.01)
    assert float(outs[-1].iq_ref_a) == 20.0
    assert float(outs[-1].pack_current_a) > 0.0  # motoring discharges the pack


def test_current_request_is_limited_by_the_available_voltage() -> None:
    params = default_params(Route.constant(-0.10))
    speed_mps = 15.0  # 54 km/h: back-EMF above V_pack / sqrt(3)
    _, outs = run_ticks(params, initial_state(params, speed_mps=speed_mps), 30,
                            TickInputs(20.0, AMBIENT_K, 0.0, 0.0))
    out = outs[-1]
    mp = params.motor
    omega = float(out.motor_speed_rpm) * 2 * math.pi / 60
    rs = mp.rs_ohm_20c * (1 + mp.rs_tempco_per_k * (float(out.winding_temp_k) - 293.15))
    ceiling_a = (float(out.pack_voltage_v) / math.sqrt(3) - mp.kt_nm_per_a / 1.5 * omega) / rs
    assert ceiling_a < 0.0
    assert float(out.iq_a) < 0.0 < 20.0
    # the stage limits with a first-order estimate of the bus voltage (E - R0 P / E)
    assert float(out.iq_a) == pytest.approx(ceiling_a, rel=0.03)
    assert float(out.pack_current_a) < 0.0  # the back-EMF drives current into the pack


def test_cadence_follows_the_wheel_and_pulses_count_revolutions() -> None:
    params = default_params(Route.constant(0.0))
    speed_mps = 5.0
    _, outs = run_ticks(params, initial_state(params, speed_mps=speed_mps), 400,
                        TickInputs(0.0, AMBIENT_K, 0.0, speed_mps))
    out = outs[-1]
    wheel_rpm = float(out.speed_mps) / params.vehicle.wheel_radius_m * 60 / (2 * math.pi)
    assert float(out.cadence_rpm) == pytest.approx(wheel_rpm / params.drivetrain.chain_ratio,
                                                   rel=1e-12)
    revolutions = float(out.distance_m) / (2 * math.pi * params.vehicle.wheel_radius_m)
    assert float(out.wheel_pulse_count) == math.floor(revolutions)
    assert float(out.wheel_pulse_count) >= 1.0
    assert float(out.motor_speed_rpm) == pytest.approx(wheel_rpm * 2.5, rel=1e-12)


def test_not_pedalling_the_crank_stands_on_its_freewheel() -> None:
    """Target speed 0: no crank torque, no rider power, cadence 0 while the wheel turns."""
    params = default_params(Route.constant(0.0))
    _, outs = run_ticks(params, initial_state(params, speed_mps=5.0), 50,
                        TickInputs(0.0, AMBIENT_K, 0.0, 0.0))
    out = outs[-1]
    assert float(out.speed_mps) > 4.0
    assert float(out.cadence_rpm) == 0.0
    assert float(out.pedal_torque_nm) == 0.0 and float(out.rider_power_w) == 0.0


def test_a_current_step_closes_the_audit_within_one_period() -> None:
    """10 ms from rest with a 35 A step (a ``--stop-on-fail`` run cut after one period): the
    audit closes to the trapezoid's error. The rectangle rule the substeps use alone left
    h/2 x (P_end - P_start) of every tick: -5.1e-4 J of the 0.81 J put in (0.051 %, over
    the gate's 0.05 %), measured before the tick's end correction (``plant/step.py``);
    with it, -1.7e-5 J (0.0017 %)."""
    params = default_params(Route.constant(0.0))
    _, outs = run_ticks(params, initial_state(params), 10, TickInputs(35.0, AMBIENT_K, 0.0, 0.0))
    last = outs[-1]
    table = audit_table({name: float(getattr(last, name)) for name in TickOutputs._fields
                         if name.startswith("e_")})
    assert table["magnetic_j"] > 0.1  # the step did store energy in the inductance
    assert table["energy_in_j"] > 0.5
    assert abs(table["residual_j"]) < 5e-5
    assert table["closure_error_pct"] < 0.005
