"""The run's records, assembled and numbered: frames both ways, one plant record per period.

Every record of a run is made here, live or in a test: :func:`tx_frame_record`
and :func:`rx_frame_record` for frames, :func:`period_record` for the plant's
10 ms record from the ticks' output rows. :class:`Recorder` numbers them in
``seq`` order and hands each to the log sink and the gates; frames of the IDLE
handshake wait in a buffer until the scenario clock starts and then get their
negative sim times (the wall time before RunState RUNNING).

The hand-off can wait (:meth:`Recorder.defer` until :meth:`Recorder.catch_up`):
the records are numbered at once and handed on later in the same order, with the
log lines and jobs queued among them (:meth:`Recorder.log`, :meth:`Recorder.later`),
so the sink and the gates see exactly what they would have seen at once. LOCKSTEP
hands a period's records over while the controller works on the next period.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from functools import partial
from typing import TYPE_CHECKING, Any, Protocol

import can
import numpy as np

from hil.codec import Codec, Decoded
from hil.records import (
    DIRECTION_RX,
    DIRECTION_TX,
    FaultRecord,
    FrameRecord,
    PeriodRecord,
    RunEnd,
    RunInfo,
    RunRecord,
    TimelineRecord,
)

if TYPE_CHECKING:
    from hil.timeline import Event

log = logging.getLogger(__name__)

# plant output columns a period record is made of (plant.realtime's output row)
PERIOD_COLUMNS = (
    "speed_kmh", "position_m", "grade", "motor_torque_nm", "motor_torque_peak_abs_nm",
    "iq_a", "iq_peak_abs_a", "iq_ref_a", "motor_speed_rpm", "pedal_torque_nm",
    "cadence_rpm", "case_temp_k", "winding_temp_k", "pack_temp_k", "ambient_temp_k",
    "soc_pct", "pack_voltage_v", "pack_current_a", "cross_up", "cross_up_time_s",
    "cross_up_speed_kmh", "cross_down", "cross_down_time_s", "cross_down_speed_kmh")
ENERGY_PREFIX = "e_"  # energy-audit columns (J), copied into PeriodRecord.energy_j


class RecordSink(Protocol):
    """Where records go besides the gates (``hil.mcaplog.sink.ProcessLogSink`` or a null sink)."""

    def write_frame(self, rec: FrameRecord) -> None: ...
    def write_period(self, rec: PeriodRecord) -> None: ...
    def write_gate_event(self, seq: int, sim_time_s: float, gate: str, verdict: str,
                         detail: dict[str, Any]) -> None: ...
    def write_gate_status(self, seq: int, sim_time_s: float, statuses: dict[str, str]) -> None: ...
    def write_log(self, sim_time_s: float, level: int, name: str, message: str) -> None: ...
    def write_fault_event(self, seq: int, sim_time_s: float, event: str,
                          injection: dict[str, Any]) -> None: ...
    def write_timeline_event(self, rec: TimelineRecord) -> None: ...
    def flush(self) -> None: ...


class LogSink(RecordSink, Protocol):
    """A run's whole log: a :class:`RecordSink` with its life cycle.

    ``hil.mcaplog.sink.ProcessLogSink`` (the MCAP file, written by a child process) or
    ``hil.mcaplog.sink.NullLogSink`` (``--no-log``): ``start`` before the first record,
    then ``finish`` with the run end (and the summary, if there is one) or ``abort``.
    """

    def start(self, info: RunInfo) -> None: ...
    def finish(self, end: RunEnd, summary: dict[str, Any] | None = None) -> None: ...
    def abort(self) -> None: ...


class GateFeed(Protocol):
    """The live gate evaluator (``hil.gates.GateSet``)."""

    @property
    def failed(self) -> bool: ...

    def on_record(self, rec: RunRecord) -> list[Any]: ...
    def live(self) -> dict[str, Any]: ...
    def status(self) -> dict[str, str]: ...


def tx_frame_record(name: str, signals: Mapping[str, float], msg: can.Message,
                    sim_time_s: float, wall_time_ns: int, codec: Codec) -> FrameRecord:
    """A frame the bench sent: its signals plus the E2E CRC and counter it carried."""
    data = bytes(msg.data)
    if not codec.knows(name):  # foreign traffic the bench sends (a fault injection's flood)
        return FrameRecord(
            seq=0, sim_time_s=sim_time_s, wall_time_ns=wall_time_ns, direction=DIRECTION_TX,
            arbitration_id=msg.arbitration_id, is_extended_id=bool(msg.is_extended_id),
            is_error_frame=False, is_remote_frame=False, dlc=msg.dlc, data=data, message=name,
            signals=None)
    sig = dict(signals)
    prot = codec.protection(name)
    if len(data) == codec.db.get_message_by_name(name).length:  # not a dlc fault's frame
        if prot.crc_signal is not None:
            sig[prot.crc_signal] = float(data[prot.crc_byte])
        if prot.counter_signal is not None:
            sig[prot.counter_signal] = float(codec.counter_in(name, data) or 0)
    return FrameRecord(
        seq=0, sim_time_s=sim_time_s, wall_time_ns=wall_time_ns, direction=DIRECTION_TX,
        arbitration_id=msg.arbitration_id, is_extended_id=bool(msg.is_extended_id),
        is_error_frame=False,
        is_remote_frame=False, dlc=msg.dlc, data=data, message=name, signals=sig)


def rx_frame_record(msg: can.Message, decoded: Decoded, sim_time_s: float,
                    wall_time_ns: int) -> FrameRecord:
    """A frame the bench received, with the codec's verdict on it."""
    return FrameRecord(
        seq=0, sim_time_s=sim_time_s, wall_time_ns=wall_time_ns, direction=DIRECTION_RX,
        arbitration_id=msg.arbitration_id, is_extended_id=bool(msg.is_extended_id),
        is_error_frame=bool(msg.is_error_frame), is_remote_frame=bool(msg.is_remote_frame),
        dlc=int(msg.dlc), data=bytes(msg.data), message=decoded.message,
        signals=decoded.signals, errors=tuple(e.name for e in decoded.errors),
        counter_skipped=decoded.counter_skipped)


