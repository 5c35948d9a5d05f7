"""Plant state: one frozen PyTree of float64 scalars, plus the energy accumulators.

Everything the step integrates is here (RK4 advances the whole tree; fields
that are constants of the run carry a zero derivative). The energy
accumulators are integrated alongside the physics on the same RK4 stages, so
the audit measures the model's consistency, not a post-hoc sum of samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from plant._jax import jax, jnp
from plant.errors import TwinConfigError
from plant.motor import magnetic_energy_j
from plant.params import PlantParams
from plant.route import altitude_at
from plant.vehicle import rotating_mass_kg

# Power flows, each integrated into ``EnergyFlows.<name>`` (J). See plant/audit.py for the
# boundary (which are in, out, or reported only).
FLOW_TERMS: tuple[str, ...] = (
    "human", "walking", "tow", "battery_terminal", "battery_internal",
    "aero", "rolling", "grade", "bearing", "brake", "gear",
    "motor_copper", "motor_core", "shaft_friction", "power_stage",
)
# Stored energies (J), computed from the state; outputs report their change since the start.
STORED_TERMS: tuple[str, ...] = (
    "kinetic_translational", "kinetic_rotational", "potential", "magnetic",
)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class EnergyFlows:
    """Time integrals (J) of the plant's power flows since the run started.

    human: rider crank power tau_c omega_c; walking: the walking rider's push and the work
    on their own body (:func:`plant.rider.walking_power_w`); tow: external force F_tow v;
    battery_terminal: V I at the pack terminals (> 0 discharging);
    battery_internal: Joule heat in the pack I^2 R0 + V1^2/R1 + V2^2/R2;
    aero, rolling, grade, bearing: each road-load force times v (grade: of the whole
    mass, the potential energy's rate); brake: the brake's heat F_brake v;
    gear: reduction loss tau_gear omega_m; motor_copper: 1.5 R_s i_q^2;
    motor_core: tau_core omega_m; shaft_friction: b_m omega_m^2;
    power_stage: inverter conduction plus switching loss.
    """

    human: Any
    walking: Any
    tow: Any
    battery_terminal: Any
    battery_internal: Any
    aero: Any
    rolling: Any
    grade: Any
    bearing: Any
    brake: Any
    gear: Any
    motor_copper: Any
    motor_core: Any
    shaft_friction: Any
    power_stage: Any


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class StoredEnergy:
    """Stored energies (J): 0.5 m v^2, 0.5 (m_eq - m) v^2, m g altitude, magnetic W_mag(i_q)."""

    kinetic_translational: Any
    kinetic_rotational: Any
    potential: Any
    magnetic: Any


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class PlantState:
    """The plant's state (SI units; temperatures in K).

    time_s: simulated time; position_m: along the route; speed_mps: true vehicle speed;
    distance_m: odometer (integral of |v|, drives the wheel pulse count);
    iq_a: true q-axis current; soc: state of charge (0..1); v_rc1_v, v_rc2_v: RC branch
    voltages; pack_core/mid/surface_temp_k: battery nodes (all equal when lumped);
    winding_temp_k, case_temp_k: motor nodes; w_prime_j: rider's W' balance;
    energy: flow accumulators; stored_start: stored energies at the start of the run
    (constant; the outputs report stored-energy changes against it).
    """

    time_s: Any
    position_m: Any
    speed_mps: Any
    distance_m: Any
    iq_a: Any
    soc: Any
    v_rc1_v: Any
    v_rc2_v: Any
    pack_core_temp_k: Any
    pack_mid_temp_k: Any
    pack_surface_temp_k: Any
    winding_temp_k: Any
    case_temp_k: Any
    w_prime_j: Any
    energy: EnergyFlows
    stored_start: StoredEnergy


def zero_flows() -> EnergyFlows:
    """All flow accumulators at 0 J."""
    return EnergyFlows(**{name: jnp.asarray(0.0, dtype=jnp.float64) for name in FLOW_TERMS})


def stored_energy(params: PlantParams, state: PlantState) -> StoredEnergy:
    """Stored energies of ``state`` (absolute, J)."""
    vp = params.vehicle
    v = state.speed_mps
    return StoredEnergy(
        kinetic_translational=0.5 * vp.mass_kg * v * v,
        kinetic_rotational=0.5 * rotating_mass_kg(params) * v * v,
        potential=vp.mass_kg * vp.gravity_mps2 * altitude_at(params.route, state.position_m),
        magnetic=magnetic_energy_j(params.motor, state.iq_a),
    )


def _check(name: str, value: float, low: float, high: float) -> float:
    if not (math.isfinite(value) and low <= value <= high):
        raise TwinConfigError(f"initial_state: {name} = {value!r} outside [{low}, {high}]")
    return float(value)


def initial_state(
    params: PlantParams,
    *,
    soc: float = 0.9,
    battery_temp_k: float = 298.15,
    winding_temp_k: float = 298.15,
    case_temp_k: float = 298.15,
    speed_mps: float = 0.0,
    position_m: float = 0.0,
) -> PlantState:
    """A plant at rest electrically (no current, relaxed RC branches, full W').

    Raises :class:`plant.errors.TwinConfigError` for a value outside its physical range
    (SOC 0..1, temperatures 200..450 K, speed -30..30 m/s, finite position).
    """
    soc = _check("soc", soc, 0.0, 1.0)
    battery_temp_k = _check("battery_temp_k", battery_temp_k, 200.0, 450.0)
    winding_temp_k = _check("winding_temp_k", winding_temp_k, 200.0, 450.0)
    case_temp_k = _check("case_temp_k", case_temp_k, 200.0, 450.0)
    speed_mps = _check("speed_mps", speed_mps, -30.0, 30.0)
    position_m = _check("position_m", position_m, -1e9, 1e9)
    def f(x: float) -> Any:
        # strongly typed float64 (a weak type here would retrace jit on the second tick)
        return jnp.asarray(x, dtype=jnp.float64)

    zero_stored = StoredEnergy(*(f(0.0) for _ in STORED_TERMS))
    state = PlantState(
        time_s=f(0.0), position_m=f(position_m), speed_mps=f(speed_mps), distance_m=f(0.0),
        iq_a=f(0.0), soc=f(soc), v_rc1_v=f(0.0), v_rc2_v=f(0.0),
        pack_core_temp_k=f(battery_temp_k), pack_mid_temp_k=f(battery_temp_k),
        pack_surface_temp_k=f(battery_temp_k),
        winding_temp_k=f(winding_temp_k), case_temp_k=f(case_temp_k),
        w_prime_j=f(float(params.rider.w_prime_j)),
        energy=zero_flows(), stored_start=zero_stored,
    )
    start = stored_energy(params, state)
    return PlantState(**{fl.name: getattr(state, fl.name) for fl in fields(state)
                         if fl.name != "stored_start"}, stored_start=start)
