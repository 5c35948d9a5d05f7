"""Plant tick cost, from one run: jitted step, the same step without jit, solve_ivp, TickStepper.

Prints one JSON object (and a short table on stderr):

- ``jit_step_us``: one 1 ms tick of ``jax.jit(step)`` (PyTree state in and out,
  ``block_until_ready``), median and p99 over ``--ticks`` ticks;
- ``tick_stepper_us``: :meth:`plant.realtime.TickStepper.tick`, the bench's call
  (flat state kept on the device, one host transfer of the output row);
- ``dispatch_floor_us``: a jitted no-op with the TickStepper's exact signature
  (state vector + 4 inputs in, state vector + output row out): the per-call
  overhead JAX itself imposes, which no plant code can go below;
- ``nojit_step_us``: the same ``step`` under ``jax.disable_jit()`` (op by op);
- ``solve_ivp_us``: ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-8) integrating the
  plant's own right-hand side (``plant.dynamics.derivatives``, jitted, every state)
  over each 1 ms tick;
- ``ratios``: nojit / jit and solve_ivp / jit (medians);
- ``period_stepper_us``: :meth:`plant.realtime.PeriodStepper.period`, one 10-tick control
  period in one dispatch (LOCKSTEP's call);
- ``soak``: the offline runner on the 1800 s soak at the 1 ms tick: compile seconds,
  run seconds, simulated seconds per wall second (compile excluded and included);
- ``sweep``: :func:`plant.sweep.run_sweep` over ``--sweep-variants`` soak variants
  (ambient 15..37.5 degC x payload), each ``--sweep-s`` long: aggregate simulated
  seconds per wall second and the worst variant (highest winding peak);
- ``spin_floor_us``: a fixed pure-Python task of about a tick's size (a 400-step loop,
  ~15 us): the machine's own floor; its p99 is how much the machine alone stretches a
  call of that size;
- ``machine``: CPU model, cores, load average before and after, versions, and the
  process's ``malloc`` (``jemalloc`` when preloaded, else ``glibc``);
- ``jemalloc``: the tick, its floor and the period again in a child process with
  jemalloc preloaded (``LD_PRELOAD``, when ``libjemalloc.so.2`` is installed; Debian's
  ``libjemalloc2``, which ``scripts/bootstrap`` installs): XLA:CPU allocates and frees
  a few dozen small aligned blocks per call, and glibc's ``memalign`` is slow at that.

``--label NAME`` tags the result; ``--compare A.json B.json`` prints two results
(e.g. before and after a change, measured back to back) as one table.

Note: ``jax.jit(step)`` pays JAX's per-leaf argument handling for the ~35-leaf
state PyTree on every call; the TickStepper passes one flat vector instead, which
is why it is the faster of the two although it runs the very same ``step``.

Run: ``.venv/bin/python benchmarks/plant_tick.py`` (a few minutes on 2 cores). To measure
another checkout's plant with this script: ``PYTHONPATH=../other .venv/bin/python
benchmarks/plant_tick.py --label before`` (items that checkout lacks are skipped).
"""

from __future__ import annotations

import os

os.environ.setdefault(
    "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")
os.environ.setdefault("JAX_ENABLE_X64", "1")

import argparse
import json
import platform
import subprocess
import sys
import time
from dataclasses import replace
from typing import Any

import numpy as np
import scipy
from jax.flatten_util import ravel_pytree
from scipy.integrate import solve_ivp

from plant import runner, verify
from plant._jax import jax, jnp
from plant.dynamics import Drive, derivatives, tick_constants
from plant.realtime import OUTPUT_FIELDS, PeriodStepper, TickStepper
from plant.route import Route
from plant.state import initial_state
from plant.step import TickInputs, step

AMBIENT_K = 298.15
INPUTS = (20.0, AMBIENT_K, 0.0, 5.0)


def stats_us(samples_s: list[float]) -> dict[str, float]:
    a = np.asarray(samples_s) * 1e6
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "min": float(np.min(a)), "n": int(a.size)}


