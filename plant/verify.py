"""The verification items of ``design/plant.md``, run offline: ``python -m plant.verify``.

Prints one JSON object of measured figures (not booleans); the tests in
``tests/test_plant_verify.py`` hold them to plant.md's tolerances. The control
laws come from ``control.law`` and enter the runner as arguments.

Scenarios (all from rest at 25 degC, SOC 90 %, still air):

1. v0: the point mass (no rotating inertia, no bearing drag, motor detached, no
   rider) pushed by a constant 180 N tow force up 4 % for 120 s.
2. coast: the full plant, no rider, no current, down -3 % for 400 s; cross-checked
   against the root of its own force balance (every drag term named), which also
   accounts for the gap to the point-mass figure.
3. thermal RC: one node (800 J/K, 0.05 K/W to 25 degC, 40 W) by the plant's own
   thermal node equation and RK4, 600 s in 10 ms steps.
4. energy audit: the accumulators at the end of the reference cycle (item 6).
5. soak: 6 % for 1800 s, IqRequest = 28.57 A x the ICD derating on the sensed case,
   the rider pedalling toward ``SOAK_TARGET_KMH``; again with derating disabled.
6. reference cycle: flat to 25 m, +6 % to 90 m, -3 % after, 60 s, ``control.law.step``
   with ``LawParams()`` (12 Nm cap), the rider pedalling toward ``CYCLE_TARGET_KMH``.
7. a stop of pedalling (issue 12): the full plant at 20 km/h on the flat, the rider not
   pedalling (the crank on its freewheel), no current, for 10 s; cross-checked against
   the coast force balance (every drag term of item 2, divided by the equivalent mass,
   integrated by RK4 in plain floats): the deceleration over the first second and the
   speed at 10 s.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from functools import partial
from typing import Any

import numpy as np

from control import law as control_law
from plant._jax import jax, jnp
from plant.audit import audit_table
from plant.integrate import rk4_step
from plant.motor import losses as motor_losses
from plant.params import ZERO_C_K, PlantParams, default_params
from plant.route import Route
from plant.runner import OfflineResult, Sensed, constant_schedule, run_offline
from plant.state import initial_state
from plant.thermal import node_rate_k_per_s
from plant.vehicle import equivalent_mass_kg, motor_force_n, road_load

AMBIENT_K = 298.15
KMH = 3.6
V0_DURATION_S = 120.0
COAST_DURATION_S = 400.0
SOAK_DURATION_S = 1800.0
CYCLE_DURATION_S = 60.0
SOAK_GRADE = 0.06
SOAK_TARGET_KMH = 12.0  # a loaded cargo bike grinding up 6 %: the rider holds ~100 W
# The rider wants to cruise at 32 km/h, above the assist limit: on the descent they stop
# pedalling there and gravity alone carries the bike to its coast terminal. (Aiming at
# 30 km/h, the 60 s cycle ends before the bike has coasted up from 30 to 32.4 km/h:
# the approach time constant m / (rho CdA v) is about 21 s.)
CYCLE_TARGET_KMH = 32.0
CYCLE_ROUTE = ((0.0, 25.0, 90.0), (0.0, 0.06, -0.03))
RC_HEAT_CAPACITY_J_PER_K = 800.0
RC_RESISTANCE_K_PER_W = 0.05
RC_POWER_W = 40.0


# --------------------------------------------------------------------------- laws
def zero_law(law_state: Any, sensed: Sensed) -> tuple[Any, Any]:
    """No current at all (passive runs)."""
    return law_state, jnp.zeros_like(sensed.speed_kmh)


def full_assist_law(params: control_law.LawParams, law_state: Any, sensed: Sensed) -> tuple[
        Any, Any]:
    """The soak's command: the assist cap times the ICD derating on the sensed case."""
    derate = control_law.derate_factor(params, sensed.case_temp_k, jnp)
    return law_state, control_law.IQ_CAP_A * derate


def reference_law(params: control_law.LawParams, law_state: Any, sensed: Sensed) -> tuple[
        Any, Any]:
    """The reference controller's law (assist, fade, cutoff with hysteresis, derating, cap)."""
    rider = control_law.RiderInputs(cadence_rpm=sensed.cadence_rpm,
                                    motor_rpm=sensed.motor_speed_rpm, level_gain=1.0,
                                    walk=0.0, brake=0.0)  # TOUR, switched on
    new_state, out = control_law.step(params, law_state, sensed.speed_kmh,
                                      sensed.pedal_torque_nm, sensed.case_temp_k, jnp, rider)
    return new_state, out.iq_request_a


