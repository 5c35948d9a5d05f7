"""Record streams for the gate tests: a LOCKSTEP run with the real reference controller logic.

``simulate`` produces the records of a LOCKSTEP run, built by the bench's own recorder
(:mod:`hil.recorder`, the functions the executive builds them with): before the run a
few IDLE-phase frames with negative sim times; then per 10 ms control period, at its
start time ``t``, the bench's sensor frames and ``BENCH_Clock`` (encoded by the real
:class:`hil.codec.Codec`, E2E counters and CRCs included), the controller's
``MCU_Command`` (and every 10th period its ``MCU_Status``) received at sim time ``t``
and decoded by the bench's codec (so bad CRCs and counter errors are the codec's own
verdicts), then the :class:`~hil.records.PeriodRecord` stamped ``t + 10 ms``.

The controller is the reference controller's own logic
(:class:`hil.controller.core.ControllerCore` with the options of its fault
variants), stepped once per clock frame as in the clock-slaved modes; the
E2E-level faults (bad CRC, stuck counter, silence, a dropped frame) are
applied on its transmit side here, as its runtime does.

The plant side is scripted, not simulated: true speed, case and winding
temperature are given functions of sim time (so a test can put a crossing
or a temperature exactly where it wants), and the q-axis current follows the
commanded ``IqRequest`` through the power stage's first-order lag (tau 5 ms,
1 ms ticks) with ``motor_torque = Kt * iq``. Crossings of 25.000 km/h are
localized by bisection on the speed function, as the plant localizes them.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from hil.binding import default as default_binding
from hil.codec import Codec, default_dbc_path
from hil.controller.core import RUN_IDLE, RUN_RUNNING, ControllerCore
from hil.controller.faults import ControllerOptions
from hil.controller.wire import ControllerWire
from hil.dropouts import DropoutPlan
from hil.gates import GateSet
from hil.inject.apply import FLOOD_NAME, Injector
from hil.inject.spec import FaultInjection
from hil.mcaplog.writer import RunLogWriter
from hil.recorder import (
    PERIOD_COLUMNS,
    PeriodColumns,
    period_record,
    rx_frame_record,
    tx_frame_record,
)
from hil.records import (
    FaultRecord,
    FrameRecord,
    Injection,
    PeriodRecord,
    RunEnd,
    RunInfo,
    RunRecord,
    TimelineRecord,
)
from hil.summary import build_summary

KT_NM_PER_A = 0.42
TAU_S = 0.005
TICK_S = 0.001
PERIOD_S = 0.010
CUT_KMH = 25.0

ALL_GATES = ("cutoff_command", "cutoff_torque", "reengage_hysteresis", "current_cap", "derating",
             "winding_limit", "sensor_timeout_reaction", "fault_reaction", "fault_tolerance",
             "fault_latch", "run_on", "brake_cutoff", "pedal_only_assist", "activation",
             "walk_assist", "cutoff_tolerance", "assist_ratio", "e2e_integrity", "command_timing",
             "energy_audit", "bench_health")


def ramp(points: Iterable[tuple[float, float]]) -> Callable[[float], float]:
    """Piecewise-linear function through (t, value) points, constant outside them."""
    pts = sorted(points)

    def f(t: float) -> float:
        if t <= pts[0][0]:
            return pts[0][1]
        for (t0, v0), (t1, v1) in itertools.pairwise(pts):
            if t <= t1:
                return v0 + (v1 - v0) * (t - t0) / (t1 - t0)
        return pts[-1][1]

    return f


def _crossing(f: Callable[[float], float], t0: float, t1: float) -> float:
    a, b = t0, t1
    up = f(a) < CUT_KMH
    for _ in range(60):
        m = 0.5 * (a + b)
        if (f(m) < CUT_KMH) == up:
            a = m
        else:
            b = m
    return b


@dataclass
class Run:
    info: RunInfo
    records: list[RunRecord]
    end: RunEnd
    commands: list[FrameRecord] = field(default_factory=list)

    def periods(self) -> list[PeriodRecord]:
        return [r for r in self.records if isinstance(r, PeriodRecord)]


def simulate(
    *,
    duration_s: float,
    speed_kmh: Callable[[float], float] = lambda t: 15.0,
    case_temp_k: Callable[[float], float] = lambda t: 300.0,
    winding_temp_k: Callable[[float], float] | None = None,
    pedal_torque_nm: float = 20.0,
    pedal_torque_at: Callable[[float], float] | None = None,
    cadence_rpm: Callable[[float], float] = lambda t: 60.0,
    motor_speed_rpm: Callable[[float], float] = lambda t: 0.0,
    fault_ack: Callable[[float], int] = lambda t: 0,
    faults: tuple[str, ...] = (),
    injections: tuple[Injection, ...] = (),
    fault_injections: tuple[FaultInjection, ...] = (),
    bench_honours_injections: bool = True,
    silent_from_s: float | None = None,
    drop_command_at_s: tuple[float, ...] = (),
    overrun_at_s: tuple[float, ...] = (),
    transport_drops_at_s: tuple[float, ...] = (),
    peer_drops_at_s: tuple[float, ...] = (),
    lateness_ns: Callable[[float, int], int] | None = None,
    frame_lateness_ns: Callable[[float, int], int] | None = None,
    energy_j: Callable[[float], dict[str, float]] | None = None,
    time_mode: str = "LOCKSTEP",
    required: tuple[str, ...] = ALL_GATES,
    thresholds: dict[str, dict[str, float]] | None = None,
    frames_dropped: int = 0,
    stop_reason: str = "completed",
    response_us: float = 250.0,
) -> Run:
    """Records of one run (see the module docstring); parameters name what they change."""
    bench = Codec.load()
    dut = Codec.load()
    options = ControllerOptions.from_faults(list(faults))
    core = ControllerCore(options)
    wire = ControllerWire(default_binding(), dut)
    winding = winding_temp_k or (lambda t: case_temp_k(t) + 10.0)
    torque = pedal_torque_at or (lambda t: pedal_torque_nm)
    info = RunInfo(scenario="synthetic", time_mode=time_mode, time_scale=1, tick_hz=1000.0,
                   duration_s=duration_s, required_gates=required,
                   thresholds=thresholds or {}, injections=injections)
    records: list[RunRecord] = []
    commands: list[FrameRecord] = []
    seq = [0]
    counts = {"rx": 0, "tx": 0}
    sent = [0]
    clock_counter = [0]
    energy_names = tuple(energy_j(0.0)) if energy_j else ()
    COL = {name: i for i, name in enumerate(PERIOD_COLUMNS + energy_names)}
    cols = PeriodColumns(COL)
    dropouts = DropoutPlan(injections)
    overrun_periods = {round(t / PERIOD_S) for t in overrun_at_s}
    dropped_commands = {round(t / PERIOD_S) for t in drop_command_at_s}
    transport_drop_periods = {round(t / PERIOD_S) for t in transport_drops_at_s}
    peer_drop_periods = {round(t / PERIOD_S) for t in peer_drops_at_s}

    def nxt() -> int:
        seq[0] += 1
        return seq[0]

    injector = Injector(fault_injections, bench, lambda t, e, d: records.append(
        FaultRecord(nxt(), t, e, d))) if fault_injections else None

    def tx(name: str, signals: dict[str, float], t: float, wall_ns: int) -> None:
        if injector is not None and t >= 0.0 and injector.disturbs(name):
            frames = injector.frames(name, signals, t)  # as the bench's transmitter does
        else:
            frames = [(signals, bench.encode(name, signals))]
        for sent_signals, msg in frames:
            send(name, sent_signals, msg, t, wall_ns)

    def send(name: str, signals: dict[str, float], msg: can.Message, t: float,
             wall_ns: int) -> None:
        rec = tx_frame_record(name, signals, msg, t, wall_ns, bench)
        rec.seq = nxt()
        counts["tx"] += 1
        records.append(rec)
        if name in core.accepted:
            decoded = dut.decode(msg)
            core.on_sensor(name, decoded.signals, tuple(e.name for e in decoded.errors))
        if name == "BENCH_Clock":
            clock_counter[0] = msg.data[1] & 0x0F

    dut_counter = {"MCU_Command": 0, "MCU_Status": 0}

    def rx(name: str, signals: dict[str, float], t: float, wall_ns: int, *,
           lost: bool = False) -> FrameRecord | None:
        sent[0] += 1
        counter = 0 if options.stuck_counter else dut_counter[name]
        dut_counter[name] = (dut_counter[name] + 1) & 0x0F
        msg = dut.encode(name, signals, counter=counter)
        if options.bad_crc_every and sent[0] % options.bad_crc_every == 0:
            msg = dut.encode(name, signals, counter=counter, crc_override=msg.data[0] ^ 0x5A)
        if lost:
            return None
        rec = rx_frame_record(msg, bench.decode(msg), t, wall_ns)
        rec.seq = nxt()
        counts["rx"] += 1
        records.append(rec)
        return rec

    iq = 0.0
    iq_cmd = 0.0
    last_cmd_t = 0.0

    def sensors(t: float, running: bool, k: int) -> None:
        wall = round((t + 100.0) * 1e9)
        s = speed_kmh(max(t, 0.0))
        suppressed = {i.message for i in injections if running and i.from_s <= t < i.to_s}
        if bench_honours_injections is False:
            suppressed = set()
        if "BENCH_Wheel" not in suppressed:
            tx("BENCH_Wheel", {"WheelSpeed": round(s, 2), "WheelPulseCount": 0}, t, wall)
        tc = max(t, 0.0)
        if "BENCH_Pedal" not in suppressed:
            tx("BENCH_Pedal", {"PedalTorque": torque(tc), "Cadence": round(cadence_rpm(tc), 1)},
               t, wall)
        if "BENCH_Motor" not in suppressed:
            tx("BENCH_Motor", {"MotorSpeed": round(motor_speed_rpm(tc) * 2) / 2,
                               "IqMeasured": round(iq, 2),
                               "MotorCaseTemp": round(case_temp_k(max(t, 0.0)) - 273.15, 1)},
               t, wall)
        if k % 10 == 0:
            tx("BENCH_Battery", {"PackVoltage": 48.0, "PackCurrent": 1.0, "SOC": 90.0,
                                 "PackTemp": 25.0}, t, wall)
        if k % 2 == 0:  # ICD 1.1: the rider's HMI every 20 ms
            tx("BENCH_HMI", {"AssistLevel": 2.0, "SystemEnable": 1.0, "WalkAssist": 0.0,
                             "FaultAck": float(fault_ack(tc)), "BrakeLever": 0.0,
                             "Profile": 0.0}, t, wall)
        tx("BENCH_Clock", {"RunState": float(RUN_RUNNING if running else RUN_IDLE),
                           "SimTime": float(max(0, round(t * 1000))), "TimeMode": 2.0,
                           "TimeScale": 1.0}, t, wall)
        if injector is not None and running:  # a flood: after the period's own frames
            for m in injector.flood(t, PERIOD_S):
                send(FLOOD_NAME, {}, m, t, wall)
        counter = clock_counter[0]
        if silent_from_s is not None and running and t >= silent_from_s:
            return
        cmd = core.step(t * 1000.0, RUN_RUNNING if running else RUN_IDLE, counter)
        if running and k in dropped_commands:
            rx("MCU_Command", wire.command(cmd), t, wall, lost=True)  # the counter advances
            return
        rec = rx("MCU_Command", wire.command(cmd), t, wall + int(response_us * 1e3))
        assert rec is not None
        commands.append(rec)
        nonlocal iq_cmd, last_cmd_t
        if not rec.errors and rec.signals is not None:
            iq_cmd = float(rec.signals["IqRequest"])  # the bench applies the decoded value
            last_cmd_t = t
        if k % 10 == 0:
            rx("MCU_Status", wire.status(core), t, wall + int(response_us * 1e3) + 1000)
        if injector is not None and running:  # late frames: after the clock, so the
            for name, s, m in injector.delayed(t, PERIOD_S):  # controller's next step
                send(name, s, m, t, wall)

    for k in (-3, -2, -1):
        sensors(k * PERIOD_S, False, k)
    n = round(duration_s / PERIOD_S)
    for k in range(n):
        t = round(k * PERIOD_S, 9)  # the executive's sim time: whole milliseconds / 1000
        if injector is not None:
            injector.update(t, 0.0)
        sensors(t, True, k)
        rows = np.zeros((10, len(COL)))
        lat: list[int] = []
        safe = False
        for j in range(10):
            tt = t + j * TICK_S
            safe = tt - last_cmd_t > 0.050
            ref = 0.0 if safe else iq_cmd
            iq += (ref - iq) * (1.0 - math.exp(-TICK_S / TAU_S))
            row = rows[j]
            row[COL["iq_a"]] = iq
            row[COL["iq_peak_abs_a"]] = abs(iq)
            row[COL["motor_torque_nm"]] = KT_NM_PER_A * iq
            row[COL["motor_torque_peak_abs_nm"]] = abs(KT_NM_PER_A * iq)
            row[COL["iq_ref_a"]] = ref
            lat.append(lateness_ns(tt, j) if lateness_ns else 0)
        t1 = t + PERIOD_S
        s0, s1 = speed_kmh(t), speed_kmh(t1)
        last = rows[-1]
        for name, value in (("speed_kmh", s1), ("pedal_torque_nm", torque(t1)),
                            ("cadence_rpm", cadence_rpm(t1)), ("case_temp_k", case_temp_k(t1)),
                            ("winding_temp_k", winding(t1)), ("pack_temp_k", 298.15),
                            ("ambient_temp_k", 298.15), ("soc_pct", 90.0),
                            ("pack_voltage_v", 48.0), ("pack_current_a", 1.0)):
            last[COL[name]] = value
        if s0 < CUT_KMH <= s1:
            last[COL["cross_up"]] = 1.0
            last[COL["cross_up_time_s"]] = _crossing(speed_kmh, t, t1)
            last[COL["cross_up_speed_kmh"]] = CUT_KMH
        if s0 >= CUT_KMH > s1:
            last[COL["cross_down"]] = 1.0
            last[COL["cross_down_time_s"]] = _crossing(speed_kmh, t, t1)
            last[COL["cross_down_speed_kmh"]] = CUT_KMH
        if energy_j:
            for name, value in energy_j(t1).items():
                last[COL[name]] = value
        records.append(period_record(
            cols, rows, seq=nxt(), sim_time_s=round(t1, 9), safe_state=safe,
            # as the executive does: the drop-outs active when it transmits (period start)
            suppressed=(dropouts.active(t) + (injector.dropping(t) if injector else ())
                        if bench_honours_injections else ()),
            tick_lateness_ns=tuple(lat), tick_overruns=1 if k in overrun_periods else 0,
            # paced runs: the frames that opened the period (4, the battery's every 10th)
            frame_lateness_ns=tuple(frame_lateness_ns(t, i) for i in range(
                5 if k % 10 == 0 else 4)) if frame_lateness_ns else (),
            transport_drops=1 if k in transport_drop_periods else 0,
            peer_drops=1 if k in peer_drop_periods else 0))
    if injector is not None:
        injector.finish(round(n * PERIOD_S, 9))
    end = RunEnd(seq=nxt(), sim_time_s=round(n * PERIOD_S, 9), wall_duration_s=n * PERIOD_S / 3,
                 frames_rx=counts["rx"], frames_tx=counts["tx"], frames_dropped=frames_dropped,
                 overruns=len(overrun_periods), stop_reason=stop_reason)
    return Run(info=info, records=records, end=end, commands=commands)


def evaluate(run: Run) -> tuple[Any, list[Any], dict[str, Any]]:
    """(RunVerdict, all events, live verdicts just before finish) of a run."""

    gs = GateSet(run.info)
    events: list[Any] = []
    for rec in run.records:
        events.extend(gs.on_record(rec))
    live = gs.live()
    result = gs.finish(run.end)
    events.extend(gs.drain_events())
    return result, events, live


def write_run(path: Path, run: Run, *, tamper: Callable[[dict[str, Any]], None] | None = None,
              with_summary: bool = True, drop_event: int | None = None) -> dict[str, Any]:
    """Log ``run`` as the bench does: records to the writer and the live gates, then the summary."""
    gs = GateSet(run.info)
    w = RunLogWriter(path, metadata={"controller": {"command": "hil-controller"}},
                     attachments=[("scenario.toml", "application/toml", b"name = 'x'\n"),
                                  ("ebike.dbc", "text/x-dbc", default_dbc_path().read_bytes())])
    w.start(run.info)
    for rec in run.records:
        if isinstance(rec, FrameRecord):
            w.write_frame(rec)
        elif isinstance(rec, FaultRecord):
            w.write_fault_event(rec.seq, rec.sim_time_s, rec.event, rec.injection)
        elif isinstance(rec, TimelineRecord):
            w.write_timeline_event(rec)
        else:
            w.write_period(rec)
        for ev in gs.on_record(rec):
            if drop_event is not None and ev.seq == drop_event:
                continue
            w.write_gate_event(ev.seq, ev.sim_time_s, ev.gate, str(ev.verdict), ev.detail)
    result = gs.finish(run.end)
    summary = build_summary(run.info, run.end, result, dut_command="hil-controller",
                            firmware_version=0x0100, mcap_path=str(path))
    stored = json.loads(json.dumps(summary))
    if tamper is not None:
        tamper(stored)
    w.finish(run.end, stored if with_summary else None)
    return summary
