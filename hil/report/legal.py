"""The "Legal" section of ``report.html``: one row per clause the run checked (legal.md),
and the plots of :mod:`hil.report.legalplots`: one per stop of pedalling (speed and motor
torque against the distance from the stop, the run-on limit marked), one per span the
rider held walk assist (speed against time, the walk limit and limit + margin marked) and,
in a JP run, the assist ratio per speed bin against the ceiling. A gate absent or not
exercised gets no plot.

The rows are the legal gates' own summary entries: the clause, the requirement in
words, the market profile's threshold, the key figure against it, the verdict. A gate
the run did not exercise is listed as such; a clause whose gate is not built yet is not
listed. The page says in one sentence that a bench run is evidence toward, not a
substitute for, the type test.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from html import escape
from typing import Any

from hil.report.keyfigures import key_line, requirement
from hil.report.legalplots import (
    holds,
    ratio_plot_data,
    ratio_svg,
    stop_svg,
    walk_plot_data,
    walk_svg,
)
from hil.report.series import PlantSeries
from hil.report.values import DASH

# gate -> (clause, the threshold keys shown, their unit)
CLAUSES: dict[str, tuple[str, tuple[str, ...], str]] = {
    "cutoff_tolerance": ("EN 15194 4.2.11; US, JP rules", ("tolerance_kmh",), "km/h"),
    "run_on": ("EN 15194 4.2.13.1 b, c", ("limit_m",), "m"),
    "brake_cutoff": ("EN 15194 4.2.13.1 c (brake cut-off switches)", ("response_s",), "s"),
    "pedal_only_assist": ("EN 15194 4.2.13.1 a; Reg. 168/2013", ("grace_s",), "s"),
    "activation": ("EN 15194 4.2.13.1 f", ("response_s",), "s"),
    "walk_assist": ("EN 15194 4.2.12", ("max_kmh",), "km/h"),
    "assist_ratio": ("JP Road Traffic Act reg. art. 1-3", ("margin",), "over the ceiling"),
    "fault_latch": ("EN 15194 4.2.1", ("response_s",), "s"),
}
MAX_STOP_PLOTS = 6
MAX_HOLD_PLOTS = 6


def _threshold(gate: str, entry: Mapping[str, Any]) -> str:
    _, keys, unit = CLAUSES[gate]
    th = {**(entry.get("thresholds") or {}), **(entry.get("figures") or {})}
    shown = [f"{float(th[k]):g} {unit}".strip() for k in keys
             if isinstance(th.get(k), int | float)]
    return ", ".join(shown) or DASH


def _rows(gates: Mapping[str, Any]) -> list[str]:
    out = []
    for gate, (clause, _, _) in CLAUSES.items():
        entry = gates.get(gate)
        if entry is None:
            continue
        verdict = str(entry.get("verdict", ""))
        line = key_line(gate, entry)
        figure = ("not exercised by this scenario" if verdict == "NOT_EXERCISED" else
                  line.text() if line is not None else DASH)
        cells = (escape(clause), escape(requirement(gate) or DASH), escape(_threshold(gate, entry)),
                 escape(figure), f'<span class="v {escape(verdict)}">{escape(verdict)}</span>')
        out.append(f'<tr data-clause="{escape(gate)}">'
                   + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    return out


def _stop_figures(run_on: Mapping[str, Any], plant: PlantSeries) -> list[str]:
    stops: Sequence[Mapping[str, Any]] = (run_on.get("figures") or {}).get("stops") or []
    if not stops:
        return []
    out = []
    limit = float((run_on.get("figures") or {}).get("limit_m") or 2.0)
    no_load = float((run_on.get("thresholds") or {}).get("no_load_nm") or 0.5)
    for i, stop in enumerate(stops[:MAX_STOP_PLOTS]):
        svg = stop_svg(plant, stop, limit, no_load, str(i))
        if svg is None:
            continue
        speed = stop.get("speed_kmh")
        title = (f"Stop of pedalling at {float(stop['stop_s']):.1f} s"
                 + (f", {float(speed):.1f} km/h" if speed is not None else "")
                 + f" - {stop.get('verdict') or 'PENDING'}")
        out.append(f'<figure id="stop-{i}"><h3>{escape(title)}</h3>{svg}<figcaption>The '
                   "plant's motor torque (blue) and speed (grey) against the distance "
                   "travelled since the rider stopped pedalling; the torque must be in "
                   "the green no-load band before the red run-on limit.</figcaption>"
                   "</figure>")
    if len(stops) > MAX_STOP_PLOTS:
        out.append(f"<p>{len(stops) - MAX_STOP_PLOTS} more stops are in the summary's "
                   "<code>run_on</code> figures.</p>")
    return out


def _float(values: Mapping[str, Any], key: str, default: float) -> float:
    v = values.get(key)
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else default


def _exercised(entry: Mapping[str, Any]) -> bool:
    """The gate is in the summary and was exercised (PASS, FAIL or INCONCLUSIVE)."""
    return bool(entry) and entry.get("verdict") != "NOT_EXERCISED"


def _ratio_figure(entry: Mapping[str, Any]) -> list[str]:
    th = entry.get("thresholds") or {}
    margin = _float(th, "margin", 0.05)
    data = ratio_plot_data(entry.get("figures") or {}, margin)
    if data is None:
        return []
    window = _float(th, "window_s", 0.5)
    title = f"Assist ratio against the JP ceiling - {entry.get('verdict') or 'PENDING'}"
    return [f'<figure id="assist-ratio"><h3>{escape(title)}</h3>'
            f"{ratio_svg(data, 'assist-ratio')}<figcaption>The largest assist ratio (the "
            f"motor's energy at the wheel over the rider's at the crank, per {window:g} s "
            "window) in each 1 km/h bin of the window's mean speed (blue), against the "
            "ceiling of legal.md (red) and the ceiling + margin the gate allows (dashed). "
            "A bar spans its bin; the gate judges each window at its own mean speed (the "
            "worst one is marked x).</figcaption></figure>"]


def _walk_figures(entry: Mapping[str, Any], plant: PlantSeries) -> list[str]:
    th = entry.get("thresholds") or {}
    max_kmh = _float(th, "max_kmh", 6.0)
    margin_kmh = _float(th, "margin_kmh", 0.2)
    spans = holds(entry.get("figures") or {})
    out = []
    for i, hold in enumerate(spans[:MAX_HOLD_PLOTS]):
        data = walk_plot_data(plant, hold, max_kmh, margin_kmh)
        if data is None:
            continue
        peak = hold.get("peak_driven_kmh")
        title = (f"Walk assist held {data.held_from_s:.1f}-{data.held_to_s:.1f} s"
                 + (f", peak speed under drive {float(peak):.2f} km/h"
                    if isinstance(peak, int | float) else "")
                 + (f" - {hold['verdict']}" if hold.get("verdict") else ""))
        out.append(f'<figure id="walk-{i}"><h3>{escape(title)}</h3>'
                   f"{walk_svg(data, f'walk-{i}')}<figcaption>The plant's speed (blue) and "
                   "motor torque (grey) against sim time while the rider holds walk assist "
                   "(shaded); the motor may not drive the bike past the dashed line "
                   f"({data.limit_kmh:g} km/h: the {max_kmh:g} km/h walk limit, red, + "
                   f"{margin_kmh:g} km/h). Coasting faster downhill with no torque is "
                   "allowed.</figcaption></figure>")
    if len(spans) > MAX_HOLD_PLOTS:
        out.append(f"<p>{len(spans) - MAX_HOLD_PLOTS} more holds are in the summary's "
                   "<code>walk_assist</code> figures.</p>")
    return out


def legal_section(summary: Mapping[str, Any], plant: PlantSeries | None = None) -> str:
    """The section's HTML ("" for a summary without legal gates)."""
    gates = summary.get("gates", {}) or {}
    rows = _rows(gates)
    if not rows:
        return ""
    judged = [g for g in CLAUSES if (gates.get(g) or {}).get("verdict") in ("PASS", "FAIL",
                                                                               "INCONCLUSIVE")]
    market = str(summary.get("profile") or "EU")
    passed = judged and all(gates[g]["verdict"] == "PASS" for g in judged)
    out = ['<h2 id="legal">Legal</h2>',
           f"<p>The EPAC rules (legal.md) for the market profile <b>{escape(market)}</b>: one "
           "row per clause, judged on the plant's true motor torque. "
           + (f"The controller met every clause this run checked for {escape(market)} "
              f"({', '.join(escape(g) for g in judged)}). " if passed else "")
           + "A bench run is evidence toward, not a substitute for, the type test.</p>",
           '<table class="legal"><thead><tr><th>clause</th><th>requirement</th>'
           "<th>threshold</th><th>figure</th><th>verdict</th></tr></thead><tbody>",
           *rows, "</tbody></table>"]
    walk: Mapping[str, Any] = gates.get("walk_assist") or {}
    ratio: Mapping[str, Any] = gates.get("assist_ratio") or {}
    if plant is not None and len(plant):
        out += _stop_figures(gates.get("run_on") or {}, plant)
        if _exercised(walk):
            out += _walk_figures(walk, plant)
    if _exercised(ratio):
        out += _ratio_figure(ratio)
    return "\n".join(out)
