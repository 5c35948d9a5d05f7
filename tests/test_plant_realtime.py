"""TickStepper: the bench's per-tick interface (one dispatch, one flat float64 array)."""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from hil.dutwatch import _stat_fields
from plant.audit import audit_table
from plant.errors import TwinConfigError, TwinStepError
from plant.params import default_params
from plant.realtime import OUTPUT_FIELDS, TickStepper, describe_error
from plant.route import Route
from plant.state import initial_state
from plant.step import TickOutputs

pytestmark = pytest.mark.heavy  # JAX compilations or real runs: not in --fast

AMBIENT_K = 298.15
BENCH_FIELDS = [
    "time_s", "position_m", "grade", "speed_mps", "speed_kmh", "wheel_speed_kmh",
    "wheel_pulse_count", "pedal_torque_nm", "cadence_rpm", "motor_speed_rpm", "iq_a",
    "iq_ref_a", "motor_torque_nm", "motor_torque_peak_abs_nm", "iq_peak_abs_a", "case_temp_k",
    "winding_temp_k", "pack_temp_k", "ambient_temp_k", "pack_voltage_v", "pack_current_a",
    "soc_pct", "cross_up", "cross_up_time_s", "cross_up_speed_kmh", "cross_down",
    "cross_down_time_s", "cross_down_speed_kmh", "error",
]


@pytest.fixture(scope="module")
def stepper() -> Iterator[TickStepper]:
    params = default_params(Route.from_table([0.0, 25.0, 90.0], [0.0, 0.06, -0.03]))
    yield TickStepper(params, initial_state(params), tick_s=1e-3, substeps=10)


def test_output_fields_cover_what_the_bench_sends(stepper: TickStepper) -> None:
    missing = [f for f in BENCH_FIELDS if f not in OUTPUT_FIELDS]
    assert not missing
    assert TickOutputs._fields == OUTPUT_FIELDS
    assert stepper.index == {name: i for i, name in enumerate(OUTPUT_FIELDS)}
    assert any(f.startswith("e_") and f.endswith("_j") for f in OUTPUT_FIELDS)


def test_tick_returns_one_flat_float64_row_and_advances_time(stepper: TickStepper) -> None:
    stepper.reset(initial_state(stepper.params))
    out = stepper.tick(20.0, AMBIENT_K, 0.0, 5.0)
    assert isinstance(out, np.ndarray)
    assert out.dtype == np.float64 and out.shape == (len(OUTPUT_FIELDS),)
    assert out[stepper.index["time_s"]] == pytest.approx(1e-3, abs=1e-15)
    assert out[stepper.index["iq_ref_a"]] == 20.0
    for _ in range(99):
        out = stepper.tick(20.0, AMBIENT_K, 0.0, 5.0)
    assert out[stepper.index["time_s"]] == pytest.approx(0.1, abs=1e-12)
    assert stepper.ticks == 100
    assert stepper.time_s == pytest.approx(0.1, abs=1e-12)
    assert out[stepper.index["speed_mps"]] > 0.0
    assert out[stepper.index["iq_a"]] == pytest.approx(20.0, rel=1e-3)


def test_energy_columns_feed_the_audit(stepper: TickStepper) -> None:
    stepper.reset(initial_state(stepper.params))
    for _ in range(2000):
        out = stepper.tick(25.0, AMBIENT_K, 0.0, 6.0)
    table = audit_table({k: out[i] for k, i in stepper.index.items() if k.startswith("e_")})
    assert table["energy_in_j"] > 300.0
    assert table["closure_error_pct"] < 0.05


