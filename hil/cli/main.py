"""``hil`` entry point: dispatches to one module per verb.

Each verb module in :data:`VERBS` defines ``add_parser(subparsers)`` and
``run(args) -> int``. Verb modules are imported lazily, only for the verb
that runs (so ``hil dbc`` never pays for importing JAX). ``main`` returns the
exit code: 0 PASS/success, 1 FAIL, 2 INCONCLUSIVE, 3 usage or configuration
error; errors are printed as ``error: ...`` (the traceback only with ``--debug``).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Sequence

from hil import __version__
from hil.errors import ConfigError, HilError
from hil.leancan import skip_mf4

EXIT_OK = 0
EXIT_FAIL = 1
EXIT_INCONCLUSIVE = 2
EXIT_USAGE = 3
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE

# verb name -> module (under hil.cli) and one-line help
VERBS: dict[str, tuple[str, str]] = {
    "dbc": ("hil.cli.dbc_cmd", "show the CAN database and its bus load"),
    "run": ("hil.cli.run_cmd", "run a scenario in closed loop with a controller"),
    "check": ("hil.cli.check_cmd", "re-evaluate every gate of a finished run from its MCAP"),
    "report": ("hil.cli.report_cmd", "write report.html, junit.xml and summary.json from an MCAP"),
    "recover": ("hil.cli.recover_cmd", "rewrite a truncated MCAP (killed run) into a valid file"),
    "export": ("hil.cli.export_cmd", "write a run's MCAP as BLF, ASC, MF4 or CSV"),
    "replay": ("hil.cli.replay_cmd", "serve a finished run's MCAP to Foxglove as if live"),
    "campaign": ("hil.cli.campaign_cmd", "run a campaign file's matrix of runs, one report"),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"error: {message}\n")


def wanted_verb(argv: Sequence[str]) -> str | None:
    """The verb ``argv`` asks for (the first word that is one), or None."""
    return next((a for a in argv if a in VERBS), None)


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = _Parser(prog="hil", description="HIL bench for e-bike motor controllers")
    parser.add_argument("--version", action="version", version=f"hil {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logs")
    parser.add_argument("-v", "--verbose", action="store_true", help="info-level logging")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", parser_class=_Parser)
    wanted = wanted_verb(argv)
    for name, (module_name, help_text) in VERBS.items():
        if wanted is None or name == wanted:
            module = importlib.import_module(module_name)
            module.add_parser(sub)
        else:
            sub.add_parser(name, help=help_text)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    if wanted_verb(args_list) == "run":
        skip_mf4()  # a bench run writes no MF4: half a second less to start (hil/leancan.py)
    parser = build_parser(args_list)
    args = parser.parse_args(args_list)
    level = logging.DEBUG if args.debug else logging.INFO if args.verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if args.verb is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        code: int = args.func(args)
        return code
    except ConfigError as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except HilError as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # whoever read our output has gone (`hil dbc | head`): say nothing more to it, and
        # exit as a program killed by SIGPIPE would (the shell's convention)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE


if __name__ == "__main__":
    sys.exit(main())
