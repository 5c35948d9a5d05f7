"""The reference assist control law: pure math, no CAN, no plant.

This one module is imported by the plant's offline verification (traced by JAX
inside ``lax.scan``) and by the reference controller program (plain NumPy on
floats, 100 times a second). Every function therefore takes the array
namespace ``xp`` (``numpy`` or ``jax.numpy``) and uses no Python ``if`` on a
value, so the same code runs in both worlds.

The law (ICD "Behaviour the controller must show", 1.0 and 1.1), per 10 ms control step:

    pedalling    = tau_rider > 2 Nm and (cadence > 0 or (v < 2 km/h and no brake))
    fade(v)      = clip(1 - (1 - f_min) (v - v_fade) / (v_cut - v_fade), f_min, 1)
    tau_pedal    = k_assist * g_level * tau_rider * fade(v)            (motor shaft, Nm)
                   (JP: at most ceiling(v) * tau_rider * cadence / motor speed, the
                   power-ratio ceiling of legal.md with a 5 % margin)
    tau_assist   = tau_pedal while pedalling; else the last tau_pedal for the run-on
                   time (0 s: none), walk assist's tau_walk (v) while it is held, else 0;
                   0 while a brake lever with a cut-off switch is pulled or g_level = 0
    d(T_case)    = clip((T_end - T_case) / (T_end - T_start), 0, 1)
    iq_assist    = min(max(tau_assist, 0) / K_t, I_cap) * d(T_case)
    cutoff latch : set when v >= v_cut, released only when v < v_cut - v_hyst
    iq_request   = iq_assist * (1 - c), with c the cutoff scale: 1 while the
                   latch is set (or ramping toward 1 over ``cutoff_ramp_s``)

Symbols: v controller's speed estimate (km/h); tau_rider rider torque at the
crank (Nm); k_assist assist ratio (motor-shaft Nm per crank Nm); g_level the
assist level's gain (OFF 0, ECO 0.5, TOUR 1, SPORT 1.5, TURBO 2; 0 while
SystemEnable is 0); K_t torque constant (Nm/A); I_cap = tau_cap / K_t the assist
current cap (A); T_case the sensed motor case temperature (K); T_start/T_end the
derating band (K). The rider's side (cadence, motor speed, level, walk assist, brake
lever) comes in :class:`RiderInputs`; :data:`PEDALLING_1_0` is a 1.0 rider (TOUR, the
crank turning) for callers that have no HMI.

Fault variants of the reference controller are expressed as parameter
changes here (a later cutoff, a slow ramp, no hysteresis, no derating, a
higher cap), so that every variant runs the very same code path.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType
from typing import Any, NamedTuple

ASSIST_INIT = 0
ASSIST_ENABLED = 1
ASSIST_CUTOFF = 2
ASSIST_DERATE = 3
ASSIST_FAULT = 4

KT_NM_PER_A = 0.42
TORQUE_CAP_NM = 12.0
IQ_CAP_A = TORQUE_CAP_NM / KT_NM_PER_A  # 28.571... A


@dataclass(frozen=True)
class LawParams:
    """Parameters of the assist law (units in the names).

    ``assist_ratio``: motor-shaft torque per rider crank torque at TOUR. With the 2.5:1
    hub reduction a ratio of 0.8 gives about twice the rider's wheel torque from
    the motor, a typical "tour" level; the 12 Nm cap binds above 15 Nm at the crank.
    ``fade_start_kmh``/``fade_min``: assist fades linearly from full at
    20 km/h to ``fade_min`` at the cutoff speed, so the legal cutoff still has
    current to remove (the cutoff, not the fade, is what the gates check).
    ``hysteresis_kmh``: 0.3 m/s = 1.08 km/h (ICD reference band).
    ``cutoff_ramp_s``: 0 means the cutoff removes assist at once; the
    ``slow-decay`` fault variant sets 2 s.
    ICD 1.1: ``pedalling_nm`` and ``start_kmh`` (pedal-only assist and its start from
    rest); ``run_on_s`` (how long assist is held after pedalling stops: 0, none);
    ``walk_max_kmh``, ``walk_band_kmh``, ``walk_torque_nm`` (walk assist drives with
    ``walk_torque_nm``, fading to 0 over the band below ``walk_max_kmh``);
    ``ratio_ceiling`` (JP); ``obey_brake``, ``obey_enable`` and ``start_torque_nm``
    (a start assist given without pedal torque) exist for the fault variants.
    """

    kt_nm_per_a: float = KT_NM_PER_A
    iq_cap_a: float = IQ_CAP_A
    assist_ratio: float = 0.8
    fade_start_kmh: float = 20.0
    fade_min: float = 0.5
    cutoff_kmh: float = 25.0
    hysteresis_kmh: float = 1.08
    derate_start_k: float = 340.0
    derate_end_k: float = 360.0
    derate_enabled: bool = True
    cutoff_ramp_s: float = 0.0
    control_period_s: float = 0.010
    pedalling_nm: float = 2.0
    start_kmh: float = 2.0
    run_on_s: float = 0.0
    walk_max_kmh: float = 5.5
    walk_band_kmh: float = 1.5
    walk_torque_nm: float = 6.0
    ratio_ceiling: bool = False
    ratio_margin: float = 0.95
    obey_brake: bool = True
    obey_enable: bool = True
    start_torque_nm: float = 0.0


# ICD 1.1 AssistLevel gains (icd.md: ECO 0.5x, TOUR 1.0x, SPORT 1.5x, TURBO 2.0x)
LEVEL_GAINS = {"OFF": 0.0, "ECO": 0.5, "TOUR": 1.0, "SPORT": 1.5, "TURBO": 2.0}


class RiderInputs(NamedTuple):
    """What the controller knows of the rider besides the crank torque (ICD 1.1)."""

    cadence_rpm: Any  # > 0: the crank turns forward
    motor_rpm: Any  # the motor shaft's speed (the JP ceiling's power ratio)
    level_gain: Any  # LEVEL_GAINS of AssistLevel; 0 while SystemEnable is 0
    walk: Any  # 1 while WalkAssist is held
    brake: Any  # 1 while a brake lever with a cut-off switch is pulled


PEDALLING_1_0 = RiderInputs(cadence_rpm=60.0, motor_rpm=0.0, level_gain=1.0, walk=0.0,
                            brake=0.0)


class LawState(NamedTuple):
    """State carried between control steps (a PyTree, since NamedTuples are)."""

    cutoff_latched: Any  # 1.0 while the cutoff latch is set, else 0.0
    cutoff_scale: Any  # 0 = full assist allowed .. 1 = assist fully removed
    idle_s: Any = 0.0  # time since the rider last pedalled (run-on), s
    pedal_torque_nm: Any = 0.0  # the last assist torque while pedalling (run-on), Nm


class LawOutput(NamedTuple):
    """One control step's command."""

    iq_request_a: Any
    assist_torque_nm: Any  # what the policy wants at the motor shaft (informational)
    derate_factor: Any  # 0..1
    assist_state: Any  # ASSIST_ENABLED, ASSIST_CUTOFF or ASSIST_DERATE