JEMALLOC_PATHS = ("/usr/lib/x86_64-linux-gnu/libjemalloc.so.2",
                  "/usr/lib/aarch64-linux-gnu/libjemalloc.so.2", "/usr/lib/libjemalloc.so.2")


def malloc_in_use() -> str:
    """``jemalloc`` if this process has it mapped (preloaded), else ``glibc``."""
    try:
        with open("/proc/self/maps") as f:
            return "jemalloc" if "libjemalloc" in f.read() else "glibc"
    except OSError:
        return "unknown"


def machine() -> dict[str, Any]:
    model = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": model, "cores": os.cpu_count(), "load_avg": list(os.getloadavg()),
            "python": platform.python_version(), "jax": jax.__version__,
            "numpy": np.__version__, "scipy": scipy.__version__,
            "platform": platform.platform(), "malloc": malloc_in_use()}


def bench_jit_step(params: Any, ticks: int) -> dict[str, float]:
    fn = jax.jit(lambda s, u: step(params, s, TickInputs(*u)))
    state = initial_state(params)
    u = jnp.asarray(INPUTS)
    state, out = fn(state, u)
    jax.block_until_ready(out)
    samples = []
    for _ in range(ticks):
        t0 = time.perf_counter()
        state, out = fn(state, u)
        jax.block_until_ready(out)
        samples.append(time.perf_counter() - t0)
    return stats_us(samples)


def bench_stepper(params: Any, ticks: int) -> tuple[dict[str, float], dict[str, float]]:
    stepper = TickStepper(params, initial_state(params))
    samples = []
    for _ in range(ticks):
        t0 = time.perf_counter()
        stepper.tick(*INPUTS)
        samples.append(time.perf_counter() - t0)
    # the floor: a jitted function with the same signature that does no work
    floor_fn, floor_args, read = _floor_program(stepper)
    box = list(floor_args)
    jax.block_until_ready(floor_fn(*box))
    floor = []
    for _ in range(ticks):
        t0 = time.perf_counter()
        box[0] = read(floor_fn(*box))
        floor.append(time.perf_counter() - t0)
    return stats_us(samples), stats_us(floor)


def _floor_program(stepper: Any) -> tuple[Any, tuple[Any, ...], Any]:
    """A jitted no-op with the stepper's call signature, its arguments, and how a result is read.

    A stepper that packs state and outputs into one vector (``stepper._z``: one array in
    and out, the trip count a device scalar) gets that signature; an older one (``_x``:
    state and output row apart, a host trip count) gets its own, so that running this
    benchmark with another checkout's plant compares like with like.
    """
    n_out = len(OUTPUT_FIELDS)
    if hasattr(stepper, "_z"):
        z0 = jnp.zeros(stepper._z.shape[0])
        fn = jax.jit(lambda z, u, n: z + u[0, 0])

        def read(z: Any) -> Any:
            np.asarray(z)
            return z
        return fn, (z0, np.array([INPUTS]), jax.device_put(np.int32(1))), read
    x0 = jnp.zeros(stepper._x.shape[0])
    fn_old = jax.jit(lambda x, u: (x + 0.0, jnp.zeros(n_out) + u[0]))

    def read_old(res: Any) -> Any:
        np.asarray(res[1])
        return res[0]
    return fn_old, (x0, np.array(INPUTS, dtype=np.float64)), read_old


def bench_nojit(params: Any, ticks: int) -> dict[str, float]:
    state = initial_state(params)
    samples = []
    with jax.disable_jit():
        for _ in range(ticks):
            t0 = time.perf_counter()
            state, out = step(params, state, TickInputs(*INPUTS))
            jax.block_until_ready(out)
            samples.append(time.perf_counter() - t0)
    return stats_us(samples)


def bench_solve_ivp(params: Any, ticks: int) -> dict[str, float]:
    state = initial_state(params)
    x0, unravel = ravel_pytree(state)
    drive = Drive(*(jnp.asarray(v) for v in INPUTS))
    consts = tick_constants(params, state)
    rhs = jax.jit(lambda x: ravel_pytree(derivatives(params, unravel(x), drive, consts)[0])[0])
    x = np.asarray(x0)
    rhs(jnp.asarray(x))

    def f(_t: float, y: np.ndarray) -> np.ndarray:
        return np.asarray(rhs(y))

    samples = []
    t = 0.0
    for _ in range(ticks):
        t0 = time.perf_counter()
        sol = solve_ivp(f, (t, t + params.tick_s), x, method="RK45", rtol=1e-8, atol=1e-10)
        x = sol.y[:, -1]
        samples.append(time.perf_counter() - t0)
        t += params.tick_s
    return stats_us(samples)


