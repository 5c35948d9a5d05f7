"""Scenario -> plant twin: the parameters, initial state and compiled step the bench runs.

The only module of ``hil`` that imports ``plant`` (and so JAX), and the one bridge
between them: the executive sees the plant through the protocols of
:mod:`hil.pacers.base` alone, the energy gate reaches the audit through
:func:`audit_table`, and the twin's own errors (``plant/errors.py``) become the bench's
here: a :class:`plant.errors.TwinConfigError` a :class:`hil.errors.ConfigError`, a
:class:`plant.errors.TwinStepError` a :class:`hil.errors.PlantError` (with the failing
row and error bits), a :class:`plant.errors.TwinAuditError` a ``PlantError`` too.

Every time mode runs :class:`plant.realtime.PeriodStepper`: the plant's step
looped over up to one control period's ticks in one dispatch, with a current
reference per tick (which carries the bench's safe state). LOCKSTEP steps a
whole period per answered clock (``period``); REALTIME and SCALED step just
the ticks that have become due (``advance``), at each command's arrival and
at each period's frames. The loop's trip count is an argument, so every span
runs the same compiled code: bit for bit the ticks of one-tick dispatches.

Compiled programs are kept in a persistent cache (``$HIL_JAX_CACHE``, default
``~/.cache/ebike-hil/jax``), so only the first run of a scenario pays for
compilation, and the traced programs beside it (``$HIL_JAX_CACHE-programs``,
:mod:`plant.programs`), so only the first run of a scenario traces the twin.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from hil.errors import ConfigError, PlantError
from hil.profiles import profile

if TYPE_CHECKING:  # hil.scenario loads OpenSSL (hashlib): not for hil check's energy audit
    from hil.scenario import Scenario
    from plant.realtime import PeriodStepper

T = TypeVar("T")

log = logging.getLogger(__name__)

TICK_S = 1e-3
SUBSTEPS = 10
CACHE_ENV = "HIL_JAX_CACHE"
PROGRAMS_SUFFIX = "-programs"  # plant.programs' folder: $HIL_JAX_CACHE-programs


def compilation_cache_dir() -> Path | None:
    """``$HIL_JAX_CACHE`` (default ``~/.cache/ebike-hil/jax``), made; None if it cannot be."""
    cache = Path(os.environ.get(CACHE_ENV, Path.home() / ".cache" / "ebike-hil" / "jax"))
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        log.warning("no JAX compilation cache (%s): %s", cache, exc)
        return None
    return cache


def _enable_compilation_cache() -> None:
    """JAX's compilation cache in ``$HIL_JAX_CACHE``, the traced programs beside it."""
    from plant import programs
    from plant._jax import jax

    cache = compilation_cache_dir()
    if cache is None:
        return
    jax.config.update("jax_compilation_cache_dir", str(cache))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    programs.use_cache(cache.with_name(cache.name + PROGRAMS_SUFFIX))


@contextmanager
def _bench_errors() -> Iterator[None]:
    """The twin's errors raised inside as the bench's (the one place that translates)."""
    from plant.errors import TwinAuditError, TwinConfigError, TwinStepError

    try:
        yield
    except TwinConfigError as exc:
        raise ConfigError(str(exc)) from exc
    except TwinStepError as exc:
        raise PlantError(str(exc), outputs=exc.outputs, error_bits=exc.error_bits) from exc
    except TwinAuditError as exc:
        raise PlantError(str(exc)) from exc


