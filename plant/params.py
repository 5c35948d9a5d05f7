"""Plant parameters: frozen PyTrees holding the calibration of ``design/plant.md``.

Every field is a real, nameable quantity with its unit in the name. Values the
design marks "about" are representative; each docstring says why the value
was chosen. Tables are tuples (immutable, hashable). ``tick_s`` and
``substeps`` are static (they set the shape of the ``lax.scan``); everything
else is data, so changing a value does not recompile the step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from plant._jax import jax
from plant.route import Route

ZERO_C_K = 273.15


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class VehicleParams:
    """Longitudinal vehicle on the road.

    m_eq dv/dt = F_trac - F_aero - F_roll - F_grade - F_bearing with
    F_aero = 0.5 rho CdA (v + w) sqrt((v + w)^2 + eps) (w headwind, m/s),
    F_roll = Crr m g tanh(v / v_roll), F_grade = m g sin(atan(grade(x))),
    F_bearing = (tau_b0 tanh(v / v_roll) + b_b omega_w) / r_w with omega_w = v / r_w.

    ``mass_kg`` m = 180 kg (bike + rider 120 kg + cargo 60 kg). ``wheel_radius_m``
    r_w = 0.29 m loaded. ``crr`` 0.008 (asphalt), ``roll_speed_scale_mps`` 0.3 m/s is the
    tanh smoothing of sgn(v). ``cda_m2`` 0.80 m^2 (upright rider plus cargo),
    ``air_density_kg_m3`` 1.20. ``drag_eps_m2_s2`` 1e-6 smooths |v| at zero airspeed.
    ``wheel_inertia_kg_m2`` about 0.20 kg m^2 for both wheels together: a 20" cargo
    front wheel (~0.07) plus a rear wheel carrying the geared hub shell (~0.13).
    ``crank_inertia_kg_m2`` about 0.01 kg m^2: crank arms and chainring (the rider's legs
    are in ``mass_kg``). ``bearing_torque_nm`` about 0.02 Nm and
    ``bearing_viscous_nm_s_per_rad`` about 5e-4 Nm s/rad (both hubs and the bottom
    bracket): about 1 W at 32 km/h, small next to rolling (14 N) as in the notebook's
    audit. ``tow_force_n`` is an external constant force at the contact patch (0 in
    use; the v0 verification applies its 180 N "constant tractive force" through it).
    """

    mass_kg: float = 180.0
    wheel_radius_m: float = 0.29
    crr: float = 0.008
    roll_speed_scale_mps: float = 0.3
    cda_m2: float = 0.80
    air_density_kg_m3: float = 1.20
    drag_eps_m2_s2: float = 1e-6
    gravity_mps2: float = 9.81
    wheel_inertia_kg_m2: float = 0.20
    crank_inertia_kg_m2: float = 0.01
    bearing_torque_nm: float = 0.02
    bearing_viscous_nm_s_per_rad: float = 5e-4
    tow_force_n: float = 0.0


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class DrivetrainParams:
    """Motor -> wheel reduction and crank -> wheel chain.

    omega_m = c G omega_w; the motor's net shaft torque tau_net reaches the wheel as
    G (tau_net - tau_gear) with the gear loss torque
    tau_gear = (1 - eta) |tau_net| tanh(omega_m / omega_g) (so the loss is (1 - eta) of
    the transmitted power whichever way it flows, and zero at standstill).
    omega_crank = omega_w / k_chain; the rider's crank torque reaches the wheel as
    tau_crank / k_chain (a fixed gear: no freewheel, cadence follows the wheel).

    ``reduction`` G = 2.5 (geared hub), ``efficiency`` eta = 0.97.
    ``gear_loss_speed_scale_rad_s`` omega_g = 1 rad/s (smoothing only).
    ``chain_ratio`` k_chain = 38/16 = 2.375 wheel turns per crank turn: 96 rpm at 25 km/h.
    ``motor_coupled`` c = 1 (motor in the hub); 0 detaches motor and rotor inertia
    ("no motor", used by the v0 point-mass verification).
    """

    reduction: float = 2.5
    efficiency: float = 0.97
    gear_loss_speed_scale_rad_s: float = 1.0
    chain_ratio: float = 38.0 / 16.0
    motor_coupled: float = 1.0


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class MotorParams:
    """PMSM (q-axis only, i_d = 0), peak-current convention.

    tau_em = K_t i_q; back-EMF (phase peak) e = K_e omega_m with K_e = K_t / 1.5;
    v_q = R_s(T_w) i_q + L_q(i_q) di_q/dt + K_e omega_m;
    R_s(T) = R_s20 (1 + alpha (T - 293.15 K)); L_q(i) = L_q0 / (1 + (i / i_sat)^2)
    (saturation), whose magnetic energy is W_mag = 0.75 L_q0 i_sat^2 ln(1 + (i/i_sat)^2).
    Losses: copper P_cu = 1.5 R_s(T_w) i_q^2; core P_core = (k1 + k2 |omega_m|) |omega_m|
    (iron, acting as a drag torque on the rotor); shaft viscous friction b_m omega_m^2.

    ``kt_nm_per_a`` K_t = 0.42 Nm/A. ``rs_ohm_20c`` R_s20 = 0.08 ohm, ``rs_tempco_per_k``
    alpha = 0.00393 /K (copper). ``lq_h`` L_q0 = 250 uH unsaturated.
    ``lq_sat_current_a`` i_sat about 80 A: L_q falls to 89 % at the 28.6 A assist cap and
    to half at 80 A, typical of a small geared-hub PMSM. ``pole_pairs`` 10.
    ``rotor_inertia_kg_m2`` about 4e-4 kg m^2 (reflected through G^2 = 6.25: 2.5e-3 kg m^2).
    ``core_loss_w_per_rad_s`` k1 about 0.02 W s/rad, ``core_loss_w_per_rad2_s2`` k2 about
    4e-4 W s^2/rad^2 (plant.md): 4 W at 32 km/h. ``friction_nm_s_per_rad`` b_m about
    1e-4 Nm s/rad: 0.6 W at 32 km/h (the notebook's audit term of that size).
    ``core_loss_speed_scale_rad_s`` 1 rad/s smooths the sign of omega_m.
    """

    kt_nm_per_a: float = 0.42
    rs_ohm_20c: float = 0.08
    rs_tempco_per_k: float = 0.00393
    rs_ref_temp_k: float = 293.15
    lq_h: float = 250e-6
    lq_sat_current_a: float = 80.0
    pole_pairs: float = 10.0
    rotor_inertia_kg_m2: float = 4e-4
    core_loss_w_per_rad_s: float = 0.02
    core_loss_w_per_rad2_s2: float = 4e-4
    core_loss_speed_scale_rad_s: float = 1.0
    friction_nm_s_per_rad: float = 1e-4


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class PowerStageParams:
    """Inverter and its current loop (the plant side of IqRequest).

    i_ref = clip(IqRequest, -I_max, I_max); the closed current loop is a first-order lag
    di_q/dt = (i_ref,v - i_q) / tau_i, where i_ref,v is i_ref limited to the currents the
    available phase voltage can hold: |R_s i + K_e omega_m| <= V_pack / sqrt(3) (SVPWM);
    di_q/dt is further bounded so that |v_q| <= V_pack / sqrt(3) (inductive voltage).
    Losses (to the controller housing, not the motor): conduction 1.5 R_on i_q^2,
    switching k_sw V_pack |i_q|.

    ``current_tau_s`` tau_i about 5 ms (plant.md). ``current_limit_a`` I_max about 40 A:
    a 250 W-class inverter's phase-current rating above the 28.6 A assist cap.
    ``r_on_ohm`` R_on about 8 mOhm (MOSFET plus shunt): 10 W at the cap.
    ``switching_loss_fraction`` k_sw about 0.003 (3 W at the cap on 48 V): together about
    1.2 % of the stage's throughput, a typical 98-99 % efficient 48 V inverter.
    ``current_eps_a`` 0.1 A smooths |i_q| at zero.
    """

    current_tau_s: float = 0.005
    current_limit_a: float = 40.0
    r_on_ohm: float = 0.008
    switching_loss_fraction: float = 0.003
    current_eps_a: float = 0.1


# Cell open-circuit voltage of an NMC 18650 (V) at these SOC points (0..1).
NMC_SOC_POINTS: tuple[float, ...] = (
    0.0, 0.05, 0.10, 0.20, 0.30, 0.40, 0.50, 0.60, 0.70, 0.80, 0.90, 1.0)
NMC_CELL_OCV_V: tuple[float, ...] = (
    3.00, 3.30, 3.45, 3.55, 3.62, 3.68, 3.74, 3.82, 3.90, 3.98, 4.07, 4.18)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class BatteryParams:
    """13S5P NMC pack as a 2-RC equivalent circuit.

    V = OCV(SOC) - I R0(T) - V1 - V2 (I > 0 discharging); dVk/dt = I / Ck - Vk / (Rk(T) Ck);
    dSOC/dt = -I / (3600 Q); Rk(T) = Rk_ref exp(Ea / R_gas (1/T - 1/T_ref)) (Arrhenius).
    OCV(SOC) = n_s * interp(SOC, soc_points, cell_ocv_v). Heat released in the pack:
    I^2 R0 + V1^2 / R1 + V2^2 / R2 (Joule; reversible heat neglected).

    ``series`` 13, ``capacity_ah`` Q = 15 Ah (5P of 3 Ah cells). OCV table: a typical NMC
    curve, 48.6 V at 50 % SOC ("about 48 V nominal"), 54.3 V full.
    Pack resistances at ``ref_temp_k`` 25 degC (cell values x 13/5): ``r0_ohm`` about
    0.078 ohm (30 mOhm cell DC resistance), ``r1_ohm`` about 0.039 ohm with ``c1_f``
    256 F (tau 10 s, charge transfer), ``r2_ohm`` about 0.052 ohm with ``c2_f`` 1923 F
    (tau 100 s, diffusion). ``activation_energy_j_per_mol`` about 20 kJ/mol: resistances
    double between 25 degC and 0 degC, as NMC cells do.
    """

    series: float = 13.0
    capacity_ah: float = 15.0
    soc_points: tuple[float, ...] = NMC_SOC_POINTS
    cell_ocv_v: tuple[float, ...] = NMC_CELL_OCV_V
    r0_ohm: float = 0.078
    r1_ohm: float = 0.039
    c1_f: float = 256.0
    r2_ohm: float = 0.052
    c2_f: float = 1923.0
    ref_temp_k: float = 298.15
    activation_energy_j_per_mol: float = 20000.0
    gas_constant_j_per_mol_k: float = 8.314


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class BatteryThermalParams:
    """Battery thermal: one lumped node, or (``radial_network``) core -> mid -> surface.

    Lumped: C dT/dt = Q - h(v) (T - T_amb), h(v) = h0 (1 + k_v |v|).
    Radial: the Joule heat enters the core; C_c dT_c/dt = Q - (T_c - T_m)/R_cm,
    C_m dT_m/dt = (T_c - T_m)/R_cm - (T_m - T_s)/R_ms, C_s dT_s/dt = (T_m - T_s)/R_ms -
    h(v)(T_s - T_amb), with C_c + C_m + C_s = C. The pack temperature reported (the BMS
    sensor) is the surface node; in lumped mode all three nodes carry the same value.

    ``heat_capacity_j_per_k`` C about 3000 J/K: 65 cells x 46 g x ~900 J/(kg K) plus
    holders and housing. ``cooling_w_per_k`` h0 = 0.15 W/K and
    ``cooling_speed_gain_s_per_m`` k_v = 0.3 s/m (plant.md). Radial split about
    40/35/25 % core/mid/surface with ``r_core_mid_k_per_w`` and ``r_mid_surface_k_per_w``
    about 0.15 K/W each: a 20 W sustained load sets up the notebook's ~6 K core-to-skin
    gradient. ``radial_network`` is static (it changes the equations).
    """

    heat_capacity_j_per_k: float = 3000.0
    cooling_w_per_k: float = 0.15
    cooling_speed_gain_s_per_m: float = 0.3
    core_fraction: float = 0.40
    mid_fraction: float = 0.35
    r_core_mid_k_per_w: float = 0.15
    r_mid_surface_k_per_w: float = 0.15
    radial_network: bool = field(default=False, metadata={"static": True})


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class MotorThermalParams:
    """Two-node motor thermal: winding (with stator iron) -> case -> ambient.

    C_w dT_w/dt = P_cu + P_core - (T_w - T_c) / R_wc;
    C_c dT_c/dt = (T_w - T_c) / R_wc + P_fric + P_gear - G_ca(v) (T_c - T_amb),
    G_ca(v) = g0 + g_v |v|. The case carries the sensor the controller derates on.

    ``winding_heat_capacity_j_per_k`` C_w about 300 J/K (~0.5 kg copper plus the stator
    teeth in contact). ``case_heat_capacity_j_per_k`` C_c about 1500 J/K (~1.6 kg of
    aluminium hub shell and gears). ``winding_case_resistance_k_per_w`` R_wc about
    0.35 K/W (slot liner, varnish, stator-to-shell contact). ``case_ambient_w_per_k`` g0
    about 1.2 W/K and ``case_ambient_speed_gain_w_s_per_k_m`` g_v about 0.1 W s/(K m).
    With these the 6 % soak at full assist (~120 W of copper loss) lands in plant.md's
    band: the case tau C_c / G_ca is about 1000 s, the winding-case offset about 40 K.
    ``insulation_limit_k`` 393.15 K (120 degC: class B 130 degC less a 10 K margin).
    """

    winding_heat_capacity_j_per_k: float = 300.0
    case_heat_capacity_j_per_k: float = 1500.0
    winding_case_resistance_k_per_w: float = 0.35
    case_ambient_w_per_k: float = 1.2
    case_ambient_speed_gain_w_s_per_k_m: float = 0.1
    insulation_limit_k: float = ZERO_C_K + 120.0


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class RiderParams:
    """Rider: pedals toward a target speed, limited by a W'-balance (Skiba 2012).

    Demanded crank torque tau_d = clip(k_v (v_target - v), 0, tau_peak); available power
    P_avail = CP + (P_max - CP) W'/W'0; tau_crank = min(tau_d, P_avail / max(omega_c, w_min))
    and 0 when v_target <= 0. Power P = tau_crank omega_c.
    W' balance: dW'/dt = -(P - CP) when P > CP, else (W'0 - W') / tau_rec with
    tau_rec = 546 exp(-0.01 (CP - P)) + 316 s (Skiba 2012).

    ``critical_power_w`` CP = 150 W, ``w_prime_j`` W'0 about 12 kJ (plant.md; an untrained
    commuter). ``max_power_w`` P_max about 350 W at a full W' (a seated effort a
    laden cargo-bike rider sustains for tens of seconds). ``peak_torque_nm`` tau_peak
    about 40 Nm at the crank (a seated standing start). ``speed_gain_nm_s_per_m`` k_v
    about 20 Nm per m/s: a 1 km/h shortfall asks 5.6 Nm, a gentle cruise controller.
    (A 500 W / 60 Nm sprinter reaches 25 km/h on the reference cycle's climb, not on
    its descent as plant.md expects.)
    ``min_crank_speed_rad_s`` w_min 1 rad/s keeps the power limit finite at standstill.

    Besides pedalling (legal.md's rider states, :mod:`plant.rider`): ``mass_kg`` 85 kg of
    the vehicle's 180 kg is the rider (plant.md), off the vehicle while walking beside
    it; the walking push F = ``walk_push_n`` (1 - v / ``walk_push_zero_mps``), 40 N
    fading to 0 at 5 km/h (legal.md) and held back by the rider beyond it, within
    +-``walk_push_n``; back-pedalling turns the crank backward on its freewheel with
    ``backpedal_torque_nm`` 10 Nm (a gentle backward push: the crank sensor's sign test).
    """

    critical_power_w: float = 150.0
    w_prime_j: float = 12000.0
    max_power_w: float = 350.0
    peak_torque_nm: float = 40.0
    speed_gain_nm_s_per_m: float = 20.0
    min_crank_speed_rad_s: float = 1.0
    recovery_tau_a_s: float = 546.0
    recovery_tau_rate_per_w: float = 0.01
    recovery_tau_b_s: float = 316.0
    mass_kg: float = 85.0
    walk_push_n: float = 40.0
    walk_push_zero_mps: float = 5.0 / 3.6
    backpedal_torque_nm: float = 10.0


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class PlantParams:
    """The whole plant: one sub-PyTree per component plus the route and the tick.

    ``crossing_speed_kmh``: the speed whose crossings the step localizes (25.000 km/h,
    the EU Class-1 cutoff). ``tick_s`` (bench tick, default 1 ms) and ``substeps``
    (RK4 substeps per tick, default 10 x 100 us) are static.
    """

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    drivetrain: DrivetrainParams = field(default_factory=DrivetrainParams)
    motor: MotorParams = field(default_factory=MotorParams)
    power_stage: PowerStageParams = field(default_factory=PowerStageParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    battery_thermal: BatteryThermalParams = field(default_factory=BatteryThermalParams)
    motor_thermal: MotorThermalParams = field(default_factory=MotorThermalParams)
    rider: RiderParams = field(default_factory=RiderParams)
    route: Route = field(default_factory=Route.flat)
    crossing_speed_kmh: float = 25.0
    tick_s: float = field(default=1e-3, metadata={"static": True})
    substeps: int = field(default=10, metadata={"static": True})


def default_params(route: Route | None = None) -> PlantParams:
    """The reference calibration of plant.md, on ``route`` (a level road when None)."""
    return PlantParams(route=Route.flat() if route is None else route)
