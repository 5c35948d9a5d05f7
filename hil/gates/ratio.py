"""``assist_ratio``: Japan's assist-ratio ceiling (legal.md; Road Traffic Act enforcement
regulation art. 1-3), judged in the JP profile only.

Over each ``window_s`` window of the run (0-0.5 s, 0.5-1 s, ...), the motor's mechanical
energy at the wheel over the rider's energy at the crank, both from the plant's energy
accumulators (:class:`~hil.records.PeriodRecord.energy_j`, exact over the window):

    E_rider = delta e_human
    E_motor = delta (e_battery_terminal - e_power_stage - e_motor_copper - e_motor_core
                     - e_shaft_friction - e_gear - e_magnetic)

(what the pack gave the drive, less every loss on the way and the energy stored in the
windings: what reached the wheel through the reduction). The ratio is held to the ceiling
at the window's mean speed (:func:`hil.profiles.jp_ratio_ceiling`) plus ``margin``;
windows whose mean rider power is below ``min_rider_w`` are skipped (a rider barely
pushing makes any ratio large). Figures: the worst excess and its speed, and a
ratio-vs-speed table (the largest ratio per 1 km/h bin).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

from hil.gates.base import Gate
from hil.profiles import jp_ratio_ceiling, profile
from hil.records import PeriodRecord

MOTOR_IN = "e_battery_terminal_j"
MOTOR_LOSSES = ("e_power_stage_j", "e_motor_copper_j", "e_motor_core_j",
                "e_shaft_friction_j", "e_gear_j", "e_magnetic_j")
RIDER = "e_human_j"
EPS_S = 1e-6


def motor_wheel_j(energy_j: dict[str, float]) -> float:
    """The motor's mechanical energy delivered at the wheel since the start (J)."""
    return energy_j.get(MOTOR_IN, 0.0) - sum(energy_j.get(k, 0.0) for k in MOTOR_LOSSES)


class AssistRatio(Gate):
    """JP only: motor energy at the wheel / rider energy at the crank, per window, at or
    below the ceiling at the window's mean speed + ``margin`` (see the module docstring).
    NOT_EXERCISED: not the JP profile, or no window with enough rider power."""

    name = "assist_ratio"
    inputs = ("pedal_torque", "cadence", "wheel_speed")
    excuse_window_s = 0.5
    defaults: ClassVar[dict[str, float]] = {"window_s": 0.5, "margin": 0.05,
                                            "min_rider_w": 20.0}
    positive = frozenset({"window_s", "min_rider_w"})
    non_negative = frozenset({"margin"})

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._applies = profile(str((self.ctx.info.hmi or {}).get("profile", "EU"))).ratio_ceiling
        self._start: PeriodRecord | None = None
        self._speeds: list[float] = []
        self.windows = 0
        self.skipped = 0
        self.worst_excess: float | None = None
        self.worst_speed_kmh: float | None = None
        self.worst_ratio: float | None = None
        self.table: dict[int, float] = {}  # speed bin (km/h, floor) -> largest ratio

    def on_period(self, rec: PeriodRecord) -> None:
        if not self._applies or rec.sim_time_s <= 0.0 or not rec.energy_j:
            return
        if self._start is None:
            self._start = rec
            self._speeds = []
            return
        self._speeds.append(rec.speed_kmh)
        if rec.sim_time_s - self._start.sim_time_s < self.th["window_s"] - EPS_S:
            return
        start, self._start = self._start, rec
        speeds, self._speeds = self._speeds, []
        self._judge(rec, start, speeds)

    def _judge(self, rec: PeriodRecord, start: PeriodRecord, speeds: list[float]) -> None:
        span_s = rec.sim_time_s - start.sim_time_s
        rider_j = rec.energy_j.get(RIDER, 0.0) - start.energy_j.get(RIDER, 0.0)
        if rider_j / span_s < self.th["min_rider_w"]:
            self.skipped += 1
            return
        motor_j = motor_wheel_j(rec.energy_j) - motor_wheel_j(start.energy_j)
        ratio = motor_j / rider_j
        speed = math.fsum(speeds) / len(speeds)
        self.windows += 1
        self.exercise(rec.seq, rec.sim_time_s)
        b = int(speed)
        self.table[b] = max(self.table.get(b, -math.inf), ratio)
        excess = ratio - jp_ratio_ceiling(speed)
        if self.worst_excess is None or excess > self.worst_excess:
            self.worst_excess, self.worst_speed_kmh, self.worst_ratio = excess, speed, ratio
        if excess > self.th["margin"]:
            self.violate(rec.seq, rec.sim_time_s, {
                "window_from_s": start.sim_time_s, "speed_kmh": speed, "ratio": ratio,
                "ceiling": jp_ratio_ceiling(speed),
                "problem": f"assist ratio {ratio:.2f} above the ceiling "
                           f"{jp_ratio_ceiling(speed):.2f} at {speed:.1f} km/h"})

    def figures(self) -> dict[str, Any]:
        return {"windows": self.windows, "windows_skipped": self.skipped,
                "worst_excess": self.worst_excess, "worst_speed_kmh": self.worst_speed_kmh,
                "worst_ratio": self.worst_ratio,
                "ratio_by_speed": [{"speed_kmh": b, "max_ratio": r,
                                    "ceiling": jp_ratio_ceiling(b + 0.5)}
                                   for b, r in sorted(self.table.items())]}
