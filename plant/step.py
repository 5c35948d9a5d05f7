"""One bench tick: ``step(params, state, inputs) -> (state, outputs)``.

A tick (``params.tick_s``, default 1 ms) is ``params.substeps`` (default 10)
substeps in one ``lax.scan``; inputs are held constant over the tick.
Fast states go by RK4, slow states by Euler inside each substep, the energy
accumulators by the trapezoid rule (:mod:`plant.partition`). The function is pure and bit-for-bit
reproducible: the same (params, state,
inputs) give the same bits. Wrap it in ``jax.jit`` (or use
:class:`plant.realtime.TickStepper`) so that one tick is one compiled call.

Errors inside jit are values: ``TickOutputs.error`` is a bit mask,
1 = the new state is not finite, 2 = the pack could not deliver the power the
stage drew (its terminal equation had no real solution), 4 = a non-finite input
(it was replaced: iq request 0 A, ambient 298.15 K, wind 0, target speed 0, rider mode
RIDE, brake force 0).
"""

from __future__ import annotations

from typing import Any, NamedTuple

from jax.flatten_util import ravel_pytree

from plant._jax import jax, jnp
from plant.crossing import localize
from plant.dynamics import Aux, Drive, derivatives, tick_constants
from plant.integrate import rk4_step
from plant.motor import current_reference_a
from plant.params import PlantParams
from plant.partition import (
    IQ_INDEX,
    N_SLOW_STATES,
    SPEED_INDEX,
    assemble,
    fast_vector,
    slow_vector,
)
from plant.rider import RIDE
from plant.route import altitude_at, grade_at
from plant.state import FLOW_TERMS, STORED_TERMS, PlantState, stored_energy

KMH_PER_MPS = 3.6
RAD_S_TO_RPM = 60.0 / (2.0 * jnp.pi)
ERROR_NONFINITE_STATE = 1
ERROR_BATTERY_INFEASIBLE = 2
ERROR_BAD_INPUT = 4
DEFAULT_AMBIENT_K = 298.15


class TickInputs(NamedTuple):
    """What the bench gives the plant for one tick.

    iq_request_a: q-axis current reference from the controller (A);
    ambient_temp_k: air temperature (K); wind_mps: headwind (m/s, negative = tailwind);
    target_speed_mps: the speed the rider pedals toward (m/s, <= 0: not pedalling);
    rider_mode: :data:`plant.rider.RIDE` (seated, the default), ``BACKPEDAL`` or ``WALK``;
    brake_force_n: the brake lever's force at the wheel (N, clipped at 0).
    """

    iq_request_a: Any
    ambient_temp_k: Any
    wind_mps: Any
    target_speed_mps: Any
    rider_mode: Any = 0.0
    brake_force_n: Any = 0.0


class TickOutputs(NamedTuple):
    """Everything one tick reports (float64 scalars; flags as 0.0/1.0; units in names).

    Instantaneous values are at the end of the tick. ``*_peak_abs_*`` are the largest
    absolute values at the tick's substep boundaries. ``cross_up``/``cross_down`` flag
    the first crossing of ``params.crossing_speed_kmh`` (25.000 km/h) inside the tick,
    with its exact time and the integrator's speed there (NaN when none).
    ``e_<flow>_j`` are the energy accumulators since the start of the run and
    ``e_<stored>_j`` the stored-energy changes since the start (see plant/audit.py).
    """

    time_s: Any
    position_m: Any
    grade: Any
    altitude_m: Any
    speed_mps: Any
    speed_kmh: Any
    wheel_speed_kmh: Any
    wheel_pulse_count: Any
    distance_m: Any
    pedal_torque_nm: Any
    rider_power_w: Any
    cadence_rpm: Any
    rider_mode: Any
    walk_push_n: Any
    brake_force_n: Any
    w_prime_j: Any
    motor_speed_rpm: Any
    iq_a: Any
    iq_ref_a: Any
    motor_torque_nm: Any
    motor_torque_peak_abs_nm: Any
    iq_peak_abs_a: Any
    case_temp_k: Any
    winding_temp_k: Any
    pack_temp_k: Any
    pack_core_temp_k: Any
    ambient_temp_k: Any
    wind_mps: Any
    target_speed_mps: Any
    pack_voltage_v: Any
    pack_current_a: Any
    pack_ocv_v: Any
    soc_pct: Any
    cross_up: Any
    cross_up_time_s: Any
    cross_up_speed_kmh: Any
    cross_down: Any
    cross_down_time_s: Any
    cross_down_speed_kmh: Any
    error: Any
    e_human_j: Any
    e_walking_j: Any
    e_tow_j: Any
    e_battery_terminal_j: Any
    e_battery_internal_j: Any
    e_aero_j: Any
    e_rolling_j: Any
    e_grade_j: Any
    e_bearing_j: Any
    e_brake_j: Any
    e_gear_j: Any
    e_motor_copper_j: Any
    e_motor_core_j: Any
    e_shaft_friction_j: Any
    e_power_stage_j: Any
    e_kinetic_translational_j: Any
    e_kinetic_rotational_j: Any
    e_potential_j: Any
    e_magnetic_j: Any


