"""The offline runner: the very same ``step`` scanned over a whole scenario, with a
control law in the loop, faster than real time (verification and design studies).

The control law is an argument, a pure function
``law(law_state, sensed: Sensed) -> (law_state, iq_request_a)``, called once per
control period (``ticks_per_period`` ticks, 10 x 1 ms by default) with the plant's
outputs at the end of the previous period (the bench's timing: sensor frames
first, command after). Its ``iq_request_a`` is held for the period's ticks. This
module never imports a control law: callers pass one in (``plant.verify`` passes
``control.law``'s).

Everything runs in one ``jax.jit``-compiled call: a ``lax.scan`` over records,
each a ``lax.scan`` over ``record_every`` control periods, each a ``lax.scan``
over the period's ticks. Outputs within a record are merged as the bench merges
ticks into a period record (:func:`merge_outputs`): instantaneous values from
the last tick, peaks as maxima, the first crossing of the record, error bits ORed.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from plant._jax import jax, jnp
from plant.errors import TwinConfigError
from plant.params import PlantParams
from plant.state import PlantState
from plant.step import TickInputs, TickOutputs, observe, step

log = logging.getLogger(__name__)


class Sensed(NamedTuple):
    """What a controller sees at the start of a control period (plant outputs, SI/km/h/K)."""

    time_s: Any
    speed_kmh: Any
    pedal_torque_nm: Any
    cadence_rpm: Any
    motor_speed_rpm: Any
    iq_a: Any
    case_temp_k: Any
    pack_voltage_v: Any
    pack_current_a: Any
    soc_pct: Any
    pack_temp_k: Any


ControlLaw = Callable[[Any, Sensed], tuple[Any, Any]]
"""``(law_state, sensed) -> (law_state, iq_request_a)``: pure, traceable by JAX."""


class Schedule(NamedTuple):
    """What the scenario varies, one value per control period (arrays of equal length)."""

    ambient_temp_k: Any
    wind_mps: Any
    target_speed_mps: Any


def constant_schedule(
    duration_s: float,
    control_period_s: float = 0.010,
    *,
    ambient_temp_k: float = 298.15,
    wind_mps: float = 0.0,
    target_speed_mps: float = 0.0,
) -> Schedule:
    """A schedule holding the same conditions for ``duration_s`` (rounded to whole periods)."""
    n = round(duration_s / control_period_s)
    if n < 1:
        raise TwinConfigError(
            f"constant_schedule: duration {duration_s} s is shorter than a period")
    full = np.full
    return Schedule(full(n, float(ambient_temp_k)), full(n, float(wind_mps)),
                    full(n, float(target_speed_mps)))


@dataclass(frozen=True)
class OfflineResult:
    """A finished offline run: final states, the trace (one row per record), wall time."""

    final_state: PlantState
    final_law_state: Any
    trace: dict[str, np.ndarray]
    wall_s: float
    simulated_s: float

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second (including compilation)."""
        return self.simulated_s / self.wall_s


def sensed_from(out: TickOutputs) -> Sensed:
    """The controller's view of a set of outputs."""
    return Sensed(**{name: getattr(out, name) for name in Sensed._fields})


def merge_outputs(prev: TickOutputs, new: TickOutputs) -> TickOutputs:
    """Outputs of two consecutive spans as one: last values, peak maxima, first crossings."""
    merged = new._asdict()
    for peak in ("motor_torque_peak_abs_nm", "iq_peak_abs_a"):
        merged[peak] = jnp.maximum(getattr(prev, peak), getattr(new, peak))
    for edge in ("up", "down"):
        had = getattr(prev, f"cross_{edge}") > 0.5
        merged[f"cross_{edge}"] = jnp.maximum(getattr(prev, f"cross_{edge}"),
                                              getattr(new, f"cross_{edge}"))
        for tail in ("time_s", "speed_kmh"):
            key = f"cross_{edge}_{tail}"
            merged[key] = jnp.where(had, getattr(prev, key), getattr(new, key))
    bits = jnp.bitwise_or(prev.error.astype(jnp.int32), new.error.astype(jnp.int32))
    merged["error"] = bits.astype(jnp.float64)
    return TickOutputs(**merged)


def _clear_events(out: TickOutputs) -> TickOutputs:
    """The same outputs with no crossings, no error and peaks at the instantaneous values."""
    nan = jnp.asarray(jnp.nan)
    return out._replace(
        cross_up=jnp.asarray(0.0), cross_up_time_s=nan, cross_up_speed_kmh=nan,
        cross_down=jnp.asarray(0.0), cross_down_time_s=nan, cross_down_speed_kmh=nan,
        error=jnp.asarray(0.0), iq_peak_abs_a=jnp.abs(out.iq_a),
        motor_torque_peak_abs_nm=jnp.abs(out.motor_torque_nm))


