"""What the bench sends each period: the due frames, encoded ahead of their send if need be.

The schedule (:mod:`hil.txschedule`) says which frames are due at a sim time;
:class:`Transmitter` builds them from a plant output row (the sensor frames,
clamped to their DBC ranges), the clock's state and the rider's HMI state (the
timeline's events due by the period's start applied first, :mod:`hil.timeline`),
withholds what a drop-out suppresses, encodes them with fresh alive counters and CRCs
(:meth:`Transmitter.prepare`), and sends them in ICD order
(:meth:`Transmitter.send`). A paced bench prepares a period's frames before
their due time and, when a command changed the plant meanwhile, prepares them
again for the new row with the same counters (:meth:`Transmitter.reprepare`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import can
import numpy as np

from hil.codec import Codec
from hil.command import CommandTracker
from hil.dropouts import DropoutPlan
from hil.errors import ConfigError
from hil.frameport import FramePort
from hil.hmi import HmiSignals, HmiState
from hil.inject.apply import FLOOD_NAME, Injector
from hil.pacers.base import PlantInputs
from hil.timeline import Event, Timeline
from hil.txschedule import ClockSignals, Schedule, SignalMapper

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Prepared:
    """A frame encoded ahead of its send."""

    name: str
    signals: dict[str, float]
    msg: can.Message
    disturbed: bool = False  # a fault injection made it (hil.inject): sent as it is


class Transmitter:
    """Builds, encodes and sends the bench's frames of one period."""

    def __init__(self, codec: Codec, port: FramePort, schedule: Schedule, mapper: SignalMapper,
                 clock: ClockSignals | None, dropouts: DropoutPlan, commands: CommandTracker, *,
                 time_mode: str, time_scale: int, hmi: HmiSignals | None = None,
                 hmi_state: HmiState | None = None, injector: Injector | None = None,
                 columns: Mapping[str, int] | None = None,
                 timeline: Timeline | None = None, plant_inputs: PlantInputs | None = None,
                 on_event: Callable[[float, float, Event], None] | None = None) -> None:
        self.codec, self.port, self.schedule, self.mapper = codec, port, schedule, mapper
        self.clock = clock
        self._clock_name = clock.message if clock is not None else None
        self.hmi = hmi
        self._hmi_name = hmi.message if hmi is not None else None
        self.hmi_state = hmi_state if hmi_state is not None else HmiState()  # what it says now
        self.injector = injector
        self.timeline = timeline
        self.on_event = on_event  # (t_s, position_m, event) for each timeline event applied
        self.plant_inputs = plant_inputs  # the rider's inputs the timeline sets
        cols = columns or {}
        self._position_col = cols.get("position_m")
        # the plant output columns the injections' when conditions read (name -> column)
        wanted = injector.condition_outputs if injector is not None else ()
        lacking = [name for name in wanted if name not in cols]
        if lacking:
            raise ConfigError(f"a fault injection's when condition reads "
                              f"{', '.join(lacking)}, which the plant does not output")
        self._condition_cols = {name: cols[name] for name in wanted}
        self.dropouts, self.commands = dropouts, commands
        self.time_mode, self.time_scale = time_mode, time_scale

    def prepare(self, run_state: str, schedule_ms: int, sim_ms: int, row: np.ndarray,
                running: bool) -> list[Prepared]:
        """The frames due at ``schedule_ms`` on the schedule, the clock saying ``sim_ms``.

        While ``running``, drop-outs active at ``sim_ms`` withhold their frames.
        """
        t_s = sim_ms / 1000.0
        out: list[Prepared] = []
        injector = self.injector if running else None
        period_s = self.schedule.control_period_ms / 1000.0
        if running and self.timeline is not None:
            self.update_timeline(t_s, row)
        if injector is not None:
            self.update_injections(t_s, row)
        for name in self.schedule.due(schedule_ms):
            if name == self._clock_name and self.clock is not None:
                signals = self.clock.signals(run_state, sim_ms, self.time_mode, self.time_scale)
            elif running and self.dropouts.suppressed(name, t_s):
                continue
            elif name == self._hmi_name and self.hmi is not None:
                signals = self.hmi.signals(self.hmi_state)
            else:
                signals = self.mapper.signals(name, row)
            if injector is not None and injector.disturbs(name):
                # inside an injection the frame is sent as disturbed (REALTIME does not
                # re-make it for a later row: its values are the row it was made from)
                hit = injector.active(name, t_s)
                out.extend(Prepared(name, s, m, disturbed=hit)
                           for s, m in injector.frames(name, signals, t_s))
                continue
            out.append(Prepared(name, signals, self.codec.encode(name, signals)))
        if injector is not None:  # late frames go out after the period's own, then a flood
            out.extend(Prepared(name, s, m, disturbed=True)
                       for name, s, m in injector.delayed(t_s, period_s))
            out.extend(Prepared(FLOOD_NAME, {}, m, disturbed=True)
                       for m in injector.flood(t_s, period_s))
        return out

    def _position_m(self, row: np.ndarray) -> float:
        return float(row[self._position_col]) if self._position_col is not None else 0.0

    def update_injections(self, t_s: float, row: np.ndarray) -> None:
        """Start and end the fault injections due by ``t_s`` (idempotent)."""
        if self.injector is not None:
            outputs = {name: float(row[i]) for name, i in self._condition_cols.items()}
            self.injector.update(t_s, self._position_m(row), outputs)

    def update_timeline(self, t_s: float, row: np.ndarray) -> None:
        """Apply the timeline's events due by ``t_s``: the HMI frame says the new state from
        this period on, the plant's rider inputs are set (:meth:`Timeline.drive`) and
        ``on_event`` is told of each."""
        if self.timeline is None:
            return
        position = self._position_m(row)
        due = self.timeline.due(t_s, position)
        if not due:
            return
        self.hmi_state = self.timeline.hmi
        if self.plant_inputs is not None:  # the rider's state after the last of them
            self.timeline.drive(self.plant_inputs)
        if self.on_event is not None:
            for event in due:
                self.on_event(t_s, position, event)

    def withheld(self, t_s: float) -> tuple[str, ...]:
        """The messages withheld on purpose at ``t_s``: drop-outs and fault drops."""
        dropped = self.injector.dropping(t_s) if self.injector is not None else ()
        return tuple(dict.fromkeys(self.dropouts.active(t_s) + dropped))

    def finish(self, t_s: float, warn: Callable[[str], None]) -> None:
        """The run ended at ``t_s``: end the injections, ``warn`` of any that hit nothing."""
        if self.injector is None:
            return
        for label in self.injector.finish(t_s):
            what = f"fault injection disturbed no frame: {label}"
            log.warning("%s", what)
            warn(what)

    def reprepare(self, prepared: list[Prepared], row: np.ndarray) -> list[Prepared]:
        """The same frames (same alive counters) for another plant output row."""
        out = []
        for p in prepared:
            if p.disturbed or p.name in (self._clock_name, self._hmi_name):  # not re-made
                out.append(p)
                continue
            signals = self.mapper.signals(p.name, row)
            out.append(Prepared(p.name, signals, self.codec.encode(
                p.name, signals, counter=self.codec.counter_in(p.name, p.msg.data))))
        return out

    def send(self, prepared: list[Prepared], on_sent: Callable[[], None] | None = None) -> None:
        """Send in order, ``on_sent`` right after each frame went out; then record them.

        The records are made once the whole burst is out (:meth:`FramePort.transmit`),
        so the controller works on the period while the bench does its bookkeeping.
        """
        sent = []
        for p in prepared:
            out = self.port.transmit(p.name, p.msg)
            if out is None:
                continue
            sent.append((out, p))
            if on_sent is not None and p.name != FLOOD_NAME:  # a flood has no schedule
                on_sent()
        for out, p in sent:
            data = self.port.record_sent(out, p.signals)
            if p.name == self._clock_name:
                self.commands.clock_sent(self.codec.counter_in(p.name, data))