def initial_state(xp: ModuleType) -> LawState:
    """The law's state at power-up: no cutoff latched."""
    return LawState(cutoff_latched=xp.asarray(0.0), cutoff_scale=xp.asarray(0.0),
                    idle_s=xp.asarray(0.0), pedal_torque_nm=xp.asarray(0.0))


def derate_factor(params: LawParams, case_temp_k: Any, xp: ModuleType) -> Any:
    """Thermal derating: 1 at or below ``derate_start_k``, 0 at ``derate_end_k``, linear between."""
    span_k = params.derate_end_k - params.derate_start_k
    factor = xp.clip((params.derate_end_k - case_temp_k) / span_k, 0.0, 1.0)
    return factor if params.derate_enabled else xp.ones_like(factor)


def speed_fade(params: LawParams, speed_kmh: Any, xp: ModuleType) -> Any:
    """Assist fade with speed: 1 below ``fade_start_kmh``, ``fade_min`` at the cutoff speed."""
    span_kmh = params.cutoff_kmh - params.fade_start_kmh
    drop = (1.0 - params.fade_min) * (speed_kmh - params.fade_start_kmh) / span_kmh
    return xp.clip(1.0 - drop, params.fade_min, 1.0)


def jp_ratio_ceiling(speed_kmh: Any, xp: ModuleType) -> Any:
    """Japan's assist-ratio ceiling (legal.md): 2 below 10 km/h, 2 - (v - 10) / 7 to 24 km/h,
    0 from 24 km/h (the controller's own reading of the rule; the bench checks it with
    its own, :mod:`hil.profiles`)."""
    return xp.clip(2.0 - (speed_kmh - 10.0) / 7.0, 0.0, 2.0)


