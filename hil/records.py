"""The records a run is made of: what the executive emits, the MCAP log stores, and the gates read.

Live and offline gate evaluation must agree exactly, so the gates never see
anything but these records, in the order given by ``seq``: the executive
feeds them to the gates as it emits them, and ``hil check`` reads the very
same records back from the MCAP file and feeds them in ``seq`` order.

Times: ``sim_time_s`` is the scenario clock (0 at RunState RUNNING);
``wall_time_ns`` is ``time.monotonic_ns()`` of the bench process (or the bus's
receive timestamp converted to it), for latency figures only.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from hil.icdmap import IcdMap

DIRECTION_RX = "rx"  # controller -> bench (or any foreign frame seen on the bus)
DIRECTION_TX = "tx"  # bench -> controller


@dataclass(slots=True)
class FrameRecord:
    """One CAN frame, either direction, with its decode result.

    ``errors`` holds the names of :class:`hil.codec.FrameError` members found
    when decoding (empty for a good frame); ``counter_skipped`` is how many
    alive-counter values were skipped before this frame (0 when in sequence).
    """

    seq: int
    sim_time_s: float
    wall_time_ns: int
    direction: str
    arbitration_id: int
    is_extended_id: bool
    is_error_frame: bool
    is_remote_frame: bool
    dlc: int
    data: bytes
    message: str | None = None
    signals: dict[str, float] | None = None
    errors: tuple[str, ...] = ()
    counter_skipped: int = 0

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["data"] = self.data.hex()
        d["errors"] = list(self.errors)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> FrameRecord:
        d = dict(d)
        d["data"] = bytes.fromhex(d["data"])
        d["errors"] = tuple(d["errors"])
        return cls(**d)


@dataclass(slots=True)
class PeriodRecord:
    """The plant over one 10 ms control period (the bench's 100 Hz state record).

    Instantaneous values are taken at the end of the period; ``*_peak_abs_*``
    are the largest absolute values over the period's ticks, so a gate that
    reads these records misses no peak between samples. ``cross_up_*`` and
    ``cross_down_*`` give the exact (substep-localized) time and speed of a
    25.000 km/h crossing inside the period, NaN when there was none.
    ``iq_ref_a`` is the current reference the plant's power stage acted on
    (0 in the safe state); ``iq_a`` the true q-axis current.
    """

    seq: int
    sim_time_s: float
    speed_kmh: float
    position_m: float
    grade: float
    motor_torque_nm: float
    motor_torque_peak_abs_nm: float
    iq_a: float
    iq_peak_abs_a: float
    iq_ref_a: float
    motor_speed_rpm: float
    pedal_torque_nm: float
    cadence_rpm: float
    case_temp_k: float
    winding_temp_k: float
    pack_temp_k: float
    ambient_temp_k: float
    soc_pct: float
    pack_voltage_v: float
    pack_current_a: float
    safe_state: bool
    cross_up_time_s: float = math.nan
    cross_up_speed_kmh: float = math.nan
    cross_down_time_s: float = math.nan
    cross_down_speed_kmh: float = math.nan
    suppressed: tuple[str, ...] = ()
    tick_lateness_ns: tuple[int, ...] = ()
    tick_overruns: int = 0
    transport_drops: int = 0  # frames the kernel dropped at the bench's sockets (hil.transport)
    peer_drops: int = 0  # ... and at the other sockets of its network namespace
    energy_j: dict[str, float] = field(default_factory=dict)
    # paced modes (REALTIME, SCALED): how late each frame that opened the period went out (ns)
    frame_lateness_ns: tuple[int, ...] = ()
    commands_late: int = 0  # commands read only after the plant had stepped past their tick
    drift_ns: int = 0  # wall clock minus plant time when the period was closed
    controller_wait_ns: int = 0  # time the controller process waited for a CPU meanwhile

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["suppressed"] = list(self.suppressed)
        d["tick_lateness_ns"] = list(self.tick_lateness_ns)
        d["frame_lateness_ns"] = list(self.frame_lateness_ns)
        for k in ("cross_up_time_s", "cross_up_speed_kmh", "cross_down_time_s",
                  "cross_down_speed_kmh"):
            if math.isnan(d[k]):
                d[k] = None
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> PeriodRecord:
        d = dict(d)
        for k in ("cross_up_time_s", "cross_up_speed_kmh", "cross_down_time_s",
                  "cross_down_speed_kmh"):
            if d.get(k) is None:
                d[k] = math.nan
        d["suppressed"] = tuple(d["suppressed"])
        d["tick_lateness_ns"] = tuple(d["tick_lateness_ns"])
        d["frame_lateness_ns"] = tuple(d.get("frame_lateness_ns", ()))
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


@dataclass(slots=True)
class FaultRecord:
    """The start or end of a fault injection (:mod:`hil.inject`), numbered like the records.

    ``injection`` is :func:`hil.inject.apply.injection_json`'s dict plus ``start_s`` (the
    resolved start) and ``frames_disturbed`` (so far). On ``/bench/faults`` in the MCAP;
    the fault gates are fed it in ``seq`` order with the frames and periods.
    """

    seq: int
    sim_time_s: float
    event: str  # "start" | "end"
    injection: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        return {"seq": self.seq, "sim_time_s": self.sim_time_s, "event": self.event,
                "injection": self.injection}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> FaultRecord:
        return cls(seq=int(d["seq"]), sim_time_s=float(d["sim_time_s"]), event=str(d["event"]),
                   injection=dict(d["injection"]))


@dataclass(slots=True)
class TimelineRecord:
    """An event of the rider's timeline (:mod:`hil.timeline`) as the bench applied it,
    numbered like the records.

    ``kind`` is the ``[[event]]``'s (``stop_pedalling``, ``hmi``, ...), ``position_m``
    the plant's distance travelled when it was applied, ``detail`` its ``label``, its
    place in the scenario (``where``) and, for ``hmi``, the ``fields`` it set. On
    ``/bench/timeline`` in the MCAP; the gates are fed it in ``seq`` order.
    """

    seq: int
    sim_time_s: float
    kind: str
    position_m: float
    detail: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        return {"seq": self.seq, "sim_time_s": self.sim_time_s, "kind": self.kind,
                "position_m": self.position_m, "detail": self.detail}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TimelineRecord:
        return cls(seq=int(d["seq"]), sim_time_s=float(d["sim_time_s"]), kind=str(d["kind"]),
                   position_m=float(d["position_m"]), detail=dict(d["detail"]))


# what the gates are fed, in seq order
RunRecord = FrameRecord | PeriodRecord | FaultRecord | TimelineRecord


@dataclass(slots=True)
class Injection:
    """A timed sensor-frame drop-out: ``message`` is not sent for from_s <= t < to_s."""

    message: str
    from_s: float
    to_s: float


def run_periods(duration_s: float, control_period_ms: float) -> int:
    """How many control periods a run of ``duration_s`` has: whole periods, at least one
    (the bench runs the last one to its end)."""
    return max(1, math.ceil(duration_s * 1000.0 / control_period_ms - 1e-9))


@dataclass(slots=True)
class RunInfo:
    """What the gates need to know about the run before the first record."""

    scenario: str
    time_mode: str  # "REALTIME" | "SCALED" | "LOCKSTEP"
    time_scale: int
    tick_hz: float
    duration_s: float
    required_gates: tuple[str, ...]
    thresholds: dict[str, dict[str, float]]  # per-gate overrides from the scenario
    injections: tuple[Injection, ...] = ()
    # the binding's messages and signals (hil.icdmap); None: the bench's own ICD (a run
    # recorded before bindings, or a test that builds records by hand)
    icd: IcdMap | None = None
    # the MCAP holds every state_every-th period's record (a scenario's [log] state_hz):
    # 1, every period; above, the gates cannot be re-evaluated from the file
    state_every: int = 1
    # the rider at the start (ICD 1.1): the HMI state's fields (hil.hmi.HmiState; None: a
    # run recorded before it, the defaults), whether they pedal, and whether the bike's
    # brake levers all have cut-off switches (legal.md: the run-on limit and brake_cutoff)
    hmi: dict[str, Any] | None = None
    pedalling: bool = True
    brake_cutoff_switches: bool = False

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["required_gates"] = list(self.required_gates)
        d["injections"] = [asdict(i) for i in self.injections]
        d["icd"] = self.icd.to_json() if self.icd is not None else None
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> RunInfo:
        d = dict(d)
        d["required_gates"] = tuple(d["required_gates"])
        d["injections"] = tuple(Injection(**i) for i in d.get("injections", ()))
        d["icd"] = IcdMap.from_json(d["icd"]) if d.get("icd") else None
        return cls(**d)


@dataclass(slots=True)
class RunEnd:
    """Bench counters at the end of a run (the last record of every run)."""

    seq: int
    sim_time_s: float
    wall_duration_s: float
    frames_rx: int
    frames_tx: int
    frames_dropped: int  # frames the bench failed to send or had to discard
    overruns: int
    stop_reason: str  # "completed" | "stop_on_fail" | "interrupted" | "controller_lost" | ...

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> RunEnd:
        return cls(**d)
