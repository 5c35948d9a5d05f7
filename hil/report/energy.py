"""The energy-audit section of ``report.html``: the closure error and every term, grouped.

The groups follow the audit's own classification (``plant/audit.py``: energy in, out,
stored, reported outside the balance); each term's share of the energy in is shown, so
that a residual reads as the fraction of the balance it is.
"""

from __future__ import annotations

from collections.abc import Mapping
from html import escape
from typing import Any

from hil.report.values import DASH, format_value

_ENERGY_GROUPS = (("in", "Energy in", "energy_in_j"), ("out", "Energy out", "energy_out_j"),
                  ("stored", "Stored energy (change over the run)", "stored_change_j"),
                  ("reported", "Reported outside the balance", None))


def energy_rows(audit: Mapping[str, Any]) -> list[tuple[str, str, Any, bool]]:
    """``(group, key, value, is_subtotal)`` rows; grouped when the audit names its terms."""
    terms = audit.get("terms")
    rows: list[tuple[str, str, Any, bool]] = []
    used = {"terms", "closure_error_pct"}
    if isinstance(terms, Mapping):
        for group, title, subtotal in _ENERGY_GROUPS:
            for term in terms.get(group) or []:
                key = f"{term}_j"
                if key in audit:
                    rows.append((title, key, audit[key], False))
                    used.add(key)
            if subtotal and subtotal in audit:
                rows.append((title, subtotal, audit[subtotal], True))
                used.add(subtotal)
            if group == "stored" and "residual_j" in audit:
                rows.append(("Balance", "residual_j", audit["residual_j"], True))
                used.add("residual_j")
    for key, value in audit.items():
        if key not in used:
            rows.append(("Other figures", key, value, False))
    return rows


def energy_section(summary: Mapping[str, Any]) -> str:
    """The page's energy-audit section: the closure error and the table of every term."""
    audit: Mapping[str, Any] = summary.get("energy_audit", {}) or {}
    out = ['<h2 id="energy">Energy audit</h2>']
    if not any(v is not None for v in audit.values()):
        out.append('<div class="empty">The run reported no energy audit (the plant records '
                   "carried no energy accumulators, or the audit was not decided).</div>")
        return "\n".join(out)
    closure = audit.get("closure_error_pct")
    gate = (summary.get("gates", {}) or {}).get("energy_audit", {}) or {}
    limit = (gate.get("thresholds") or {}).get("closure_max_pct")
    limit_text = f" (limit {format_value(limit)} %)" if limit is not None else ""
    out.append(f"<p>Closure error of the plant's energy balance: "
               f"<strong>{escape(format_value(closure))} %</strong>{escape(limit_text)}. "
               "Every power flow is integrated into its own accumulator inside the plant "
               "step; the residual is energy in minus energy out minus the change of stored "
               "energy.</p>")
    e_in = audit.get("energy_in_j")
    scale = abs(float(e_in)) if isinstance(e_in, int | float) and e_in else 0.0
    rows = ['<table id="energy-table"><thead><tr><th>group</th><th>term</th>'
            "<th>energy [J]</th><th>share of energy in</th></tr></thead><tbody>"]
    last_group = ""
    for group, key, value, subtotal in energy_rows(audit):
        share = (f"{100.0 * float(value) / scale:.3f} %"
                 if scale and isinstance(value, int | float) and not isinstance(value, bool)
                 and key.endswith("_j") else DASH)
        cls = ' class="subtotal"' if subtotal else ""
        shown_group = group if group != last_group else ""
        last_group = group
        rows.append(f"<tr{cls}><td>{escape(shown_group)}</td><td>{escape(key)}</td>"
                    f"<td class=\"num\">{escape(format_value(value))}</td>"
                    f"<td class=\"num\">{share}</td></tr>")
    rows.append("</tbody></table>")
    out.append("\n".join(rows))
    out.append("<p>Read: the residual must be a negligible fraction of the energy in; a "
               "large residual is a modelling bug, not a rounding footnote.</p>")
    return "\n".join(out)