def test_error_raises_plant_error_and_keeps_the_state(stepper: TickStepper) -> None:
    stepper.reset(initial_state(stepper.params))
    for _ in range(10):
        good = stepper.tick(10.0, AMBIENT_K, 0.0, 3.0)
    with pytest.raises(TwinStepError, match="non-finite input") as caught:
        stepper.tick(float("nan"), AMBIENT_K, 0.0, 3.0)
    assert caught.value.error_bits == 4  # type: ignore[attr-defined]
    assert stepper.ticks == 10
    assert stepper.time_s == pytest.approx(good[stepper.index["time_s"]], abs=1e-15)
    after = stepper.tick(10.0, AMBIENT_K, 0.0, 3.0)  # carries on from the last good state
    assert after[stepper.index["time_s"]] == pytest.approx(0.011, abs=1e-12)
    assert describe_error(7) == ["non-finite state", "pack cannot deliver the demanded power",
                                 "non-finite input"]


def test_state_round_trip_and_reset_checks(stepper: TickStepper) -> None:
    stepper.reset(initial_state(stepper.params, speed_mps=4.0))
    assert float(stepper.state.speed_mps) == 4.0
    assert math.isclose(stepper.time_s, 0.0)


def test_bad_construction_is_refused() -> None:
    params = default_params()
    state = initial_state(params)
    with pytest.raises(TwinConfigError, match="tick_s"):
        TickStepper(params, state, tick_s=0.0)
    with pytest.raises(TwinConfigError, match="substeps"):
        TickStepper(params, state, substeps=0)
    with pytest.raises(TwinConfigError, match="soc"):
        initial_state(params, soc=1.5)


def test_period_stepper_equals_tick_stepper_bit_for_bit() -> None:
    """LOCKSTEP's one-dispatch period gives exactly the states TickStepper gives one by one,
    and the same outputs and energy accumulators to their last bits (XLA may round an
    output's arithmetic differently in the two programs: seen once in pack_current_a,
    7e-15 relative; and in an accumulator's end-of-tick trapezoid correction, 1.4e-16:
    the accumulators feed nothing back into the states)."""
    from plant.partition import N_FAST, N_SLOW, N_SLOW_STATES
    from plant.realtime import N_STATE, PeriodStepper

    states = list(range(N_FAST + N_SLOW_STATES)) + list(range(N_FAST + N_SLOW, N_STATE))
    flows = slice(N_FAST + N_SLOW_STATES, N_FAST + N_SLOW)

    params = default_params(Route.from_table([0.0, 25.0, 90.0], [0.0, 0.06, -0.03]))
    state0 = initial_state(params, speed_mps=6.0)
    ticks = TickStepper(params, state0, tick_s=1e-3, substeps=10)
    periods = PeriodStepper(params, state0, ticks=10, tick_s=1e-3, substeps=10)
    rng = np.random.default_rng(7)
    for _ in range(3):
        iq = rng.uniform(0.0, 28.57, size=10)
        iq[7:] = 0.0  # a safe-state switch inside the period
        rows = periods.period(iq, AMBIENT_K, 1.0, 7.0)
        one_by_one = np.stack([ticks.tick(float(i), AMBIENT_K, 1.0, 7.0) for i in iq])
        assert rows.shape == one_by_one.shape
        np.testing.assert_allclose(rows, one_by_one, rtol=1e-13, atol=0.0, equal_nan=True)
        np.testing.assert_array_equal(np.asarray(periods._z)[states],
                                      np.asarray(ticks._z)[states])
        np.testing.assert_allclose(np.asarray(periods._z)[flows], np.asarray(ticks._z)[flows],
                                   rtol=1e-14, atol=0.0)


def test_period_stepper_keeps_its_state_on_a_plant_error() -> None:
    from plant.realtime import PeriodStepper

    params = default_params(Route.flat())
    periods = PeriodStepper(params, initial_state(params), ticks=10)
    good = periods.period(np.zeros(10), AMBIENT_K, 0.0, 0.0)
    bad = np.zeros(10)
    bad[3] = math.nan
    with pytest.raises(TwinStepError, match="tick 3"):
        periods.period(bad, AMBIENT_K, 0.0, 0.0)
    again = periods.period(np.zeros(10), AMBIENT_K, 0.0, 0.0)
    assert again[0, periods.index["time_s"]] == pytest.approx(
        good[-1, periods.index["time_s"]] + 1e-3)