def _simulate(
    params: PlantParams,
    state0: PlantState,
    law_state0: Any,
    schedule: Schedule,
    law: ControlLaw,
    ticks_per_period: int,
    record_every: int,
) -> tuple[PlantState, Any, TickOutputs]:
    n_periods = schedule.ambient_temp_k.shape[0]
    blocks = Schedule(*(jnp.reshape(a, (n_periods // record_every, record_every))
                        for a in schedule))
    first = schedule_at(schedule, 0)
    out0 = _clear_events(observe(params, state0, TickInputs(0.0, *first)))

    def period(carry: tuple[PlantState, Any, TickOutputs, TickOutputs], row: Any) -> tuple[
            tuple[PlantState, Any, TickOutputs, TickOutputs], None]:
        state, law_state, last, acc = carry
        ambient, wind, target = row
        law_state, iq_request = law(law_state, sensed_from(last))
        inputs = TickInputs(iq_request, ambient, wind, target)

        def tick(c: tuple[PlantState, TickOutputs], _: Any) -> tuple[
                tuple[PlantState, TickOutputs], None]:
            s, a = c
            s, o = step(params, s, inputs)
            return (s, merge_outputs(a, o)), None

        s1, o1 = step(params, state, inputs)
        (state, span), _ = jax.lax.scan(tick, (s1, o1), None, length=ticks_per_period - 1)
        return (state, law_state, span, merge_outputs(acc, span)), None

    def record(carry: tuple[PlantState, Any, TickOutputs], rows: Schedule) -> tuple[
            tuple[PlantState, Any, TickOutputs], TickOutputs]:
        state, law_state, last = carry
        acc0 = _clear_events(last)
        (state, law_state, last, acc), _ = jax.lax.scan(
            period, (state, law_state, last, acc0), tuple(rows))
        return (state, law_state, last), acc

    (state, law_state, _), trace = jax.lax.scan(record, (state0, law_state0, out0), blocks)
    return state, law_state, trace


def schedule_at(schedule: Schedule, i: int) -> tuple[Any, Any, Any]:
    """The schedule's (ambient, wind, target) of period ``i``."""
    return schedule.ambient_temp_k[i], schedule.wind_mps[i], schedule.target_speed_mps[i]


# The parameters are compiled in as constants (a static argument, hashed by value; a
# Route by identity): XLA folds the expressions of parameters alone, which made the
# 1800 s soak about 30 % faster than with the parameters as arguments (250x -> 321x
# real time, benchmarks/plant_tick.py). A new parameter set compiles anew (a few
# seconds); plant.sweep runs many parameter sets in one program instead.
_simulate_jit = jax.jit(
    _simulate, static_argnames=("params", "law", "ticks_per_period", "record_every"))


def _validate(schedule: Schedule, ticks_per_period: int, record_every: int) -> Schedule:
    arrays = [np.asarray(a, dtype=np.float64).reshape(-1) for a in schedule]
    lengths = {a.shape[0] for a in arrays}
    if len(lengths) != 1:
        raise TwinConfigError(f"schedule arrays differ in length: {[a.shape[0] for a in arrays]}")
    n = lengths.pop()
    for name, a in zip(Schedule._fields, arrays, strict=True):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise TwinConfigError(f"schedule.{name}[{bad[0]}] = {float(a[bad[0]])} is not finite")
    if not (isinstance(ticks_per_period, int) and ticks_per_period >= 1):
        raise TwinConfigError(f"ticks_per_period = {ticks_per_period!r} must be an integer >= 1")
    if not (isinstance(record_every, int) and record_every >= 1):
        raise TwinConfigError(f"record_every = {record_every!r} must be an integer >= 1")
    if n == 0 or n % record_every:
        raise TwinConfigError(
            f"schedule has {n} periods: must be a positive multiple of record_every={record_every}")
    return Schedule(*arrays)


def run_offline(
    params: PlantParams,
    state0: PlantState,
    law: ControlLaw,
    law_state0: Any,
    schedule: Schedule,
    *,
    ticks_per_period: int = 10,
    record_every: int = 1,
) -> OfflineResult:
    """Run a whole scenario offline with ``law`` in the loop; see the module docstring.

    ``schedule`` has one row per control period; the run lasts
    ``len(schedule) * ticks_per_period * params.tick_s`` seconds and the trace has one
    row per ``record_every`` periods (keys: :data:`plant.realtime.OUTPUT_FIELDS`).
    ``law`` must be hashable (a module-level function or a ``functools.partial``):
    it is a static argument of the compiled run.
    """
    schedule = _validate(schedule, ticks_per_period, record_every)
    started = time.perf_counter()
    state, law_state, trace = _simulate_jit(
        params, state0, law_state0, schedule, law=law,
        ticks_per_period=ticks_per_period, record_every=record_every)
    host = {name: np.asarray(getattr(trace, name)) for name in TickOutputs._fields}
    wall_s = time.perf_counter() - started
    simulated_s = schedule.ambient_temp_k.shape[0] * ticks_per_period * params.tick_s
    errors = np.flatnonzero(host["error"] != 0.0)
    if errors.size:
        log.warning("offline run: error bits %d first at t = %.3f s",
                    int(host["error"][errors[0]]), host["time_s"][errors[0]])
    log.info("offline run: %.1f s simulated in %.2f s wall (x%.0f)", simulated_s, wall_s,
             simulated_s / wall_s if wall_s > 0 else math.inf)
    return OfflineResult(final_state=state, final_law_state=law_state, trace=host,
                         wall_s=wall_s, simulated_s=simulated_s)
