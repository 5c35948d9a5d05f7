"""Batched what-if sweeps: each variant as its own offline run would give, in one call."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_plant_runner import IQ_A, counting_law

from plant._jax import jnp
from plant.errors import TwinConfigError
from plant.params import default_params
from plant.route import Route
from plant.runner import constant_schedule, run_offline
from plant.state import initial_state
from plant.sweep import run_sweep

pytestmark = pytest.mark.heavy  # JAX compilations or real runs: not in --fast


def variant(mass_kg: float, ambient_k: float) -> tuple:
    base = default_params(Route.constant(0.04))
    p = replace(base, vehicle=replace(base.vehicle, mass_kg=mass_kg))
    state0 = initial_state(p, case_temp_k=ambient_k, winding_temp_k=ambient_k)
    sched = constant_schedule(0.3, ambient_temp_k=ambient_k, target_speed_mps=4.0)
    return p, state0, (jnp.asarray(0.0), jnp.asarray(0.0)), sched


def test_each_variant_equals_its_own_offline_run() -> None:
    variants = [variant(150.0, 280.0), variant(200.0, 310.0), variant(180.0, 298.15)]
    res = run_sweep([v[0] for v in variants], [v[1] for v in variants], counting_law,
                    [v[2] for v in variants], [v[3] for v in variants], record_every=5)
    assert res.variants == 3 and res.simulated_s == pytest.approx(0.3)
    assert res.trace["speed_mps"].shape == (3, 6)
    for i, (p, s0, l0, sched) in enumerate(variants):
        alone = run_offline(p, s0, counting_law, l0, sched, record_every=5)
        for name in ("speed_mps", "iq_a", "case_temp_k", "winding_temp_k", "e_human_j",
                     "e_battery_terminal_j", "soc_pct"):
            np.testing.assert_allclose(res.trace[name][i], alone.trace[name], rtol=1e-12,
                                       atol=1e-12, err_msg=f"variant {i}: {name}")
    # the variants really differ: a heavier bike climbs slower
    assert res.trace["speed_mps"][1, -1] < res.trace["speed_mps"][0, -1]
    assert res.aggregate_realtime_factor_run > res.aggregate_realtime_factor > 0.0
    assert np.all(res.trace["iq_a"][:, -1] > 0.5 * IQ_A)


def test_variants_must_be_alike() -> None:
    a = variant(150.0, 280.0)
    other_route = default_params(Route.from_table([0.0, 10.0], [0.0, 0.05]))
    b = (other_route, initial_state(other_route), a[2], a[3])
    with pytest.raises(TwinConfigError, match="differ"):
        run_sweep([a[0], b[0]], [a[1], b[1]], counting_law, [a[2], b[2]], [a[3], b[3]])
    with pytest.raises(TwinConfigError, match="one of each per variant"):
        run_sweep([a[0]], [a[1], a[1]], counting_law, [a[2]], [a[3]])
    short = constant_schedule(0.2, target_speed_mps=4.0)
    with pytest.raises(TwinConfigError, match="different lengths"):
        run_sweep([a[0], a[0]], [a[1], a[1]], counting_law, [a[2], a[2]], [a[3], short])
    with pytest.raises(TwinConfigError, match="no parameter sets"):
        run_sweep([], [], counting_law, [], [])
