"""Scenario -> plant twin: the parameters, initial state and compiled step the bench runs.

The only module of ``hil`` that imports ``plant`` (and so JAX); the executive
sees the plant through the protocols of :mod:`hil.pacers.base` alone.

Every time mode runs :class:`plant.realtime.PeriodStepper`: the plant's step
looped over up to one control period's ticks in one dispatch, with a current
reference per tick (which carries the bench's safe state). LOCKSTEP steps a
whole period per answered clock (``period``); REALTIME and SCALED step just
the ticks that have become due (``advance``), at each command's arrival and
at each period's frames. The loop's trip count is an argument, so every span
runs the same compiled code: bit for bit the ticks of one-tick dispatches.

Compiled programs are kept in a persistent cache (``$HIL_JAX_CACHE``, default
``~/.cache/ebike-hil/jax``), so only the first run of a scenario pays for
compilation.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from pathlib import Path

import numpy as np

from hil.executive import Stepper
from hil.scenario import Scenario

log = logging.getLogger(__name__)

TICK_S = 1e-3
SUBSTEPS = 10
CACHE_ENV = "HIL_JAX_CACHE"


def _enable_compilation_cache() -> None:
    from plant._jax import jax

    cache = Path(os.environ.get(CACHE_ENV, Path.home() / ".cache" / "ebike-hil" / "jax"))
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        log.warning("no JAX compilation cache (%s): %s", cache, exc)
        return
    jax.config.update("jax_compilation_cache_dir", str(cache))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def build_stepper(sc: Scenario, time_mode: str = "LOCKSTEP", period_ticks: int = 10
                  ) -> tuple[Stepper, np.ndarray]:
    """Compile the plant for this scenario; returns the stepper and the t=0 output row.

    The output row is what the bench sends during the IDLE handshake, before
    the scenario clock starts: the plant is stepped once with zero current from
    the initial state, then put back to that initial state.
    """
    _enable_compilation_cache()
    from plant.params import default_params
    from plant.realtime import PeriodStepper
    from plant.route import Route
    from plant.state import initial_state

    params = default_params()
    rider = dataclasses.replace(
        params.rider, critical_power_w=sc.rider.critical_power_w, w_prime_j=sc.rider.w_prime_j)
    if not sc.rider.enabled:
        rider = dataclasses.replace(rider, max_power_w=0.0)
    params = dataclasses.replace(
        params, route=Route.from_table(sc.route_position_m, sc.route_grade), rider=rider)
    state0 = initial_state(
        params, soc=sc.initial_soc_pct / 100.0, battery_temp_k=sc.initial_battery_temp_k,
        winding_temp_k=sc.initial_winding_temp_k, case_temp_k=sc.initial_case_temp_k,
        speed_mps=sc.initial_speed_kmh / 3.6)
    target_mps = sc.rider.target_speed_kmh / 3.6 if sc.rider.enabled else 0.0
    stepper = PeriodStepper(params, state0, period_ticks, tick_s=TICK_S, substeps=SUBSTEPS)
    row0 = np.array(stepper.period(np.zeros(period_ticks), sc.ambient_temp_k, sc.wind_mps,
                                   target_mps)[0], copy=True)
    stepper.reset(state0)
    return stepper, row0