assert tuple(f"e_{t}_j" for t in FLOW_TERMS + STORED_TERMS) == tuple(
    n for n in TickOutputs._fields if n.startswith("e_"))


class _Crossings(NamedTuple):
    up: Any
    up_time_s: Any
    up_speed_mps: Any
    down: Any
    down_time_s: Any
    down_speed_mps: Any
    iq_peak_abs_a: Any
    infeasible: Any


class _Seen(NamedTuple):
    """The first substep of a tick in which speed crossed the threshold one way.

    ``seen``: whether it happened; ``k``: the substep's index; ``xf0``/``kf1``/``xf1``: its
    fast states at the start, their derivative there and the states at its end;
    ``xs0``: the slow states it was integrated with (what the localization needs).
    """

    seen: Any
    k: Any
    xf0: Any
    kf1: Any
    xf1: Any
    xs0: Any


def _first(seen: _Seen, now: Any, here: _Seen) -> _Seen:
    """``seen``, or ``here`` if this is the first substep with a crossing (``now``)."""
    take = now & ~seen.seen
    return _Seen(*(jnp.where(take, new, old) for new, old in zip(here, seen, strict=True)))


def _crossings(rhs: Any, up_at: _Seen, down_at: _Seen, t_start: Any, h: Any,
               threshold: Any) -> tuple[Any, Any, Any, Any]:
    """Exact time and speed of the crossings stored in ``up_at`` and ``down_at``.

    ``(up_time_s, up_speed_mps, down_time_s, down_speed_mps)``, NaN for a direction without
    a crossing. Localized once per tick, after the substep loop, from the substep each
    happened in: the same computation as inside that substep. One ``lax.cond`` for both
    directions, so a tick without a crossing pays nothing for it, and a batched (vmapped)
    run localizes once per tick instead of once per substep. (One conditional rather than
    one per direction: each is a region of its own in the compiled program, with constants
    XLA:CPU hands to every call as buffers; ``plant/README.md``.)
    """
    nan = jnp.asarray(jnp.nan)

    def localized(at: _Seen) -> tuple[Any, Any]:
        def f(xf: Any) -> tuple[Any, None]:
            return rhs(xf, at.xs0)[0], None

        theta, speed = localize(f, at.xf0, at.kf1, at.xf1, h, threshold, _speed_of)
        return jnp.where(at.seen, theta, nan), jnp.where(at.seen, speed, nan)

    def both() -> tuple[Any, Any, Any, Any]:
        return (*localized(up_at), *localized(down_at))

    up_theta, up_speed, down_theta, down_speed = jax.lax.cond(
        up_at.seen | down_at.seen, both, lambda: (nan, nan, nan, nan))
    return (t_start + (up_at.k + up_theta) * h, up_speed,
            t_start + (down_at.k + down_theta) * h, down_speed)


def sanitize(params: PlantParams, inputs: TickInputs) -> tuple[Drive, Any]:
    """Replace non-finite inputs by safe values, clip the current reference; flag bad input."""
    values = [jnp.asarray(x, dtype=jnp.float64) for x in inputs]
    finite = [jnp.isfinite(x) for x in values]
    defaults = (0.0, DEFAULT_AMBIENT_K, 0.0, 0.0, 0.0, 0.0)
    clean = [jnp.where(ok, x, d) for x, ok, d in zip(values, finite, defaults, strict=True)]
    bad = ~(finite[0] & finite[1] & finite[2] & finite[3] & finite[4] & finite[5])
    drive = Drive(iq_ref_a=current_reference_a(params.power_stage, clean[0]),
                  ambient_temp_k=clean[1], wind_mps=clean[2], target_speed_mps=clean[3],
                  rider_mode=clean[4], brake_force_n=jnp.maximum(clean[5], 0.0))
    return drive, bad


