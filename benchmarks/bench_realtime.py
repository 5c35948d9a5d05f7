"""REALTIME against the machine's own floor, and LOCKSTEP speed per scenario.

Prints, side by side, from one invocation:

1. the machine's floor: a bare Python loop pinned to one CPU reading
   ``time.monotonic_ns()`` for ``--floor-s`` seconds (gaps over 200 us and over
   1 ms, the longest, p99 of the gaps over 10 us);
2. the first-send probe: a udp_multicast ``send`` hot (back to back), after a
   5 ms sleep, and after a sleep plus 300 us and 2 ms of spinning (sealed
   namespace; what every period's first frame pays on this machine);
3. a REALTIME run of ``--realtime-s`` seconds (``soak_6pct`` cut to that length;
   the reference controller on its own 10 ms timer; MCAP logging on): frame
   lateness p50/p99/max against the DBC schedule, overruns (frames more than
   1 ms late), commands applied late, the plant-to-wall drift, the steal time of
   the VM from ``/proc/stat`` over the run, and the ratio of the bench's p99 to
   the floor's;
4. LOCKSTEP: simulated seconds per wall second for each ``--lockstep`` scenario.

Every run is a real ``hil run --sealed`` (bench and reference controller in a
private loopback-only network namespace over udp_multicast; nothing leaves the
machine).

    python benchmarks/bench_realtime.py [--realtime-s 600] [--floor-s 20]
        [--lockstep reference_cycle soak_6pct]

The figures are the machine's at the moment it ran; say which machine and when.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent

FIRST_SEND_PROBE = r"""
import time, can
bus = can.Bus(interface="udp_multicast", channel="239.74.163.12")
msg = can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False)
def probe(before, n=300):
    out = []
    for _ in range(n):
        before()
        t = time.perf_counter_ns(); bus.send(msg); out.append(time.perf_counter_ns() - t)
        while bus.recv(0) is not None:
            pass
    out.sort()
    return out[len(out) // 2] / 1e3, out[int(len(out) * 0.99)] / 1e3
def spin(ns):
    def f():
        time.sleep(0.005)
        end = time.perf_counter_ns() + ns
        while time.perf_counter_ns() < end:
            pass
    return f
for label, before in (("hot (back to back)", lambda: None),
                      ("after a 5 ms sleep", lambda: time.sleep(0.005)),
                      ("after a sleep + 300 us spin", spin(300_000)),
                      ("after a sleep + 2 ms spin", spin(2_000_000))):
    p50, p99 = probe(before)
    print(f"{label}\t{p50:.1f}\t{p99:.1f}")
bus.shutdown()
"""


def floor(seconds: float, cpu: int) -> dict[str, float]:
    """A bare loop reading the monotonic clock, pinned to ``cpu``: the gaps it sees."""
    os.sched_setaffinity(0, {cpu})
    gaps = []
    end = time.monotonic_ns() + round(seconds * 1e9)
    last = time.monotonic_ns()
    while last < end:
        now = time.monotonic_ns()
        if now - last > 10_000:
            gaps.append(now - last)
        last = now
    os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
    g = np.asarray(gaps, dtype=float) / 1e3
    return {"over_200us": int((g > 200).sum()), "over_1ms": int((g > 1000).sum()),
            "longest_us": float(g.max()) if len(g) else 0.0,
            "p99_us": float(np.percentile(g, 99)) if len(g) else 0.0}


def steal_ticks() -> int:
    with open("/proc/stat") as f:
        fields = f.readline().split()
    return int(fields[8])  # cpu user nice system idle iowait irq softirq steal ...


def hil_run(scenario: str, mode: str, out: Path, *, log: bool = True) -> dict:
    argv = [sys.executable, "-m", "hil.cli.main", "run", "--sealed", "--scenario", scenario,
            "--time-mode", mode, "--out", str(out), "--quiet", "--no-report"]
    if not log:
        argv.append("--no-log")
    proc = subprocess.run(argv, capture_output=True, text=True, stdin=subprocess.DEVNULL)
    if proc.returncode not in (0, 1, 2):
        sys.exit(f"hil run failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return json.loads((out / "summary.json").read_text())


def cut_scenario(name: str, seconds: float, tmp: Path) -> Path:
    text = (REPO / "scenarios" / f"{name}.toml").read_text()
    text, n = re.subn(r"(?m)^duration_s\s*=.*$", f"duration_s = {seconds:.1f}", text)
    if n != 1:
        sys.exit(f"cannot cut {name} to {seconds} s: no single duration_s line")
    text = re.sub(r'(?m)^name\s*=.*$', f'name = "{name}_{seconds:.0f}s"', text)
    path = tmp / f"{name}_{seconds:.0f}s.toml"
    path.write_text(text)
    return path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--realtime-s", type=float, default=600.0)
    ap.add_argument("--floor-s", type=float, default=20.0)
    ap.add_argument("--lockstep", nargs="*", default=["reference_cycle", "soak_6pct"])
    args = ap.parse_args()
    print(f"machine: {platform.node()} {platform.machine()} {os.cpu_count()} cores, "
          f"{platform.platform()}, Python {platform.python_version()}, "
          f"load {os.getloadavg()[0]:.2f}", flush=True)

    f = floor(args.floor_s, cpu=(os.cpu_count() or 1) - 1)
    print(f"\nfloor: bare loop pinned to one CPU for {args.floor_s:.0f} s: "
          f"{f['over_200us']} gaps over 200 us, {f['over_1ms']} over 1 ms, longest "
          f"{f['longest_us']:.0f} us; p99 of the gaps over 10 us {f['p99_us']:.1f} us",
          flush=True)

    probe = subprocess.run([str(REPO / "scripts" / "sealed"), sys.executable, "-c",
                            FIRST_SEND_PROBE], capture_output=True, text=True)
    print("\nfirst send (udp_multicast, sealed)     p50 us   p99 us")
    for line in probe.stdout.strip().splitlines():
        label, p50, p99 = line.split("\t")
        print(f"  {label:<36} {float(p50):7.1f} {float(p99):8.1f}")

    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        scenario = cut_scenario("soak_6pct", args.realtime_s, tmp)
        steal0, t0 = steal_ticks(), time.monotonic()
        s = hil_run(str(scenario), "realtime", tmp / "realtime")
        steal_s = (steal_ticks() - steal0) / os.sysconf("SC_CLK_TCK")
        wall = time.monotonic() - t0
        b = s["gates"]["bench_health"]["figures"]
        lat = b["lateness_us"]
        print(f"\nREALTIME {scenario.stem}, logging on ({s['sim_duration_s']:.0f} s simulated "
              f"in {s['wall_duration_s']:.0f} s): verdict {s['verdict']}")
        print(f"  frame lateness p50 {lat['p50']:.1f} us, p99 {lat['p99']:.1f} us, max "
              f"{lat['max']:.0f} us over {b['frames_paced']} frames; {b['overruns']} "
              f"overruns (frames > 1 ms late)")
        print(f"  commands applied late {b['commands_late']}; plant-to-wall drift p99 "
              f"{b['drift_us']['p99']:.0f} us, max {b['drift_us']['max']:.0f} us; "
              f"controller waited {b['controller_wait_ms']['total']:.0f} ms for a CPU")
        print(f"  ticks: p50 {b['tick_lateness_us']['p50']:.0f} us, p99 "
              f"{b['tick_lateness_us']['p99']:.0f} us after their interval ended (stepped in "
              f"batches)")
        print(f"  steal time over the run {steal_s:.2f} s of {wall:.0f} s; bench p99 / floor "
              f"p99 = {lat['p99'] / max(f['p99_us'], 1e-9):.1f}x")
        print("  controller gates: " + ", ".join(
            f"{k}={v['verdict']}" for k, v in s["gates"].items() if k != "bench_health"))

        if args.lockstep:
            print("\nLOCKSTEP                 sim s    wall s   sim/wall  verdict")
        for name in args.lockstep:
            s = hil_run(name, "lockstep", tmp / f"lockstep-{name}")
            print(f"  {name:<20} {s['sim_duration_s']:8.0f} {s['wall_duration_s']:9.1f} "
                  f"{s['sim_duration_s'] / s['wall_duration_s']:9.1f}x  {s['verdict']}",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