def pedalling(params: LawParams, speed_kmh: Any, pedal_torque_nm: Any, rider: RiderInputs,
              xp: ModuleType) -> Any:
    """ICD 1.1 pedal-only assist: the rider pedals forward (a boolean array)."""
    start = (speed_kmh < params.start_kmh) & (rider.brake < 0.5)
    return (pedal_torque_nm > params.pedalling_nm) & ((rider.cadence_rpm > 0.0) | start)


def _pedal_torque(params: LawParams, speed_kmh: Any, pedal_torque_nm: Any, gain: Any,
                  rider: RiderInputs, xp: ModuleType) -> Any:
    torque = params.assist_ratio * gain * xp.maximum(pedal_torque_nm, 0.0)
    torque = torque * speed_fade(params, speed_kmh, xp)
    if params.ratio_ceiling:  # motor power <= ceiling x rider power (shaft speeds)
        ceiling = params.ratio_margin * jp_ratio_ceiling(speed_kmh, xp)
        per_rpm = xp.maximum(rider.cadence_rpm, 0.0) / xp.maximum(rider.motor_rpm, 1.0)
        limit = ceiling * xp.maximum(pedal_torque_nm, 0.0) * per_rpm
        torque = xp.where(rider.motor_rpm > 1.0, xp.minimum(torque, limit), torque)
    return torque


def step(
    params: LawParams,
    state: LawState,
    speed_kmh: Any,
    pedal_torque_nm: Any,
    case_temp_k: Any,
    xp: ModuleType,
    rider: RiderInputs = PEDALLING_1_0,
) -> tuple[LawState, LawOutput]:
    """Advance the law by one control period and return the new state and command."""
    above_cut = speed_kmh >= params.cutoff_kmh
    below_release = speed_kmh < params.cutoff_kmh - params.hysteresis_kmh
    latched = xp.where(above_cut, 1.0, xp.where(below_release, 0.0, state.cutoff_latched))

    if params.cutoff_ramp_s > 0.0:
        ramp_step = params.control_period_s / params.cutoff_ramp_s
        rising = xp.minimum(state.cutoff_scale + ramp_step, 1.0)
        scale = xp.where(latched > 0.5, rising, 0.0)
    else:
        scale = latched

    gain = rider.level_gain if params.obey_enable else xp.maximum(rider.level_gain, 1.0)
    enabled = gain > 0.0
    pedals = pedalling(params, speed_kmh, pedal_torque_nm, rider, xp)
    pedal_nm = _pedal_torque(params, speed_kmh, pedal_torque_nm, gain, rider, xp)
    idle_s = xp.where(pedals, 0.0, state.idle_s + params.control_period_s)
    held_nm = xp.where(pedals, pedal_nm, state.pedal_torque_nm)
    walking = (rider.walk > 0.5) & ~pedals
    walk_nm = params.walk_torque_nm * xp.clip(
        (params.walk_max_kmh - speed_kmh) / params.walk_band_kmh, 0.0, 1.0)
    torque_nm = xp.where(pedals, pedal_nm,
                         xp.where(walking, walk_nm,
                                  xp.where(idle_s <= params.run_on_s + 1e-9, held_nm, 0.0)))
    if params.start_torque_nm > 0.0:  # the assist-without-pedalling variant's start assist
        starting = (~pedals & ~walking & (speed_kmh < params.start_kmh)
                    & (rider.brake < 0.5))
        torque_nm = xp.where(starting, params.start_torque_nm, torque_nm)
    torque_nm = xp.where(enabled, torque_nm, 0.0)
    if params.obey_brake:
        torque_nm = xp.where(rider.brake > 0.5, 0.0, torque_nm)
    derate = derate_factor(params, case_temp_k, xp)
    iq_a = xp.minimum(xp.maximum(torque_nm, 0.0) / params.kt_nm_per_a, params.iq_cap_a) * derate
    iq_a = iq_a * (1.0 - scale)

    assist_state = xp.where(
        latched > 0.5, ASSIST_CUTOFF, xp.where(derate < 1.0, ASSIST_DERATE, ASSIST_ENABLED)
    )
    out = LawOutput(
        iq_request_a=iq_a,
        assist_torque_nm=torque_nm * (1.0 - scale),
        derate_factor=derate,
        assist_state=assist_state,
    )
    return LawState(cutoff_latched=latched, cutoff_scale=scale, idle_s=idle_s,
                    pedal_torque_nm=held_nm), out