def step(
    params: PlantParams, state: PlantState, inputs: TickInputs
) -> tuple[PlantState, TickOutputs]:
    """Advance the plant by one tick of ``params.tick_s`` under ``inputs``.

    Each of the ``params.substeps`` substeps advances the fast states by classic RK4
    and the slow states by explicit Euler from the substep's start, the energy
    accumulators by the trapezoid rule (see :mod:`plant.partition` for why and how
    accurate), then localizes any
    crossing of ``params.crossing_speed_kmh`` inside the substep.
    """
    s_end, _, _, out = advance(params, state, fast_vector(state), slow_vector(state), inputs)
    return s_end, out


def advance(
    params: PlantParams, state: PlantState, xf0: Any, xs0: Any, inputs: TickInputs
) -> tuple[PlantState, Any, Any, TickOutputs]:
    """:func:`step` on the partition vectors: ``xf0``/``xs0`` are ``state``'s fast/slow vectors.

    Returns the new state, its fast and slow vectors, and the outputs (the
    :class:`plant.realtime.TickStepper` keeps the vectors, not the PyTree).
    """
    drive, bad_input = sanitize(params, inputs)
    h = params.tick_s / params.substeps
    threshold = params.crossing_speed_kmh / KMH_PER_MPS
    t_start = state.time_s
    consts = tick_constants(params, state)

    def rhs(xf: Any, xs: Any) -> tuple[Any, Any, Any]:
        ds, aux = derivatives(params, assemble(state, xf, xs, t_start), drive, consts)
        return fast_vector(ds), slow_vector(ds), aux.battery_infeasible

    def substep(carry: tuple[Any, Any, Any, Any, _Seen, _Seen, Any], _: None) -> tuple[
            tuple[Any, Any, Any, Any, _Seen, _Seen, Any], None]:
        k, xf0, xs0, iq_peak, up_at, down_at, infeasible_any = carry
        kf1, ks1, infeasible = rhs(xf0, xs0)

        def f(xf: Any) -> tuple[Any, None]:
            return rhs(xf, xs0)[0], None

        xf1 = rk4_step(f, xf0, h, kf1)
        xs1 = xs0 + h * ks1
        v0, v1 = xf0[SPEED_INDEX], xf1[SPEED_INDEX]
        up = (v0 < threshold) & (v1 >= threshold)
        down = (v0 >= threshold) & (v1 < threshold)
        here = _Seen(True, k, xf0, kf1, xf1, xs0)
        up_at = _first(up_at, up, here)
        down_at = _first(down_at, down, here)
        return (k + 1.0, xf1, xs1, jnp.maximum(iq_peak, jnp.abs(xf0[IQ_INDEX])), up_at, down_at,
                infeasible_any | infeasible), None

    # the substep index k is carried (not scanned over an arange: no array constant)
    none_seen = _Seen(jnp.asarray(False), jnp.asarray(0.0), xf0, xf0, xf0, xs0)
    carry0 = (jnp.asarray(0.0), xf0, xs0, jnp.asarray(0.0), none_seen, none_seen,
              jnp.asarray(False))
    (_, xf_end, xs_end, iq_peak, up_at, down_at, infeasible_any), _ = jax.lax.scan(
        substep, carry0, None, length=params.substeps)
    up_time_s, up_speed_mps, down_time_s, down_speed_mps = _crossings(
        rhs, up_at, down_at, t_start, h, threshold)
    acc = _Crossings(up=up_at.seen, up_time_s=up_time_s, up_speed_mps=up_speed_mps,
                     down=down_at.seen, down_time_s=down_time_s, down_speed_mps=down_speed_mps,
                     iq_peak_abs_a=iq_peak, infeasible=infeasible_any)
    # the substeps sum the flows by the rectangle rule; adding h/2 (P_end - P_start) makes
    # it the trapezoid rule over every substep (the drive is constant over the tick, so the
    # rectangle's error telescopes; plant/partition.py)
    _, ks_start, _ = rhs(xf0, xs0)
    s_rect = assemble(state, xf_end, xs_end, t_start + params.tick_s)
    ds_end, aux = derivatives(params, s_rect, drive, consts)
    xs_end = jnp.concatenate([xs_end[:N_SLOW_STATES], xs_end[N_SLOW_STATES:] + (0.5 * h) * (
        slow_vector(ds_end)[N_SLOW_STATES:] - ks_start[N_SLOW_STATES:])])
    s_end = assemble(state, xf_end, xs_end, t_start + params.tick_s)
    finite = jnp.all(jnp.isfinite(xf_end)) & jnp.all(jnp.isfinite(xs_end))
    error = (jnp.where(finite, 0, ERROR_NONFINITE_STATE)
             + jnp.where(acc.infeasible | aux.battery_infeasible, ERROR_BATTERY_INFEASIBLE, 0)
             + jnp.where(bad_input, ERROR_BAD_INPUT, 0))
    return s_end, xf_end, xs_end, _outputs(params, s_end, drive, aux, acc, error)


