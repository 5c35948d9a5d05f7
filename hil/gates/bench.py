"""``bench_health`` (a bench gate): no overrun, frame lateness when paced, no frame lost."""

from __future__ import annotations

from typing import Any, ClassVar

from hil.gates.base import Gate
from hil.gates.quantiles import Quantiles
from hil.records import DIRECTION_RX, FrameRecord, PeriodRecord, RunEnd


class BenchHealth(Gate):
    """The bench itself: overruns <= ``max_overruns``, frame lateness p99 (paced), frames lost.

    In the paced modes (REALTIME, SCALED) lateness is every frame's ``frame_lateness_ns``
    from the plant records: how late it went out against its due time on the schedule
    (p50/p99/max in microseconds: streaming percentiles that keep no value per tick or
    frame, to 1 us below 10 ms and 1 % above, the max exact, :mod:`hil.gates.quantiles`);
    its p99 is judged. LOCKSTEP
    has no deadlines: there the figure is the ticks' (all zero), reported, not judged. The
    tick figures (``tick_lateness_us``: when each tick was computed against the end of its
    wall-clock interval), the command-apply figure (``commands_late``: commands read only
    after the plant had stepped past the tick they arrived in), the plant-to-wall drift and
    the time the controller waited for a CPU are reported. Overruns (a paced frame more than
    a tick late): the larger of the periods' ``tick_overruns`` sum and ``RunEnd.overruns``;
    they fail the gate as soon as a period shows more than allowed. Frames dropped
    (``RunEnd.frames_dropped``: sends that failed, receives that errored) are judged at the
    end, together with the frames the kernel dropped at the bench's own sockets
    (``transport_drops``, summed over the periods; udp_multicast and socketcan, see
    :mod:`hil.transport`); drops at the other sockets of the namespace (the controller's)
    are reported as ``peer_drops`` and not judged here. The RX/TX counts are the bench's own
    counters; the numbers of frame records seen are reported beside them
    (``rx_records``/``tx_records``) so a log that lost frames shows. Received frames that
    failed to decode cleanly (a foreign node's frame with an unknown ID, a wrong DLC, a bad
    CRC, ...) are counted by error kind in ``rx_invalid_by_error``, whichever node sent
    them: they are reported, not judged here (``e2e_integrity`` judges the controller's).
    The bench cannot excuse itself: never INCONCLUSIVE. NOT_EXERCISED: no plant record (the
    run never ticked).
    """

    name = "bench_health"
    defaults: ClassVar[dict[str, float]] = {
        "lateness_p99_max_us": 200.0,
        "max_overruns": 0.0,
        "max_frames_dropped": 0.0,
    }
    positive = frozenset({"lateness_p99_max_us"})
    non_negative = frozenset({"max_overruns", "max_frames_dropped"})
    all_frames = True

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # streaming percentiles, 1 us resolution below 10 ms (hil/gates/quantiles.py)
        self.lateness_ns = Quantiles()  # ticks
        self.frame_lateness_ns = Quantiles()
        self.drift_ns = Quantiles()
        self.commands_late = 0
        self.controller_wait_ns = 0
        self.controller_wait_max_ns = 0
        self.overruns = 0
        self.transport_drops = 0
        self.peer_drops = 0
        self.rx_records = 0
        self.tx_records = 0
        self.rx_invalid = 0
        self.rx_invalid_by_error: dict[str, int] = {}
        self.end: RunEnd | None = None
        self.overrun_failed = False
        self.paced = self.ctx.info.time_mode.upper() in ("REALTIME", "SCALED")
        self._overrun_problem = "frame overrun" if self.paced else "tick overrun"

    def on_frame(self, rec: FrameRecord) -> None:
        if rec.direction == DIRECTION_RX:
            self.rx_records += 1
            if rec.errors:
                self.rx_invalid += 1
                for e in rec.errors:
                    self.rx_invalid_by_error[e] = self.rx_invalid_by_error.get(e, 0) + 1
        else:
            self.tx_records += 1

    def on_period(self, rec: PeriodRecord) -> None:
        self.exercise(rec.seq, rec.sim_time_s)
        self.lateness_ns.extend(rec.tick_lateness_ns)
        self.frame_lateness_ns.extend(rec.frame_lateness_ns)
        if self.paced:
            self.drift_ns.add(rec.drift_ns)
        self.commands_late += rec.commands_late
        self.controller_wait_ns += rec.controller_wait_ns
        self.controller_wait_max_ns = max(self.controller_wait_max_ns, rec.controller_wait_ns)
        self.overruns += rec.tick_overruns
        self.transport_drops += rec.transport_drops
        self.peer_drops += rec.peer_drops
        if not self.overrun_failed and self.overruns > self.th["max_overruns"]:
            self.overrun_failed = True
            self.violate(rec.seq, rec.sim_time_s, {
                "problem": self._overrun_problem, "overruns": self.overruns,
                "max_overruns": self.th["max_overruns"]})

    def close(self, end: RunEnd) -> None:
        self.end = end
        if not self.exercised:
            return
        overruns = max(self.overruns, end.overruns)
        if not self.overrun_failed and overruns > self.th["max_overruns"]:
            self.overrun_failed = True
            self.violate(end.seq, end.sim_time_s, {
                "problem": self._overrun_problem, "overruns": overruns,
                "max_overruns": self.th["max_overruns"]})
        if end.stop_reason == "bench_starved":
            self.violate(end.seq, end.sim_time_s, {
                "problem": "the machine starved the controller of CPU: the run was stopped",
                "stop_reason": end.stop_reason})
        if end.frames_dropped + self.transport_drops > self.th["max_frames_dropped"]:
            self.violate(end.seq, end.sim_time_s, {
                "problem": "frames lost by the bench", "frames_dropped": end.frames_dropped,
                "transport_drops": self.transport_drops,
                "max_frames_dropped": self.th["max_frames_dropped"]})
        if self.paced:
            p99 = self.lateness_us()[1]
            if p99 is not None and p99 > self.th["lateness_p99_max_us"]:
                self.violate(end.seq, end.sim_time_s, {
                    "problem": "frame lateness p99 above the limit", "lateness_p99_us": p99,
                    "lateness_p99_max_us": self.th["lateness_p99_max_us"]})

    def lateness_us(self) -> list[float | None]:
        """p50/p99/max of the judged lateness: the frames' when paced, else the ticks'."""
        return _us(self.frame_lateness_ns if self.paced else self.lateness_ns)

    def figures(self) -> dict[str, Any]:
        p50, p99, pmax = self.lateness_us()
        end = self.end
        t50, t99, tmax = _us(self.lateness_ns)
        d50, d99, dmax = _us(self.drift_ns)
        paced = {
            "frames_paced": len(self.frame_lateness_ns),
            "tick_lateness_us": {"p50": t50, "p99": t99, "max": tmax},
            "commands_late": self.commands_late,
            "drift_us": {"p50": d50, "p99": d99, "max": dmax},
            "controller_wait_ms": {"total": self.controller_wait_ns / 1e6,
                                   "max_period": self.controller_wait_max_ns / 1e6},
        } if self.paced else {}
        return {
            "lateness_us": {"p50": p50, "p99": p99, "max": pmax},
            "lateness_judged": self.paced,
            **paced,
            "ticks": len(self.lateness_ns),
            "overruns": max(self.overruns, end.overruns if end else 0),
            "frames_rx": end.frames_rx if end else None,
            "frames_tx": end.frames_tx if end else None,
            "frames_dropped": end.frames_dropped if end else None,
            "transport_drops": self.transport_drops,
            "peer_drops": self.peer_drops,
            "rx_records": self.rx_records,
            "tx_records": self.tx_records,
            "rx_invalid": self.rx_invalid,
            "rx_invalid_by_error": dict(sorted(self.rx_invalid_by_error.items())),
            "bench_fault_periods": self.ctx.bench_fault_count,
            "stop_reason": end.stop_reason if end else None,
        }


def _us(values_ns: Quantiles) -> list[float | None]:
    return [None if v is None else v / 1e3 for v in values_ns.percentiles([50.0, 99.0, 100.0])]
