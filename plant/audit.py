"""The energy audit table (NumPy only: the bench's ``hil check`` imports this without JAX).

Key convention. The plant reports energies as ``e_<term>_j`` (J), where
``<term>`` is one of the names below; :func:`audit_table` takes either
``e_<term>_j`` or bare ``<term>`` keys, so
``audit_table({k: out[i] for k, i in stepper.index.items() if k.startswith("e_")})``
works on a :class:`plant.realtime.TickStepper` row.

- Flows (time integrals of power since the run started, J):
  IN  ``human`` (rider at the crank), ``walking`` (the rider on foot: the push and
  the work on their own body), ``tow`` (external test force),
  ``battery_terminal`` (V I at the pack terminals, > 0 discharging);
  OUT ``aero``, ``rolling``, ``bearing``, ``brake`` (the brake's heat), ``gear``
  (reduction loss),
  ``motor_copper``, ``motor_core``, ``shaft_friction``, ``power_stage``.
- Stored (change since the start of the run, J): ``kinetic_translational``,
  ``kinetic_rotational``, ``potential``, ``magnetic`` (the q-axis inductance).
- Reported, outside the balance: ``battery_internal`` (Joule heat inside the pack,
  upstream of the terminals: the boundary is the terminals) and ``grade``
  (the integral of m g sin(theta) v, which is the potential-energy change counted in
  ``stored``; the table reports their difference as ``grade_vs_potential_j``).

Definitions: energy_in_j = sum(IN), energy_out_j = sum(OUT), stored_change_j =
sum(stored), residual_j = energy_in_j - energy_out_j - stored_change_j and
closure_error_pct = 100 |residual_j| / max(energy_in_j, sum of |IN| terms, 1 J).
(energy_in_j is the natural scale; the max guards a run where regeneration makes
the IN sum small or negative.) An unexplained residual is a bug, not rounding.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from plant.errors import TwinAuditError

IN_TERMS: tuple[str, ...] = ("human", "walking", "tow", "battery_terminal")
OUT_TERMS: tuple[str, ...] = (
    "aero", "rolling", "bearing", "brake", "gear",
    "motor_copper", "motor_core", "shaft_friction", "power_stage",
)
STORED_TERMS: tuple[str, ...] = (
    "kinetic_translational", "kinetic_rotational", "potential", "magnetic",
)
REPORTED_TERMS: tuple[str, ...] = ("battery_internal", "grade")
ALL_TERMS: tuple[str, ...] = IN_TERMS + OUT_TERMS + STORED_TERMS + REPORTED_TERMS


def _bare(key: str) -> str:
    if key.startswith("e_") and key.endswith("_j"):
        return key[2:-2]
    return key


def audit_table(energy_j: Mapping[str, float]) -> dict[str, Any]:
    """The audit of one run from its energy terms (see the module docstring).

    Returns ``{"<term>_j": value for every term}`` plus ``energy_in_j``,
    ``energy_out_j``, ``stored_change_j``, ``residual_j``, ``closure_error_pct``,
    ``grade_vs_potential_j`` and ``terms`` ({"in": [...], "out": [...],
    "stored": [...], "reported": [...]}). Raises :class:`plant.errors.TwinAuditError`
    naming the missing or non-finite terms.
    """
    values: dict[str, float] = {}
    for key, value in energy_j.items():
        values[_bare(key)] = float(value)
    missing = [t for t in ALL_TERMS if t not in values]
    if missing:
        raise TwinAuditError(f"energy audit: missing terms {missing} (have {sorted(values)})")
    bad = [t for t in ALL_TERMS if not math.isfinite(values[t])]
    if bad:
        raise TwinAuditError(f"energy audit: non-finite terms {[(t, values[t]) for t in bad]}")
    energy_in = sum(values[t] for t in IN_TERMS)
    energy_out = sum(values[t] for t in OUT_TERMS)
    stored = sum(values[t] for t in STORED_TERMS)
    residual = energy_in - energy_out - stored
    scale = max(energy_in, sum(abs(values[t]) for t in IN_TERMS), 1.0)
    table: dict[str, Any] = {f"{t}_j": values[t] for t in ALL_TERMS}
    table.update(
        energy_in_j=energy_in,
        energy_out_j=energy_out,
        stored_change_j=stored,
        residual_j=residual,
        closure_error_pct=100.0 * abs(residual) / scale,
        grade_vs_potential_j=values["grade"] - values["potential"],
        terms={"in": list(IN_TERMS), "out": list(OUT_TERMS), "stored": list(STORED_TERMS),
               "reported": list(REPORTED_TERMS)},
    )
    return table


def format_table(table: Mapping[str, Any]) -> str:
    """The audit as aligned text lines (IN, OUT, STORED, residual), for reports and logs."""
    lines = []
    for group, names in (("IN", IN_TERMS), ("OUT", OUT_TERMS), ("STORED", STORED_TERMS),
                         ("REPORTED", REPORTED_TERMS)):
        for name in names:
            lines.append(f"{group:<9}{name:<24}{table[f'{name}_j']:14.3f} J")
    lines.append(f"{'':<9}{'energy in':<24}{table['energy_in_j']:14.3f} J")
    lines.append(f"{'':<9}{'energy out':<24}{table['energy_out_j']:14.3f} J")
    lines.append(f"{'':<9}{'stored change':<24}{table['stored_change_j']:14.3f} J")
    lines.append(f"{'':<9}{'residual':<24}{table['residual_j']:14.3f} J")
    lines.append(f"{'':<9}{'closure error':<24}{table['closure_error_pct']:14.5f} %")
    return "\n".join(lines)
