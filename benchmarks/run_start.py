"""What a bench run pays before its first frame and after its last, each part in a fresh process.

Every end-to-end test and every campaign variant is a bench run, so its fixed cost is
paid hundreds of times a CI. Measured here, each in new processes (median of
``--runs``): the machine's floor (``python -c pass``), importing JAX as the plant does
(``plant._jax``), building the bench's initial state and period stepper with its traced
program made in the run (``plant.programs`` off) and loaded from ``plant.programs``'
folder (a warm folder of this run's own), and a whole ``hil run --sealed`` of
``reference_cycle`` cut to 1 s simulated (no report; one run first, uncounted, fills
the caches for its parameters). The ratios are against the floor.

    python benchmarks/run_start.py [--runs 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hil.cli.main import EXIT_INCONCLUSIVE, EXIT_OK

REPO = Path(__file__).resolve().parent.parent

BUILD = """
import sys, time
t0 = time.perf_counter()
from hil.plant_adapter import _enable_compilation_cache
_enable_compilation_cache()
from plant import programs
if sys.argv[1] == "traced":
    programs.use_cache(None)
from plant.params import default_params
from plant.realtime import PeriodStepper
from plant.state import initial_state
params = default_params()
t1 = time.perf_counter()
PeriodStepper(params, initial_state(params), 10)
print(time.perf_counter() - t1)
"""


def _wall_s(cmd: list[str], env: dict[str, str], ok: tuple[int, ...] = (0,)) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True)
    wall_s = time.perf_counter() - t0
    if proc.returncode not in ok:
        sys.exit(f"{' '.join(cmd)}: exit code {proc.returncode}\n{proc.stderr[-2000:]}")
    return wall_s


def _printed_s(cmd: list[str], env: dict[str, str]) -> float:
    out = subprocess.run(cmd, check=True, env=env, cwd=REPO, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    py = sys.executable
    with tempfile.TemporaryDirectory(prefix="run-start-") as tmp:
        env = {**os.environ, "HIL_JAX_CACHE": str(Path(tmp) / "jax")}
        short = Path(tmp) / "short.toml"
        text = (REPO / "scenarios" / "reference_cycle.toml").read_text()
        short.write_text("\n".join("duration_s = 1.0" if line.startswith("duration_s")
                                   else line for line in text.splitlines()) + "\n")
        # fill both caches once (what every run after a scenario's first finds)
        subprocess.run([py, "-c", BUILD, "cached"], check=True, env=env, cwd=REPO,
                       capture_output=True)
        rows: list[tuple[str, list[float]]] = [
            ("floor: python -c pass", [_wall_s([py, "-c", "pass"], env)
                                       for _ in range(args.runs)]),
            ("import plant._jax (JAX)", [_wall_s([py, "-c", "import plant._jax"], env)
                                         for _ in range(args.runs)]),
            ("initial state + PeriodStepper, program traced",
             [_printed_s([py, "-c", BUILD, "traced"], env) for _ in range(args.runs)]),
            ("initial state + PeriodStepper, program loaded",
             [_printed_s([py, "-c", BUILD, "cached"], env) for _ in range(args.runs)]),
        ]
        run = [py, "-m", "hil.cli.main", "run", "--scenario", str(short), "--controller",
               "hil-controller", "--time-mode", "lockstep", "--sealed", "--quiet",
               "--no-report"]
        # a 1 s cut judges few gates: INCONCLUSIVE (exit code 2) is its verdict; the first
        # run fills the caches for the scenario's own parameters (its route), uncounted
        _wall_s([*run, "--out", str(Path(tmp) / "first")], env, ok=(EXIT_OK, EXIT_INCONCLUSIVE))
        rows.append(("hil run --sealed, 1 s simulated, whole",
                     [_wall_s([*run, "--out", str(Path(tmp) / f"run{i}")], env,
                              ok=(EXIT_OK, EXIT_INCONCLUSIVE)) for i in range(args.runs)]))
    floor = statistics.median(rows[0][1])
    load = os.getloadavg()[0]
    print(f"run start, {args.runs} fresh processes each (median, min..max); load {load:.2f}; "
          f"{os.cpu_count()} CPUs")
    print(f"{'':50s} {'median s':>9s} {'min..max s':>14s} {'x floor':>8s}")
    for name, values in rows:
        med = statistics.median(values)
        print(f"{name:50s} {med:9.3f} {min(values):6.3f}..{max(values):6.3f} "
              f"{med / floor:8.1f}")


if __name__ == "__main__":
    main()
