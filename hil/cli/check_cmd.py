"""``hil check RUN.mcap [--json]``: re-evaluate every gate of a finished run from its MCAP.

The run's records are streamed back (``hil.mcaplog.stream``) and fed, in
``seq`` order, to a fresh :class:`hil.gates.GateSet` built from the stored
``RunInfo``: the very code the bench ran live. The gate table is printed;
then the verdicts and figures are compared with the ``summary`` the bench
stored in the file, and the gate events it logged live (when the file holds
any) with those of the re-evaluation. Exit code: 0 PASS, 1 FAIL, 2
INCONCLUSIVE by the recomputed verdict; 3 when the file cannot be read, has
no run-end record (a killed run: recover it, then there is still no verdict
to give), or the re-evaluation differs from what the bench stored (each
difference printed).

A run that logged its plant state thinned (a scenario's ``[log] state_hz``)
cannot be re-evaluated: the gates need every period. ``hil check`` then says
so, reads the whole file (every frame is there: the frame counts must match
the run-end record) and prints the stored, live verdicts (exit code by them;
3 when the file holds no stored summary).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from hil.cli.main import EXIT_FAIL, EXIT_INCONCLUSIVE, EXIT_OK, EXIT_USAGE

EXIT_BY_VERDICT = {"PASS": EXIT_OK, "FAIL": EXIT_FAIL, "INCONCLUSIVE": EXIT_INCONCLUSIVE}


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "check", help="re-evaluate every gate of a finished run from its MCAP",
        description="Re-evaluate every gate from a run's MCAP file, print the gate table and "
                    "compare it with the summary the bench stored. Exit 0 PASS, 1 FAIL, "
                    "2 INCONCLUSIVE, 3 unreadable file or a mismatch with the stored summary.")
    p.add_argument("mcap", help="the run's MCAP file (run.mcap in the run's --out directory)")
    p.add_argument("--json", action="store_true",
                   help="print the recomputed summary (summary.json schema) as JSON, with "
                        "'stored_summary_matches' and 'differences'")
    p.set_defaults(func=run)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_fmt(v)}" for k, v in value.items()) + "}"
    return str(value)


def gate_table(summary: dict[str, Any]) -> list[str]:
    """The gate table as text lines: verdict, required flag and the scalar figures."""
    lines = [f"{'gate':<24} {'verdict':<14} {'req':<4} figures"]
    for name, g in summary["gates"].items():
        figs = [f"{k}={_fmt(v)}" for k, v in g["figures"].items()
                if not isinstance(v, list) and v is not None and k not in (
                    "violations", "excused_violations")]
        lines.append(f"{name:<24} {g['verdict']:<14} {'yes' if g['required'] else 'no':<4} "
                     + ", ".join(figs))
        if g.get("failure"):
            lines.append(f"{'':<24} failure: {_fmt(g['failure'])}")
    return lines


def _event_json(ev: Any) -> dict[str, Any]:
    """A :class:`hil.gates.GateEvent` as the MCAP's /gates/events stores it."""
    return {"seq": ev.seq, "sim_time_s": ev.sim_time_s, "gate": ev.gate,
            "verdict": str(ev.verdict), "detail": ev.detail}


def compare_events(stored: list[dict[str, Any]], fresh: list[dict[str, Any]]) -> list[str]:
    """Differences between the gate events logged live and those of the re-evaluation."""
    from hil.summary import event_differences

    a = json.loads(json.dumps(stored))
    b = json.loads(json.dumps(fresh))
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        if event_differences(x, y):
            return [f"gate event {i}: logged {x!r}, recomputed {y!r}"]
    if len(a) != len(b):
        return [f"gate events: {len(a)} logged, {len(b)} recomputed"]
    return []


