"""The offline runner: the same step scanned over a scenario with a law in the loop."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from plant._jax import jnp
from plant.errors import TwinConfigError
from plant.params import default_params
from plant.realtime import TickStepper
from plant.route import Route
from plant.runner import (
    Schedule,
    Sensed,
    constant_schedule,
    merge_outputs,
    run_offline,
)
from plant.state import initial_state
from plant.step import TickOutputs

pytestmark = pytest.mark.heavy  # JAX compilations or real runs: not in --fast

AMBIENT_K = 298.15
IQ_A = 12.0


def counting_law(law_state: Any, sensed: Sensed) -> tuple[Any, Any]:
    """Counts its calls and remembers the time it last saw; commands a fixed current."""
    calls, _ = law_state
    return (calls + 1.0, sensed.time_s), jnp.full_like(sensed.speed_kmh, IQ_A)


def test_law_runs_once_per_period_on_the_previous_period_outputs() -> None:
    params = default_params(Route.constant(0.03))
    sched = constant_schedule(2.0, ambient_temp_k=AMBIENT_K, target_speed_mps=4.0)
    res = run_offline(params, initial_state(params), counting_law,
                      (jnp.asarray(0.0), jnp.asarray(-1.0)), sched, record_every=5)
    calls, last_seen = res.final_law_state
    assert float(calls) == 200.0
    assert float(last_seen) == pytest.approx(1.99, abs=1e-9)  # start of the last period
    assert res.trace["time_s"].shape == (40,)
    assert res.trace["time_s"][-1] == pytest.approx(2.0, abs=1e-9)
    assert np.all(res.trace["iq_ref_a"] == IQ_A)
    assert np.all(res.trace["error"] == 0.0)
    assert res.simulated_s == pytest.approx(2.0)
    assert res.realtime_factor > 0.0


def test_offline_run_matches_the_tick_stepper() -> None:
    params = default_params(Route.constant(0.03))
    state0 = initial_state(params)
    sched = constant_schedule(0.5, ambient_temp_k=AMBIENT_K, target_speed_mps=4.0)
    res = run_offline(params, state0, counting_law, (jnp.asarray(0.0), jnp.asarray(0.0)),
                      sched)
    stepper = TickStepper(params, state0)
    for _ in range(500):
        out = stepper.tick(IQ_A, AMBIENT_K, 0.0, 4.0)
    for name in ("speed_mps", "position_m", "iq_a", "soc_pct", "winding_temp_k",
                 "e_battery_terminal_j", "e_human_j"):
        assert res.trace[name][-1] == pytest.approx(out[stepper.index[name]], rel=1e-9,
                                                    abs=1e-12), name


def test_merge_keeps_last_values_peaks_and_first_crossing() -> None:
    nan = float("nan")
    base = dict.fromkeys(TickOutputs._fields, 0.0)

    def outputs(**kw: float) -> TickOutputs:
        return TickOutputs(**{k: jnp.asarray(v) for k, v in {**base, **kw}.items()})

    a = outputs(speed_kmh=24.0, iq_peak_abs_a=30.0, cross_up=1.0, cross_up_time_s=1.0,
                cross_up_speed_kmh=25.0, cross_down_time_s=nan, cross_down_speed_kmh=nan,
                error=4.0)
    b = outputs(speed_kmh=26.0, iq_peak_abs_a=10.0, cross_up=1.0, cross_up_time_s=2.0,
                cross_up_speed_kmh=25.0, cross_down=1.0, cross_down_time_s=2.5,
                cross_down_speed_kmh=25.0, error=2.0)
    m = merge_outputs(a, b)
    assert float(m.speed_kmh) == 26.0
    assert float(m.iq_peak_abs_a) == 30.0
    assert float(m.cross_up_time_s) == 1.0
    assert float(m.cross_down) == 1.0 and float(m.cross_down_time_s) == 2.5
    assert float(m.error) == 6.0


@pytest.mark.parametrize(
    ("schedule", "kw", "fragment"),
    [
        (Schedule(np.ones(10), np.ones(9), np.ones(10)), {}, "differ in length"),
        (Schedule(np.ones(10), np.full(10, np.nan), np.ones(10)), {}, r"wind_mps\[0\]"),
        (Schedule(np.ones(10), np.ones(10), np.ones(10)), {"record_every": 3}, "multiple"),
        (Schedule(np.ones(10), np.ones(10), np.ones(10)), {"ticks_per_period": 0}, "ticks"),
    ],
)
def test_bad_schedules_are_refused(schedule: Schedule, kw: dict, fragment: str) -> None:
    params = default_params()
    with pytest.raises(TwinConfigError, match=fragment):
        run_offline(params, initial_state(params), counting_law,
                    (jnp.asarray(0.0), jnp.asarray(0.0)), schedule, **kw)


def test_constant_schedule_refuses_zero_duration() -> None:
    with pytest.raises(TwinConfigError, match="shorter than a period"):
        constant_schedule(0.001)
