"""Batched what-if sweeps: the offline runner over many parameter sets in one compiled call.

``run_sweep`` runs the very same :func:`plant.runner._simulate` as
:func:`plant.runner.run_offline`, vectorised with ``jax.vmap`` over a batch of
variants: each variant has its own parameters (payload, ambient-dependent
conditions, route grade, ...), initial state, law state and schedule, and the
control law is shared. One run of the soak is a chain of dependent scalar
operations (each RK4 stage waits for the previous one); a batch gives the CPU
independent work instead. Measured here (``benchmarks/plant_tick.py`` prints
both), 256 soak variants run at 602 simulated seconds per wall second in
aggregate against 394 for one run alone: only 1.5x (the batched program's 601
loop fusions each write a batch-sized buffer the next one reads, where one run's
scalars stay in registers: ``plant/README.md``, "Why the batch buys so little"). It
answers "which variant is the worst case" in one call.

Every variant must have the same structure: routes with the same number of rows,
the same battery-thermal switch, schedules of the same length. A variant's trace
is what ``run_offline`` would record for it alone (one row per ``record_every``
control periods); keep ``record_every`` large for long sweeps, since the trace
holds ``variants x records x 54`` float64 values.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from plant._jax import jax
from plant.errors import TwinConfigError
from plant.params import PlantParams
from plant.runner import ControlLaw, Schedule, _simulate, _validate
from plant.state import PlantState
from plant.step import TickOutputs

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SweepResult:
    """A finished sweep: per-variant traces (``trace[name][variant, record]``) and timing."""

    final_states: PlantState
    trace: dict[str, np.ndarray]
    wall_s: float
    compile_s: float
    simulated_s: float
    variants: int

    @property
    def aggregate_realtime_factor(self) -> float:
        """Simulated seconds of all variants per wall-clock second (including compilation)."""
        return self.variants * self.simulated_s / self.wall_s

    @property
    def aggregate_realtime_factor_run(self) -> float:
        """The same, compilation excluded."""
        return self.variants * self.simulated_s / (self.wall_s - self.compile_s)


def stack(trees: Sequence[Any], what: str) -> Any:
    """One PyTree whose leaves are the ``trees``' leaves stacked along a new first axis."""
    if not trees:
        raise TwinConfigError(f"sweep: no {what} given")
    structures = {jax.tree.structure(t) for t in trees}
    if len(structures) != 1:
        raise TwinConfigError(f"sweep: the {what} differ in structure (for example a route with "
                          f"another number of rows); a sweep needs them all alike")
    shapes = [[np.shape(leaf) for leaf in jax.tree.leaves(t)] for t in trees]
    if any(s != shapes[0] for s in shapes):
        raise TwinConfigError(f"sweep: the {what} differ in array shapes (route tables of "
                          f"different lengths?); a sweep needs them all alike")
    return jax.tree.map(lambda *leaves: np.stack([np.asarray(x) for x in leaves]), *trees)


_sweep_jit = jax.jit(
    jax.vmap(_simulate, in_axes=(0, 0, 0, 0, None, None, None)),
    static_argnums=(4, 5, 6))


def run_sweep(
    params: Sequence[PlantParams],
    states0: Sequence[PlantState],
    law: ControlLaw,
    law_states0: Sequence[Any],
    schedules: Sequence[Schedule],
    *,
    ticks_per_period: int = 10,
    record_every: int = 1,
) -> SweepResult:
    """Run every variant ``i`` (``params[i]``, ``states0[i]``, ``law_states0[i]``,
    ``schedules[i]``) offline with ``law`` in the loop, all in one compiled call.

    Raises :class:`plant.errors.TwinConfigError` when the sequences differ in length or the
    variants differ in structure, and for any schedule ``run_offline`` would refuse.
    """
    n = len(params)
    if n == 0:
        raise TwinConfigError("sweep: no parameter sets given")
    if not (len(states0) == len(law_states0) == len(schedules) == n):
        raise TwinConfigError(
            f"sweep: {n} parameter sets, {len(states0)} initial states, {len(law_states0)} law "
            f"states and {len(schedules)} schedules: give one of each per variant")
    checked = [_validate(s, ticks_per_period, record_every) for s in schedules]
    lengths = {s.ambient_temp_k.shape[0] for s in checked}
    if len(lengths) != 1:
        raise TwinConfigError(f"sweep: schedules of different lengths {sorted(lengths)}")
    tick_s = {float(p.tick_s) for p in params}
    if len(tick_s) != 1:
        raise TwinConfigError(f"sweep: parameter sets with different ticks {sorted(tick_s)}")
    batch = (stack(params, "parameter sets"), stack(states0, "initial states"),
             stack(law_states0, "law states"), stack(checked, "schedules"))
    started = time.perf_counter()
    compiled = _sweep_jit.lower(*batch, law, ticks_per_period, record_every).compile()
    compiled_at = time.perf_counter()
    state, _, trace = compiled(*batch)
    host = {name: np.asarray(getattr(trace, name)) for name in TickOutputs._fields}
    wall_s = time.perf_counter() - started
    simulated_s = lengths.pop() * ticks_per_period * tick_s.pop()
    log.info("sweep: %d variants x %.1f s simulated in %.2f s wall (x%.0f aggregate)",
             n, simulated_s, wall_s, n * simulated_s / wall_s if wall_s > 0 else float("inf"))
    return SweepResult(final_states=state, trace=host, wall_s=wall_s,
                       compile_s=compiled_at - started, simulated_s=simulated_s, variants=n)
