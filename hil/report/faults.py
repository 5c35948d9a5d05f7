"""The "Fault reactions" section of ``report.html``: the fault gates' rows and a strip plot
per injection (faults.md "Where it shows").

The rows are ``fault_reaction``'s and ``fault_tolerance``'s ``figures["injections"]``
(the summary, so the table is the verdict's own figures); the strips are
:class:`~hil.report.faultseries.FaultWindow` s: the commanded IqRequest over the
AssistState as background, the injection shaded, the onset, the reaction and the first
valid frame marked, and for a signal kind the disturbed signal as sent.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from html import escape
from typing import Any

import numpy as np

from hil.report.faultseries import FaultWindow
from hil.report.plots import STATE_COLOURS
from hil.report.series import ASSIST_STATES, state_intervals
from hil.report.svg import figure_to_inline_svg, new_figure
from hil.report.values import DASH

FAULT_GATES = ("fault_reaction", "fault_tolerance")


def _ms(value: Any) -> str:
    return DASH if value is None else f"{float(value) * 1e3:.0f} ms"


def _rows(gates: Mapping[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    out = []
    for gate in FAULT_GATES:
        for row in ((gates.get(gate) or {}).get("figures") or {}).get("injections") or []:
            out.append((gate, row))
    return sorted(out, key=lambda gr: (gr[1].get("start_s") or 0.0, gr[0]))


def _owed(row: Mapping[str, Any]) -> str:
    owed = str(row.get("expected") or "")
    code = row.get("expected_code")
    return f"{owed} ({code})" if owed == "react" and code else owed


def _table(rows: Sequence[tuple[str, Mapping[str, Any]]]) -> str:
    head = ("injection", "owed", "onset", "reaction", "FaultCode seen", "recovery", "verdict",
            "why")
    out = ['<table class="faults"><thead><tr>'
           + "".join(f"<th>{h}</th>" for h in head) + "</tr></thead><tbody>"]
    for gate, r in rows:
        verdict = str(r.get("verdict") or "PENDING")
        code = r.get("code_seen")
        cells = (
            f'<a href="#fault-{escape(_key(r))}">{escape(str(r.get("injection", "")))}</a>',
            escape(_owed(r)),
            DASH if r.get("onset_s") is None else f"{float(r['onset_s']):.3f} s",
            _ms(r.get("reaction_s")),
            DASH if code is None else
            f"{r.get('code_seen_name') or code} after {_ms(r.get('code_s'))}",
            _ms(r.get("recovery_s")),
            f'<span class="v {escape(verdict)}">{escape(verdict)}</span>',
            escape(str(r.get("problem") or r.get("why") or "")),
        )
        out.append(f'<tr title="{gate}">' + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def _key(row: Mapping[str, Any]) -> str:
    start = float(row.get("start_s") or 0.0)
    target = str(row.get("target", "")).replace(".", "-")
    return f"{row.get('kind', '')}-{target}-{start * 1e3:.0f}"


def strip_svg(w: FaultWindow, row: Mapping[str, Any] | None, key: str) -> str:
    """One injection's strip plot as inline SVG."""
    signal = bool(w.signal_t_s)
    fig = new_figure(10.0, 3.0 if signal else 2.2)
    axes = fig.subplots(2 if signal else 1, 1, sharex=True, squeeze=False)[:, 0]
    ax = axes[0]
    t = np.asarray(w.command_t_s, dtype=np.float64)
    states = np.asarray(w.assist_state, dtype=np.int64)
    for start, stop, state in state_intervals(t, states, w.t1_s):
        ax.axvspan(start, stop, color=STATE_COLOURS.get(state, "#cccccc"), alpha=0.6,
                   linewidth=0)
    if t.size:
        iq = np.asarray(w.iq_request_a, dtype=np.float64)
        ax.step(t, iq, where="post", color="#1f4e79", linewidth=1.0, label="IqRequest")
        top = float(np.nanmax(np.abs(iq))) if np.isfinite(iq).any() else 0.0
        ax.set_ylim(min(0.0, float(np.nanmin(iq))) - 0.5, max(top * 1.15, 1.0))
    for a in axes:
        a.axvspan(w.start_s, w.end_s, color="#7f7f7f", alpha=0.25, linewidth=0,
                  label="injection")
        a.grid(True, linewidth=0.3)
    marks = (("onset_s", "onset", "#c00000", "-"),
             ("first_valid_s", "first valid frame", "#2e7d32", "--"))
    for field, label, colour, style in marks:
        if row is not None and row.get(field) is not None:
            ax.axvline(float(row[field]), color=colour, linestyle=style, linewidth=1.0,
                       label=label)
    ax.set_ylabel("IqRequest [A]")
    ax.legend(loc="upper right", fontsize=7, ncols=4)
    if signal:
        axes[1].step(w.signal_t_s, w.signal_value, where="post", color="#7030a0",
                     linewidth=1.0)
        axes[1].set_ylabel(str(w.injection.get("signal")), fontsize=8)
    axes[-1].set_xlabel("simulated time [s]")
    axes[-1].set_xlim(w.t0_s, w.t1_s)
    return figure_to_inline_svg(fig, f"fault-{key}")


def fault_section(gates: Mapping[str, Any], windows: Sequence[FaultWindow]) -> str:
    """The section's HTML ("" for a run without fault injections)."""
    rows = _rows(gates)
    if not rows and not windows:
        return ""
    by_key = {_key(r): r for _, r in rows}
    out = ['<h2 id="faults">Fault reactions</h2>',
           "<p>Each fault injection of the run, what the controller owed it (faults.md's "
           "default, or the scenario's <code>expect</code>) and what it did: the reaction "
           "timed from the onset (the first disturbed frame, or a dropped frame's timeout), "
           "the FaultCode its status frames carried, the recovery timed from the first "
           "valid frame after the injection. The rows are the "
           "<code>fault_reaction</code> and <code>fault_tolerance</code> gates' own.</p>",
           _table(rows)]
    state_names = ", ".join(f"{ASSIST_STATES[s]} {c}" for s, c in (
        (1, "green"), (4, "red"), (2, "orange"), (3, "yellow"), (0, "grey")))
    for w in windows:
        key = _key({"kind": w.injection.get("kind"), "start_s": w.start_s,
                    "target": (f"{w.injection['message']}.{w.injection['signal']}"
                               if w.injection.get("signal") else w.injection["message"])})
        row = by_key.get(key)
        title = str(w.injection.get("label", key))
        verdict = f" - {row.get('verdict')}" if row is not None else ""
        out.append(f'<figure id="fault-{escape(key)}"><h3>{escape(title)}{escape(verdict)}'
                   f"</h3>{strip_svg(w, row, key)}<figcaption>The commanded IqRequest; the "
                   f"background is the AssistState ({state_names}); grey: the injection."
                   "</figcaption></figure>")
    return "\n".join(out)