def bench_soak(duration_s: float) -> dict[str, float]:
    """The offline soak through the public ``run_offline``, twice: the first call compiles
    and runs, the second (same parameters, compiled program reused) only runs."""
    p = verify.default_params(Route.constant(verify.SOAK_GRADE))
    sched = runner.constant_schedule(duration_s,
                                     target_speed_mps=verify.SOAK_TARGET_KMH / 3.6)
    walls = []
    for _ in range(2):
        res = runner.run_offline(p, initial_state(p), verify.SOAK_LAW, jnp.asarray(0.0), sched,
                                 ticks_per_period=10, record_every=10)
        walls.append(res.wall_s)
    first, second = walls
    return {"simulated_s": duration_s, "compile_s": first - second, "run_s": second,
            "sim_s_per_wall_s": duration_s / second,
            "sim_s_per_wall_s_incl_compile": duration_s / first}


def bench_period(params: Any, periods: int) -> dict[str, float]:
    stepper = PeriodStepper(params, initial_state(params), 10)
    iq = np.full(10, INPUTS[0])
    samples = []
    for _ in range(periods):
        t0 = time.perf_counter()
        stepper.period(iq, *INPUTS[1:])
        samples.append(time.perf_counter() - t0)
    return stats_us(samples)


def _python_work() -> float:
    x = 0.0
    for i in range(400):
        x += i * 0.5
    return x


def bench_spin(n: int) -> dict[str, float]:
    """The machine's own floor: a fixed pure-Python task of about a tick's size (~15 us).

    Its p99 against its median is how much this machine alone (scheduler, interrupts,
    the hypervisor) stretches a call of that size: a floor for the tick's p99.
    """
    samples = []
    clock = time.perf_counter
    for _ in range(n):
        t0 = clock()
        _python_work()
        samples.append(clock() - t0)
    return stats_us(samples)


