"""The plant's right-hand side: d(state)/dt and the algebraic quantities at one instant.

Couplings (all in one place so the energy bookkeeping can be read in one go):

- kinematics: omega_w = v / r_w, omega_m = c G omega_w, omega_c = omega_w / k_chain;
- motor: tau_net = K_t i_q - tau_core - b_m omega_m, reaching the wheel as
  G (tau_net - tau_gear); the inverter draws P_dc = P_stage + P_cu + P_L + K_t i_q omega_m
  from the pack, with P_L = 1.5 L_q(i_q) i_q di_q/dt (the magnetic-energy rate);
- road: m_eq dv/dt = c G (tau_net - tau_gear) / r_w + tau_c / (k_chain r_w) + F_tow
  + F_walk - F_aero - F_roll - F_grade - F_bearing - F_brake, where a walking rider
  (:data:`plant.rider.WALK`) pushes with F_walk and their mass m_r is off the wheels
  (m_eq, F_roll and F_grade less theirs) and the brake's F_brake = F_lever tanh(v / v_roll)
  at the wheel turns into heat (the audit's ``brake`` sink);
- heat: copper + core into the winding, friction + gear into the case, Joule into the pack.

The bus voltage that limits the current loop is the pack terminal voltage at the
power drawn without the inductive term, to first order (E - R0 P / E; this breaks
the algebraic loop I -> V -> di/dt -> I); the pack current itself is solved exactly
from the full P_dc, so the audit stays exact.

Temperature-dependent resistances (R_s(T_w), R0/R1/R2(T_pack)) are evaluated once
per tick at the tick's starting temperatures (:class:`TickConstants`): the
temperatures move by well under 1 mK in a 1 ms tick, and keeping exp() out of the
40 right-hand-side evaluations per tick is a large part of the tick's cost. The
same constants enter both the flows and their accumulators, so the audit is exact.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from plant import battery, motor, rider, thermal
from plant._jax import jnp
from plant.params import PlantParams
from plant.route import sin_theta_at
from plant.state import EnergyFlows, PlantState, StoredEnergy
from plant.vehicle import equivalent_mass_kg, motor_force_n, road_load


class Drive(NamedTuple):
    """Per-substep inputs: already sanitized (finite) and clipped."""

    iq_ref_a: Any
    ambient_temp_k: Any
    wind_mps: Any
    target_speed_mps: Any
    rider_mode: Any = rider.RIDE  # plant.rider's RIDE, BACKPEDAL or WALK
    brake_force_n: Any = 0.0  # the brake lever's force at the wheel (>= 0)


class TickConstants(NamedTuple):
    """Slow quantities held for one tick (evaluated at the tick's starting state)."""

    phase_resistance_ohm: Any
    battery: battery.Resistances


def tick_constants(params: PlantParams, s: PlantState) -> TickConstants:
    """R_s at the winding temperature and the pack resistances at the core temperature."""
    return TickConstants(
        phase_resistance_ohm=motor.phase_resistance_ohm(params.motor, s.winding_temp_k),
        battery=battery.resistances(params.battery, s.pack_core_temp_k))


class Aux(NamedTuple):
    """Algebraic quantities at one instant (what the outputs report)."""

    motor_speed_rad_s: Any
    crank_speed_rad_s: Any
    motor_torque_nm: Any  # electromagnetic K_t i_q
    pedal_torque_nm: Any  # what the crank sensor reads (negative back-pedalling)
    walk_push_n: Any
    rider_power_w: Any
    pack_voltage_v: Any
    pack_current_a: Any
    pack_ocv_v: Any
    battery_infeasible: Any


def derivatives(
    params: PlantParams, s: PlantState, u: Drive, c: TickConstants
) -> tuple[PlantState, Aux]:
    """d(state)/dt at ``s`` under ``u`` with the tick's constants ``c``, and the algebraics."""
    vp, dp, mp, ps, bp = (params.vehicle, params.drivetrain, params.motor,
                          params.power_stage, params.battery)
    v = s.speed_mps
    omega_w = v / vp.wheel_radius_m
    omega_m = dp.motor_coupled * dp.reduction * omega_w
    omega_c = omega_w / dp.chain_ratio
    sin_theta = sin_theta_at(params.route, s.position_m)

    # battery state -> internal emf; motor operating point
    res = c.battery
    emf = battery.internal_emf_v(bp, s.soc, s.v_rc1_v, s.v_rc2_v)
    rs = c.phase_resistance_ohm
    loss = motor.losses(mp, ps, s.iq_a, omega_m, rs, emf)
    tau_em = mp.kt_nm_per_a * s.iq_a
    p_em = tau_em * omega_m
    p_static = loss.stage_w + loss.copper_w + p_em
    bus_v = emf - res.r0_ohm * p_static / emf
    diq, _ = motor.current_derivative_a_per_s(mp, ps, s.iq_a, u.iq_ref_a, omega_m, bus_v, rs)
    p_inductive = 1.5 * motor.q_inductance_h(mp, s.iq_a) * s.iq_a * diq
    pack = battery.terminal(emf, res.r0_ohm, p_static + p_inductive)

    # mechanics
    tau_net = tau_em - loss.core_torque_nm - loss.friction_torque_nm
    f_motor, tau_gear = motor_force_n(params, tau_net, omega_m)
    rp = params.rider
    walking = u.rider_mode == rider.WALK
    seated_target = jnp.where(u.rider_mode == rider.RIDE, u.target_speed_mps, 0.0)
    effort = rider.effort(rp, v, seated_target, omega_c, s.w_prime_j)
    off_kg = jnp.where(walking, rp.mass_kg, 0.0)  # the walking rider's mass
    load = road_load(vp, v, u.wind_mps, sin_theta, vp.mass_kg - off_kg)
    f_rider = effort.crank_torque_nm / (dp.chain_ratio * vp.wheel_radius_m)
    f_walk = jnp.where(walking, rider.walk_push_n(rp, v), 0.0)
    f_brake = u.brake_force_n * jnp.tanh(v / vp.roll_speed_scale_mps)
    f_net = (f_motor + f_rider + vp.tow_force_n + f_walk
             - load.aero_n - load.rolling_n - load.grade_n - load.bearing_n - f_brake)
    dv = f_net / (equivalent_mass_kg(params) - off_kg)
    walking_w = jnp.where(walking, rider.walking_power_w(rp, f_walk, v, dv, vp.gravity_mps2,
                                                         sin_theta), 0.0)

    # electrochemistry and heat
    dsoc, dv1, dv2 = battery.derivatives(bp, res, pack.current_a, s.v_rc1_v, s.v_rc2_v)
    joule = battery.joule_heat_w(res, pack.current_a, s.v_rc1_v, s.v_rc2_v)
    gear_w = tau_gear * omega_m
    d_tw, d_tc = thermal.motor_rates(
        params.motor_thermal, s.winding_temp_k, s.case_temp_k, u.ambient_temp_k, v,
        winding_heat_w=loss.copper_w + loss.core_w, case_heat_w=loss.friction_w + gear_w)
    d_core, d_mid, d_surf = thermal.battery_rates(
        params.battery_thermal, s.pack_core_temp_k, s.pack_mid_temp_k, s.pack_surface_temp_k,
        u.ambient_temp_k, v, joule)

    flows = EnergyFlows(
        human=effort.power_w,
        walking=walking_w,
        tow=vp.tow_force_n * v,
        battery_terminal=pack.voltage_v * pack.current_a,
        battery_internal=joule,
        aero=load.aero_n * v,
        rolling=load.rolling_n * v,
        grade=vp.mass_kg * vp.gravity_mps2 * sin_theta * v,  # the whole mass: potential's
        bearing=load.bearing_n * v,
        brake=f_brake * v,
        gear=gear_w,
        motor_copper=loss.copper_w,
        motor_core=loss.core_w,
        shaft_friction=loss.friction_w,
        power_stage=loss.stage_w,
    )
    zero = jnp.zeros_like(v)
    ds = PlantState(
        time_s=jnp.ones_like(v), position_m=v, speed_mps=dv, distance_m=jnp.abs(v),
        iq_a=diq, soc=dsoc, v_rc1_v=dv1, v_rc2_v=dv2,
        pack_core_temp_k=d_core, pack_mid_temp_k=d_mid, pack_surface_temp_k=d_surf,
        winding_temp_k=d_tw, case_temp_k=d_tc, w_prime_j=effort.w_prime_rate_w,
        energy=flows, stored_start=StoredEnergy(zero, zero, zero, zero),
    )
    aux = Aux(
        motor_speed_rad_s=omega_m, crank_speed_rad_s=omega_c,
        motor_torque_nm=tau_em,
        pedal_torque_nm=jnp.where(u.rider_mode == rider.BACKPEDAL, -rp.backpedal_torque_nm,
                                  effort.crank_torque_nm),
        walk_push_n=f_walk,
        rider_power_w=effort.power_w, pack_voltage_v=pack.voltage_v,
        pack_current_a=pack.current_a, pack_ocv_v=battery.ocv_v(bp, s.soc),
        battery_infeasible=pack.infeasible,
    )
    return ds, aux
