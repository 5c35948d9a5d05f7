"""The campaign's one report from its runs' summaries: ``campaign.json``, ``junit.xml``
(one testsuite per run, one testcase ``gate.<name>`` per gate) and ``campaign.html`` (the
matrix of runs x gates coloured by verdict, each cell the gate's key figure and a link to
the run's report; per gate, the run that came closest to its threshold). With a baseline
(:mod:`hil.campaign.baseline`, ``--baseline OLD_DIR``) every gate worse than in the last
accepted campaign is marked in the matrix and listed."""

from __future__ import annotations

import html
import json
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hil.campaign import baseline as baseline_mod
from hil.campaign.execute import Outcome, finished
from hil.campaign.spec import Campaign, as_mapping
from hil.gates.registry import GATE_NAMES
from hil.report.keyfigures import key_line

COLOURS = {"PASS": "#1e7b34", "FAIL": "#b3261e", "INCONCLUSIVE": "#9a6700",
           "NOT_EXERCISED": "#59636e", "ERROR": "#6f42c1"}


def _row(o: Outcome, out: Path) -> dict[str, Any]:
    summary = finished(o.folder) or {}
    gates: dict[str, Any] = {}
    for name, entry in (summary.get("gates") or {}).items():
        key = key_line(name, entry) if entry.get("verdict") in ("PASS", "FAIL") else None
        gates[name] = {"verdict": entry.get("verdict"), "required": entry.get("required"),
                       "key": key.text() if key is not None else None,
                       "label": key.label if key is not None else None,
                       "margin": key.margin if key is not None else None}
    return {**as_mapping(o.run), "verdict": o.verdict, "folder": str(o.folder.relative_to(out)),
            "wall_s": o.wall_s, "attempts": o.attempts, "problem": o.problem, "gates": gates}


def build(c: Campaign, outcomes: Sequence[Outcome], out: Path,
          baseline: tuple[Path, dict[str, Any]] | None = None) -> dict[str, Any]:
    """Write the three files into ``out``; returns campaign.json's content. ``baseline``:
    the last accepted campaign's folder and its campaign.json."""
    rows = [_row(o, out) for o in outcomes]
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["verdict"]] = counts.get(r["verdict"], 0) + 1
    verdict = ("ERROR" if counts.get("ERROR") else "FAIL" if counts.get("FAIL")
               else "INCONCLUSIVE" if counts.get("INCONCLUSIVE") else "PASS")
    doc: dict[str, Any] = {"campaign": c.name, "file": str(c.path), "verdict": verdict,
                           "counts": counts, "runs": rows}
    if baseline is not None:
        doc["baseline"] = {"dir": str(baseline[0]), **baseline_mod.compare(doc, baseline[1])}
    (out / "campaign.json").write_text(json.dumps(doc, indent=1, allow_nan=False))
    _junit(doc, out / "junit.xml")
    (out / "campaign.html").write_text(_html(doc))
    return doc


def _gates(doc: dict[str, Any]) -> tuple[list[str], list[str]]:
    """The gates some run judged (the matrix's columns), and those no run exercised."""
    seen = {g for r in doc["runs"] for g in r["gates"]}
    judged = {g for r in doc["runs"] for g, e in r["gates"].items()
              if e["verdict"] != "NOT_EXERCISED"}
    return ([g for g in GATE_NAMES if g in judged],
            [g for g in GATE_NAMES if g in seen and g not in judged])


def _junit(doc: dict[str, Any], path: Path) -> None:
    suites = ET.Element("testsuites", name=doc["campaign"])
    for r in doc["runs"]:
        suite = ET.SubElement(suites, "testsuite", name=r["id"])
        failures = errors = skipped = 0
        if r["verdict"] == "ERROR":
            case = ET.SubElement(suite, "testcase", name="run", classname=r["id"])
            ET.SubElement(case, "error", message=r["problem"] or "the run crashed")
            errors += 1
        for name, g in r["gates"].items():
            case = ET.SubElement(suite, "testcase", name=f"gate.{name}", classname=r["id"])
            if g["verdict"] == "FAIL":
                ET.SubElement(case, "failure", message=g["key"] or "FAIL")
                failures += 1
            elif g["verdict"] == "INCONCLUSIVE":
                ET.SubElement(case, "error", message="INCONCLUSIVE (the bench, not the "
                              "controller: see the run's report)")
                errors += 1
            elif g["verdict"] == "NOT_EXERCISED":
                ET.SubElement(case, "skipped", message="not exercised by this scenario")
                skipped += 1
        suite.set("tests", str(len(suite)))
        suite.set("failures", str(failures))
        suite.set("errors", str(errors))
        suite.set("skipped", str(skipped))
    ET.ElementTree(suites).write(path, encoding="utf-8", xml_declaration=True)


