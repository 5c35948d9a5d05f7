"""What a pacer drives: the plant steppers and the orchestrator's services (protocols only)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hil.command import CommandTracker
from hil.errors import PlantError
from hil.frameport import FramePort
from hil.recorder import Recorder


class TickStepper(Protocol):
    """The plant one tick per call (``plant.realtime.TickStepper``)."""

    index: dict[str, int]

    def tick(self, iq_request_a: float, ambient_temp_k: float, wind_mps: float,
             target_speed_mps: float, *, rider_mode: float = 0.0,
             brake_force_n: float = 0.0) -> np.ndarray: ...


class PeriodStepper(Protocol):
    """The plant one control period per call, for LOCKSTEP (``plant.realtime.PeriodStepper``).

    ``iq_request_a`` holds one reference per tick; the result one output row per tick.
    """

    index: dict[str, int]

    def period(self, iq_request_a: np.ndarray, ambient_temp_k: float, wind_mps: float,
               target_speed_mps: float, *, rider_mode: float = 0.0,
               brake_force_n: float = 0.0) -> np.ndarray: ...


class SpanStepper(PeriodStepper, Protocol):
    """A period stepper that can also step fewer ticks (``plant.realtime.PeriodStepper``)."""

    def advance(self, iq_request_a: np.ndarray, n: int, ambient_temp_k: float, wind_mps: float,
                target_speed_mps: float, *, rider_mode: float = 0.0,
                brake_force_n: float = 0.0, commit: bool = True) -> np.ndarray: ...
    def commit(self) -> None: ...


Stepper = TickStepper | PeriodStepper | SpanStepper


@dataclass
class PlantInputs:
    """The plant inputs besides the current reference: the scenario's, and the rider's as
    the timeline's events change them (:meth:`hil.timeline.Timeline.drive`, at a period's
    start; the pacers read them at each step): the target speed (0 while the rider does
    not pedal), the rider's mode (plant.rider's) and the brake lever's force."""

    ambient_temp_k: float
    wind_mps: float
    target_speed_mps: float
    rider_mode: float = 0.0
    brake_force_n: float = 0.0


class RunLoop(Protocol):
    """The orchestrator's services a pacer calls (``hil.executive.Executive``)."""

    stop_requested: bool
    port: FramePort
    commands: CommandTracker
    # the run's records: hold() the frames back while a period closes, or defer() the
    # whole hand-off to the log and the gates until catch_up()
    recorder: Recorder

    @property
    def sim_ms(self) -> int: ...
    @sim_ms.setter
    def sim_ms(self, value: int) -> None: ...

    def transmit_period(self, run_state: str,
                        on_sent: Callable[[], None] | None = None) -> None:
        """Send everything due at the current sim time (sensor frames, then the clock).

        ``on_sent`` is called right after each frame went out.
        """

    def prepare_period(self, run_state: str, row: np.ndarray | None) -> list[Any]:
        """Encode the frames due at the current sim time from ``row`` (None: the latest)."""

    def reprepare(self, prepared: list[Any], row: np.ndarray) -> list[Any]:
        """The same frames, alive counters kept, for another plant output row."""

    def send_prepared(self, prepared: list[Any],
                      on_sent: Callable[[], None] | None = None) -> None:
        """Send frames prepared before; ``on_sent`` right after each one went out."""

    def reference(self) -> tuple[float, bool]:
        """The current reference for the tick starting now, and whether it is the safe state."""

    def finish_period(self, rows: np.ndarray, safe: bool, lateness_ns: list[int],
                      overruns: int, *, frame_lateness_ns: list[int] | None = None,
                      commands_late: int = 0, drift_ns: int = 0) -> None:
        """Emit the period's plant record (rows: one per tick, the last at the current time)."""

    def plant_failed(self, exc: PlantError) -> None: ...
    def housekeeping(self) -> None: ...
    def stop_on_fail(self) -> bool:
        """True (and the stop reason set) when a gate failed and the run should end."""

    def dut_alive(self) -> bool: ...
    def warn(self, message: str) -> None:
        """Write a warning into the run's MCAP log (the console has it already)."""