# --------------------------------------------------------------------------- scenarios
def v0_params() -> PlantParams:
    """The v0 point mass: no rotating inertia, no bearing drag, no motor, 180 N tow, 4 %."""
    p = default_params(Route.constant(0.04))
    vehicle = replace(p.vehicle, wheel_inertia_kg_m2=0.0, crank_inertia_kg_m2=0.0,
                      bearing_torque_nm=0.0, bearing_viscous_nm_s_per_rad=0.0,
                      tow_force_n=180.0)
    return replace(p, vehicle=vehicle, drivetrain=replace(p.drivetrain, motor_coupled=0.0))


def v0_analytic_terminal_mps(p: PlantParams) -> float:
    """Solve F_tow = 0.5 rho CdA v^2 + Crr m g + m g sin(atan(grade)) by hand."""
    vp = p.vehicle
    grade = float(np.asarray(p.route.grade)[0])
    resist = vp.crr * vp.mass_kg * vp.gravity_mps2 + vp.mass_kg * vp.gravity_mps2 * math.sin(
        math.atan(grade))
    return math.sqrt((vp.tow_force_n - resist) / (0.5 * vp.air_density_kg_m3 * vp.cda_m2))


def coast_analytic_terminal_mps(p: PlantParams, grade: float) -> float:
    """Gravity minus rolling against drag: sqrt((m g (sin(atan(-grade)) - Crr)) / (0.5 rho CdA))."""
    vp = p.vehicle
    push = vp.mass_kg * vp.gravity_mps2 * (math.sin(math.atan(-grade)) - vp.crr)
    return math.sqrt(push / (0.5 * vp.air_density_kg_m3 * vp.cda_m2))


def coast_drag_n(p: PlantParams, speed_mps: float,
                 mass_kg: float | None = None) -> dict[str, float]:
    """Every force against the bike coasting at ``speed_mps`` (N): no rider, iq = 0, still air.

    The plant's own component laws at one operating point; ``motor`` is the drag of the
    rotor (core loss, shaft friction) and of the reduction, referred to the contact patch.
    ``mass_kg``: the mass on the wheels (default the vehicle's; the rider walking, less).
    """
    vp, dp = p.vehicle, p.drivetrain
    load = road_load(vp, speed_mps, 0.0, 0.0, mass_kg)
    omega_m = dp.motor_coupled * dp.reduction * (speed_mps / vp.wheel_radius_m)
    loss = motor_losses(p.motor, p.power_stage, 0.0, omega_m, 0.0, 0.0)
    f_motor, _ = motor_force_n(p, -loss.core_torque_nm - loss.friction_torque_nm, omega_m)
    return {"aero": float(load.aero_n), "rolling": float(load.rolling_n),
            "bearing": float(load.bearing_n), "motor": -float(f_motor)}


def coast_balance_terminal_mps(p: PlantParams, grade: float) -> float:
    """The speed where gravity down ``grade`` equals the sum of :func:`coast_drag_n` (bisection)."""
    vp = p.vehicle
    push_n = vp.tow_force_n - vp.mass_kg * vp.gravity_mps2 * math.sin(math.atan(grade))

    def net_n(v: float) -> float:
        return push_n - sum(coast_drag_n(p, v).values())

    lo, hi = 0.5, 60.0
    if not net_n(lo) > 0.0 > net_n(hi):
        raise ValueError(f"no coast terminal between {lo} and {hi} m/s on grade {grade}")
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if net_n(mid) > 0.0 else (lo, mid)
    return 0.5 * (lo + hi)


def run_v0() -> dict[str, float]:
    p = v0_params()
    res = run_offline(p, initial_state(p), zero_law, jnp.asarray(0.0),
                      constant_schedule(V0_DURATION_S), record_every=10)
    t, v = res.trace["time_s"], res.trace["speed_kmh"]
    return {
        "v0_terminal_kmh": float(v[-1]),
        "v0_at_20s_kmh": float(np.interp(20.0, t, v)),
        "v0_analytic_kmh": v0_analytic_terminal_mps(p) * KMH,
    }


def run_coast() -> dict[str, float]:
    p = default_params(Route.constant(-0.03))
    res = run_offline(p, initial_state(p), zero_law, jnp.asarray(0.0),
                      constant_schedule(COAST_DURATION_S), record_every=10)
    balance_mps = coast_balance_terminal_mps(p, -0.03)
    return {
        "coast_terminal_kmh": float(res.trace["speed_kmh"][-1]),
        "coast_analytic_kmh": coast_analytic_terminal_mps(p, -0.03) * KMH,
        "coast_balance_kmh": balance_mps * KMH,
        **{f"coast_drag_{k}_n": v for k, v in coast_drag_n(p, balance_mps).items()},
    }


STOP_SPEED_KMH = 20.0
STOP_DURATION_S = 10.0