def run(args: argparse.Namespace) -> int:
    from hil.gates import GateSet
    from hil.mcaplog.reader import require_end, stream_finished_run
    from hil.summary import build_summary, compare_summaries

    log = stream_finished_run(args.mcap)
    if log.info.state_every > 1:
        return _thinned(args, log)
    gs = GateSet(log.info)
    events: list[dict[str, Any]] = []
    for rec in log.all_records():  # streamed: one record at a time, bounded memory
        events += [_event_json(ev) for ev in gs.on_record(rec)]
    end = require_end(args.mcap, log.end)
    result = gs.finish(end)
    events += [_event_json(ev) for ev in gs.drain_events()]  # decided at the end (as live)
    stored = log.summary
    dut = (stored or {}).get("dut") or {}
    dut_command = dut.get("command") or log.metadata.get("controller", {}).get("command",
                                                                                "unknown")
    fresh = build_summary(log.info, end, result, dut_command=str(dut_command),
                          firmware_version=dut.get("firmware_version"),
                          mcap_path=str(args.mcap))
    differences = compare_summaries(stored, fresh) if stored is not None else []
    if log.gate_events:
        differences += compare_events(log.gate_events, events)
    if args.json:
        out = dict(fresh)
        out["stored_summary_matches"] = None if stored is None else not differences
        out["differences"] = differences
        print(json.dumps(out, indent=2, allow_nan=False))
    else:
        print(f"run {log.info.scenario} ({log.info.time_mode}), {fresh['sim_duration_s']:.2f} s "
              f"simulated, stop reason {end.stop_reason}: {fresh['verdict']}")
        for line in gate_table(fresh):
            print(line)
        if stored is None:
            print("no stored summary in the file: nothing to compare with")
        elif not differences:
            print("stored summary reproduced: identical verdicts and figures"
                  + (f", and the {len(events)} gate events logged live" if log.gate_events
                     else ""))
    if differences:
        print(f"error: the re-evaluation differs from the stored summary or events in "
              f"{len(differences)} place(s):", file=sys.stderr)
        for d in differences:
            print(f"  {d}", file=sys.stderr)
        return EXIT_USAGE
    return EXIT_BY_VERDICT[fresh["verdict"]]


def _thinned(args: argparse.Namespace, log: Any) -> int:
    """A run whose plant state was logged thinned: the live verdicts, the file checked."""
    from hil.mcaplog.reader import require_end
    from hil.records import FrameRecord

    frames = {"rx": 0, "tx": 0}
    periods = 0
    for rec in log.records():
        if isinstance(rec, FrameRecord):
            frames[rec.direction] += 1
        else:
            periods += 1
    end = require_end(args.mcap, log.end)
    stored = log.summary
    every = log.info.state_every
    note = (f"the plant state was logged every {every}th period ([log] state_hz): the gates "
            "need every period, so they are not re-evaluated from this file")
    problems = []
    if stored is None:
        problems.append("the file holds no stored summary: there is no verdict to give")
    if (frames["rx"], frames["tx"]) != (end.frames_rx, end.frames_tx):
        problems.append(f"frames in the file: {frames['rx']} received, {frames['tx']} sent; "
                        f"the run ended with {end.frames_rx} and {end.frames_tx}")
    if args.json:
        out = dict(stored or {})
        out["stored_summary_matches"] = None
        out["reevaluated"] = False
        out["note"] = note
        out["differences"] = problems
        print(json.dumps(out, indent=2, allow_nan=False))
    else:
        print(f"run {log.info.scenario} ({log.info.time_mode}), stop reason {end.stop_reason}: "
              f"{(stored or {}).get('verdict', 'no verdict')} (live)")
        print(f"note: {note}; {periods} plant records logged, every frame "
              f"({frames['rx']} received, {frames['tx']} sent)")
        if stored is not None:
            for line in gate_table(stored):
                print(line)
    if problems:
        for line in problems:
            print(f"error: {line}", file=sys.stderr)
        return EXIT_USAGE
    assert stored is not None
    return EXIT_BY_VERDICT.get(str(stored.get("verdict")), EXIT_USAGE)
