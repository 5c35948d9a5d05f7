"""``hil run``: run a scenario in closed loop with a controller under test.

Exit code: 0 PASS, 1 FAIL, 2 INCONCLUSIVE, 3 usage or configuration error.

``--sealed`` re-runs this very command inside a private network namespace with
loopback only (``unshare -n``) on python-can's ``udp_multicast``, so a machine
without SocketCAN needs no set-up and no frame can leave it.

``--live [HOST:]PORT`` serves the run to Foxglove while it goes on (a Foxglove
WebSocket server with the MCAP's channels, on 127.0.0.1 unless a host is
given; port 0 picks a free one). Open Foxglove, "Open connection", Foxglove
WebSocket, ws://127.0.0.1:PORT, and import docs/foxglove/bench-layout.json.
The server runs in the log writer's process, off the tick path; a viewer that
cannot keep up loses messages, never ticks. A sealed run serves it from the
host's network namespace, so a viewer on this machine can connect.
"""

from __future__ import annotations

import argparse
import os
import sys
from datetime import datetime
from pathlib import Path
from typing import Any

from hil.cli.main import EXIT_FAIL, EXIT_INCONCLUSIVE, EXIT_OK
from hil.icdmap import PROFILES

VERDICT_EXIT = {"PASS": EXIT_OK, "FAIL": EXIT_FAIL, "INCONCLUSIVE": EXIT_INCONCLUSIVE}
SEALED_ENV = "HIL_SEALED_CHILD"