def run_stop(duration_s: float = STOP_DURATION_S) -> dict[str, float]:
    """Item 7: the bike coasting on the flat from 20 km/h, and its force balance."""
    p = default_params(Route.constant(0.0))
    v0 = STOP_SPEED_KMH / KMH
    res = run_offline(p, initial_state(p, speed_mps=v0), zero_law, jnp.asarray(0.0),
                      constant_schedule(duration_s), record_every=10)
    t, v = res.trace["time_s"], res.trace["speed_kmh"] / KMH
    mass_kg = float(equivalent_mass_kg(p))

    def decel(speed: float) -> float:
        return -sum(coast_drag_n(p, speed).values()) / mass_kg

    h_s, speed, balance = 1e-3, v0, {}
    for k in range(1, round(duration_s / h_s) + 1):  # RK4 on dv/dt = -sum(F_drag(v)) / m_eq
        k1 = decel(speed)
        k2 = decel(speed + 0.5 * h_s * k1)
        k3 = decel(speed + 0.5 * h_s * k2)
        k4 = decel(speed + h_s * k3)
        speed += h_s / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if k in (1000, round(duration_s / h_s)):
            balance[k] = speed
    end = round(duration_s / h_s)
    return {
        "stop_decel_1s_mps2": (v0 - float(np.interp(1.0, t, v))) / 1.0,
        "stop_balance_decel_1s_mps2": (v0 - balance[1000]) / 1.0,
        "stop_speed_end_kmh": float(v[-1]) * KMH,
        "stop_balance_speed_end_kmh": balance[end] * KMH,
        "stop_initial_decel_balance_mps2": -decel(v0),
        "stop_cadence_max_rpm": float(np.max(res.trace["cadence_rpm"])),
    }


def run_thermal_rc(duration_s: float = 600.0, h_s: float = 0.01) -> dict[str, float]:
    """One RC node by the plant's node equation and RK4; tau from the 63.2 % rise."""
    def rate(temp_k: Any) -> tuple[Any, None]:
        out_w = (temp_k - AMBIENT_K) / RC_RESISTANCE_K_PER_W
        return node_rate_k_per_s(RC_HEAT_CAPACITY_J_PER_K, RC_POWER_W, out_w), None

    def body(temp_k: Any, _: Any) -> tuple[Any, Any]:
        new = rk4_step(rate, temp_k, h_s)
        return new, new

    n = round(duration_s / h_s)
    _, temps = jax.lax.scan(body, jnp.asarray(AMBIENT_K), None, length=n)
    temps = np.concatenate([[AMBIENT_K], np.asarray(temps)])
    times = np.arange(n + 1) * h_s
    steady = float(temps[-1])
    rise = steady - AMBIENT_K
    target = AMBIENT_K + (1.0 - math.exp(-1.0)) * rise
    tau = float(np.interp(target, temps, times))
    return {"thermal_rc_steady_c": steady - ZERO_C_K, "thermal_rc_tau_s": tau}


SOAK_LAW = partial(full_assist_law, control_law.LawParams())
SOAK_LAW_NO_DERATE = partial(full_assist_law, control_law.LawParams(derate_enabled=False))
CYCLE_LAW = partial(reference_law, control_law.LawParams())


def soak_run(derate: bool, duration_s: float = SOAK_DURATION_S, tick_s: float = 1e-3,
             substeps: int = 10, params: PlantParams | None = None) -> OfflineResult:
    """The 6 % soak at full assist (derating as the ICD says, or disabled).

    The law runs every 10 ms whatever the tick; one record per 100 ms.
    """
    p = default_params(Route.constant(SOAK_GRADE)) if params is None else params
    p = replace(p, tick_s=tick_s, substeps=substeps)
    period_s = control_law.LawParams().control_period_s
    sched = constant_schedule(duration_s, period_s, ambient_temp_k=AMBIENT_K,
                              target_speed_mps=SOAK_TARGET_KMH / KMH)
    return run_offline(p, initial_state(p), SOAK_LAW if derate else SOAK_LAW_NO_DERATE,
                       jnp.asarray(0.0), sched, ticks_per_period=round(period_s / tick_s),
                       record_every=10)