class PeriodColumns:
    """Where each period-record quantity sits in a plant output row."""

    def __init__(self, index: Mapping[str, int]) -> None:
        missing = [c for c in PERIOD_COLUMNS if c not in index]
        if missing:
            raise KeyError(f"plant output row lacks {', '.join(missing)}")
        self.col = {name: index[name] for name in PERIOD_COLUMNS}
        self.energy = [(k, i) for k, i in index.items() if k.startswith(ENERGY_PREFIX)]
        self.peak_cols = [index["motor_torque_peak_abs_nm"], index["iq_peak_abs_a"]]
        self.cross_cols = [index["cross_up"], index["cross_down"]]


def period_record(cols: PeriodColumns, rows: np.ndarray, *, seq: int, sim_time_s: float,
                  safe_state: bool, suppressed: tuple[str, ...] = (),
                  tick_lateness_ns: tuple[int, ...] = (), tick_overruns: int = 0,
                  transport_drops: int = 0, peer_drops: int = 0,
                  frame_lateness_ns: tuple[int, ...] = (), commands_late: int = 0,
                  drift_ns: int = 0, controller_wait_ns: int = 0) -> PeriodRecord:
    """The plant record of one period from its ticks' output rows (one row per tick).

    Instantaneous values are the last tick's; peaks the largest over the ticks;
    a 25 km/h crossing is the first tick that saw one (its localized time and speed).
    """
    c = cols.col
    last = rows[-1].tolist()  # one conversion: Python floats for every field
    peaks = rows[:, cols.peak_cols].max(axis=0).tolist()
    seen = rows[:, cols.cross_cols] > 0.5
    up_at = int(seen[:, 0].argmax()) if seen[:, 0].any() else -1
    down_at = int(seen[:, 1].argmax()) if seen[:, 1].any() else -1

    def at(tick: int, column: str) -> float:
        return float(rows[tick, c[column]]) if tick >= 0 else math.nan

    return PeriodRecord(
        seq=seq, sim_time_s=sim_time_s,
        speed_kmh=last[c["speed_kmh"]], position_m=last[c["position_m"]],
        grade=last[c["grade"]], motor_torque_nm=last[c["motor_torque_nm"]],
        motor_torque_peak_abs_nm=peaks[0],
        iq_a=last[c["iq_a"]], iq_peak_abs_a=peaks[1],
        iq_ref_a=last[c["iq_ref_a"]], motor_speed_rpm=last[c["motor_speed_rpm"]],
        pedal_torque_nm=last[c["pedal_torque_nm"]],
        cadence_rpm=last[c["cadence_rpm"]], case_temp_k=last[c["case_temp_k"]],
        winding_temp_k=last[c["winding_temp_k"]],
        pack_temp_k=last[c["pack_temp_k"]],
        ambient_temp_k=last[c["ambient_temp_k"]], soc_pct=last[c["soc_pct"]],
        pack_voltage_v=last[c["pack_voltage_v"]],
        pack_current_a=last[c["pack_current_a"]], safe_state=bool(safe_state),
        cross_up_time_s=at(up_at, "cross_up_time_s"),
        cross_up_speed_kmh=at(up_at, "cross_up_speed_kmh"),
        cross_down_time_s=at(down_at, "cross_down_time_s"),
        cross_down_speed_kmh=at(down_at, "cross_down_speed_kmh"),
        suppressed=suppressed, tick_lateness_ns=tick_lateness_ns, tick_overruns=tick_overruns,
        transport_drops=transport_drops, peer_drops=peer_drops,
        energy_j={k: last[i] for k, i in cols.energy},
        frame_lateness_ns=frame_lateness_ns, commands_late=commands_late, drift_ns=drift_ns,
        controller_wait_ns=controller_wait_ns)


