"""Fast/slow partition of the plant state for the substep scheme.

The substep integrates the FAST states (position, speed, odometer, q-axis
current: time constants from 5 ms) with classic RK4, and the SLOW states (SOC,
RC branches with tau >= 10 s, thermal nodes with tau >= 40 s, the rider's W'
with tau >= 300 s) by explicit Euler at the substep's start (h = 100 us, so
h / tau <= 1e-5: the first-order error is far below anything a gate can see).

The energy accumulators (the flows, last in the slow vector) are summed at the
substeps' starts too (the rectangle rule), then corrected once per tick to the
trapezoid rule over every substep: the drive is constant over a tick, so the
rectangle's error within it telescopes to h/2 (P_end - P_start), which
:func:`plant.step.advance` adds from the flows at the tick's two ends. Without it
the audit saw that error (0.022 J over the reference cycle, and 0.05 % of a
single 10 ms period that starts a 35 A current step); with it, what is left is
second order, and first order only where a flow depends on a slow state (the
rider's W'), which the fast stages see frozen over the substep
(``plant/README.md``, "The energy audit's residual").

Why: every right-hand-side output costs a compiled kernel launch inside the
scan on XLA:CPU. RK4 stages 2-4 only need the 4 fast derivatives, so XLA's
dead-code elimination drops the slow and energy outputs from them; this cuts a
tick's kernel launches about threefold (``benchmarks/plant_tick.py`` measures
the tick).
"""

from __future__ import annotations

from typing import Any

from plant._jax import jnp
from plant.state import FLOW_TERMS, STORED_TERMS, EnergyFlows, PlantState, StoredEnergy

FAST_FIELDS: tuple[str, ...] = ("position_m", "speed_mps", "distance_m", "iq_a")
SLOW_FIELDS: tuple[str, ...] = (
    "soc", "v_rc1_v", "v_rc2_v", "pack_core_temp_k", "pack_mid_temp_k",
    "pack_surface_temp_k", "winding_temp_k", "case_temp_k", "w_prime_j",
)
SPEED_INDEX = FAST_FIELDS.index("speed_mps")
IQ_INDEX = FAST_FIELDS.index("iq_a")


def fast_vector(s: PlantState) -> Any:
    """The fast states (or their derivatives) as one vector, in FAST_FIELDS order."""
    return jnp.stack([getattr(s, n) for n in FAST_FIELDS])


def slow_vector(s: PlantState) -> Any:
    """The slow states then the energy flows (or their derivatives) as one vector."""
    return jnp.stack([getattr(s, n) for n in SLOW_FIELDS]
                     + [getattr(s.energy, n) for n in FLOW_TERMS])


N_FAST = len(FAST_FIELDS)
N_SLOW_STATES = len(SLOW_FIELDS)  # the slow vector's states; the energy flows follow them
N_SLOW = N_SLOW_STATES + len(FLOW_TERMS)


def to_vector(s: PlantState) -> Any:
    """The whole state as one vector: [fast | slow + flows | time_s | stored_start]."""
    stored = [getattr(s.stored_start, n) for n in STORED_TERMS]
    return jnp.concatenate([fast_vector(s), slow_vector(s), jnp.stack([s.time_s, *stored])])


def from_vector(x: Any) -> tuple[Any, Any, PlantState]:
    """(fast, slow, state) from a :func:`to_vector` vector (slices: no copies in jit)."""
    fast = x[:N_FAST]
    slow = x[N_FAST:N_FAST + N_SLOW]
    rest = N_FAST + N_SLOW
    stored = StoredEnergy(**{n: x[rest + 1 + i] for i, n in enumerate(STORED_TERMS)})
    values = {n: fast[i] for i, n in enumerate(FAST_FIELDS)}
    values.update({n: slow[i] for i, n in enumerate(SLOW_FIELDS)})
    energy = EnergyFlows(**{n: slow[len(SLOW_FIELDS) + i] for i, n in enumerate(FLOW_TERMS)})
    state = PlantState(time_s=x[rest], energy=energy, stored_start=stored, **values)
    return fast, slow, state


def assemble(template: PlantState, fast: Any, slow: Any, time_s: Any) -> PlantState:
    """A state with ``template``'s constants (stored_start) and the given vectors and time."""
    values = {n: fast[i] for i, n in enumerate(FAST_FIELDS)}
    values.update({n: slow[i] for i, n in enumerate(SLOW_FIELDS)})
    base = len(SLOW_FIELDS)
    energy = EnergyFlows(**{n: slow[base + i] for i, n in enumerate(FLOW_TERMS)})
    return PlantState(time_s=time_s, energy=energy, stored_start=template.stored_start,
                      **values)