def soak_figures(with_derate: OfflineResult, without: OfflineResult) -> dict[str, float]:
    tr = with_derate.trace
    t, case, winding, iq = tr["time_s"], tr["case_temp_k"], tr["winding_temp_k"], tr["iq_a"]
    hot = np.flatnonzero(case >= 340.0)
    nan = float("nan")
    if hot.size:
        i = int(hot[0])
        t_cross = float(np.interp(340.0, case[max(i - 1, 0):i + 1], t[max(i - 1, 0):i + 1]))
        offset = float(np.interp(t_cross, t, winding - case))
        before, after = float(np.median(iq[:i])), float(np.median(iq[i:]))
    else:
        t_cross = offset = before = after = nan
    return {
        "case_cross_340k_s": t_cross,
        "winding_case_offset_k": offset,
        "iq_median_before_a": before,
        "iq_median_after_a": after,
        "winding_peak_c": float(np.max(winding)) - ZERO_C_K,
        "winding_peak_no_derate_c": float(np.max(without.trace["winding_temp_k"])) - ZERO_C_K,
        "winding_end_no_derate_c": float(without.trace["winding_temp_k"][-1]) - ZERO_C_K,
        "mean_speed_kmh": float(np.mean(tr["speed_kmh"])),
    }


def cycle_params() -> PlantParams:
    return default_params(Route.from_table(*CYCLE_ROUTE))


def cycle_run(tick_s: float = 1e-3, substeps: int = 10, duration_s: float = CYCLE_DURATION_S,
              params: PlantParams | None = None,
              target_kmh: float | None = None) -> OfflineResult:
    """The reference drive cycle with the reference law (``LawParams()`` defaults)."""
    p = replace(cycle_params() if params is None else params, tick_s=tick_s, substeps=substeps)
    target_kmh = CYCLE_TARGET_KMH if target_kmh is None else target_kmh
    period_s = control_law.LawParams().control_period_s
    sched = constant_schedule(duration_s, period_s, ambient_temp_k=AMBIENT_K,
                              target_speed_mps=target_kmh / KMH)
    return run_offline(p, initial_state(p), CYCLE_LAW, control_law.initial_state(jnp), sched,
                       ticks_per_period=round(period_s / tick_s))


def cycle_figures(res: OfflineResult) -> dict[str, float]:
    tr = res.trace
    ups = np.flatnonzero(tr["cross_up"] > 0.5)
    if not ups.size:
        return {"cross_25kmh_s": float("nan"), "speed_at_cross_kmh": float("nan"),
                "peak_after_cross_kmh": float("nan")}
    i = int(ups[0])
    return {
        "cross_25kmh_s": float(tr["cross_up_time_s"][i]),
        "speed_at_cross_kmh": float(tr["cross_up_speed_kmh"][i]),
        "peak_after_cross_kmh": float(np.max(tr["speed_kmh"][i:])),
    }


def final_energy(res: OfflineResult) -> dict[str, float]:
    """The ``e_*`` terms at the end of a run."""
    return {k: float(v[-1]) for k, v in res.trace.items() if k.startswith("e_")}


def run_all(soak: bool = True) -> dict[str, Any]:
    """Every item; ``soak=False`` skips the two 1800 s soak runs (figures NaN)."""
    result: dict[str, Any] = {}
    v0 = run_v0()
    coast = run_coast()
    rc = run_thermal_rc()
    cycle = cycle_run()
    audit = audit_table(final_energy(cycle))
    result.update(v0_terminal_kmh=v0["v0_terminal_kmh"], v0_at_20s_kmh=v0["v0_at_20s_kmh"],
                  coast_terminal_kmh=coast["coast_terminal_kmh"],
                  thermal_rc_steady_c=rc["thermal_rc_steady_c"],
                  thermal_rc_tau_s=rc["thermal_rc_tau_s"],
                  energy_closure_pct=audit["closure_error_pct"])
    if soak:
        result["soak"] = soak_figures(soak_run(True), soak_run(False))
    else:
        result["soak"] = dict.fromkeys(
            ("case_cross_340k_s", "winding_case_offset_k", "iq_median_before_a",
             "iq_median_after_a", "winding_peak_c", "winding_peak_no_derate_c"), float("nan"))
    result["reference_cycle"] = cycle_figures(cycle)
    result["stop_of_pedalling"] = run_stop()
    result["energy_audit"] = audit
    result["analytic"] = {"v0_terminal_kmh": v0["v0_analytic_kmh"],
                          "coast_terminal_kmh": coast["coast_analytic_kmh"],
                          "coast_balance_kmh": coast["coast_balance_kmh"],
                          "coast_drag_n": {k.removeprefix("coast_drag_").removesuffix("_n"): v
                                           for k, v in coast.items()
                                           if k.startswith("coast_drag_")}}
    return result


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m plant.verify", description=__doc__)
    parser.add_argument("--no-soak", action="store_true", help="skip the two 1800 s soaks")
    args = parser.parse_args(argv)
    result = run_all(soak=not args.no_soak)
    sys.stdout.write(json.dumps(_jsonable(result), indent=2) + "\n")  # this CLI's output
    return 0


if __name__ == "__main__":
    sys.exit(main())