def _badge(verdict: str | None, text: str = "") -> str:
    v = verdict or "-"
    colour = COLOURS.get(v, "#888")
    return (f'<span class="v" style="background:{colour}">{html.escape(v)}</span>'
            + (f'<br><small>{html.escape(text)}</small>' if text else ""))


def _html(doc: dict[str, Any]) -> str:
    gates, idle = _gates(doc)
    base = doc.get("baseline")
    worse = {(w["run"], w["gate"]): w for w in base["worse"]} if base else {}
    head = "".join(f"<th><code>{html.escape(g)}</code></th>" for g in gates)
    body = []
    for r in doc["runs"]:
        link = f'{html.escape(r["folder"])}/report.html'
        cells = []
        for g in gates:
            entry = r["gates"].get(g)
            if entry is None or entry["verdict"] == "NOT_EXERCISED":
                cells.append('<td class="ne">not exercised</td>' if entry else "<td></td>")
                continue
            w = worse.get((r["id"], g))
            mark = (f' class="worse" title="worse than the baseline: was {html.escape(w["was"])}"'
                    if w else "")
            was = f'<br><small>worse: was {html.escape(w["was"])}</small>' if w else ""
            cells.append(f'<td data-gate="{html.escape(g)}"{mark}><a href="{link}">'
                         f'{_badge(entry["verdict"], entry["key"] or "")}{was}</a></td>')
        problem = f"<br><small>{html.escape(r['problem'])}</small>" if r["problem"] else ""
        body.append(f'<tr data-run="{html.escape(r["id"])}"><th><a href="{link}">'
                    f'{html.escape(r["id"])}</a></th><td>{_badge(r["verdict"])}{problem}</td>'
                    + "".join(cells) + "</tr>")
    worst = []
    for g in gates:
        judged = [(r["gates"][g]["margin"], r) for r in doc["runs"]
                  if g in r["gates"] and r["gates"][g]["margin"] is not None]
        if not judged:
            continue
        _, r = min(judged, key=lambda x: x[0])
        worst.append(f'<tr><td><code>{html.escape(g)}</code></td><td>{html.escape(r["id"])}'
                     f'</td><td>{_badge(r["gates"][g]["verdict"], r["gates"][g]["key"])}</td>'
                     "</tr>")
    counts = ", ".join(f"{n} {v}" for v, n in sorted(doc["counts"].items()))
    against = _baseline_html(base) if base else ""
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Campaign {html.escape(doc['campaign'])}</title>
<style>body{{font-family:sans-serif;margin:1.5em}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:4px 6px;vertical-align:top;font-size:13px}}
.v{{color:#fff;padding:1px 5px;border-radius:3px;font-weight:bold;font-size:12px}}
a{{color:inherit;text-decoration:none}}.ne{{color:#888;font-size:11px}}
.worse{{outline:3px solid #b3261e;outline-offset:-3px}}</style></head><body>
<h1>Campaign {html.escape(doc['campaign'])}: {_badge(doc['verdict'])}</h1>
<p>{len(doc['runs'])} runs ({html.escape(counts)}) from <code>{html.escape(doc['file'])}</code>.
Each cell is a gate's verdict and its key figure against its threshold; a click opens the
run's own report. ERROR is a run that crashed twice: no verdict.</p>
<table id="matrix"><tr><th>run</th><th>verdict</th>{head}</tr>
{''.join(body)}</table>
<p>Not exercised by any run: {html.escape(', '.join(idle) or 'none')}.</p>
<h2>Closest to the threshold, per gate</h2>
<table id="worst"><tr><th>gate</th><th>run</th><th>figure</th></tr>{''.join(worst)}</table>
{against}</body></html>
"""


def _baseline_html(base: dict[str, Any]) -> str:
    rows = "".join(f'<tr><td>{html.escape(w["run"])}</td><td><code>{html.escape(w["gate"])}'
                   f'</code></td><td>{html.escape(w["why"])}</td><td>{html.escape(w["was"])}'
                   f'</td><td>{html.escape(w["now"])}</td></tr>' for w in base["worse"])
    extra = []
    if base["new_runs"]:
        extra.append(f"New runs (no baseline): {html.escape(', '.join(base['new_runs']))}.")
    if base["missing_runs"]:
        extra.append("In the baseline, not in this campaign: "
                     f"{html.escape(', '.join(base['missing_runs']))}.")
    table = (f'<table id="baseline"><tr><th>run</th><th>gate</th><th>worse by</th>'
             f'<th>baseline</th><th>now</th></tr>{rows}</table>' if rows
             else "<p>No gate is worse than in the baseline.</p>")
    return (f'<h2>Against the baseline <code>{html.escape(base["dir"])}</code>: '
            f'{len(base["worse"])} gates worse</h2>\n<p>A gate is worse when its verdict '
            "is, or its key figure has less margin to the threshold than in the last "
            f"accepted campaign. {' '.join(extra)}</p>{table}\n")