def _translated(call: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    with _bench_errors():
        return call(*args, **kwargs)


class BenchStepper:
    """A :class:`plant.realtime.PeriodStepper` whose errors are the bench's.

    What the executive calls (``hil.pacers.base.SpanStepper``): the same methods, each
    one call through; a plant error comes out as :class:`hil.errors.PlantError` or
    :class:`hil.errors.ConfigError`.
    """

    def __init__(self, stepper: PeriodStepper) -> None:
        self._stepper = stepper
        self.index: dict[str, int] = stepper.index
        self.ticks = stepper.ticks

    def period(self, iq_request_a: np.ndarray, ambient_temp_k: float, wind_mps: float,
               target_speed_mps: float, *, rider_mode: float = 0.0,
               brake_force_n: float = 0.0) -> np.ndarray:
        return _translated(self._stepper.period, iq_request_a, ambient_temp_k, wind_mps,
                           target_speed_mps, rider_mode=rider_mode, brake_force_n=brake_force_n)

    def advance(self, iq_request_a: np.ndarray, n: int, ambient_temp_k: float, wind_mps: float,
                target_speed_mps: float, *, rider_mode: float = 0.0,
                brake_force_n: float = 0.0, commit: bool = True) -> np.ndarray:
        return _translated(self._stepper.advance, iq_request_a, n, ambient_temp_k, wind_mps,
                           target_speed_mps, rider_mode=rider_mode, brake_force_n=brake_force_n,
                           commit=commit)

    def commit(self) -> None:
        _translated(self._stepper.commit)

    def reset(self, state: Any) -> None:
        _translated(self._stepper.reset, state)


def audit_table(energy_j: Mapping[str, float]) -> dict[str, Any]:
    """The twin's energy audit of these accumulators (``plant.audit.audit_table``)."""
    from plant.audit import audit_table as twin_audit_table

    return _translated(twin_audit_table, energy_j)


def build_stepper(sc: Scenario, time_mode: str = "LOCKSTEP", period_ticks: int = 10
                  ) -> tuple[BenchStepper, np.ndarray]:
    """Compile the plant for this scenario; returns the stepper and the t=0 output row.

    The output row is what the bench sends during the IDLE handshake, before
    the scenario clock starts: the plant is stepped once with zero current from
    the initial state, then put back to that initial state.
    """
    _enable_compilation_cache()
    with _bench_errors():
        return _build(sc, period_ticks)


def _build(sc: Scenario, period_ticks: int) -> tuple[BenchStepper, np.ndarray]:
    from hil.scenario import DEFAULT_PAYLOAD_KG
    from plant.params import default_params
    from plant.realtime import PeriodStepper
    from plant.route import Route
    from plant.state import initial_state

    params = default_params()
    rider = dataclasses.replace(
        params.rider, critical_power_w=sc.rider.critical_power_w, w_prime_j=sc.rider.w_prime_j)
    if not sc.rider.enabled:
        rider = dataclasses.replace(rider, max_power_w=0.0)
    # the scenario's cargo in place of plant.md's 60 kg (the bike and rider stay 120 kg)
    vehicle = dataclasses.replace(
        params.vehicle, mass_kg=params.vehicle.mass_kg - DEFAULT_PAYLOAD_KG + sc.payload_kg)
    params = dataclasses.replace(
        params, route=Route.from_table(sc.route_position_m, sc.route_grade), rider=rider,
        vehicle=vehicle,
        crossing_speed_kmh=profile(sc.profile).cutoff_kmh)  # the market's cutoff (legal.md)
    state0 = initial_state(
        params, soc=sc.initial_soc_pct / 100.0, battery_temp_k=sc.initial_battery_temp_k,
        winding_temp_k=sc.initial_winding_temp_k, case_temp_k=sc.initial_case_temp_k,
        speed_mps=sc.initial_speed_kmh / 3.6)
    target_mps = sc.rider.target_speed_kmh / 3.6 if sc.rider.enabled else 0.0
    stepper = PeriodStepper(params, state0, period_ticks, tick_s=TICK_S, substeps=SUBSTEPS)
    row0 = np.array(stepper.period(np.zeros(period_ticks), sc.ambient_temp_k, sc.wind_mps,
                                   target_mps)[0], copy=True)
    stepper.reset(state0)
    return BenchStepper(stepper), row0
