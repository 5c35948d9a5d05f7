"""``hil-controller``: the reference motor controller as a separate program.

It uses only the DBC and a python-can bus taken from the environment, the way
the bench starts every controller: ``can.Bus()`` reads ``CAN_INTERFACE``,
``CAN_CHANNEL`` and ``CAN_CONFIG`` (JSON), then python-can's config files.
The bus is opened by :func:`hil.bus.open_bus` without flags, i.e. exactly as
``can.Bus()`` would open it, plus the bench's set-up checks (SocketCAN present,
device up, ``udp_multicast`` only inside a sealed namespace). It never imports
``plant`` or JAX, so it starts in well under a second.

    CAN_INTERFACE=virtual CAN_CHANNEL=0 hil-controller --fault late-cutoff --fault bad-crc=20

Exit codes: 0 after RunState STOPPED or SIGTERM/SIGINT; 1 when the bus fails
while running; 2 for a bad command line (argparse); 3 when the DBC or the bus
cannot be opened.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from types import FrameType

from hil import __version__
from hil.controller.faults import FAULTS, ControllerOptions, FaultSpec, parse_fault
from hil.errors import ConfigError, HilError
from hil.leancan import skip_mf4

logger = logging.getLogger("hil.controller")

EXIT_OK = 0
EXIT_RUNTIME = 1
EXIT_CONFIG = 3


def _fault_arg(text: str) -> FaultSpec:
    try:
        return parse_fault(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def build_parser() -> argparse.ArgumentParser:
    rows = []
    for kind in FAULTS:
        usage = kind.name
        if kind.takes_value:
            usage += "=VALUE" if kind.value_required else "[=VALUE]"
        default = f" (default {kind.default:g})" if kind.default is not None else ""
        rows.append(f"  {usage:<26} {kind.help}{default}")
    parser = argparse.ArgumentParser(
        prog="hil-controller",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Reference e-bike motor controller on a python-can bus taken from "
                    "CAN_INTERFACE / CAN_CHANNEL / CAN_CONFIG.",
        epilog="fault variants (--fault, repeatable):\n" + "\n".join(rows))
    parser.add_argument("--fault", metavar="NAME[=VALUE]", type=_fault_arg, action="append",
                        default=[], help="run a fault variant (repeatable; see below)")
    parser.add_argument("--dbc", metavar="PATH", default=None,
                        help="CAN database (default: the bench's dbc/ebike.dbc, or the "
                             "binding's)")
    parser.add_argument("--binding", metavar="FILE", default=None,
                        help="ICD binding (docs/binding.md): the DBC it names, the frames the "
                             "controller reads and sends, where the law's inputs are "
                             "(default: the bench's own ICD)")
    parser.add_argument("--log-level", default="WARNING",
                        choices=["DEBUG", "INFO", "WARNING", "ERROR"],
                        help="log level on stderr (default WARNING)")
    parser.add_argument("--version", action="version", version=f"hil-controller {__version__}")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    skip_mf4()  # a controller writes no MF4: half a second less to start (hil/leancan.py)
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    stop = threading.Event()

    def _on_signal(signum: int, _frame: FrameType | None) -> None:
        logger.info("signal %d: stopping", signum)
        stop.set()

    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    try:
        from hil.binding import load as load_binding
        from hil.bus import open_bus
        from hil.codec import Codec
        from hil.controller.runtime import run_controller

        options = ControllerOptions.from_faults(args.fault)
        binding = load_binding(args.binding) if args.binding is not None else None
        if binding is not None and args.dbc is not None and \
                Path(args.dbc).resolve() != binding.dbc_path:
            raise ConfigError(f"--dbc {args.dbc} is not the binding's DBC ({binding.dbc_path})")
        codec = Codec.load(args.dbc) if binding is None else Codec.load(binding.dbc_path,
                                                                       binding.protections)
        bus = open_bus()  # no flags: CAN_INTERFACE/CAN_CHANNEL/CAN_CONFIG, then config files
    except ConfigError as exc:
        logger.error("%s", exc)
        return EXIT_CONFIG
    logger.info("firmware 0x%04X, faults: %s, bus: %s", options.firmware_version,
                ", ".join(str(f) for f in options.faults) or "none", bus.channel_info)
    try:
        with bus:
            summary = run_controller(bus, options, stop, codec=codec, binding=binding)
    except HilError as exc:
        logger.error("%s", exc)
        return EXIT_RUNTIME
    logger.info("exit after %s", summary.stop_reason)
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
