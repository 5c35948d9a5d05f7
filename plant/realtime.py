"""The real-time face of the plant: one compiled dispatch per bench tick.

:class:`TickStepper` compiles :func:`plant.step.step` once (in ``__init__``) for a
fixed ``PlantParams`` (baked into the program as constants) and keeps, on the
device, one flat float64 vector ``z``: the state followed by the last call's
output row. Each :meth:`TickStepper.tick` writes the six inputs into a small
host array it reuses, runs one jitted call ``z' = span(z, u, n)`` (the trip count
``n`` a device scalar made once) and reads ``z'`` back as one array whose tail is
the row, column ``i`` = ``OUTPUT_FIELDS[i]``. One array in and one out, no
per-call conversions of Python values: ``benchmarks/plant_tick.py`` measures what
is left. :class:`PeriodStepper` runs a control period's ticks in one such call;
both run the same compiled loop (:func:`_span`), so their states are bit for bit
the same (an output may differ in its last bit: ``tests/test_plant_realtime.py``).

Errors inside jit are values (``TickOutputs.error``); this is the boundary where
they become exceptions: a nonzero error raises :class:`plant.errors.TwinStepError`
and the stepper keeps the last good state (nothing is lost).
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from typing import Any

import numpy as np

from plant._jax import jax, jnp
from plant.errors import TwinConfigError, TwinStepError
from plant.params import PlantParams
from plant.partition import N_FAST, N_SLOW, from_vector, to_vector
from plant.programs import cached_jit
from plant.state import STORED_TERMS, PlantState
from plant.step import (
    ERROR_BAD_INPUT,
    ERROR_BATTERY_INFEASIBLE,
    ERROR_NONFINITE_STATE,
    TickInputs,
    TickOutputs,
    advance,
)

log = logging.getLogger(__name__)

OUTPUT_FIELDS: tuple[str, ...] = TickOutputs._fields
"""Column names of :meth:`TickStepper.tick`'s array, in order (units in the names)."""

_ERROR_NAMES = {
    ERROR_NONFINITE_STATE: "non-finite state",
    ERROR_BATTERY_INFEASIBLE: "pack cannot deliver the demanded power",
    ERROR_BAD_INPUT: "non-finite input",
}


def describe_error(error_bits: float) -> list[str]:
    """Names of the error bits set in a ``TickOutputs.error`` value."""
    bits = int(error_bits)
    return [name for bit, name in _ERROR_NAMES.items() if bits & bit]


def _flat_tick(params: PlantParams, x: Any, u: Any) -> tuple[Any, Any]:
    """One tick on the flat state vector of :func:`plant.partition.to_vector`."""
    xf, xs, state = from_vector(x)
    s_end, xf1, xs1, out = advance(params, state, xf, xs, TickInputs(*(u[i] for i in
                                                                         range(N_INPUTS))))
    stored = [getattr(s_end.stored_start, n) for n in STORED_TERMS]
    return jnp.concatenate([xf1, xs1, jnp.stack([s_end.time_s, *stored])]), jnp.stack(out)


N_STATE = N_FAST + N_SLOW + 1 + len(STORED_TERMS)
"""Length of the flat state vector (:func:`plant.partition.to_vector`: fast, slow, time, stored)."""

N_OUTPUTS = len(OUTPUT_FIELDS)
N_INPUTS = len(TickInputs._fields)


# XLA's loop-invariant code motion lifts what the tick computes from its inputs alone (the
# clipped and checked ``u[j]`` values) out of the loop as ~20 small kernels of their own,
# independent of each other; XLA:CPU's thunk executor then runs that graph of kernels on its
# intra-op thread pool, so every call woke the pool's threads, waited for them, and left
# them spinning (``perf``: the ``tf_XLAEigen`` threads 30 % of a tick loop's samples, in
# ``GlobalSteal``). Without the pass the call is a chain of 5 kernels, the loop one of them,
# run on the calling thread. The offline runner keeps the pass: one call, many ticks.
SPAN_COMPILER_OPTIONS = {"xla_disable_hlo_passes": "while-loop-invariant-code-motion"}


