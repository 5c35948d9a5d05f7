"""What the bench transmits, and when: the DBC cycle times turned into a per-tick schedule.

The schedule comes from the ``GenMsgCycleTime`` attributes of the bench's own
messages (node ``BENCH``), never from constants in code. A message with cycle
``C`` ms is due on every tick whose sim time is a multiple of ``C`` (phase 0),
and the messages due on one tick are sent in ascending frame ID, which is the
ICD's order: Wheel, Pedal, Motor, Battery, and ``BENCH_Clock`` last, so a
controller that has seen the clock frame has seen that period's sensor frames.

:func:`sensor_signals` maps one row of plant outputs to the physical signal
values of each sensor message, clamped to the DBC's signal ranges (a plant
value beyond the sensor's range saturates, as a real sensor does, instead of
raising inside the tick).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from hil.binding import Binding
from hil.binding import default as default_binding
from hil.codec import Codec
from hil.errors import DbcError

CLOCK_MESSAGE = "BENCH_Clock"
COMMAND_MESSAGE = "MCU_Command"
STATUS_MESSAGE = "MCU_Status"
RUN_STATE = {"IDLE": 0, "RUNNING": 1, "PAUSED": 2, "STOPPED": 3}
TIME_MODE_CODE = {"REALTIME": 0, "SCALED": 1, "LOCKSTEP": 2}

@dataclass(frozen=True)
class Schedule:
    """Transmission plan: ``cycle_ms`` per message, in send order within a tick."""

    messages: tuple[str, ...]  # ascending frame ID (ICD order)
    cycle_ms: tuple[int, ...]
    tick_ms: float

    @classmethod
    def from_codec(cls, codec: Codec, tick_s: float) -> Schedule:
        bench_msgs = [m for m in codec.db.messages if "BENCH" in m.senders]
        if not bench_msgs:
            raise DbcError("the DBC has no message sent by node BENCH")
        bench_msgs.sort(key=lambda m: m.frame_id)
        tick_ms = tick_s * 1000.0
        cycles = []
        for m in bench_msgs:
            cycle = codec.cycle_time_ms(m.name)
            if cycle <= 0 or abs(cycle / tick_ms - round(cycle / tick_ms)) > 1e-9:
                raise DbcError(f"{m.name}: GenMsgCycleTime {cycle} ms is not a whole number "
                               f"of {tick_ms} ms ticks")
            cycles.append(int(cycle))
        if bench_msgs[-1].name != CLOCK_MESSAGE:
            raise DbcError(f"{CLOCK_MESSAGE} must have the highest BENCH frame ID (sent last)")
        return cls(tuple(m.name for m in bench_msgs), tuple(cycles), tick_ms)

    @property
    def control_period_ms(self) -> int:
        """The clock frame's cycle: one controller step per period."""
        return self.cycle_ms[self.messages.index(CLOCK_MESSAGE)]

    def due(self, sim_time_ms: int) -> list[str]:
        """Messages due at this sim time (ms since start), in send order."""
        return [m for m, c in zip(self.messages, self.cycle_ms, strict=True)
                if sim_time_ms % c == 0]


class SignalMapper:
    """Plant output row -> clamped physical signal values, per sensor message.

    Which signal carries which plant output, and in which unit, is the binding's
    ``[sensors]`` table (``hil/binding.py``; default: the bench's own ICD).
    """

    def __init__(self, codec: Codec, index: Mapping[str, int],
                 binding: Binding | None = None) -> None:
        bound = binding if binding is not None else default_binding()
        # message -> (signal, column, scale, offset, low, high, wrap modulus or 0)
        self._rows: dict[str, list[tuple[str, int, float, float, float, float, int]]] = {}
        for s in bound.sensors:
            if s.column not in index:
                raise DbcError(f"plant output {s.column!r} (for {s.message}.{s.signal}) "
                               "is missing")
            sig = codec.db.get_message_by_name(s.message).get_signal_by_name(s.signal)
            lo = float(sig.minimum) if sig.minimum is not None else -np.inf
            hi = float(sig.maximum) if sig.maximum is not None else np.inf
            modulus = 2 ** sig.length if s.wraps else 0
            self._rows.setdefault(s.message, []).append(
                (s.signal, index[s.column], s.scale, s.offset, lo, hi, modulus))

    def signals(self, message: str, row: np.ndarray) -> dict[str, float]:
        out: dict[str, float] = {}
        for signal, col, scale, offset, lo, hi, modulus in self._rows.get(message, ()):
            value = float(row[col]) * scale + offset
            if modulus:
                out[signal] = float(int(value) % modulus)
            else:
                out[signal] = lo if value < lo else hi if value > hi else value
        return out


def clock_signals(run_state: str, sim_time_ms: int, time_mode: str, time_scale: int
                  ) -> dict[str, float]:
    return {
        "RunState": float(RUN_STATE[run_state]),
        "SimTime": float(sim_time_ms % 2**32),
        "TimeMode": float(TIME_MODE_CODE[time_mode]),
        "TimeScale": float(max(1, min(15, time_scale))),
    }
