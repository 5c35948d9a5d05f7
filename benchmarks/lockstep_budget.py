"""Where a LOCKSTEP period's wall time goes, from one real run: plant, codec, send, wait, gates.

Runs ``hil run`` in this process (the reference controller as its own process, as
always) over udp_multicast inside a private loopback-only network namespace (the
script re-runs itself under ``unshare``, as ``hil run --sealed`` does), with a
timer around each job of the bench's side of a period. Times are exclusive (a
job's time without the jobs it called), so the rows add up to the run's wall
time; "waiting for the controller" is the time the bench spent blocked in
``recv`` for the answer, i.e. the controller's half of the round trip plus the
kernel's delivery both ways.

    python benchmarks/lockstep_budget.py [--scenario reference_cycle] [--detail]

Prints one table (us per period and share of the wall time) and the run's
simulated-to-wall ratio. The timers cost about 1 us per call, which shows in
the "timers" row (measured here, not guessed). ``--detail`` splits "the pacer
loop and the rest" into the bench's own methods that make it up (rows starting
with "~"): 27 more timers, whose row grew from 34 to 175 us a period in the
runs of 2026-12-25 (the split shows proportions; the run itself is slower).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

GROUP = "239.74.163.11"
SEALED_ENV = "HIL_BUDGET_SEALED"


class Budget:
    """Nested exclusive timers."""

    def __init__(self) -> None:
        self.exclusive: dict[str, int] = defaultdict(int)
        self.calls: dict[str, int] = defaultdict(int)
        self._stack: list[list[int]] = []  # [start, child time]

    def wrap(self, owner: Any, attr: str, name: str) -> None:
        orig: Callable[..., Any] = getattr(owner, attr)
        budget = self

        def timed(*args: Any, **kwargs: Any) -> Any:
            frame = [time.perf_counter_ns(), 0]
            budget._stack.append(frame)
            try:
                return orig(*args, **kwargs)
            finally:
                elapsed = time.perf_counter_ns() - frame[0]
                budget._stack.pop()
                budget.exclusive[name] += elapsed - frame[1]
                budget.calls[name] += 1
                if budget._stack:
                    budget._stack[-1][1] += elapsed

        setattr(owner, attr, timed)


def timer_cost_ns() -> float:
    b = Budget()

    class Probe:
        def f(self) -> None:
            return None

    b.wrap(Probe, "f", "probe")
    p = Probe()
    n = 200_000
    t = time.perf_counter_ns()
    for _ in range(n):
        p.f()
    timed = time.perf_counter_ns() - t
    plain = _plain_call_ns(n)
    return (timed - plain) / n


def _plain_call_ns(n: int) -> int:
    class Probe:
        def f(self) -> None:
            return None

    p = Probe()
    t = time.perf_counter_ns()
    for _ in range(n):
        p.f()
    return time.perf_counter_ns() - t


def wrap_details(b: Budget) -> None:
    """Timers on the methods that make up "the pacer loop and the rest".

    Called after ``period_record`` is wrapped: the executive, imported here first,
    binds it by name.
    """
    import hil.pacers.lockstep as lockstep
    from hil.dutwatch import ControllerWatch
    from hil.executive import Executive
    from hil.frameport import FramePort
    from hil.housekeeping import Housekeeper
    from hil.plant_adapter import BenchStepper
    from hil.recorder import Recorder
    from hil.sparecpu import SpareCpu
    from hil.transmit import Transmitter
    from hil.transport import DropSampler

    methods: list[tuple[type, tuple[str, ...]]] = [
        (lockstep.LockstepPacer, ("_await_echo", "_await_echo_watched", "_wait",
                                  "_await_rest_of_answer")),
        (Executive, ("finish_period", "_emit_period", "housekeeping", "stop_on_fail",
                     "reference", "_on_rx")),
        (Transmitter, ("prepare", "send", "withheld")),
        (Recorder, ("catch_up", "later", "defer", "emit", "_hand_off", "frame")),
        (FramePort, ("poll", "drain", "clock_delivered")),
        (ControllerWatch, ("busy",)),
        (SpareCpu, ("probe",)),
        (DropSampler, ("sample",)),
        (Housekeeper, ("maybe_run",)),
        (BenchStepper, ("period",)),
    ]
    for owner, attrs in methods:
        for attr in attrs:
            b.wrap(owner, attr, f"~ {owner.__name__}.{attr}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="reference_cycle")
    ap.add_argument("--detail", action="store_true",
                    help="split the pacer loop's own time by the methods it calls")
    args = ap.parse_args()

    from hil import netns

    if not netns.is_sealed():
        if os.environ.get(SEALED_ENV):
            sys.exit("lockstep_budget: the private namespace was not set up")
        os.environ[SEALED_ENV] = "1"
        argv = netns.sealed_argv([sys.executable, *sys.argv])
        os.execvp(argv[0], argv)



    from can.interfaces.udp_multicast import UdpMulticastBus

    import hil.pacers.lockstep as lockstep
    from hil import recorder
    from hil.cli.main import main as hil_main
    from hil.codec import Codec
    from hil.dutwatch import ControllerWatch
    from hil.frameport import FramePort
    from hil.gates import GateSet
    from hil.mcaplog.sink import ProcessLogSink
    from hil.transport import UdpDropCounter
    from plant.realtime import PeriodStepper
    b = Budget()
    b.wrap(PeriodStepper, "period", "plant (one dispatch of 10 ticks)")
    b.wrap(Codec, "encode", "codec: encode")
    b.wrap(Codec, "decode", "codec: decode")
    b.wrap(UdpMulticastBus, "send", "send (python-can + sendto)")
    b.wrap(UdpMulticastBus, "recv", "waiting for the controller (recv)")
    b.wrap(FramePort, "transmit", "frame records, echo filter")
    b.wrap(FramePort, "record_sent", "frame records, echo filter")
    b.wrap(FramePort, "_handle", "frame records, echo filter")
    b.wrap(GateSet, "on_record", "gates")
    for attr in ("write_frame", "write_period", "write_log", "write_gate_event", "flush"):
        b.wrap(ProcessLogSink, attr, "log (hand-off to the MCAP writer)")
    b.wrap(recorder, "period_record", "period record")
    b.wrap(UdpDropCounter, "read", "drop counter (/proc/net/udp)")
    b.wrap(ControllerWatch, "sample", "controller watch (/proc/PID/task)")
    b.wrap(lockstep.LockstepPacer, "run", "pacer loop and the rest")
    if args.detail:
        wrap_details(b)

    cost_ns = timer_cost_ns()
    with tempfile.TemporaryDirectory() as tmp:
        argv = ["run", "--scenario", args.scenario, "--controller", "hil-controller",
                "--interface", "udp_multicast", "--channel", GROUP, "--time-mode", "lockstep",
                "--out", tmp, "--quiet", "--no-report"]
        sys.argv = ["hil", *argv]
        import json
        from pathlib import Path

        code = hil_main(argv)
        summary = json.loads((Path(tmp) / "summary.json").read_text())
    if code not in (0, 1, 2):
        sys.exit(f"hil run failed with exit code {code}")
    periods = round(summary["sim_duration_s"] / 0.010)
    wall_s = summary["wall_duration_s"]
    calls = sum(b.calls.values())
    b.exclusive["timers (measured cost x calls)"] = round(cost_ns * calls)
    total = sum(b.exclusive.values())
    print(f"LOCKSTEP {args.scenario}: {summary['sim_duration_s']:.0f} s simulated in "
          f"{wall_s:.2f} s wall = {summary['sim_duration_s'] / wall_s:.1f}x real time, "
          f"{periods} periods, {wall_s / periods * 1e6:.0f} us per period; verdict "
          f"{summary['verdict']}")
    print(f"{'job':<44} {'us/period':>10} {'share':>7} {'calls/period':>13}")
    for name, ns in sorted(b.exclusive.items(), key=lambda kv: -kv[1]):
        print(f"{name:<44} {ns / periods / 1e3:10.1f} {ns / total:7.1%} "
              f"{b.calls.get(name, 0) / periods:13.2f}")
    print(f"{'sum of the timed jobs':<44} {total / periods / 1e3:10.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