def _span(params: PlantParams, ticks: int) -> Any:
    """The compiled program both steppers call: up to ``ticks`` ticks, tick ``j`` under ``u[j]``.

    ``(z, u, n) -> z'``, with ``z = [state | rows]`` one flat float64 vector: the state
    (``N_STATE`` values, :func:`plant.partition.to_vector`'s layout) then ``ticks`` rows of
    outputs. Each call runs ``n`` ticks from ``z``'s state and returns the new state and
    their rows in a new ``z``. One array in and one out is what a call costs least with:
    every further argument or result is a buffer XLA and JAX allocate, wrap and free per
    call (``plant/README.md``, "Where a tick's time went"). The ticks run in a
    ``lax.fori_loop`` whose trip count ``n`` is an argument, so XLA:CPU compiles the whole
    span, outputs included, as one function (``plant/_jax.py``), and :class:`TickStepper`
    (``ticks`` = 1) and :class:`PeriodStepper` run the very same loop body: their ticks are
    bit for bit the same (a trip count XLA could see would let it inline a one-tick loop
    and round differently around it). With :mod:`plant.programs`' cache on (the bench's),
    the traced program is kept on disk and a later stepper of the same parameters
    loads it instead of tracing the model again.
    """
    def span(z: Any, u: Any, n: Any) -> Any:
        rows0 = jnp.zeros((ticks, N_OUTPUTS), dtype=jnp.float64)

        def tick(j: Any, carry: tuple[Any, Any]) -> tuple[Any, Any]:
            xc, rows = carry
            xn, out = _flat_tick(params, xc, u[j])
            return xn, rows.at[j].set(out)

        x, rows = jax.lax.fori_loop(0, n, tick, (z[:N_STATE], rows0))
        return jnp.concatenate([x, rows.ravel()])

    args = (jax.ShapeDtypeStruct((N_STATE + ticks * N_OUTPUTS,), jnp.float64),
            jax.ShapeDtypeStruct((ticks, N_INPUTS), jnp.float64),
            jax.ShapeDtypeStruct((), jnp.int32))
    return cached_jit(f"span{ticks}", span, params, args, SPAN_COMPILER_OPTIONS)


def _packed(state: PlantState, ticks: int) -> Any:
    """``state`` as the span's ``z`` (rows zero), committed to the device.

    Committed, as the span's own result is: the program ``plant.programs`` kept is
    lowered for the placement of its arguments, so with an uncommitted first ``z`` the
    second call (the first on a result) lowered and compiled it again (180 ms of a
    bench run's first periods with JAX's compilation cache warm, 1.4 s without it,
    measured; ``tests/test_plant_realtime.py`` counts the compilations).
    """
    x = to_vector(state)
    if x.dtype != jnp.float64:
        raise TwinConfigError(f"plant state dtype {x.dtype} is not float64")
    return jax.device_put(jnp.concatenate([x, jnp.zeros(ticks * N_OUTPUTS, jnp.float64)]),
                          jax.devices()[0])


def _trip_counts(ticks: int) -> list[Any]:
    """Device scalars 0..ticks: a trip count already on the device is not converted per call."""
    return [jax.device_put(np.int32(k)) for k in range(ticks + 1)]


