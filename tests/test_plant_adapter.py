"""The one bridge between bench and twin: ``hil/plant_adapter.py`` and nothing else.

``plant/`` imports nothing of ``hil``; ``hil/`` reaches ``plant`` only through the adapter,
which turns the twin's errors (``plant/errors.py``) into the bench's (``hil/errors.py``).
"""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from hil.errors import ConfigError, HilError, PlantError
from hil.plant_adapter import BenchStepper, audit_table

REPO = Path(__file__).resolve().parent.parent


def _imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_the_plant_imports_nothing_of_the_bench() -> None:
    offenders = {str(p.relative_to(REPO)): sorted(m for m in _imported_modules(p)
                                                   if m.split(".")[0] == "hil")
                 for p in (REPO / "plant").rglob("*.py")}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_only_the_adapter_imports_the_plant() -> None:
    offenders = {str(p.relative_to(REPO)) for p in (REPO / "hil").rglob("*.py")
                 if any(m.split(".")[0] == "plant" for m in _imported_modules(p))}
    assert offenders == {"hil/plant_adapter.py"}


def test_an_audit_of_missing_terms_is_a_bench_plant_error() -> None:
    with pytest.raises(PlantError, match="missing terms"):
        audit_table({"e_aero_j": 1.0})
    with pytest.raises(PlantError, match="non-finite"):
        audit_table(dict.fromkeys(_all_energy_terms(), math.nan))


def _all_energy_terms() -> list[str]:
    from plant.realtime import OUTPUT_FIELDS
    return [n for n in OUTPUT_FIELDS if n.startswith("e_")]


@pytest.mark.heavy
def test_a_failing_tick_and_a_bad_argument_come_out_as_the_bench_errors() -> None:
    from plant.params import default_params
    from plant.realtime import PeriodStepper
    from plant.state import initial_state

    params = default_params()
    stepper = BenchStepper(PeriodStepper(params, initial_state(params), 10))
    good = stepper.period(np.zeros(10), 298.15, 0.0, 0.0)
    bad = np.zeros(10)
    bad[2] = math.nan
    with pytest.raises(PlantError, match="tick 2") as caught:
        stepper.period(bad, 298.15, 0.0, 0.0)
    assert caught.value.error_bits & 4  # a non-finite input
    assert caught.value.outputs is not None
    assert caught.value.outputs[stepper.index["time_s"]] == pytest.approx(
        good[-1, stepper.index["time_s"]] + 3e-3)
    with pytest.raises(ConfigError, match="n = 11") as wrong:
        stepper.advance(np.zeros(10), 11, 298.15, 0.0, 0.0)
    assert isinstance(wrong.value, HilError)
