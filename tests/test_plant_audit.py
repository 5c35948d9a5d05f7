"""The energy audit table (NumPy only): arithmetic, key convention, refusal of bad input."""

from __future__ import annotations

import subprocess
import sys

import pytest

from plant.audit import (
    ALL_TERMS,
    IN_TERMS,
    OUT_TERMS,
    STORED_TERMS,
    audit_table,
    format_table,
)
from plant.errors import TwinAuditError


def _terms(**overrides: float) -> dict[str, float]:
    values = dict.fromkeys(ALL_TERMS, 0.0)
    values.update(overrides)
    return {f"e_{k}_j": v for k, v in values.items()}


def test_balance_arithmetic_and_keys() -> None:
    # 1000 J in (600 human + 400 battery), 700 J out, 299 J stored: 1 J residual.
    energy = _terms(human=600.0, battery_terminal=400.0, aero=300.0, rolling=250.0,
                    motor_copper=150.0, kinetic_translational=200.0, potential=99.0,
                    grade=99.5, battery_internal=12.0)
    table = audit_table(energy)
    assert table["energy_in_j"] == pytest.approx(1000.0, abs=1e-9)
    assert table["energy_out_j"] == pytest.approx(700.0, abs=1e-9)
    assert table["stored_change_j"] == pytest.approx(299.0, abs=1e-9)
    assert table["residual_j"] == pytest.approx(1.0, abs=1e-9)
    assert table["closure_error_pct"] == pytest.approx(0.1, abs=1e-12)
    assert table["grade_vs_potential_j"] == pytest.approx(0.5, abs=1e-12)
    for term in ALL_TERMS:
        assert f"{term}_j" in table
    assert table["terms"]["in"] == list(IN_TERMS)
    assert table["terms"]["out"] == list(OUT_TERMS)
    assert table["terms"]["stored"] == list(STORED_TERMS)
    text = format_table(table)
    assert "motor_copper" in text and "closure error" in text


def test_bare_keys_are_accepted_too() -> None:
    bare = {k[2:-2]: v for k, v in _terms(human=10.0, aero=10.0).items()}
    assert audit_table(bare)["residual_j"] == pytest.approx(0.0, abs=1e-12)


def test_regeneration_does_not_divide_by_a_small_input() -> None:
    # Battery charging (-50 J) while the rider puts in 60 J: the scale is the sum of |IN|.
    table = audit_table(_terms(human=60.0, battery_terminal=-50.0, aero=9.0))
    assert table["closure_error_pct"] == pytest.approx(100.0 * 1.0 / 110.0, rel=1e-12)


def test_missing_term_is_named() -> None:
    energy = _terms()
    del energy["e_shaft_friction_j"]
    with pytest.raises(TwinAuditError, match="shaft_friction"):
        audit_table(energy)


def test_non_finite_term_is_named() -> None:
    with pytest.raises(TwinAuditError, match="aero"):
        audit_table(_terms(aero=float("nan")))


def test_audit_and_package_import_without_jax() -> None:
    code = ("import sys, plant, plant.audit; "
            "assert 'jax' not in sys.modules, 'jax imported'; print('ok')")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"