def _speed_of(xf: Any) -> Any:
    return xf[SPEED_INDEX]


def observe(params: PlantParams, state: PlantState, inputs: TickInputs) -> TickOutputs:
    """The outputs of ``state`` itself under ``inputs``, without advancing (no crossings).

    Used for the sensed values before the first tick (``time_s`` = the state's time).
    """
    drive, bad_input = sanitize(params, inputs)
    _, aux = derivatives(params, state, drive, tick_constants(params, state))
    nan = jnp.asarray(jnp.nan)
    acc = _Crossings(up=jnp.asarray(False), up_time_s=nan, up_speed_mps=nan,
                     down=jnp.asarray(False), down_time_s=nan, down_speed_mps=nan,
                     iq_peak_abs_a=jnp.abs(state.iq_a), infeasible=aux.battery_infeasible)
    x, _ = ravel_pytree(state)
    error = (jnp.where(jnp.all(jnp.isfinite(x)), 0, ERROR_NONFINITE_STATE)
             + jnp.where(aux.battery_infeasible, ERROR_BATTERY_INFEASIBLE, 0)
             + jnp.where(bad_input, ERROR_BAD_INPUT, 0))
    return _outputs(params, state, drive, aux, acc, error)


def _outputs(params: PlantParams, s: PlantState, drive: Drive, aux: Aux, acc: _Crossings,
             error: Any) -> TickOutputs:
    vp = params.vehicle
    f64 = jnp.float64
    speed_kmh = s.speed_mps * KMH_PER_MPS
    circumference_m = 2.0 * jnp.pi * vp.wheel_radius_m
    torque = params.motor.kt_nm_per_a * s.iq_a
    iq_peak = jnp.maximum(acc.iq_peak_abs_a, jnp.abs(s.iq_a))
    stored = stored_energy(params, s)
    energy = {f"e_{t}_j": getattr(s.energy, t) for t in FLOW_TERMS}
    energy.update({f"e_{t}_j": getattr(stored, t) - getattr(s.stored_start, t)
                   for t in STORED_TERMS})
    return TickOutputs(
        time_s=s.time_s,
        position_m=s.position_m,
        grade=grade_at(params.route, s.position_m),
        altitude_m=altitude_at(params.route, s.position_m),
        speed_mps=s.speed_mps,
        speed_kmh=speed_kmh,
        wheel_speed_kmh=speed_kmh,
        wheel_pulse_count=jnp.floor(s.distance_m / circumference_m),
        distance_m=s.distance_m,
        pedal_torque_nm=aux.pedal_torque_nm,
        rider_power_w=aux.rider_power_w,
        # not pedalling, the crank stands on its freewheel (plant.md's rider row); walking
        # or back-pedalling, the crank sensor sees no forward cadence (icd.md 1.1)
        cadence_rpm=jnp.where((drive.target_speed_mps > 0.0) & (drive.rider_mode == RIDE),
                              aux.crank_speed_rad_s * RAD_S_TO_RPM, 0.0),
        rider_mode=jnp.asarray(drive.rider_mode, dtype=f64),
        walk_push_n=aux.walk_push_n,
        brake_force_n=drive.brake_force_n,
        w_prime_j=s.w_prime_j,
        motor_speed_rpm=aux.motor_speed_rad_s * RAD_S_TO_RPM,
        iq_a=s.iq_a,
        iq_ref_a=drive.iq_ref_a,
        motor_torque_nm=torque,
        motor_torque_peak_abs_nm=params.motor.kt_nm_per_a * iq_peak,
        iq_peak_abs_a=iq_peak,
        case_temp_k=s.case_temp_k,
        winding_temp_k=s.winding_temp_k,
        pack_temp_k=s.pack_surface_temp_k,
        pack_core_temp_k=s.pack_core_temp_k,
        ambient_temp_k=drive.ambient_temp_k,
        wind_mps=drive.wind_mps,
        target_speed_mps=drive.target_speed_mps,
        pack_voltage_v=aux.pack_voltage_v,
        pack_current_a=aux.pack_current_a,
        pack_ocv_v=aux.pack_ocv_v,
        soc_pct=100.0 * s.soc,
        cross_up=acc.up.astype(f64),
        cross_up_time_s=acc.up_time_s,
        cross_up_speed_kmh=acc.up_speed_mps * KMH_PER_MPS,
        cross_down=acc.down.astype(f64),
        cross_down_time_s=acc.down_time_s,
        cross_down_speed_kmh=acc.down_speed_mps * KMH_PER_MPS,
        error=jnp.asarray(error, dtype=f64),
        **energy,
    )
