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


@pytest.mark.heavy
def test_the_scenario_payload_is_the_plant_mass(tmp_path: Path) -> None:
    """The bike stands on a 6 % grade, no rider, no current: in the first 10 ms it rolls
    back at g sin(theta) m / m_eq (rolling and bearing friction start at zero speed, the
    air at rest); with no cargo m = 120 kg, with plant.md's 60 kg m = 180 kg."""
    from hil.plant_adapter import build_stepper
    from hil.scenario import load
    from plant.params import default_params
    from plant.vehicle import rotating_mass_kg

    p = default_params()
    g, sin_theta = p.vehicle.gravity_mps2, math.sin(math.atan(0.06))
    for payload_kg, mass_kg in ((0.0, 120.0), (60.0, 180.0)):
        path = tmp_path / f"p{payload_kg:g}.toml"
        path.write_text("name = 'p'\nduration_s = 1.0\n[route]\nposition_m = [0.0]\n"
                        "grade = [0.06]\n[rider]\nenabled = false\n"
                        f"[vehicle]\npayload_kg = {payload_kg}\n")
        stepper, _ = build_stepper(load(str(path)))
        rows = stepper.period(np.zeros(10), 293.15, 0.0, 0.0)
        speed_mps = float(rows[-1][stepper.index["speed_mps"]])
        expected = -g * sin_theta * mass_kg / (mass_kg + float(rotating_mass_kg(p))) * 0.010
        assert speed_mps == pytest.approx(expected, rel=2e-3), (payload_kg, speed_mps)
