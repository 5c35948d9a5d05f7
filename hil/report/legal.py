"""The "Legal" section of ``report.html``: one row per clause the run checked (legal.md),
and a plot per stop of pedalling (speed and motor torque against the distance from the
stop, the run-on limit marked).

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

import numpy as np

from hil.report.keyfigures import key_line, requirement
from hil.report.series import PlantSeries
from hil.report.svg import figure_to_inline_svg, new_figure
from hil.report.values import DASH

# gate -> (clause, the threshold keys shown, their unit)
CLAUSES: dict[str, tuple[str, tuple[str, ...], str]] = {
    "cutoff_tolerance": ("EN 15194 4.2.11; US, JP rules", ("tolerance_kmh",), "km/h"),
    "run_on": ("EN 15194 4.2.13.1 b, c", ("limit_m",), "m"),
    "pedal_only_assist": ("EN 15194 4.2.13.1 a; Reg. 168/2013", ("grace_s",), "s"),
    "activation": ("EN 15194 4.2.13.1 f", ("response_s",), "s"),
    "assist_ratio": ("JP Road Traffic Act reg. art. 1-3", ("margin",), "over the ceiling"),
    "fault_latch": ("EN 15194 4.2.1", ("response_s",), "s"),
}
MAX_STOP_PLOTS = 6
BEFORE_S = 0.5  # drawn before each stop
AFTER_M = 6.0  # drawn up to this far past the stop (or the run-on, if longer)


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
        cells = (escape(clause), escape(requirement(gate)), escape(_threshold(gate, entry)),
                 escape(figure), f'<span class="v {escape(verdict)}">{escape(verdict)}</span>')
        out.append(f'<tr data-clause="{escape(gate)}">'
                   + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    return out


def _distance_m(plant: PlantSeries, t0_s: float) -> np.ndarray:
    """Distance from the plant's position at ``t0_s`` (the period record at or before it)."""
    pos = plant.position_m
    i = int(np.searchsorted(plant.time_s, t0_s, side="right")) - 1
    return np.asarray(pos - pos[max(i, 0)], dtype=np.float64)


def stop_svg(plant: PlantSeries, stop: Mapping[str, Any], limit_m: float, no_load_nm: float,
             key: str) -> str | None:
    """Speed and motor torque against the distance from one stop of pedalling."""
    t0 = float(stop["stop_s"])
    run_on = stop.get("run_on_m")
    reach = max(AFTER_M, float(run_on) + 1.0 if run_on is not None else AFTER_M)
    d = _distance_m(plant, t0)
    keep = (plant.time_s >= t0 - BEFORE_S) & (d <= reach)
    if int(keep.sum()) < 2:
        return None
    fig = new_figure(10.0, 2.6)
    ax = fig.subplots()
    ax.plot(d[keep], plant.motor_torque_nm[keep], color="#1f4e79", linewidth=1.0,
            label="motor torque (plant)")
    ax.axhspan(-no_load_nm, no_load_nm, color="#b7e1b0", alpha=0.5, linewidth=0,
               label=f"no-load (|torque| < {no_load_nm:g} Nm)")
    ax.axvline(limit_m, color="#c00000", linewidth=1.2, label=f"run-on limit {limit_m:g} m")
    if run_on is not None:
        ax.axvline(float(run_on), color="#2e7d32", linestyle="--", linewidth=1.0,
                   label=f"no-load reached {float(run_on):.2f} m")
    ax.set_xlabel("distance from the stop of pedalling [m]")
    ax.set_ylabel("motor torque [Nm]")
    ax.grid(True, linewidth=0.3)
    speed = ax.twinx()
    speed.plot(d[keep], plant.speed_kmh[keep], color="#7f7f7f", linewidth=0.9,
               label="speed")
    speed.set_ylabel("speed [km/h]")
    ax.legend(loc="upper right", fontsize=7, ncols=2)
    return figure_to_inline_svg(fig, f"stop-{key}")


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
    run_on = gates.get("run_on") or {}
    stops: Sequence[Mapping[str, Any]] = (run_on.get("figures") or {}).get("stops") or []
    if plant is not None and len(plant) and stops:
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
    return "\n".join(out)