class TickStepper:
    """Steps the plant one tick per call, keeping its state on the device.

    ``params`` are fixed for the stepper's life (they are compiled in); ``tick_s`` and
    ``substeps`` override the params' tick. Compilation and a warm-up call happen
    here, so the first :meth:`tick` is as fast as the rest.
    """

    def __init__(self, params: PlantParams, state0: PlantState, tick_s: float = 1e-3,
                 substeps: int = 10) -> None:
        if not (isinstance(tick_s, int | float) and math.isfinite(tick_s) and tick_s > 0.0):
            raise TwinConfigError(f"TickStepper: tick_s = {tick_s!r} must be a positive number")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise TwinConfigError(f"TickStepper: substeps = {substeps!r} must be an integer >= 1")
        self.params = replace(params, tick_s=float(tick_s), substeps=int(substeps))
        self._z = _packed(state0, 1)
        self._fn = _span(self.params, 1)
        self._one = _trip_counts(1)[1]
        self._u = np.zeros((1, N_INPUTS))
        self.index: dict[str, int] = {name: i for i, name in enumerate(OUTPUT_FIELDS)}
        self._error_col = N_STATE + self.index["error"]
        self.ticks = 0
        self._u[0, 1] = 298.15
        jax.block_until_ready(self._fn(self._z, self._u, self._one))
        log.debug("TickStepper compiled: tick %.6f s, %d substeps, %d outputs",
                  tick_s, substeps, N_OUTPUTS)

    def tick(self, iq_request_a: float, ambient_temp_k: float, wind_mps: float,
             target_speed_mps: float, *, rider_mode: float = 0.0,
             brake_force_n: float = 0.0) -> np.ndarray:
        """Advance one tick; return the outputs as a float64 array (column i = OUTPUT_FIELDS[i]).

        The inputs are :class:`plant.step.TickInputs`' (``rider_mode``: plant.rider's).

        Raises :class:`plant.errors.TwinStepError` when the step reports an error value; the
        state is then left as it was before the call.
        """
        u = self._u  # filled in place: the call reads it synchronously (no async dispatch)
        u[0, 0] = iq_request_a
        u[0, 1] = ambient_temp_k
        u[0, 2] = wind_mps
        u[0, 3] = target_speed_mps
        u[0, 4] = rider_mode
        u[0, 5] = brake_force_n
        z = self._fn(self._z, u, self._one)
        host = np.asarray(z)
        if host[self._error_col] != 0.0:
            self._raise(host[N_STATE:], (iq_request_a, ambient_temp_k, wind_mps,
                                         target_speed_mps, rider_mode, brake_force_n))
        self._z = z
        self.ticks += 1
        return host[N_STATE:]

    def _raise(self, row: np.ndarray, inputs: tuple[float, ...]) -> None:
        err = row[self.index["error"]]
        names = ", ".join(describe_error(err)) or f"error {err}"
        raise TwinStepError(
            f"plant step failed at t = {self.time_s:.6f} s (tick {self.ticks}): {names}; "
            f"inputs iq_request_a={inputs[0]!r}, ambient_temp_k={inputs[1]!r}, "
            f"wind_mps={inputs[2]!r}, target_speed_mps={inputs[3]!r}, "
            f"rider_mode={inputs[4]!r}, brake_force_n={inputs[5]!r}; state kept",
            outputs=row, error_bits=int(err))

    @property
    def state(self) -> PlantState:
        """The current state as a :class:`plant.state.PlantState` (device arrays)."""
        return from_vector(self._z[:N_STATE])[2]

    @property
    def time_s(self) -> float:
        """Simulated time of the current state (s)."""
        return float(self.state.time_s)

    def reset(self, state: PlantState) -> None:
        """Replace the current state (same structure as ``state0``); no recompilation."""
        self._z = _checked_reset("TickStepper", state, 1)
        self.ticks = 0


def _checked_reset(owner: str, state: PlantState, ticks: int) -> Any:
    """``state`` packed for a stepper of ``ticks`` rows, refused if it is not a plant state."""
    n = int(to_vector(state).shape[0])
    if n != N_STATE:
        raise TwinConfigError(f"{owner}.reset: state has {n} values, expected {N_STATE}")
    return _packed(state, ticks)