def add_parser(sub: argparse._SubParsersAction) -> None:
    from hil.bus import add_bus_arguments
    from hil.inject.spec import KINDS

    p = sub.add_parser("run", help="run a scenario in closed loop with a controller",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", "-s", required=True,
                   help="a shipped scenario name (reference_cycle, soak_6pct, ...) or a .toml file")
    p.add_argument("--controller", default="hil-controller",
                   help="command that starts the controller under test (it gets CAN_INTERFACE/"
                        "CAN_CHANNEL/CAN_CONFIG), or 'external' for one already on the bus "
                        "(default: %(default)s, the reference controller)")
    add_bus_arguments(p)
    p.add_argument("--sealed", action="store_true",
                   help="run bench and controller in a private loopback-only network namespace "
                        "over udp_multicast (no --interface/--channel needed)")
    p.add_argument("--time-mode", default=None,
                   help="realtime | scaled:N | lockstep (default: the scenario's)")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder for the MCAP, summary.json and reports "
                        "(default: runs/<scenario>-<time>)")
    p.add_argument("--binding", default=None, metavar="FILE",
                   help="ICD binding of the controller's DBC (docs/binding.md; default: the "
                        "bench's own, dbc/ebike.binding.toml); check it with hil dbc --binding")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="disturb a bench frame (repeatable; faults.md, docs/faults.md): "
                        "MESSAGE[.SIGNAL]:KIND[=VALUE][,PARAM=VALUE...]@STARTs|STARTm|"
                        "OUTPUT>VALUE+DURATIONs, e.g. BENCH_Wheel:crc@12s+0.3s, "
                        "BENCH_Wheel:drop@speed_kmh>24+0.2s or "
                        "BENCH_Battery.PackTemp:signal_offset=5@0s+60s or (foreign traffic on "
                        "the bus) BUS:flood=4000@10s+30s; kinds: "
                        + ", ".join(KINDS))
    p.add_argument("--profile", default=None, choices=PROFILES,
                   help="the market profile (legal.md) instead of the scenario's: its cutoff "
                        "speed and legal thresholds, sent in BENCH_HMI.Profile")
    p.add_argument("--stop-on-fail", action="store_true", help="end the run at the first FAIL")
    p.add_argument("--quiet", "-q", action="store_true", help="plain progress lines only")
    p.add_argument("--no-log", action="store_true", help="do not write an MCAP (benchmarks)")
    p.add_argument("--no-report", action="store_true", help="skip report.html and junit.xml")
    p.add_argument("--live", default=None, metavar="[HOST:]PORT",
                   help="serve the run live to Foxglove on ws://HOST:PORT (HOST 127.0.0.1 "
                        "unless given; port 0: any free port, printed); layout: "
                        "docs/foxglove/bench-layout.json")
    p.add_argument("--start-timeout", type=float, default=60.0, metavar="SECONDS",
                   help="how long to wait for the controller's first MCU_Command (%(default)s)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from hil import netns
    from hil.bench import BenchOptions, parse_time_mode, run_bench
    from hil.binding import load as load_binding
    from hil.bus import bus_env, open_bus, resolve_bus_config
    from hil.errors import ConfigError
    from hil.gates import default_thresholds
    from hil.inject.spec import parse as parse_fault
    from hil.live.address import parse_address
    from hil.progress import ConsoleProgress
    from hil.scenario import load

    live = parse_address(args.live) if args.live is not None else None
    if live is not None and args.no_log:
        raise ConfigError("--live serves the run's log: it cannot go with --no-log")
    binding = load_binding(args.binding) if args.binding is not None else None
    scenario = load(args.scenario, known_gates=default_thresholds(),
                    droppable=tuple(m.name for m in binding.icd.sensors) if binding else None)
    if args.fault:
        extra = tuple(parse_fault(s) for s in args.fault)
        for inj in extra:
            if inj.at_s is not None and inj.at_s >= scenario.duration_s:
                raise ConfigError(f"{inj.where}: starts at {inj.at_s:g} s, after the end of "
                                  f"the run ({scenario.duration_s:g} s)")
        scenario = dataclasses.replace(scenario, faults=scenario.faults + extra)
    if args.profile is not None:
        scenario = dataclasses.replace(scenario, profile=args.profile,
                                       hmi=dataclasses.replace(scenario.hmi,
                                                               profile=args.profile))
    mode, scale = parse_time_mode(args.time_mode or scenario.time_mode +
                                  (f":{scenario.time_scale}" if scenario.time_mode == "scaled"
                                   else ""))
    if binding is not None:
        binding.check_time_mode(mode)
    if args.sealed:
        if args.interface not in (None, "udp_multicast") or args.channel not in (
                None, netns.SEALED_GROUP_IPV4):
            raise ConfigError("--sealed chooses its own bus (udp_multicast on "
                              f"{netns.SEALED_GROUP_IPV4}); drop --interface/--channel")
        if not netns.is_sealed():
            if os.environ.get(SEALED_ENV):
                raise ConfigError("--sealed: the private namespace was not set up "
                                  "(unshare/ip failed)")
            os.environ[SEALED_ENV] = "1"
            if live is not None:
                netns.keep_host_netns()
            argv = netns.sealed_argv([sys.executable, "-m", "hil.cli.main", *sys.argv[1:]])
            sys.stdout.flush()
            sys.stderr.flush()
            os.execvp(argv[0], argv)
        args.interface, args.channel = "udp_multicast", netns.SEALED_GROUP_IPV4

    out_dir = args.out or Path("runs") / f"{scenario.name}-{datetime.now():%Y%m%d-%H%M%S}"
    bus_config = resolve_bus_config(args.interface, args.channel, **args.bus_config)
    env = bus_env(None, None, bus_config)
    bus = open_bus(args.interface, args.channel, **args.bus_config)
    try:
        interface = str(bus.channel_info)
        progress = ConsoleProgress(sys.stderr, tty=sys.stderr.isatty(), quiet=args.quiet)
        opts = BenchOptions(
            scenario=scenario, controller=args.controller, bus=bus, bus_env=env,
            bus_description=interface, time_mode=mode, time_scale=scale, out_dir=out_dir,
            log_enabled=not args.no_log, stop_on_fail=args.stop_on_fail,
            start_timeout_s=args.start_timeout, reports=not args.no_report, progress=progress,
            binding=binding, live=live, on_live_url=_print_live_url)
        print(f"hil run: {scenario.name} ({scenario.duration_s:.0f} s, {mode}"
              f"{f' x{scale}' if mode == 'SCALED' else ''}) controller: {args.controller} "
              f"bus: {env.get('CAN_INTERFACE')}:{env.get('CAN_CHANNEL')} -> {out_dir}",
              file=sys.stderr)
        try:
            result = run_bench(opts)
        finally:
            progress.close()
    finally:
        bus.shutdown()
    _print_result(result.summary, result.summary_path)
    return VERDICT_EXIT.get(result.verdict, EXIT_INCONCLUSIVE)


def _print_live_url(url: str) -> None:
    print(f"live: {url} (Foxglove: Open connection, Foxglove WebSocket; layout "
          "docs/foxglove/bench-layout.json)", file=sys.stderr, flush=True)


def _print_result(summary: dict[str, Any], summary_path: Path) -> None:
    print(f"verdict: {summary['verdict']}  (sim {summary['sim_duration_s']:.1f} s in "
          f"{summary['wall_duration_s']:.1f} s wall)")
    for name, gate in summary["gates"].items():
        req = "required" if gate["required"] else "        "
        figs = ", ".join(f"{k}={_fmt(v)}" for k, v in list(gate["figures"].items())[:4])
        print(f"  {gate['verdict']:<13} {req} {name:<24} {figs}")
    print(f"summary: {summary_path}")
    if summary.get("mcap"):
        print(f"mcap:    {summary['mcap']}")


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list | dict):
        return "[...]"
    return str(v)
