"""Sensor-loss supervision of the reference controller (ICD "Behaviour", sensor loss).

For every 10 ms sensor message (``BENCH_Wheel``, ``BENCH_Pedal``, ``BENCH_Motor``)
the monitor keeps the time of the last valid frame and the start of the current
healthy streak, on the controller's time base in milliseconds (SimTime in the
clock-slaved modes, the monotonic wall clock in REALTIME):

    timeout      : now - last_valid_ms > timeout_ms (50 ms)      -> FAULT, SENSOR_TIMEOUT
    E2E error    : a frame with a bad CRC, a stale (repeated) counter or a wrong DLC
                                                                  -> FAULT, E2E_ERROR
    gap          : two consecutive valid frames more than gap_ms apart (1.5 cycles)
    recovery     : every sensor has a healthy streak (no gap, no E2E error, no timeout)
                   of at least recovery_ms (500 ms)              -> FaultCode NONE

The fault code is the cause that started the fault; it is cleared only by a
recovery. ``ignore_timeout`` (the ``ignore-sensor-timeout`` fault variant)
leaves timeouts unreported; E2E errors still lead to FAULT.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

logger = logging.getLogger(__name__)

FAULT_NONE = 0
FAULT_SENSOR_TIMEOUT = 1
FAULT_E2E_ERROR = 2
FAULT_HMI_TIMEOUT = 6  # ICD 1.1
CODE_NAMES = {FAULT_SENSOR_TIMEOUT: "SENSOR_TIMEOUT", FAULT_E2E_ERROR: "E2E_ERROR",
              FAULT_HMI_TIMEOUT: "HMI_TIMEOUT"}

SENSOR_TIMEOUT_MS = 50.0  # ICD: "missing for more than 50 ms"
SENSOR_RECOVERY_MS = 500.0  # ICD: "arrived valid for 0.5 s without a gap"


@dataclass
class _Track:
    last_valid_ms: float
    gap_ms: float
    timeout_ms: float
    code: int  # the fault code of its timeout
    streak_start_ms: float | None = None
    timed_out: bool = False


class SensorMonitor:
    """Tracks sensor-frame health and derives the controller's sensor fault code."""

    def __init__(
        self,
        names: Sequence[str],
        *,
        cycle_ms: float = 10.0,
        timeout_ms: float = SENSOR_TIMEOUT_MS,
        recovery_ms: float = SENSOR_RECOVERY_MS,
        ignore_timeout: bool = False,
    ) -> None:
        if not names:
            raise ValueError("SensorMonitor needs at least one sensor message name")
        self.names = tuple(names)
        self.gap_ms = 1.5 * cycle_ms
        self.timeout_ms = timeout_ms
        self.recovery_ms = recovery_ms
        self.ignore_timeout = ignore_timeout
        self.fault_code = FAULT_NONE
        self._tracks: dict[str, _Track] | None = None
        # name -> (gap_ms, timeout_ms, timeout code): the 10 ms sensors, and what add() adds
        self._specs = {name: (self.gap_ms, timeout_ms, FAULT_SENSOR_TIMEOUT) for name in names}

    def add(self, name: str, *, cycle_ms: float, timeout_ms: float, code: int) -> None:
        """Supervise one more message (ICD 1.1: ``BENCH_HMI``, its own timeout and code)."""
        self._specs[name] = (1.5 * cycle_ms, timeout_ms, code)
        self.names = (*self.names, name)

    @property
    def started(self) -> bool:
        return self._tracks is not None

    def start(self, now_ms: float) -> None:
        """Begin supervision: every sensor counts as last seen at ``now_ms`` (no streak yet)."""
        self._tracks = {name: _Track(now_ms, *spec) for name, spec in self._specs.items()}

    def _track(self, name: str) -> _Track:
        if self._tracks is None:
            raise RuntimeError("SensorMonitor.start() must be called before frames are fed")
        return self._tracks[name]

    def valid_frame(self, name: str, t_ms: float) -> None:
        """A frame of ``name`` arrived intact at ``t_ms``."""
        track = self._track(name)
        gap = t_ms - track.last_valid_ms > track.gap_ms
        if track.streak_start_ms is None or gap or track.timed_out:
            track.streak_start_ms = t_ms
        track.timed_out = False
        track.last_valid_ms = max(track.last_valid_ms, t_ms)

    def e2e_error(self, name: str, t_ms: float, what: str) -> None:
        """A frame of ``name`` arrived with a bad CRC, a stale counter or a wrong length."""
        track = self._track(name)
        track.streak_start_ms = None
        if self.fault_code == FAULT_NONE:
            logger.warning("sensor %s: %s at %.1f ms -> FAULT (E2E_ERROR)", name, what, t_ms)
            self.fault_code = FAULT_E2E_ERROR

    def evaluate(self, now_ms: float) -> int:
        """Apply timeouts and recovery at ``now_ms``; return the current fault code."""
        if self._tracks is None:
            return self.fault_code
        for name, track in self._tracks.items():
            missing_ms = now_ms - track.last_valid_ms
            if missing_ms > track.timeout_ms:
                track.streak_start_ms = None
                if not track.timed_out:
                    track.timed_out = True
                    logger.info("sensor %s missing for %.1f ms", name, missing_ms)
                if self.fault_code == FAULT_NONE and not self.ignore_timeout:
                    logger.warning("%s missing for %.1f ms -> FAULT (%s)",
                                   name, missing_ms, CODE_NAMES.get(track.code, track.code))
                    self.fault_code = track.code
        if self.fault_code != FAULT_NONE and self._healthy(now_ms):
            logger.warning("all sensors valid for %.0f ms -> fault cleared at %.1f ms",
                           self.recovery_ms, now_ms)
            self.fault_code = FAULT_NONE
        return self.fault_code

    def _healthy(self, now_ms: float) -> bool:
        assert self._tracks is not None
        for track in self._tracks.values():
            if track.streak_start_ms is None:
                return False
            if now_ms - track.streak_start_ms < self.recovery_ms:
                return False
            if now_ms - track.last_valid_ms > track.gap_ms:
                return False
        return True
