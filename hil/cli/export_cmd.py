"""``hil export RUN.mcap --format blf|asc|mf4|csv --out FILE``: a run's log for other tools.

BLF, ASC (Vector CANalyzer/CANoe, python-can) and MF4 (ASAM MDF 4 bus log with the DBC
attached: asammdf, MDF tools; needs ``pip install 'ebike-hil[mf4]'``; ``--decoded`` adds the
decoded signals as channels) hold every CAN frame
of the run, both directions, stamped with the MCAP's log time (the run's sim time); CSV holds
the decoded signals and the plant state, one value per row (``time_s,topic,name,value``).
See ``hil/export.py``. The output appears complete or not at all. Exit 0, or 3 when the
file cannot be read or the output not written.
"""

from __future__ import annotations

import argparse
from typing import Any

from hil.cli.main import EXIT_OK


def add_parser(subparsers: Any) -> None:
    from hil.export import FORMATS

    p = subparsers.add_parser("export", help="write a run's MCAP as BLF, ASC, MF4 or CSV",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mcap", help="the run's MCAP file")
    p.add_argument("--format", required=True, choices=FORMATS, dest="fmt")
    p.add_argument("--out", required=True, metavar="FILE", help="the file to write")
    p.add_argument("--decoded", action="store_true",
                   help="MF4: also write the decoded signals as channels (a group per "
                        "/frames/... topic)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.export import export

    n = export(args.mcap, args.fmt, args.out, decoded=args.decoded)
    what = "values" if args.fmt == "csv" else "frames"
    print(f"{args.out}: {n} {what} from {args.mcap}")
    return EXIT_OK
