"""``hil campaign FILE.toml --out DIR [--jobs N | --ray ADDRESS] [--baseline OLD_DIR]``: a
release's acceptance matrix in one command (:mod:`hil.campaign`): every run sealed
LOCKSTEP, N at once on this machine or as Ray tasks on a cluster, resumable (a run with a
finished summary.json is not run again), one report (campaign.html, junit.xml,
campaign.json), the gates worse than in the last accepted campaign marked. Exit 0 when
every run PASSes, 1 when one FAILs, 2 INCONCLUSIVE, 3 ERROR."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from hil.cli.main import EXIT_FAIL, EXIT_INCONCLUSIVE, EXIT_OK, EXIT_USAGE

EXIT_BY_VERDICT = {"PASS": EXIT_OK, "FAIL": EXIT_FAIL, "INCONCLUSIVE": EXIT_INCONCLUSIVE,
                   "ERROR": EXIT_USAGE}


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "campaign", help="run a campaign file's matrix of runs and write one report",
        description="Expand a campaign file (controllers x scenarios x matrix of overrides) "
                    "into sealed LOCKSTEP runs, run them N at once (resumable: finished runs "
                    "are kept), and write campaign.html, junit.xml and campaign.json.")
    p.add_argument("file", help="the campaign file (TOML; see hil/campaign/spec.py)")
    p.add_argument("--out", required=True, help="the campaign's folder (runs/ and the report)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="runs at once on this machine (default: the core count)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run the runs as Ray tasks: a cluster's address, 'auto' (the one "
                        "'ray start' made here) or 'local' (a new one on this machine); "
                        "needs pip install '.[ray]'")
    p.add_argument("--baseline", default=None, metavar="OLD_DIR",
                   help="the last accepted campaign's folder: every gate whose verdict or key "
                        "figure is worse than there is marked in the report and listed")
    p.add_argument("--list", action="store_true", help="print the run ids and stop")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.campaign import baseline, execute, report, spec
    from hil.errors import ConfigError

    if args.jobs < 1:
        raise ConfigError(f"--jobs must be at least 1, got {args.jobs}")
    campaign = spec.load(args.file)
    base = (Path(args.baseline), baseline.load(args.baseline)) if args.baseline else None
    runs = campaign.runs()
    if args.list:
        for r in runs:
            print(r.run_id)
        return EXIT_OK
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    where = f"Ray at {args.ray}" if args.ray else f"{args.jobs} at once"
    print(f"hil campaign: {campaign.name}: {len(runs)} runs, {where} -> {out}", flush=True)

    def write(line: str) -> None:
        print(line, flush=True)

    if args.ray:
        from hil.campaign import rayexec

        outcomes = rayexec.run_all(campaign, out, address=args.ray, write=write)
    else:
        outcomes = execute.run_all(campaign, out, jobs=args.jobs, write=write)
    doc = report.build(campaign, outcomes, out, baseline=base)
    if "baseline" in doc:
        b = doc["baseline"]
        print(f"baseline {b['dir']}: {len(b['worse'])} gates worse", flush=True)
        for w in b["worse"]:
            print(f"  worse ({w['why']}): {w['run']} {w['gate']}: was {w['was']}, "
                  f"now {w['now']}", flush=True)
    print(f"campaign: {doc['verdict']} {doc['counts']}; report {out / 'campaign.html'}",
          file=sys.stdout)
    return EXIT_BY_VERDICT[doc["verdict"]]