class Recorder:
    """Numbers the run's records and hands them to the log sink and the gates, in order."""

    def __init__(self, sink: RecordSink, gates: GateFeed, *, state_every: int = 1) -> None:
        self.sink, self.gates = sink, gates
        self.state_every = state_every  # periods per logged plant record ([log] state_hz)
        self._periods = 0
        self.seq = 0
        self.running = False
        self._pre_run: list[FrameRecord] = []
        self._held: list[FrameRecord] | None = None
        self._queue: list[Callable[[], None]] | None = None  # deferred hand-offs, in order

    def next_seq(self) -> int:
        self.seq += 1
        return self.seq

    def frame(self, rec: FrameRecord) -> None:
        """Record a frame: at once while running, at the clock's start before it."""
        if not self.running:
            self._pre_run.append(rec)
            return
        if self._held is not None:
            self._held.append(rec)
            return
        rec.seq = self.next_seq()
        self.emit(rec)

    def hold(self) -> None:
        """Keep frames back until :meth:`release` (records made meanwhile go first)."""
        self._held = []

    def release(self) -> None:
        held, self._held = self._held or [], None
        for rec in held:
            rec.seq = self.next_seq()
            self.emit(rec)

    def start_clock(self, now_ns: int) -> None:
        """RunState RUNNING from ``now_ns``: the handshake's frames get negative sim times."""
        self.running = True
        for rec in self._pre_run:
            rec.sim_time_s = (rec.wall_time_ns - now_ns) / 1e9
            rec.seq = self.next_seq()
            self.emit(rec)
        self._pre_run.clear()

    def fault(self, sim_time_s: float, event: str, injection: dict[str, Any]) -> None:
        """The start or end of a fault injection: numbered, logged, and fed to the gates."""
        self.emit(FaultRecord(self.next_seq(), sim_time_s, event, injection))

    def timeline(self, sim_time_s: float, kind: str, position_m: float,
                 detail: dict[str, Any]) -> None:
        """An event of the rider's timeline, as applied: numbered, logged, fed to the gates."""
        self.emit(TimelineRecord(self.next_seq(), sim_time_s, kind, position_m, detail))

    def timeline_event(self, sim_time_s: float, position_m: float, event: Event) -> None:
        """:meth:`timeline` for one applied :class:`~hil.timeline.Event`, and a log line."""
        self.timeline(sim_time_s, event.kind, position_m, event.record_detail())
        log.info("event at %.3f s: %s", sim_time_s, event.label())
        self.log(sim_time_s, logging.INFO, "hil.timeline", f"event: {event.label()}")

    # ------------------------------------------------------------ deferred hand-off
    def defer(self) -> None:
        """Queue every hand-off from now on, until :meth:`catch_up`."""
        if self._queue is None:
            self._queue = []

    def later(self, job: Callable[[], None]) -> None:
        """Run ``job`` now, or in its turn after the records queued before it."""
        if self._queue is None:
            job()
        else:
            self._queue.append(job)

    def catch_up(self) -> None:
        """Hand on everything queued since :meth:`defer`, in order; no more queuing."""
        queue, self._queue = self._queue, None
        for job in queue or ():
            job()

    def log(self, sim_time_s: float, level: int, name: str, message: str) -> None:
        """A line of the run's log, in its place among the records."""
        self.later(partial(self.sink.write_log, sim_time_s, level, name, message))

    def emit(self, rec: RunRecord) -> None:
        """Hand a numbered record to the log sink and the gates (queued while deferred)."""
        if self._queue is not None:
            self._queue.append(partial(self._hand_off, rec))
            return
        self._hand_off(rec)

    def _hand_off(self, rec: RunRecord) -> None:
        if isinstance(rec, FrameRecord):
            self.sink.write_frame(rec)
        elif isinstance(rec, FaultRecord):
            self.sink.write_fault_event(rec.seq, rec.sim_time_s, rec.event, rec.injection)
        elif isinstance(rec, TimelineRecord):
            self.sink.write_timeline_event(rec)
        else:
            if self._periods % self.state_every == 0:
                self.sink.write_period(rec)
            self._periods += 1
        for ev in self.gates.on_record(rec):
            self.sink.write_gate_event(ev.seq, ev.sim_time_s, ev.gate, str(ev.verdict), ev.detail)
            log.info("gate %s -> %s at %.3f s %s", ev.gate, ev.verdict, ev.sim_time_s, ev.detail)
            self.sink.write_log(ev.sim_time_s, logging.WARNING if str(ev.verdict) == "FAIL"
                                else logging.INFO, "hil.gates",
                                f"{ev.gate}: {ev.verdict} {ev.detail}")
