"""control.scalar gives NumPy's answers bit for bit: its functions, and the whole law run on it."""

from __future__ import annotations

import dataclasses
import itertools
import math
import random

import numpy as np
import pytest

from control import law, scalar
from control.law import LawParams, RiderInputs
from control.scalar import f64

EDGES = [-0.0, 0.0, 0.5, 1.0, -1.0, 2.0, 1e-300, -1e300, math.inf, -math.inf, math.nan]


def same(a: object, b: object) -> bool:
    """Equal as float64, the sign of a zero included; NaN equals NaN."""
    x, y = float(a), float(b)  # type: ignore[arg-type]
    if x != x or y != y:
        return x != x and y != y
    return x == y and math.copysign(1.0, x) == math.copysign(1.0, y)


def test_the_functions_match_numpy_on_every_edge_and_on_fuzzed_values() -> None:
    rng = random.Random(7)
    pool = EDGES + [rng.uniform(-3.0, 3.0) for _ in range(12)]
    checked = 0
    for x, lo, hi in itertools.product(pool, repeat=3):
        assert same(scalar.clip(f64(x), lo, hi), np.clip(f64(x), lo, hi)), (x, lo, hi)
        checked += 1
    for a, b in itertools.product(pool, repeat=2):
        assert same(scalar.maximum(f64(a), b), np.maximum(f64(a), b)), (a, b)
        assert same(scalar.minimum(f64(a), b), np.minimum(f64(a), b)), (a, b)
        assert same(scalar.where(f64(a) > b, a, b), np.where(f64(a) > b, a, b)), (a, b)
    assert checked == len(pool) ** 3
    assert same(scalar.asarray(0.0), np.asarray(0.0)) and same(scalar.ones_like(f64(3.0)), 1.0)


VARIANTS = {
    "default": LawParams(),
    "jp_ceiling": LawParams(ratio_ceiling=True),
    "slow_ramp": LawParams(cutoff_ramp_s=2.0),
    "run_on": LawParams(run_on_s=0.5),
    "start_assist": LawParams(start_torque_nm=4.0, obey_brake=False, obey_enable=False),
    "no_derate": LawParams(derate_enabled=False, hysteresis_kmh=0.0),
}


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_the_law_on_scalars_is_the_law_on_numpy(name: str) -> None:
    """5000 steps of fuzzed inputs (speeds across the cutoff, torques across the pedalling
    threshold, case temperatures across the derating band, rider levels, walk and brake),
    the state carried: every output and every state field bit for bit NumPy's."""
    params = VARIANTS[name]
    rng = random.Random(name)
    s_np, s_sc = law.initial_state(np), law.initial_state(scalar)
    states_seen: set[int] = set()
    for _ in range(5000):
        speed = rng.choice([rng.uniform(-1.0, 40.0), 25.0, 23.92, 2.0, 0.0, -0.0, 5.5])
        pedal = rng.choice([rng.uniform(-10.0, 60.0), 2.0, 0.0, -0.0])
        case_k = rng.choice([rng.uniform(290.0, 380.0), 340.0, 360.0])
        rider = RiderInputs(cadence_rpm=rng.choice([0.0, 60.0, rng.uniform(-5.0, 120.0)]),
                            motor_rpm=rng.choice([0.0, 1.0, rng.uniform(0.0, 400.0)]),
                            level_gain=rng.choice(list(law.LEVEL_GAINS.values())),
                            walk=rng.choice([0.0, 1.0]), brake=rng.choice([0.0, 0.0, 1.0]))
        s_np, out_np = law.step(params, s_np, speed, pedal, case_k, np, rider)
        s_sc, out_sc = law.step(params, s_sc, f64(speed), f64(pedal), f64(case_k), scalar,
                                rider)
        for field in law.LawOutput._fields:
            assert same(getattr(out_sc, field), getattr(out_np, field)), (field, speed, pedal)
        for field in law.LawState._fields:
            assert same(getattr(s_sc, field), getattr(s_np, field)), (field, speed, pedal)
        states_seen.add(int(out_np.assist_state))
        assert same(law.derate_factor(params, f64(case_k), scalar),
                    law.derate_factor(params, case_k, np))
    # the fuzz reached plain assist, the cutoff and (where it is on) the derating
    wanted = {law.ASSIST_ENABLED, law.ASSIST_CUTOFF}
    assert wanted | ({law.ASSIST_DERATE} if params.derate_enabled else set()) <= states_seen


def test_a_python_bool_would_break_the_law_which_is_why_inputs_are_float64() -> None:
    """The law negates comparisons with ``~``: on NumPy booleans that is "not", on a Python
    bool it is -1 or -2 (both true). The controller passes float64 inputs for this."""
    assert bool(~(f64(3.0) > 2.0)) is False
    assert bool(~(3.0 > 2.0)) is True  # the trap the f64 inputs avoid
    params = dataclasses.replace(LawParams(), start_torque_nm=4.0)
    rider = RiderInputs(cadence_rpm=60.0, motor_rpm=0.0, level_gain=1.0, walk=0.0, brake=0.0)
    _, out = law.step(params, law.initial_state(scalar), f64(1.0), f64(20.0), f64(300.0),
                      scalar, rider)
    _, ref = law.step(params, law.initial_state(np), 1.0, 20.0, 300.0, np, rider)
    assert same(out.assist_torque_nm, ref.assist_torque_nm)