class PeriodStepper:
    """Steps the plant a whole control period (``ticks`` ticks) per call: one dispatch.

    The same compiled loop as :class:`TickStepper` (:func:`_span`), run over the
    period's ticks in one call, with a current reference per tick. For
    clock-slaved runs (LOCKSTEP), where the controller's command only changes at
    period boundaries: bit for bit the states :class:`TickStepper` would compute,
    with a tenth of the dispatch overhead.
    """

    def __init__(self, params: PlantParams, state0: PlantState, ticks: int = 10,
                 tick_s: float = 1e-3, substeps: int = 10) -> None:
        if not (isinstance(ticks, int) and ticks >= 1):
            raise TwinConfigError(f"PeriodStepper: ticks = {ticks!r} must be an integer >= 1")
        if not (isinstance(tick_s, int | float) and math.isfinite(tick_s) and tick_s > 0.0):
            raise TwinConfigError(f"PeriodStepper: tick_s = {tick_s!r} must be a positive number")
        self.params = replace(params, tick_s=float(tick_s), substeps=int(substeps))
        self.ticks = ticks
        self._fn = _span(self.params, ticks)
        self._n = _trip_counts(ticks)
        self._z = _packed(state0, ticks)
        self._u = np.zeros((ticks, N_INPUTS))
        self._u[:, 1] = 298.15
        self._pending: Any = None
        self.index: dict[str, int] = {name: i for i, name in enumerate(OUTPUT_FIELDS)}
        self._error_col = self.index["error"]
        jax.block_until_ready(self._fn(self._z, self._u, self._n[ticks]))

    def period(self, iq_request_a: np.ndarray, ambient_temp_k: float, wind_mps: float,
               target_speed_mps: float, *, rider_mode: float = 0.0,
               brake_force_n: float = 0.0) -> np.ndarray:
        """Advance ``ticks`` ticks (tick j with ``iq_request_a[j]``); row j is tick j's outputs.

        Raises :class:`plant.errors.TwinStepError` if any tick reports an error value; the
        state is then left as it was before the call.
        """
        return self.advance(iq_request_a, self.ticks, ambient_temp_k, wind_mps,
                            target_speed_mps, rider_mode=rider_mode,
                            brake_force_n=brake_force_n)

    def advance(self, iq_request_a: np.ndarray, n: int, ambient_temp_k: float, wind_mps: float,
                target_speed_mps: float, *, rider_mode: float = 0.0,
                brake_force_n: float = 0.0, commit: bool = True) -> np.ndarray:
        """Advance ``n`` (1..``ticks``) ticks in one dispatch; rows ``0..n-1`` are theirs.

        The same compiled loop for any ``n`` (its trip count is an argument), so a
        paced bench can step just the ticks that have become due. With ``commit``
        False the new state is kept aside: :meth:`commit` adopts it, any other call
        forgets it (a paced bench computes the last tick before a frame ahead of
        time and keeps it only if no command arrived meanwhile). Errors as
        :meth:`period`.
        """
        self._pending = None
        if not 1 <= n <= self.ticks:
            raise TwinConfigError(f"PeriodStepper.advance: n = {n} is not in 1..{self.ticks}")
        u = self._u  # filled in place: the call reads it synchronously (no async dispatch)
        u[:n, 0] = iq_request_a[:n]
        u[:, 1] = ambient_temp_k
        u[:, 2] = wind_mps
        u[:, 3] = target_speed_mps
        u[:, 4] = rider_mode
        u[:, 5] = brake_force_n
        z = self._fn(self._z, u, self._n[n])
        rows = np.asarray(z)[N_STATE:].reshape(self.ticks, N_OUTPUTS)[:n]
        bad = np.flatnonzero(rows[:, self._error_col])
        if len(bad):
            err = rows[bad[0], self._error_col]
            names = ", ".join(describe_error(err)) or f"error {err}"
            raise TwinStepError(
                f"plant step failed in tick {bad[0]} of a span starting at "
                f"t = {float(from_vector(self._z[:N_STATE])[2].time_s):.6f} s: {names}; "
                f"iq_request_a={[float(v) for v in iq_request_a[:n]]!r}, "
                f"ambient_temp_k={ambient_temp_k!r}, wind_mps={wind_mps!r}, "
                f"target_speed_mps={target_speed_mps!r}, rider_mode={rider_mode!r}, "
                f"brake_force_n={brake_force_n!r}; state kept",
                outputs=rows[bad[0]], error_bits=int(err))
        if commit:
            self._z = z
        else:
            self._pending = z
        return rows

    def commit(self) -> None:
        """Adopt the state of the last ``advance(..., commit=False)``."""
        if self._pending is None:
            raise TwinConfigError("PeriodStepper.commit: no uncommitted advance to adopt")
        self._z, self._pending = self._pending, None

    def reset(self, state: PlantState) -> None:
        """Replace the current state; no recompilation."""
        self._pending = None
        self._z = _checked_reset("PeriodStepper", state, self.ticks)