def bench_sweep(variants: int, duration_s: float) -> dict[str, Any] | None:
    import plant
    try:
        from plant import sweep
    except ImportError:  # a checkout from before plant.sweep
        return None
    if os.path.dirname(sweep.__file__) != os.path.dirname(plant.__file__):
        return None  # another checkout's plant (PYTHONPATH) without a sweep of its own
    run_sweep = sweep.run_sweep
    base = verify.default_params(Route.constant(verify.SOAK_GRADE))
    params, states, laws, schedules, labels = [], [], [], [], []
    side = max(1, round(variants ** 0.5))
    for i in range(variants):
        ambient_k = 288.15 + 1.5 * (i % side)
        mass_kg = 160.0 + 4.0 * (i // side)
        p = replace(base, vehicle=replace(base.vehicle, mass_kg=mass_kg))
        params.append(p)
        states.append(initial_state(p, battery_temp_k=ambient_k, winding_temp_k=ambient_k,
                                    case_temp_k=ambient_k))
        laws.append(jnp.asarray(0.0))
        schedules.append(runner.constant_schedule(
            duration_s, ambient_temp_k=ambient_k, target_speed_mps=verify.SOAK_TARGET_KMH / 3.6))
        labels.append(f"ambient={ambient_k - 273.15:.1f}C/mass={mass_kg:.0f}kg")
    res = run_sweep(params, states, verify.SOAK_LAW, laws, schedules, record_every=10)
    peaks = res.trace["winding_temp_k"].max(axis=1)
    worst = int(np.argmax(peaks))
    return {"variants": variants, "simulated_s_each": duration_s,
            "compile_s": res.compile_s, "run_s": res.wall_s - res.compile_s,
            "aggregate_sim_s_per_wall_s": res.aggregate_realtime_factor_run,
            "aggregate_sim_s_per_wall_s_incl_compile": res.aggregate_realtime_factor,
            "worst_variant": labels[worst], "worst_winding_peak_c": float(peaks[worst]) - 273.15}


ROWS = (
    ("tick_stepper_us", "TickStepper.tick (one 1 ms tick)"),
    ("period_stepper_us", "PeriodStepper.period (10 ticks)"),
    ("jit_step_us", "jax.jit(step), PyTree state"),
    ("dispatch_floor_us", "dispatch floor (jitted no-op)"),
    ("solve_ivp_us", "solve_ivp on the same RHS"),
    ("nojit_step_us", "step without jit"),
    ("spin_floor_us", "machine floor (pure-Python ~15 us task)"),
)


def compare(paths: list[str]) -> str:
    """The results in ``paths`` as one table (a column per file)."""
    results = []
    for path in paths:
        with open(path) as f:
            results.append(json.load(f))
    names = [r.get("label", path) for r, path in zip(results, paths, strict=True)]
    lines = ["| item | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]

    def cell(r: dict[str, Any], key: str, stat: str) -> str:
        v = r.get(key)
        return "n/a" if not v else f"{v[stat]:.1f}"

    for key, title in ROWS:
        for stat in ("median", "p99"):
            lines.append(f"| {title}, {stat} (us) | "
                         + " | ".join(cell(r, key, stat) for r in results) + " |")
    for key, title in (*ROWS[:2], ROWS[3]):
        for stat in ("median", "p99"):
            lines.append(f"| {title}, jemalloc, {stat} (us) | " + " | ".join(
                cell(r["jemalloc"], key, stat) if r.get("jemalloc") else "n/a"
                for r in results) + " |")
    for key, title in (("solve_ivp_over_tick_stepper", "solve_ivp / TickStepper (medians)"),
                       ("nojit_over_tick_stepper", "no-jit / TickStepper (medians)"),
                       ("tick_stepper_over_dispatch_floor", "TickStepper / dispatch floor")):
        lines.append(f"| {title} | " + " | ".join(
            f"{r['ratios'][key]:.1f}" if key in r.get("ratios", {}) else "n/a"
            for r in results) + " |")
    for key, title in (("sim_s_per_wall_s", "offline soak, sim s per wall s"),
                       ("sim_s_per_wall_s_incl_compile", "the same, compile included"),
                       ("compile_s", "offline soak compile (s)")):
        lines.append(f"| {title} | " + " | ".join(f"{r['soak'][key]:.1f}" for r in results)
                     + " |")
    for key, title in (("aggregate_sim_s_per_wall_s", "sweep, aggregate sim s per wall s"),
                       ("aggregate_sim_s_per_wall_s_incl_compile", "the same, compile included")):
        lines.append(f"| {title} | " + " | ".join(
            f"{r['sweep'][key]:.0f}" if r.get("sweep") else "n/a" for r in results) + " |")
    lines.append("| load average before / after | " + " | ".join(
        f"{r['machine_before']['load_avg'][0]:.2f} / {r['machine_after']['load_avg'][0]:.2f}"
        for r in results) + " |")
    return "\n".join(lines)


def tick_figures(params: Any, ticks: int) -> dict[str, Any]:
    """The tick, its dispatch floor and the period (what ``--tick-only`` prints)."""
    tick, floor = bench_stepper(params, ticks)
    return {"malloc": malloc_in_use(), "tick_stepper_us": tick, "dispatch_floor_us": floor,
            "period_stepper_us": bench_period(params, ticks)}


def bench_jemalloc(ticks: int) -> dict[str, Any] | None:
    """:func:`tick_figures` in a child process with jemalloc preloaded (None without it)."""
    lib = next((p for p in JEMALLOC_PATHS if os.path.exists(p)), None)
    if lib is None or malloc_in_use() == "jemalloc":
        return None
    env = dict(os.environ, LD_PRELOAD=lib)
    out = subprocess.run([sys.executable, os.path.abspath(__file__), "--tick-only",
                          "--ticks", str(ticks)], env=env, capture_output=True, text=True,
                         check=True)
    figures: dict[str, Any] = json.loads(out.stdout)
    return figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=3000, help="ticks per jitted measurement")
    parser.add_argument("--nojit-ticks", type=int, default=3,
                        help="ticks for the no-jit measurement (seconds each)")
    parser.add_argument("--ivp-ticks", type=int, default=300,
                        help="ticks for the solve_ivp measurement")
    parser.add_argument("--soak-s", type=float, default=verify.SOAK_DURATION_S)
    parser.add_argument("--sweep-variants", type=int, default=256)
    parser.add_argument("--sweep-s", type=float, default=60.0,
                        help="simulated seconds of each sweep variant")
    parser.add_argument("--label", default="", help="a name for this result (e.g. before)")
    parser.add_argument("--tick-only", action="store_true",
                        help="measure only the tick, its floor and the period; print them as JSON")
    parser.add_argument("--compare", nargs="+", metavar="JSON",
                        help="print these results as one table and exit")
    args = parser.parse_args(argv)
    if args.compare:
        print(compare(args.compare))
        return 0
    params = verify.cycle_params()
    if args.tick_only:
        print(json.dumps(tick_figures(params, args.ticks)))
        return 0
    result: dict[str, Any] = {"label": args.label, "machine_before": machine()}
    result["spin_floor_us"] = bench_spin(args.ticks)
    result["jit_step_us"] = bench_jit_step(params, args.ticks)
    result["tick_stepper_us"], result["dispatch_floor_us"] = bench_stepper(params, args.ticks)
    result["period_stepper_us"] = bench_period(params, args.ticks)
    result["nojit_step_us"] = bench_nojit(params, args.nojit_ticks)
    result["solve_ivp_us"] = bench_solve_ivp(params, args.ivp_ticks)
    jit_med = result["jit_step_us"]["median"]
    stepper_med = result["tick_stepper_us"]["median"]
    result["ratios"] = {
        "nojit_over_jit": result["nojit_step_us"]["median"] / jit_med,
        "solve_ivp_over_jit": result["solve_ivp_us"]["median"] / jit_med,
        "nojit_over_tick_stepper": result["nojit_step_us"]["median"] / stepper_med,
        "solve_ivp_over_tick_stepper": result["solve_ivp_us"]["median"] / stepper_med,
        "tick_stepper_over_jit": stepper_med / jit_med,
        "tick_stepper_over_dispatch_floor": stepper_med / result["dispatch_floor_us"]["median"],
    }
    result["jemalloc"] = bench_jemalloc(args.ticks)
    result["soak"] = bench_soak(args.soak_s)
    result["sweep"] = bench_sweep(args.sweep_variants, args.sweep_s)
    result["machine_after"] = {"load_avg": list(os.getloadavg())}
    for key in ("spin_floor_us", "tick_stepper_us", "period_stepper_us", "jit_step_us",
                "dispatch_floor_us", "nojit_step_us", "solve_ivp_us"):
        r = result[key]
        print(f"{key:<20} median {r['median']:10.1f} us   p99 {r['p99']:10.1f} us",
              file=sys.stderr)
    if result["jemalloc"]:
        for key in ("tick_stepper_us", "period_stepper_us", "dispatch_floor_us"):
            r = result["jemalloc"][key]
            print(f"{key:<20} median {r['median']:10.1f} us   p99 {r['p99']:10.1f} us"
                  "   (jemalloc)", file=sys.stderr)
    soak = result["soak"]
    print(f"offline soak         {soak['sim_s_per_wall_s']:.1f} sim s per wall s "
          f"({soak['sim_s_per_wall_s_incl_compile']:.1f} with {soak['compile_s']:.1f} s compile)",
          file=sys.stderr)
    if result["sweep"]:
        sw = result["sweep"]
        print(f"sweep                {sw['variants']} x {sw['simulated_s_each']:.0f} s: "
              f"{sw['aggregate_sim_s_per_wall_s']:.0f} sim s per wall s aggregate "
              f"({sw['run_s']:.1f} s run, {sw['compile_s']:.1f} s compile); worst "
              f"{sw['worst_variant']} (winding peak {sw['worst_winding_peak_c']:.1f} degC)",
              file=sys.stderr)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
