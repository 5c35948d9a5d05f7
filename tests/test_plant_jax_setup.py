"""The XLA:CPU set-up of plant._jax: inline dispatch, the substep loop as one kernel."""

from __future__ import annotations

import numpy as np
import pytest
from jax._src import xla_bridge

from plant import verify
from plant._jax import SMALL_LOOP_OPTION, _with_small_loop_threshold, jax
from plant.partition import to_vector
from plant.realtime import _flat_tick
from plant.state import initial_state

pytestmark = pytest.mark.heavy  # JAX compilations: not in --fast

OPTION = f"{SMALL_LOOP_OPTION}=1000000000"


@pytest.mark.parametrize(("flags", "expected"), [
    ("", f"--xla_backend_extra_options={OPTION}"),
    ("--xla_cpu_max_isa=AVX2", f"--xla_backend_extra_options={OPTION} --xla_cpu_max_isa=AVX2"),
    # XLA stops reading at a word that is not a --flag: the option must come first
    ("--a=1 stray=2", f"--xla_backend_extra_options={OPTION} --a=1 stray=2"),
    ("--xla_backend_extra_options=k=v --b", f"--xla_backend_extra_options=k=v,{OPTION} --b"),
    (f"--xla_backend_extra_options={SMALL_LOOP_OPTION}=0", f"--xla_backend_extra_options="
                                                          f"{SMALL_LOOP_OPTION}=0"),
])
def test_small_loop_option_joins_the_callers_flags(flags: str, expected: str) -> None:
    assert _with_small_loop_threshold(flags) == expected


def test_cpu_dispatch_is_inline() -> None:
    assert xla_bridge._CPU_ENABLE_ASYNC_DISPATCH.value is False


def test_the_tick_compiles_its_substep_loop_as_one_kernel() -> None:
    """Lose the option (as a stray word in XLA_FLAGS once did) and this fails: the loop is
    then ~60 separately dispatched kernels a substep."""
    params = verify.cycle_params()
    compiled = jax.jit(lambda x, u: _flat_tick(params, x, u)).lower(
        to_vector(initial_state(params)), np.zeros(4)).compile()
    entry = compiled.as_text().split("\nENTRY ", 1)[1]
    assert " while(" not in entry  # no loop is run kernel by kernel from the entry ...
    assert 'xla_cpu_small_call="true"' in entry  # ... it is one call of one function
