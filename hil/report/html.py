"""``report.html``: one self-contained page for a controller's release review.

Order of the page: the verdict and what was tested; the gate table (verdict,
figures, thresholds in force, and for a FAIL the moment and the values that
broke it; with a baseline, the baseline's verdict and figures and a flag on
every gate whose verdict changed); the plots with their captions; the energy
audit; the bench figures; every metadata record and the text attachments of
the MCAP. Styles are inline, plots are inline SVG, fonts are the system's:
the page fetches nothing. Every value is HTML-escaped.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from html import escape
from typing import Any

from hil.jsonvalues import json_clean
from hil.report.compare import GateComparison, compare_gates
from hil.report.energy import energy_section
from hil.report.faults import fault_section
from hil.report.faultseries import FaultWindow
from hil.report.keyfigures import key_line, requirement
from hil.report.plots import Plot
from hil.report.values import DASH, format_mapping, format_value

logger = logging.getLogger(__name__)

MAX_ATTACHMENT_BYTES = 64 * 1024

_CSS = """
:root { --pass: #1e7b34; --fail: #b00020; --inc: #9a6700; --ne: #57606a; }
* { box-sizing: border-box; }
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif;
       font-size: 14px; line-height: 1.4; color: #1f2328; margin: 0 auto; max-width: 1400px;
       padding: 16px 20px 40px; background: #fff; }
h1 { font-size: 22px; margin: 0 0 4px; }
h2 { font-size: 17px; margin: 28px 0 8px; border-bottom: 1px solid #d0d7de; padding-bottom: 3px; }
table { border-collapse: collapse; width: 100%; margin: 6px 0; }
th, td { border: 1px solid #d0d7de; padding: 4px 6px; vertical-align: top; text-align: left; }
th { background: #f6f8fa; font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.banner { border-radius: 6px; padding: 10px 14px; color: #fff; font-size: 20px;
          font-weight: 700; margin: 10px 0 12px; }
.banner small { font-size: 13px; font-weight: 400; display: block; }
.v { font-weight: 700; padding: 1px 6px; border-radius: 4px; color: #fff; display: inline-block;
     line-height: 1.25; text-align: center; max-width: 100%; }
.PASS { background: var(--pass); } .FAIL { background: var(--fail); }
.INCONCLUSIVE { background: var(--inc); } .NOT_EXERCISED { background: var(--ne); }
dl.kv { margin: 0; display: grid; grid-template-columns: fit-content(55%) minmax(0, 1fr);
        gap: 0 10px; }
dl.kv dt { color: #57606a; overflow-wrap: anywhere; }
dl.kv dd { margin: 0; font-variant-numeric: tabular-nums; overflow-wrap: break-word;
           min-width: 0; }
dl.kv details summary { cursor: pointer; color: #0969da; }
dl.kv details ol { margin: 2px 0; padding-left: 18px; font-size: 12px; }
#gates { table-layout: fixed; }
#gates col.c-gate { width: 13%; } #gates col.c-key { width: 37%; }
#gates col.c-req { width: 6%; } #gates col.c-verdict { width: 10%; }
#gates col.c-fig { width: 20%; } #gates col.c-th { width: 14%; }
#gates.with-baseline col.c-key { width: 27%; } #gates.with-baseline col.c-fig { width: 14%; }
#gates.with-baseline col.c-th { width: 10%; }
#gates.with-baseline col.c-bv { width: 8%; } #gates.with-baseline col.c-bf { width: 14%; }
#gates.with-baseline col.c-gate { width: 11%; } #gates.with-baseline col.c-req { width: 6%; }
#gates.with-baseline col.c-verdict { width: 9%; }
#gates .key { font-weight: 600; margin-top: 0.2em; }
#gates code { overflow-wrap: anywhere; }
.failure { background: #ffebe9; border-left: 4px solid var(--fail); padding: 4px 6px;
           margin-top: 4px; }
tr.changed td { background: #fff8c5; }
tr.subtotal td { font-weight: 600; background: #f6f8fa; }
.flag { color: var(--fail); font-weight: 700; white-space: nowrap; }
.diff { font-weight: 700; }
figure { margin: 12px 0 22px; break-inside: avoid; page-break-inside: avoid; }
figure svg { display: block; width: 100%; height: auto; }
figcaption { font-size: 13px; color: #3d444d; margin-top: 4px; }
.empty { border: 1px dashed #d0d7de; padding: 14px; color: #57606a; }
pre { background: #f6f8fa; padding: 8px; white-space: pre-wrap; font-size: 12px; }
#why { margin: 0 0 10px; padding-left: 20px; } #why li { margin: 2px 0; }
footer { margin-top: 30px; color: #57606a; font-size: 12px; }
code { font-size: 12px; }
@media print {
  body { max-width: none; padding: 0; font-size: 11px; }
  h2 { break-after: avoid; page-break-after: avoid; }
  tr { break-inside: avoid; page-break-inside: avoid; }
  .banner, .v, tr.changed td, .failure { -webkit-print-color-adjust: exact;
    print-color-adjust: exact; }
}
"""


@dataclass(frozen=True, slots=True)
class BaselineView:
    """The run a report is compared against."""

    summary: Mapping[str, Any]
    metadata: Mapping[str, Mapping[str, str]]


def _meta(metadata: Mapping[str, Mapping[str, str]], record: str, *keys: str) -> str | None:
    rec = metadata.get(record, {})
    for key in keys:
        if rec.get(key):
            return str(rec[key])
    return None


def _verdict(v: str | None) -> str:
    name = v or "UNKNOWN"
    return f'<span class="v {escape(name)}">{escape(name.replace("_", " "))}</span>'


def _kv(pairs: Sequence[tuple[str, str]], highlight: frozenset[str] = frozenset()) -> str:
    if not pairs:
        return DASH
    rows = []
    for k, v in pairs:
        cls = ' class="diff"' if k in highlight else ""
        rows.append(f"<dt>{escape(k)}</dt><dd{cls}>{escape(v)}</dd>")
    return '<dl class="kv">' + "".join(rows) + "</dl>"


def _figures_html(values: Mapping[str, Any] | None, highlight: frozenset[str] = frozenset(),
                  fold_all: bool = False) -> str:
    """Figures as a key/value list; lists of records (with ``fold_all``: every list and
    dict) fold into a <details>, as they can be long."""
    if not values:
        return DASH
    rows = []
    for k, v in values.items():
        cls = ' class="diff"' if k in highlight else ""
        text = escape(format_value(v))
        records = isinstance(v, list | tuple) and all(isinstance(x, Mapping) for x in v)
        if v and isinstance(v, list | tuple) and (records or fold_all):
            items = "".join(f"<li>{escape(format_value(x))}</li>" for x in v)
            word = "entry" if len(v) == 1 else "entries"
            text = (f"<details><summary>{len(v)} {word}</summary><ol>{items}</ol></details>")
        elif v and isinstance(v, Mapping) and (fold_all or len(text) > 120):
            text = f"<details><summary>{len(v)} values</summary>{text}</details>"
        rows.append(f"<dt>{escape(str(k))}</dt><dd{cls}>{text}</dd>")
    return '<dl class="kv">' + "".join(rows) + "</dl>"


def _either(*values: str | None) -> str:
    return next((v for v in values if v), DASH)


def _header(summary: Mapping[str, Any], metadata: Mapping[str, Mapping[str, str]],
            baseline: BaselineView | None) -> str:
    verdict = str(summary.get("verdict", "UNKNOWN"))
    dut = summary.get("dut", {}) or {}
    firmware = dut.get("firmware_version")
    gates = summary.get("gates", {}) or {}
    counts: dict[str, int] = {}
    for g in gates.values():
        counts[g.get("verdict", "?")] = counts.get(g.get("verdict", "?"), 0) + 1
    count_text = ", ".join(f"{n} {k.replace('_', ' ')}" for k, n in sorted(counts.items()))
    scenario_hash = _meta(metadata, "scenario", "sha256", "file_sha256", "hash")
    scenario_file = _meta(metadata, "scenario", "path", "file", "source")
    dbc_version = _meta(metadata, "dbc", "version")
    dbc_hash = _meta(metadata, "dbc", "sha256", "hash", "file_sha256")
    time_scale = _meta(metadata, "time_mode", "time_scale", "scale")
    mode = str(summary.get("time_mode", DASH))
    if time_scale and mode == "SCALED":
        mode += f" x{time_scale}"
    rows: list[tuple[str, str]] = [
        ("controller command", str(dut.get("command", DASH))),
        ("firmware version", format_value(firmware)),
        ("scenario", str(summary.get("scenario", DASH))
         + (f" ({scenario_file})" if scenario_file else "")),
        ("scenario file sha256", _either(scenario_hash)),
        ("DBC version", _either(dbc_version)),
        ("DBC sha256", _either(dbc_hash)),
        ("time mode", mode),
        ("market profile", str(summary.get("profile") or "EU")),
        ("bench version", _either(_meta(metadata, "bench", "version", "bench_version"),
                                  str(summary.get("bench_version") or ""))),
        ("run date (UTC)", _either(_meta(metadata, "bench", "started_utc", "start_utc", "date",
                                         "started"),
                                   _meta(metadata, "host", "started_utc", "date"))),
        ("host", _either(_meta(metadata, "host", "hostname", "host", "node", "name"))),
        ("simulated time", f"{format_value(summary.get('sim_duration_s'))} s"),
        ("wall time", f"{format_value(summary.get('wall_duration_s'))} s"),
        ("stop reason", str(summary.get("stop_reason") or DASH)),
        ("MCAP", str(summary.get("mcap", DASH))),
    ]
    out = [
        f"<h1>Controller acceptance report: {escape(str(summary.get('scenario', '')))}</h1>",
        f'<div class="banner {escape(verdict)}" id="verdict">{escape(verdict)}'
        f"<small>{escape(str(dut.get('command', '')))} &middot; {len(gates)} gates: "
        f"{escape(count_text)}</small></div>",
        _why(gates),
        '<h2 id="tested">What was tested</h2>',
        _kv(rows),
    ]
    if baseline is not None:
        b = baseline.summary
        bdut = b.get("dut", {}) or {}
        out.append("<h2 id=\"baseline\">Baseline</h2>")
        out.append(_kv([
            ("baseline verdict", str(b.get("verdict", DASH))),
            ("baseline controller", str(bdut.get("command", DASH))),
            ("baseline firmware", format_value(bdut.get("firmware_version"))),
            ("baseline scenario", str(b.get("scenario", DASH))),
            ("baseline scenario sha256",
             _either(_meta(baseline.metadata, "scenario", "sha256", "file_sha256", "hash"))),
            ("baseline MCAP", str(b.get("mcap", DASH))),
        ]))
        if b.get("scenario") != summary.get("scenario"):
            out.append('<p class="flag">The baseline ran a different scenario: figures are '
                       "not comparable one to one.</p>")
    return "\n".join(out)


def _why(gates: Mapping[str, Mapping[str, Any]]) -> str:
    """The gates that decided a non-PASS verdict, each with the moment it broke."""
    items = []
    for name, g in gates.items():
        verdict = g.get("verdict")
        if verdict == "FAIL" or (g.get("required") and verdict in ("INCONCLUSIVE",
                                                                    "NOT_EXERCISED")):
            failure = g.get("failure")
            detail = ""
            if isinstance(failure, Mapping) and failure:
                rest = {k: v for k, v in failure.items() if k != "sim_time_s"}
                detail = (f" broke at t = {format_value(failure.get('sim_time_s'))} s: "
                          + ", ".join(f"{k} = {format_value(v)}" for k, v in rest.items()))
            items.append(f"<li>{_verdict(verdict)} <code>{escape(name)}</code>"
                         f"{escape(detail)}</li>")
    if not items:
        return ""
    return '<ul id="why">' + "".join(items) + "</ul>"


def _failure_html(failure: Any) -> str:
    if not failure:
        return ""
    if isinstance(failure, Mapping):
        body = _kv(format_mapping(failure))
    else:
        body = escape(format_value(failure))
    return f'<div class="failure"><strong>broke at:</strong> {body}</div>'


def _gate_table(summary: Mapping[str, Any], comparison: list[GateComparison] | None) -> str:
    gates: Mapping[str, Mapping[str, Any]] = summary.get("gates", {}) or {}
    head = ["gate", "requirement and key figure", "required", "verdict", "all figures",
            "thresholds in force"]
    cols = ["c-gate", "c-key", "c-req", "c-verdict", "c-fig", "c-th"]
    if comparison is not None:
        head += ["baseline verdict", "baseline figures"]
        cols += ["c-bv", "c-bf"]
    cls_table = ' class="with-baseline"' if comparison is not None else ""
    rows = [f'<table id="gates"{cls_table}><colgroup>'
            + "".join(f'<col class="{c}">' for c in cols) + "</colgroup><thead><tr>"
            + "".join(f"<th>{h}</th>" for h in head) + "</tr></thead><tbody>"]
    by_name = {c.name: c for c in comparison} if comparison is not None else {}
    names = list(gates)
    if comparison is not None:
        names += [c.name for c in comparison if c.name not in gates]
    for name in names:
        g = gates.get(name, {})
        figures = g.get("figures")
        cmp = by_name.get(name)
        changed = cmp is not None and cmp.verdict_changed
        cls = ' class="changed"' if changed else ""
        figures_json = escape(json.dumps(json_clean(figures or {}), sort_keys=True), quote=True)
        line = key_line(name, g)
        n_th = len(g.get("thresholds") or {})
        cells = [
            f"<td><code>{escape(name)}</code></td>",
            f"<td class=\"requirement\">{escape(requirement(name)) or DASH}"
            f"<div class=\"key\">{escape(line.text()) if line is not None else ''}</div>"
            f"{_failure_html(g.get('failure'))}</td>",
            f"<td>{'yes' if g.get('required') else 'no'}</td>",
            f"<td class=\"verdict\">{_verdict(g.get('verdict')) if g else DASH}</td>",
            f"<td class=\"figures\" data-figures=\"{figures_json}\"><details><summary>"
            f"{len(figures or {})} figures</summary>{_figures_html(figures)}</details></td>",
            f"<td class=\"thresholds\"><details><summary>{n_th} "
            f"{'threshold' if n_th == 1 else 'thresholds'}</summary>"
            f"{_kv(format_mapping(g.get('thresholds')))}</details></td>",
        ]
        if comparison is not None:
            if cmp is None or cmp.baseline_verdict is None:
                cells += ["<td>not in baseline</td>", f"<td>{DASH}</td>"]
            else:
                flag = (f'<div class="flag">changed: {escape(cmp.baseline_verdict)} &rarr; '
                        f"{escape(cmp.verdict or DASH)}"
                        f"{' (regression)' if cmp.regression else ''}</div>" if changed else "")
                cells += [f"<td class=\"baseline-verdict\">{_verdict(cmp.baseline_verdict)}"
                          f"{flag}</td>",
                          f"<td class=\"baseline-figures\">"
                          f"{_figures_html(cmp.baseline_figures, cmp.differing, True)}</td>"]
        rows.append(f"<tr data-gate=\"{escape(name)}\"{cls}>" + "".join(cells) + "</tr>")
    rows.append("</tbody></table>")
    return "\n".join(rows)


def _agreement(live_agrees: bool | None, state_every: int = 1) -> str:
    if state_every > 1:
        text = (f"The run logged its plant state every {state_every}th period (the "
                "scenario's [log] state_hz), so the gates cannot be re-evaluated from the "
                "file: the verdicts and figures are those the bench evaluated live from "
                "every period; the plots draw the periods logged. Every frame is logged.")
    elif live_agrees is None:
        text = ("The gates were evaluated from the MCAP's records; the file holds no live "
                "summary to compare with.")
    elif live_agrees:
        text = ("The gates were re-evaluated offline from the MCAP's records and agree with "
                "the live evaluation of the run: same verdicts, same figures.")
    else:
        return ('<p class="flag" id="live-agreement">The gates re-evaluated offline from the '
                "MCAP DIFFER from the live evaluation stored in it; this page shows the "
                "offline result. This is a bench defect: report it.</p>")
    return f'<p id="live-agreement">{text}</p>'


def _plots(plots: Sequence[Plot]) -> str:
    out = ['<h2 id="plots">Evidence</h2>']
    for p in plots:
        body = p.svg if p.svg is not None else f'<div class="empty">{escape(p.caption)}</div>'
        caption = "" if p.svg is None else f"<figcaption>{escape(p.caption)}</figcaption>"
        out.append(f'<figure id="plot-{escape(p.key)}"><h3>{escape(p.title)}</h3>{body}'
                   f"{caption}</figure>")
    return "\n".join(out)


def _bench(summary: Mapping[str, Any]) -> str:
    bench: Mapping[str, Any] = summary.get("bench", {}) or {}
    pairs = format_mapping({k: v for k, v in bench.items() if k != "lateness_us"})
    lat = bench.get("lateness_us") or {}
    pairs += [(f"lateness {k} [us]", format_value(v)) for k, v in lat.items()]
    return '<h2 id="bench">Bench</h2>' + _kv(pairs)


def _metadata(metadata: Mapping[str, Mapping[str, str]], attachments: Mapping[str, bytes]) -> str:
    out = ['<h2 id="metadata">Run metadata</h2>']
    for name, rec in metadata.items():
        out.append(f"<h3>{escape(name)}</h3>{_kv([(str(k), str(v)) for k, v in rec.items()])}")
    for name, data in attachments.items():
        if len(data) > MAX_ATTACHMENT_BYTES:
            out.append(f"<p>attachment <code>{escape(name)}</code>: {len(data)} bytes "
                       "(too large to inline; it is in the MCAP)</p>")
            continue
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            out.append(f"<p>attachment <code>{escape(name)}</code>: {len(data)} bytes "
                       "(binary)</p>")
            continue
        out.append(f"<details><summary>attachment <code>{escape(name)}</code> "
                   f"({len(data)} bytes)</summary><pre>{escape(text)}</pre></details>")
    return "\n".join(out)


def render_html(summary: Mapping[str, Any], metadata: Mapping[str, Mapping[str, str]],
                plots: Sequence[Plot], attachments: Mapping[str, bytes] | None = None,
                baseline: BaselineView | None = None, generated_utc: str = "",
                live_agrees: bool | None = None, state_every: int = 1,
                fault_windows: Sequence[FaultWindow] = (), legal: str = "") -> str:
    """The whole page as one string."""
    comparison = (compare_gates(summary, baseline.summary) if baseline is not None else None)
    title = f"{summary.get('verdict', '')} {summary.get('scenario', '')} - HIL acceptance report"
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{escape(title)}</title>",
        f"<style>{_CSS}</style></head><body>",
        _header(summary, metadata, baseline),
        '<h2 id="gate-table">Gates</h2>',
        "<p>Each gate checks one requirement of the controller (or of the bench itself); "
        "figures are the measured values, thresholds the limits in force for this run "
        "(defaults merged with the scenario's overrides).</p>",
        _gate_table(summary, comparison),
        _agreement(live_agrees, state_every),
        fault_section(summary.get("gates", {}) or {}, fault_windows),
        legal,
        _plots(plots),
        energy_section(summary),
        _bench(summary),
        _metadata(metadata, attachments or {}),
        f"<footer>Generated {escape(generated_utc)} from "
        f"<code>{escape(str(summary.get('mcap', '')))}</code> alone; regenerate with "
        f"<code>hil report {escape(str(summary.get('mcap', 'RUN.mcap')))} --out DIR</code>."
        "</footer>",
        "</body></html>",
    ]
    return "\n".join(parts) + "\n"
