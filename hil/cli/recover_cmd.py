"""``hil recover RUN.mcap [-o OUT.mcap] [--force]``: rewrite a truncated run log.

A run killed in the middle (SIGKILL, power loss) leaves an MCAP file without
its index and footer, which ``hil check``, ``hil report`` and Foxglove
refuse. This verb copies every complete chunk into a valid, indexed file
(default ``RUN.recovered.mcap`` next to the input), prints what it kept and,
when the result is a run log of this bench, what the run contains.
Exit code 0 when the output was written, 3 on bad input.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from hil.errors import ConfigError, McapError


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "recover", help="rewrite a truncated MCAP (killed run) into a valid file",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None)
    p.add_argument("mcap", type=Path, help="the truncated MCAP file (left untouched)")
    p.add_argument("-o", "--output", type=Path, default=None,
                   help="output file (default: <input stem>.recovered.mcap)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    p.set_defaults(func=run)


def default_output(src: Path) -> Path:
    return src.with_name(f"{src.stem}.recovered.mcap")


def run(args: argparse.Namespace) -> int:
    from hil.mcaplog.recover import recover_file
    from hil.mcaplog.stream import stream_run
    from hil.records import FrameRecord

    src: Path = args.mcap
    dst: Path = args.output if args.output is not None else default_output(src)
    if not src.is_file():
        raise ConfigError(f"{src}: no such file")
    if dst.exists() and not args.force:
        raise ConfigError(f"{dst} exists; pass --force to overwrite it or -o to choose another")
    stats = recover_file(src, dst)
    for line in stats.lines():
        print(line)
    # one streamed pass over what was recovered: bounded memory for a run of any length
    periods = 0
    counts = {"rx": 0, "tx": 0}
    last_t = 0.0
    try:
        log = stream_run(dst)
        for rec in log.records():
            if isinstance(rec, FrameRecord):
                counts[rec.direction] = counts.get(rec.direction, 0) + 1
            else:
                periods += 1
            last_t = max(last_t, rec.sim_time_s)
    except McapError as exc:
        print(f"note: the recovered file is not a complete run log of this bench: {exc}")
        return 0
    print(f"run: scenario {log.info.scenario!r}, {log.info.time_mode}, "
          f"{periods} plant periods, frames rx {counts.get('rx', 0)} "
          f"tx {counts.get('tx', 0)}, sim time up to {last_t:.3f} s, "
          f"run end: {'present' if log.end is not None else 'missing (run was cut short)'}")
    return 0