@pytest.mark.parametrize("kept", [False, True], ids=["traced", "kept-program"])
def test_steppers_compile_once_whatever_their_state_was_made_from(
        tmp_path: Path, kept: bool) -> None:
    """After construction no call lowers or compiles the program again: not the first call
    on the stepper's own result, not a call after a reset, with the program traced here or
    kept by ``plant.programs`` (as the bench runs it). (An uncommitted first state made
    the kept program's second call lower and compile it again: 180 ms of every bench
    run's first periods.)"""
    import jax.monitoring

    from plant import programs
    from plant.realtime import PeriodStepper

    compiles: list[str] = []

    def listener(name: str, secs: float, **kwargs: object) -> None:
        if name.startswith("/jax/core/compile/"):
            compiles.append(name)

    params = default_params(Route.from_table([0.0, 25.0, 90.0], [0.0, 0.06, -0.03]))
    state0 = initial_state(params, speed_mps=6.0)
    before = programs.cache_dir()
    programs.use_cache(tmp_path if kept else None)
    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        for make in (lambda: TickStepper(params, state0),
                     lambda: PeriodStepper(params, state0, ticks=10)):
            compiles.clear()
            stepper = make()
            made = len(compiles)
            assert made > 0  # the listener hears compilations (the constructor's)
            for _ in range(3):
                if isinstance(stepper, TickStepper):
                    stepper.tick(10.0, AMBIENT_K, 0.0, 7.0)
                else:
                    stepper.period(np.full(10, 10.0), AMBIENT_K, 0.0, 7.0)
                    stepper.advance(np.full(10, 10.0), 4, AMBIENT_K, 0.0, 7.0)
            stepper.reset(state0)
            if isinstance(stepper, TickStepper):
                stepper.tick(10.0, AMBIENT_K, 0.0, 7.0)
            else:
                stepper.period(np.full(10, 10.0), AMBIENT_K, 0.0, 7.0)
            assert compiles[made:] == [], type(stepper).__name__
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
        programs.use_cache(before)


def _entry_computation(stepper: TickStepper) -> str:
    """The optimized HLO of the stepper's program, its entry computation only."""
    text: str = stepper._fn.lower(stepper._z, stepper._u, stepper._one).compile().as_text()
    return text[text.index("\nENTRY"):]


def test_a_call_is_one_chain_of_kernels_with_the_inputs_read_inside_the_loop(
        stepper: TickStepper) -> None:
    """XLA's loop-invariant code motion is off for the span (plant.realtime): nothing is
    computed from the inputs ``u`` outside the loop, so the call has no kernels that could
    run side by side on the intra-op thread pool."""
    entry = _entry_computation(stepper)
    kernels = [line for line in entry.splitlines() if " fusion(" in line]
    reading_u = [line for line in kernels if "fusion(%u" in line]
    assert reading_u == [], reading_u[:3]
    assert len(kernels) <= 4, kernels


def _pool_cpu_ticks() -> int:
    """CPU time (clock ticks) of this process's XLA intra-op pool threads (``tf_XLAEigen``)."""
    total, found = 0, 0
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        if stat[stat.index("(") + 1:stat.rindex(")")] != "tf_XLAEigen":
            continue
        found += 1
        fields = _stat_fields(stat)
        total += int(fields[11]) + int(fields[12])  # utime, stime
    assert found, "no tf_XLAEigen threads: JAX's CPU client names its pool otherwise now"
    return total


def test_ticks_leave_the_intra_op_pool_asleep(stepper: TickStepper) -> None:
    """Measured before the span kept its invariants in the loop: the pool's threads took
    about 30 % of a tick loop's CPU samples, spinning for work each call handed them."""
    before = _pool_cpu_ticks()
    for _ in range(5000):
        stepper.tick(20.0, AMBIENT_K, 0.0, 5.0)
    assert _pool_cpu_ticks() - before <= 1  # one clock tick (10 ms) of slack
