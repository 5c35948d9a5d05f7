"""control.law's ICD 1.1 rules, one by one, in NumPy and under jax.jit (the same code)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from control import law
from control.law import LawParams, RiderInputs

P = LawParams()
T_CASE_K = 300.0


def rider(cadence: float = 60.0, motor_rpm: float = 0.0, gain: float = 1.0, walk: float = 0.0,
          brake: float = 0.0) -> RiderInputs:
    return RiderInputs(cadence, motor_rpm, gain, walk, brake)


def torque(speed_kmh: float, pedal_nm: float, r: RiderInputs, params: LawParams = P,
           state: law.LawState | None = None) -> float:
    s = law.initial_state(np) if state is None else state
    return float(law.step(params, s, speed_kmh, pedal_nm, T_CASE_K, np, r)[1].assist_torque_nm)


@pytest.mark.parametrize(("speed", "pedal", "cadence", "brake", "expect"), [
    (15.0, 2.01, 60.0, 0.0, True),  # pedalling forward, just above the 2 Nm threshold
    (15.0, 2.0, 60.0, 0.0, False),  # at it: not
    (15.0, 20.0, 0.0, 0.0, False),  # torque on a still crank above 2 km/h
    (1.9, 20.0, 0.0, 0.0, True),  # a start from rest
    (1.9, 20.0, 0.0, 1.0, False),  # ... but not against the brake
    (2.1, 20.0, 0.0, 0.0, False),
    (10.0, -8.0, 0.0, 0.0, False),  # back-pedalling
])
def test_pedal_only_assist(speed: float, pedal: float, cadence: float, brake: float,
                           expect: bool) -> None:
    got = bool(law.pedalling(P, speed, pedal, rider(cadence=cadence, brake=brake), np))
    assert got is expect
    assert (torque(speed, pedal, rider(cadence=cadence, brake=brake)) > 0.0) is expect


def test_levels_scale_the_assist_and_off_or_disabled_gives_none() -> None:
    tour = torque(12.0, 10.0, rider(gain=law.LEVEL_GAINS["TOUR"]))
    assert tour == pytest.approx(0.8 * 10.0)
    assert torque(12.0, 10.0, rider(gain=law.LEVEL_GAINS["ECO"])) == pytest.approx(tour / 2)
    assert torque(12.0, 10.0, rider(gain=law.LEVEL_GAINS["TURBO"])) == pytest.approx(2 * tour)
    assert torque(12.0, 10.0, rider(gain=0.0)) == 0.0
    ignores = dataclasses.replace(P, obey_enable=False)
    assert torque(12.0, 10.0, rider(gain=0.0), ignores) == pytest.approx(tour)


def _steps_until_zero(params: LawParams) -> int:
    s = law.initial_state(np)
    s, _ = law.step(params, s, 15.0, 10.0, T_CASE_K, np, rider())
    for n in range(1, 1000):
        s, out = law.step(params, s, 15.0, 0.0, T_CASE_K, np, rider(cadence=0.0))
        if float(out.iq_request_a) == 0.0:
            return n
    raise AssertionError("assist never stopped")


def test_run_on_none_by_default_and_held_by_the_long_run_on_variant() -> None:
    assert _steps_until_zero(P) == 1  # the first period without pedalling has no assist
    held = _steps_until_zero(dataclasses.replace(P, run_on_s=1.0))
    assert held == 101  # 1 s of 10 ms periods held, then none


def test_walk_assist_drives_below_its_limit_only_while_held_and_switched_on() -> None:
    walk = rider(cadence=0.0, walk=1.0)
    assert torque(3.0, 0.0, walk) == pytest.approx(P.walk_torque_nm)
    mid = P.walk_max_kmh - P.walk_band_kmh / 2
    assert torque(mid, 0.0, walk) == pytest.approx(P.walk_torque_nm / 2)
    assert torque(P.walk_max_kmh, 0.0, walk) == 0.0
    assert torque(3.0, 0.0, rider(cadence=0.0)) == 0.0  # not held
    assert torque(3.0, 0.0, rider(cadence=0.0, walk=1.0, gain=0.0)) == 0.0  # switched off
    fast = dataclasses.replace(P, walk_max_kmh=9.0)
    assert torque(7.0, 0.0, walk, fast) > 0.0  # the walk-overspeed variant


def test_a_pulled_brake_lever_removes_assist_unless_ignored() -> None:
    assert torque(15.0, 10.0, rider(brake=1.0)) == 0.0
    assert torque(15.0, 10.0, rider(brake=1.0), dataclasses.replace(P, obey_brake=False)) > 0.0


def test_the_start_assist_variant_pushes_without_pedal_torque() -> None:
    assert torque(0.5, 0.0, rider(cadence=0.0)) == 0.0
    variant = dataclasses.replace(P, start_torque_nm=5.0)
    assert torque(0.5, 0.0, rider(cadence=0.0), variant) == 5.0
    assert torque(0.5, 0.0, rider(cadence=0.0, brake=1.0), variant) == 0.0


@pytest.mark.parametrize("speed_kmh", [5.0, 10.0, 17.0, 23.0])
def test_the_jp_ceiling_bounds_motor_over_rider_power(speed_kmh: float) -> None:
    jp = dataclasses.replace(P, ratio_ceiling=True, cutoff_kmh=24.0, fade_start_kmh=19.0)
    cadence, motor_rpm, pedal = 70.0, 2.5 * speed_kmh / 3.6 / 0.35 * 60 / (2 * np.pi), 15.0
    tq = torque(speed_kmh, pedal, rider(cadence=cadence, motor_rpm=motor_rpm), jp)
    ratio = tq * motor_rpm / (pedal * cadence)
    ceiling = float(law.jp_ratio_ceiling(speed_kmh, np))
    assert ratio <= 0.95 * ceiling + 1e-12
    free = torque(speed_kmh, pedal, rider(cadence=cadence, motor_rpm=motor_rpm),
                  dataclasses.replace(jp, ratio_ceiling=False))
    assert free * motor_rpm / (pedal * cadence) > ceiling or tq == free


def test_jitted_jax_gives_what_numpy_gives() -> None:
    params = dataclasses.replace(P, run_on_s=0.05)

    def run(xp, step):  # type: ignore[no-untyped-def]
        s = law.initial_state(xp)
        out = []
        for k in range(20):
            pedal = 10.0 if k < 5 else 0.0
            r = RiderInputs(xp.asarray(60.0 if k < 5 else 0.0), xp.asarray(300.0),
                            xp.asarray(1.0), xp.asarray(1.0 if k > 12 else 0.0), xp.asarray(0.0))
            s, o = step(s, xp.asarray(4.0), xp.asarray(pedal), r)
            out.append(float(o.iq_request_a))
        return out

    jitted = jax.jit(lambda s, v, tq, r: law.step(params, s, v, tq, T_CASE_K, jnp, r))
    ref = run(np, lambda s, v, tq, r: law.step(params, s, v, tq, T_CASE_K, np, r))
    assert run(jnp, jitted) == pytest.approx(ref, rel=1e-6)
    assert ref[5] > 0.0 and ref[10] == 0.0 and ref[15] > 0.0  # run-on, none, walk
