"""One bench run, assembled: scenario -> plant, bus, controller, gates, MCAP, summary, reports.

:func:`run_bench` is what ``hil run`` calls once the command line is parsed.
It owns the order of start-up and shutdown, so that whatever happens (a
controller that never answers, SIGINT, a gate FAIL with ``--stop-on-fail``) the
controller is stopped, the bus is shut down and the MCAP file is finished.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import platform
import shlex
import signal
import socket
import sys
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from types import FrameType
from typing import Any

import can

from hil import __version__, netns, rtsetup
from hil.binding import Binding
from hil.binding import default as default_binding
from hil.codec import Codec
from hil.dut import ControllerProcess
from hil.errors import ConfigError, ControllerError
from hil.executive import ExecConfig, Executive, Snapshot
from hil.inject.apply import check_injections
from hil.inject.expect import check_expectations
from hil.live.address import LiveAddress
from hil.recorder import LogSink
from hil.records import RunEnd, RunInfo
from hil.scenario import Scenario
from hil.transport import (
    SocketDropCounter,
    UdpDropCounter,
    enlarge_receive_buffer,
    open_drop_counter,
)

log = logging.getLogger(__name__)

MODE_NAMES = {"realtime": "REALTIME", "scaled": "SCALED", "lockstep": "LOCKSTEP"}


@dataclass
class BenchOptions:
    """Everything ``hil run`` decided (the bus is already open)."""

    scenario: Scenario
    controller: str  # a command line, or "external"
    bus: can.BusABC
    bus_env: dict[str, str]
    bus_description: str
    time_mode: str  # "REALTIME" | "SCALED" | "LOCKSTEP"
    time_scale: int
    out_dir: Path
    log_enabled: bool = True
    stop_on_fail: bool = False
    start_timeout_s: float = 60.0
    reports: bool = True
    progress: Callable[[Snapshot], None] | None = None
    binding: Binding | None = None  # None: the bench's own ICD (dbc/ebike.binding.toml)
    live: LiveAddress | None = None  # serve the run to Foxglove viewers (needs the log)
    on_live_url: Callable[[str], None] | None = None  # told the live URL once it listens


@dataclass
class BenchResult:
    verdict: str
    summary: dict[str, Any]
    summary_path: Path
    mcap_path: Path | None


def parse_time_mode(text: str) -> tuple[str, int]:
    """``realtime`` | ``scaled:N`` | ``lockstep`` -> (mode name, scale)."""
    name, _, scale_text = text.strip().lower().partition(":")
    if name not in MODE_NAMES:
        raise ConfigError(f"--time-mode {text!r}: expected realtime, scaled:N or lockstep")
    scale = 1
    if name == "scaled":
        try:
            scale = int(scale_text)
        except ValueError as exc:
            raise ConfigError(
                f"--time-mode {text!r}: scaled needs a factor, e.g. scaled:4") from exc
        if not 1 <= scale <= 15:
            raise ConfigError(f"--time-mode {text!r}: the factor must be 1..15 (ICD TimeScale)")
    elif scale_text:
        raise ConfigError(f"--time-mode {text!r}: only scaled takes a factor")
    return MODE_NAMES[name], scale


def _metadata(opts: BenchOptions, codec: Codec, binding: Binding) -> dict[str, dict[str, str]]:
    sc = opts.scenario
    return {
        "scenario": {"name": sc.name, "path": str(sc.path), "sha256": sc.sha256,
                     "description": sc.description, "duration_s": repr(sc.duration_s)},
        "dbc": {"path": str(codec.path), "version": codec.dbc_version,
                "sha256": codec.dbc_sha256},
        "binding": {"path": str(binding.path),
                    "sha256": hashlib.sha256(binding.path.read_bytes()).hexdigest()},
        "bench": {"version": __version__, "python": platform.python_version(),
                  "argv": shlex.join(sys.argv)},
        "controller": {"command": opts.controller},
        "time_mode": {"mode": opts.time_mode, "scale": str(opts.time_scale)},
        "host": {"hostname": socket.gethostname(), "platform": platform.platform(),
                 "started_utc": datetime.now(UTC).isoformat(timespec="seconds"),
                 "bus": opts.bus_description},
    }


def _pin_apart(plan: rtsetup.CpuPlan | None, dut: ControllerProcess | None
               ) -> dict[str, str]:
    """Pin the loop (this thread) and the controller the bench started to separate CPUs
    (the log writer is started on the controller's, :class:`rtsetup.CpuPlan`); every mode.

    In LOCKSTEP the two hand each period back and forth; left to the scheduler, they
    were often woken on the same CPU, one waiting behind the other (measured
    2026-12-25 on the 2-vCPU EPYC VM, ``reference_cycle``, interleaved runs: 8.8x
    median unpinned, 10.3x pinned, pinned faster in 8 of 9 pairs; both on one CPU
    about 4.5x). Reports outcomes.
    """
    granted: dict[str, str] = {}
    if plan is None:
        granted["loop_affinity"] = "not attempted: a single CPU"
        return granted
    granted["loop_affinity"] = rtsetup.pin(0, plan.loop_cpus)
    plan.granted = granted
    if dut is not None:
        granted["controller_affinity"] = rtsetup.pin(dut.pid, plan.other_cpus)
    return granted


def _realtime_setup(plan: rtsetup.CpuPlan | None, dut: ControllerProcess | None
                    ) -> dict[str, str]:
    """Pin the loop, the controller and the log writer apart; lock memory. Reports outcomes."""
    granted = _pin_apart(plan, dut)
    granted["mlockall"] = rtsetup.lock_memory()
    granted["sched_fifo"] = "not requested (RT throttling stalls a spinning loop)"
    return granted


def log_state_every(state_hz: float | None, period_s: float) -> int:
    """Periods per logged plant record for a scenario's ``[log] state_hz`` (None: 1)."""
    if state_hz is None:
        return 1
    rate_hz = 1.0 / period_s
    every = round(rate_hz / state_hz)
    if every < 1 or abs(every * state_hz - rate_hz) > 1e-9 * rate_hz:
        rates = ", ".join(f"{rate_hz / n:g}" for n in (1, 2, 4, 5, 10, 20))
        raise ConfigError(f"[log] state_hz = {state_hz:g}: the plant state is logged every "
                          f"n-th control period, so it must be the {rate_hz:g} Hz control "
                          f"rate divided by a whole number ({rates}, ...)")
    return every


def run_bench(opts: BenchOptions) -> BenchResult:
    """Run the scenario; always stops the controller and finishes the log."""
    from hil.gates import GateSet
    from hil.mcaplog.sink import NullLogSink, ProcessLogSink
    from hil.plant_adapter import build_stepper
    from hil.summary import build_summary

    sc = opts.scenario
    opts.out_dir.mkdir(parents=True, exist_ok=True)
    binding = opts.binding if opts.binding is not None else default_binding()
    binding.check_time_mode(opts.time_mode)
    codec = Codec.load(binding.dbc_path, binding.protections)
    state_every = log_state_every(sc.log_state_hz, binding.icd.control_period_s)
    check_injections(sc.faults, codec, binding.bench_node, binding.clock_message)
    check_expectations(sc.faults, binding.icd)
    info = RunInfo(
        scenario=sc.name, time_mode=opts.time_mode, time_scale=opts.time_scale,
        tick_hz=1000.0, duration_s=sc.duration_s, required_gates=sc.required_gates,
        thresholds=sc.thresholds, injections=sc.dropouts, icd=binding.icd,
        state_every=state_every, hmi=dataclasses.asdict(sc.hmi),
        pedalling=sc.rider.enabled and sc.rider.target_speed_kmh > 0.0,
        brake_cutoff_switches=sc.brake_cutoff_switches)
    gates = GateSet(info)

    paced = opts.time_mode in ("REALTIME", "SCALED")
    cpu_plan = rtsetup.plan_cpus()
    mcap_path = opts.out_dir / f"{sc.name}.mcap" if opts.log_enabled else None
    sink: LogSink
    if mcap_path is not None:
        attachments = [(codec.path.name, "text/x-dbc", codec.path.read_bytes()),
                       (binding.path.name, "application/toml", binding.path.read_bytes()),
                       (sc.path.name, "application/toml", sc.text.encode())]
        sink = ProcessLogSink(mcap_path, metadata=_metadata(opts, codec, binding),
                              attachments=attachments,
                              cpus=cpu_plan.other_cpus if cpu_plan else None,
                              live=opts.live,
                              live_netns=netns.host_netns_path() if opts.live else None)
        if sink.live_url is not None and opts.on_live_url is not None:
            opts.on_live_url(sink.live_url)
    else:
        if opts.live is not None:
            raise ConfigError("--live serves the run's log: it cannot go with --no-log")
        sink = NullLogSink()
    sink.start(info)

    dut: ControllerProcess | None = None
    executive: Executive | None = None
    drop_counter: UdpDropCounter | SocketDropCounter | None = None
    end: RunEnd | None = None
    previous_handlers: dict[signal.Signals, Any] = {}

    def _request_stop(signum: int, _frame: FrameType | None) -> None:
        if executive is not None and not executive.stop_requested:
            log.warning("signal %d: stopping the run (again to abort)", signum)
            executive.stop_requested = True
        else:
            raise KeyboardInterrupt

    try:
        if opts.controller != "external":
            # started before JAX spins up its threads: forking a process that runs JAX
            # threads can deadlock the child; the controller just waits for BENCH_Clock
            dut = ControllerProcess(opts.controller, opts.bus_env,
                                    opts.out_dir / "controller.log")
        log.info("compiling the plant step")
        stepper, initial_row = build_stepper(sc, opts.time_mode)
        spin_ns = ExecConfig.spin_ns
        granted = _realtime_setup(cpu_plan, dut) if paced else _pin_apart(cpu_plan, dut)
        for what, outcome in granted.items():
            log.info("OS set-up: %s %s", what, outcome)
            sink.write_log(0.0, logging.INFO, "hil.rtsetup", f"{what}: {outcome}")
        cfg = ExecConfig(
            time_mode=opts.time_mode, time_scale=opts.time_scale, duration_s=sc.duration_s,
            ambient_temp_k=sc.ambient_temp_k, wind_mps=sc.wind_mps,
            target_speed_mps=sc.rider.target_speed_kmh / 3.6 if sc.rider.enabled else 0.0,
            injections=sc.dropouts, hmi=sc.hmi, state_every=state_every, faults=sc.faults,
            events=sc.events,
            start_timeout_s=opts.start_timeout_s, stop_on_fail=opts.stop_on_fail,
            spin_ns=spin_ns,
            # paced runs hand small batches over every period, in its quiet middle tick
            flush_interval_ns=10_000_000 if paced else ExecConfig.flush_interval_ns)
        rcvbuf = enlarge_receive_buffer(opts.bus)
        if rcvbuf is not None:
            log.info("the bench's receive buffer: %d bytes", rcvbuf)
        drop_counter = open_drop_counter(opts.bus_env.get("CAN_INTERFACE", ""),
                                         opts.bus_env.get("CAN_CHANNEL", ""), opts.bus)
        executive = Executive(
            opts.bus, codec, stepper, initial_row, cfg, sink, gates, progress=opts.progress,
            dut_alive=(lambda: dut.exit_code() is None) if dut is not None else (lambda: True),
            transport_drops=drop_counter.read if drop_counter is not None else None,
            dut_pid=dut.pid if dut is not None else None, binding=binding)
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous_handlers[sig] = signal.signal(sig, _request_stop)
        try:
            executive.wait_for_controller()
        except ControllerError as exc:
            tail = dut.tail() if dut is not None else ""
            raise ControllerError(f"{exc}" + (f"\ncontroller output:\n{tail}" if tail else "")
                                  ) from exc
        log.info("controller answered; RunState RUNNING")
        end = executive.run()
    finally:
        if drop_counter is not None:
            drop_counter.close()
        if paced:
            rtsetup.unlock_memory()
        if cpu_plan is not None and cpu_plan.pinned:
            # a run inside a longer-lived process (a test, a benchmark) leaves it as it was
            rtsetup.pin(0, cpu_plan.loop_cpus | cpu_plan.other_cpus)
        for sig, handler in previous_handlers.items():
            signal.signal(sig, handler)
        if dut is not None:
            dut.stop()
        if end is None:
            counters = executive.counters if executive is not None else None
            end = RunEnd(seq=(executive.seq + 1) if executive is not None else 1,
                         sim_time_s=0.0, wall_duration_s=0.0,
                         frames_rx=counters.frames_rx if counters else 0,
                         frames_tx=counters.frames_tx if counters else 0,
                         frames_dropped=counters.frames_dropped if counters else 0,
                         overruns=0, stop_reason="aborted")
            sink.finish(end, None)

    result = gates.finish(end)
    for ev in gates.drain_events():
        sink.write_gate_event(ev.seq, ev.sim_time_s, ev.gate, str(ev.verdict), ev.detail)
    sink.write_gate_status(end.seq, end.sim_time_s, gates.status())  # the verdicts
    firmware = executive.counters.firmware_version
    summary = build_summary(info, end, result, dut_command=opts.controller,
                            firmware_version=firmware,
                            mcap_path=str(mcap_path) if mcap_path else "")
    sink.finish(end, summary)
    summary_path = opts.out_dir / "summary.json"
    summary_path.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    if opts.reports and mcap_path is not None:
        try:
            from hil.report import write_reports
        except ImportError:  # pragma: no cover - reports arrive with their own package
            log.warning("hil.report is not available: no HTML/JUnit report written")
        else:
            # regenerated from the MCAP alone: summary.json is rewritten with the same
            # content plus its generation time
            write_reports(mcap_path, opts.out_dir)
    return BenchResult(verdict=str(summary["verdict"]), summary=summary,
                       summary_path=summary_path, mcap_path=mcap_path)
