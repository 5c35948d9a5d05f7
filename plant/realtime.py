"""The real-time face of the plant: one compiled dispatch per bench tick.

:class:`TickStepper` compiles :func:`plant.step.step` once (in ``__init__``) for a
fixed ``PlantParams`` (baked into the program as constants) and keeps the state
on the device as one flat float64 vector between calls. Each
:meth:`TickStepper.tick` passes the four inputs as one small array, runs one
jitted call and makes ONE device -> host transfer of one flat float64 array whose
column ``i`` is ``OUTPUT_FIELDS[i]``. Per-call Python work is a handful of
attribute loads; ``benchmarks/plant_tick.py`` measures what it costs.
:class:`PeriodStepper` runs a control period's ticks in one such call; both run
the same compiled loop (:func:`_span`), so their ticks are bit for bit the same.

Errors inside jit are values (``TickOutputs.error``); this is the boundary where
they become exceptions: a nonzero error raises :class:`hil.errors.PlantError`
and the stepper keeps the last good state (nothing is lost).
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from typing import Any

import numpy as np

from hil.errors import ConfigError, PlantError
from plant._jax import jax, jnp
from plant.params import PlantParams
from plant.partition import from_vector, to_vector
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
    s_end, xf1, xs1, out = advance(params, state, xf, xs, TickInputs(u[0], u[1], u[2], u[3]))
    stored = [getattr(s_end.stored_start, n) for n in STORED_TERMS]
    return jnp.concatenate([xf1, xs1, jnp.stack([s_end.time_s, *stored])]), jnp.stack(out)


def _span(params: PlantParams) -> Any:
    """The compiled program both steppers call: ``n`` ticks, tick ``j`` under ``u[j]``.

    ``(x, u, n) -> (x, rows)``: ``u`` has one row of the four inputs per tick, ``rows``
    one row of outputs per tick. The ticks run in a ``lax.fori_loop`` whose trip count
    ``n`` is an argument, so XLA:CPU compiles the whole span, outputs included, as one
    function (``plant/_jax.py``), and :class:`TickStepper` (``n`` = 1) and
    :class:`PeriodStepper` (``n`` = the period's ticks) run the very same loop body:
    their ticks are bit for bit the same (a trip count XLA could see would let it
    inline a one-tick loop and round differently around it).
    """
    def span(x: Any, u: Any, n: Any) -> tuple[Any, Any]:
        rows0 = jnp.zeros((u.shape[0], len(OUTPUT_FIELDS)), dtype=jnp.float64)

        def tick(j: Any, carry: tuple[Any, Any]) -> tuple[Any, Any]:
            xc, rows = carry
            xn, out = _flat_tick(params, xc, u[j])
            return xn, rows.at[j].set(out)

        return jax.lax.fori_loop(0, n, tick, (x, rows0))

    return jax.jit(span)


class TickStepper:
    """Steps the plant one tick per call, keeping its state on the device.

    ``params`` are fixed for the stepper's life (they are compiled in); ``tick_s`` and
    ``substeps`` override the params' tick. Compilation and a warm-up call happen
    here, so the first :meth:`tick` is as fast as the rest.
    """

    def __init__(self, params: PlantParams, state0: PlantState, tick_s: float = 1e-3,
                 substeps: int = 10) -> None:
        if not (isinstance(tick_s, int | float) and math.isfinite(tick_s) and tick_s > 0.0):
            raise ConfigError(f"TickStepper: tick_s = {tick_s!r} must be a positive number")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ConfigError(f"TickStepper: substeps = {substeps!r} must be an integer >= 1")
        self.params = replace(params, tick_s=float(tick_s), substeps=int(substeps))
        x0 = to_vector(state0)
        if x0.dtype != jnp.float64:
            raise ConfigError(f"TickStepper: state dtype {x0.dtype} is not float64")
        self._fn = _span(self.params)
        self._one = np.int32(1)
        self._x = jax.device_put(x0)
        self.index: dict[str, int] = {name: i for i, name in enumerate(OUTPUT_FIELDS)}
        self._error_col = self.index["error"]
        self.ticks = 0
        warm_x, warm_out = self._fn(self._x, np.array([[0.0, 298.15, 0.0, 0.0]]), self._one)
        jax.block_until_ready((warm_x, warm_out))
        log.debug("TickStepper compiled: tick %.6f s, %d substeps, %d outputs",
                  tick_s, substeps, len(OUTPUT_FIELDS))

    def tick(self, iq_request_a: float, ambient_temp_k: float, wind_mps: float,
             target_speed_mps: float) -> np.ndarray:
        """Advance one tick; return the outputs as a float64 array (column i = OUTPUT_FIELDS[i]).

        Raises :class:`hil.errors.PlantError` when the step reports an error value; the
        state is then left as it was before the call.
        """
        x, out = self._fn(self._x, np.array(
            ((iq_request_a, ambient_temp_k, wind_mps, target_speed_mps),), dtype=np.float64),
            self._one)
        host = np.asarray(out)[0]
        if host[self._error_col] != 0.0:
            self._raise(host, (iq_request_a, ambient_temp_k, wind_mps, target_speed_mps))
        self._x = x
        self.ticks += 1
        return host

    def _raise(self, host: np.ndarray, inputs: tuple[float, float, float, float]) -> None:
        err = host[self._error_col]
        names = ", ".join(describe_error(err)) or f"error {err}"
        exc = PlantError(
            f"plant step failed at t = {self.time_s:.6f} s (tick {self.ticks}): {names}; "
            f"inputs iq_request_a={inputs[0]!r}, ambient_temp_k={inputs[1]!r}, "
            f"wind_mps={inputs[2]!r}, target_speed_mps={inputs[3]!r}; state kept")
        exc.outputs = host  # type: ignore[attr-defined]
        exc.error_bits = int(err)  # type: ignore[attr-defined]
        raise exc

    @property
    def state(self) -> PlantState:
        """The current state as a :class:`plant.state.PlantState` (device arrays)."""
        return from_vector(self._x)[2]

    @property
    def time_s(self) -> float:
        """Simulated time of the current state (s)."""
        return float(self.state.time_s)

    def reset(self, state: PlantState) -> None:
        """Replace the current state (same structure as ``state0``); no recompilation."""
        x = to_vector(state)
        if x.shape != self._x.shape:
            raise ConfigError(
                f"TickStepper.reset: state has {x.shape[0]} values, expected {self._x.shape[0]}")
        self._x = jax.device_put(x)
        self.ticks = 0


class PeriodStepper:
    """Steps the plant a whole control period (``ticks`` ticks) per call: one dispatch.

    The same compiled loop as :class:`TickStepper` (:func:`_span`), run over the
    period's ticks in one call, with a current reference per tick. For
    clock-slaved runs (LOCKSTEP), where the controller's command only changes at
    period boundaries: bit for bit the ticks :class:`TickStepper` would compute,
    with a tenth of the dispatch overhead.
    """

    def __init__(self, params: PlantParams, state0: PlantState, ticks: int = 10,
                 tick_s: float = 1e-3, substeps: int = 10) -> None:
        if not (isinstance(ticks, int) and ticks >= 1):
            raise ConfigError(f"PeriodStepper: ticks = {ticks!r} must be an integer >= 1")
        if not (isinstance(tick_s, int | float) and math.isfinite(tick_s) and tick_s > 0.0):
            raise ConfigError(f"PeriodStepper: tick_s = {tick_s!r} must be a positive number")
        self.params = replace(params, tick_s=float(tick_s), substeps=int(substeps))
        self.ticks = ticks
        self._fn = _span(self.params)
        self._n = np.int32(ticks)
        self._x = jax.device_put(to_vector(state0))
        self._u = np.zeros((ticks, 4))
        self._u[:, 1] = 298.15
        self._pending: Any = None
        self.index: dict[str, int] = {name: i for i, name in enumerate(OUTPUT_FIELDS)}
        self._error_col = self.index["error"]
        jax.block_until_ready(self._fn(self._x, self._u, self._n))

    def period(self, iq_request_a: np.ndarray, ambient_temp_k: float, wind_mps: float,
               target_speed_mps: float) -> np.ndarray:
        """Advance ``ticks`` ticks (tick j with ``iq_request_a[j]``); row j is tick j's outputs.

        Raises :class:`hil.errors.PlantError` if any tick reports an error value; the
        state is then left as it was before the call.
        """
        return self.advance(iq_request_a, self.ticks, ambient_temp_k, wind_mps,
                            target_speed_mps)

    def advance(self, iq_request_a: np.ndarray, n: int, ambient_temp_k: float, wind_mps: float,
                target_speed_mps: float, *, commit: bool = True) -> np.ndarray:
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
            raise ConfigError(f"PeriodStepper.advance: n = {n} is not in 1..{self.ticks}")
        u = self._u
        u[:n, 0] = iq_request_a[:n]
        u[:, 1] = ambient_temp_k
        u[:, 2] = wind_mps
        u[:, 3] = target_speed_mps
        x, out = self._fn(self._x, u, self._n if n == self.ticks else np.int32(n))
        rows = np.asarray(out)[:n]
        bad = np.flatnonzero(rows[:, self._error_col])
        if len(bad):
            err = rows[bad[0], self._error_col]
            names = ", ".join(describe_error(err)) or f"error {err}"
            exc = PlantError(
                f"plant step failed in tick {bad[0]} of a span starting at "
                f"t = {float(from_vector(self._x)[2].time_s):.6f} s: {names}; "
                f"iq_request_a={[float(v) for v in iq_request_a[:n]]!r}, "
                f"ambient_temp_k={ambient_temp_k!r}, wind_mps={wind_mps!r}, "
                f"target_speed_mps={target_speed_mps!r}; state kept")
            exc.outputs = rows[bad[0]]  # type: ignore[attr-defined]
            exc.error_bits = int(err)  # type: ignore[attr-defined]
            raise exc
        if commit:
            self._x = x
        else:
            self._pending = x
        return rows

    def commit(self) -> None:
        """Adopt the state of the last ``advance(..., commit=False)``."""
        if self._pending is None:
            raise ConfigError("PeriodStepper.commit: no uncommitted advance to adopt")
        self._x, self._pending = self._pending, None

    def reset(self, state: PlantState) -> None:
        """Replace the current state; no recompilation."""
        self._pending = None
        x = to_vector(state)
        if x.shape != self._x.shape:
            raise ConfigError(
                f"PeriodStepper.reset: state has {x.shape[0]} values, expected {self._x.shape[0]}")
        self._x = jax.device_put(x)
