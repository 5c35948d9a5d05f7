"""Vehicle road load, rotating inertias and the drivetrain (motor reduction, chain).

Equations and symbols: :class:`plant.params.VehicleParams` and
:class:`plant.params.DrivetrainParams`. Forces in N, torques in Nm, speeds in
m/s and rad/s; positive is forward.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from plant._jax import jnp
from plant.params import PlantParams, VehicleParams


class RoadLoad(NamedTuple):
    """Resisting forces at the contact patch (N), positive when they oppose forward motion."""

    aero_n: Any
    rolling_n: Any
    grade_n: Any
    bearing_n: Any


def rotating_mass_kg(params: PlantParams) -> Any:
    """Rotating inertias reflected to the contact patch: (J_w + J_c/k^2 + c G^2 J_m) / r_w^2."""
    vp, dp = params.vehicle, params.drivetrain
    inertia = (vp.wheel_inertia_kg_m2
               + vp.crank_inertia_kg_m2 / dp.chain_ratio**2
               + dp.motor_coupled * params.motor.rotor_inertia_kg_m2 * dp.reduction**2)
    return inertia / vp.wheel_radius_m**2


def equivalent_mass_kg(params: PlantParams) -> Any:
    """m_eq = m + rotating_mass_kg: the mass the net force accelerates."""
    return params.vehicle.mass_kg + rotating_mass_kg(params)


def road_load(vp: VehicleParams, speed_mps: Any, wind_mps: Any, sin_theta: Any,
              mass_kg: Any = None) -> RoadLoad:
    """Aero (against the airspeed v + headwind), smoothed rolling, grade and bearing forces.

    ``sin_theta`` is sin(atan(grade)) at the vehicle's position; ``mass_kg`` the mass on
    the wheels (default the vehicle's; less the rider's while they walk beside it).
    """
    airspeed = speed_mps + wind_mps
    aero = 0.5 * vp.air_density_kg_m3 * vp.cda_m2 * airspeed * jnp.sqrt(
        airspeed * airspeed + vp.drag_eps_m2_s2)
    sign = jnp.tanh(speed_mps / vp.roll_speed_scale_mps)
    m_g = (vp.mass_kg if mass_kg is None else mass_kg) * vp.gravity_mps2
    rolling = vp.crr * m_g * sign
    grade_n = m_g * sin_theta
    omega_w = speed_mps / vp.wheel_radius_m
    bearing_nm = vp.bearing_torque_nm * sign + vp.bearing_viscous_nm_s_per_rad * omega_w
    return RoadLoad(aero_n=aero, rolling_n=rolling, grade_n=grade_n,
                    bearing_n=bearing_nm / vp.wheel_radius_m)


def gear_loss_torque_nm(
    params: PlantParams, motor_net_torque_nm: Any, motor_speed_rad_s: Any
) -> Any:
    """Reduction loss torque at the motor shaft, against rotation: (1-eta) |tau_net| tanh(w/w_g)."""
    dp = params.drivetrain
    return ((1.0 - dp.efficiency) * jnp.abs(motor_net_torque_nm)
            * jnp.tanh(motor_speed_rad_s / dp.gear_loss_speed_scale_rad_s))


def motor_force_n(
    params: PlantParams, motor_net_torque_nm: Any, motor_speed_rad_s: Any
) -> tuple[Any, Any]:
    """The motor's force at the contact patch through the reduction, c G (tau_net - tau_gear) / r_w,
    and the reduction's loss torque tau_gear (:func:`gear_loss_torque_nm`)."""
    dp = params.drivetrain
    tau_gear = gear_loss_torque_nm(params, motor_net_torque_nm, motor_speed_rad_s)
    force = (dp.motor_coupled * dp.reduction * (motor_net_torque_nm - tau_gear)
             / params.vehicle.wheel_radius_m)
    return force, tau_gear
