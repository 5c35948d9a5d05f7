"""Campaign throughput on this machine: runs per hour with ``--jobs 1``, ``--jobs 2`` and the
Ray executor on a local cluster (two workers), the same runs each time.

    scripts/sealed .venv/bin/python benchmarks/campaign_throughput.py [--runs 6]

Run it sealed (the Ray cluster then binds to loopback alone). The runs are the 12 s
``tests/files/short_activation.toml`` at different ambient temperatures; each executor
starts from an empty folder. The baseline is ``--jobs 1`` measured in the same run; the
floor is one run alone (its wall time is what a run costs: start-up, compile, 12 s of
LOCKSTEP). Prints the machine's load before and after (a shared machine is noisy).
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

from hil.campaign import execute, rayexec, spec

REPO = Path(__file__).resolve().parent.parent
SHORT = REPO / "tests" / "files" / "short_activation.toml"


def campaign(folder: Path, runs: int) -> spec.Campaign:
    temps = ", ".join(f"{10.0 + 2.0 * i:g}" for i in range(runs))
    path = folder / "bench.toml"
    path.write_text(f'name = "bench"\nscenarios = ["{SHORT}"]\n[controllers]\n'
                    f'reference = "hil-controller"\n[matrix]\nambient_c = [{temps}]\n')
    return spec.load(path)


def timed(label: str, fn: object, runs: int) -> float:
    start = time.monotonic()
    outcomes = fn()  # type: ignore[operator]
    wall = time.monotonic() - start
    verdicts = {o.verdict for o in outcomes}
    print(f"{label:<22} {runs} runs in {wall:7.1f} s: {3600.0 * runs / wall:6.1f} runs/h "
          f"(verdicts {sorted(verdicts)})", flush=True)
    return wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=6)
    args = ap.parse_args()
    print(f"load before: {os.getloadavg()}, cores {os.cpu_count()}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        one = campaign(root, 1)
        floor = timed("one run alone", lambda: execute.run_all(one, root / "one", jobs=1,
                                                                write=lambda _: None), 1)
        c = campaign(root, args.runs)
        results = {}
        for jobs in (1, 2):
            out = root / f"jobs{jobs}"
            results[f"--jobs {jobs}"] = timed(
                f"--jobs {jobs}", lambda o=out, j=jobs: execute.run_all(
                    c, o, jobs=j, write=lambda _: None), args.runs)
        import ray

        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
                 _node_ip_address="127.0.0.1")
        try:
            results["ray, 2 workers"] = timed(
                "ray, 2 workers", lambda: rayexec.run_all(c, root / "ray", address="local",
                                                          write=lambda _: None), args.runs)
        finally:
            ray.shutdown()
        base = results["--jobs 1"]
        for label, wall in results.items():
            print(f"{label:<22} {base / wall:5.2f}x --jobs 1; "
                  f"{wall / args.runs / floor:5.2f} x one run alone per run")
        shutil.rmtree(root, ignore_errors=True)
    print(f"load after: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
