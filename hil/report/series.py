"""Time series for the report's plots, taken from a run's records.

The plant's 100 Hz :class:`~hil.records.PeriodRecord` stream becomes numpy
arrays; the controller's ``MCU_Command`` frames become the assist-state
series that shades the speed plot. A long run (the 1800 s soak is 180,000
periods) is decimated for plotting by :func:`minmax_decimate`, which keeps
the minimum and the maximum of every bucket so that no peak disappears.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from operator import attrgetter

import numpy as np
import numpy.typing as npt

from hil.records import DIRECTION_RX, FrameRecord, PeriodRecord

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

COMMAND_MESSAGE = "MCU_Command"
STATUS_MESSAGE = "MCU_Status"

# AssistState values of the ICD (MCU_Command.AssistState)
ASSIST_STATES: dict[int, str] = {0: "INIT", 1: "ENABLED", 2: "CUTOFF", 3: "DERATE", 4: "FAULT"}


@dataclass(frozen=True, slots=True)
class PlantSeries:
    """The plant's state per 10 ms period, one array element per PeriodRecord."""

    time_s: FloatArray
    speed_kmh: FloatArray
    motor_torque_nm: FloatArray
    motor_torque_peak_abs_nm: FloatArray
    iq_a: FloatArray
    iq_peak_abs_a: FloatArray
    iq_ref_a: FloatArray
    case_temp_k: FloatArray
    winding_temp_k: FloatArray
    pack_temp_k: FloatArray
    soc_pct: FloatArray
    pack_voltage_v: FloatArray
    safe_state: npt.NDArray[np.bool_]
    cross_up_time_s: FloatArray  # exact 25 km/h upward crossings, one element per crossing
    cross_up_speed_kmh: FloatArray
    tick_lateness_us: FloatArray  # every tick of the run
    frame_lateness_us: FloatArray = field(  # every paced frame (REALTIME, SCALED)
        default_factory=lambda: np.zeros(0))

    def __len__(self) -> int:
        return int(self.time_s.size)


@dataclass(frozen=True, slots=True)
class CommandSeries:
    """The controller's ``MCU_Command`` frames as decoded by the bench (valid frames only)."""

    time_s: FloatArray
    assist_state: IntArray
    iq_request_a: FloatArray

    def __len__(self) -> int:
        return int(self.time_s.size)


_PLANT_COLUMNS = ("sim_time_s", "speed_kmh", "motor_torque_nm", "motor_torque_peak_abs_nm",
                  "iq_a", "iq_peak_abs_a", "iq_ref_a", "case_temp_k", "winding_temp_k",
                  "pack_temp_k", "soc_pct", "pack_voltage_v")


def plant_series(periods: Sequence[PeriodRecord]) -> PlantSeries:
    """Columns of ``periods`` (in the order given) as float64 arrays."""
    get = attrgetter(*_PLANT_COLUMNS)
    table = np.array([get(p) for p in periods], dtype=np.float64).reshape(
        len(periods), len(_PLANT_COLUMNS))
    cols = {name: np.ascontiguousarray(table[:, i]) for i, name in enumerate(_PLANT_COLUMNS)}
    cross_t = [p.cross_up_time_s for p in periods if not math.isnan(p.cross_up_time_s)]
    cross_v = [p.cross_up_speed_kmh for p in periods if not math.isnan(p.cross_up_time_s)]
    lateness = np.fromiter(
        (ns for p in periods for ns in p.tick_lateness_ns), dtype=np.float64
    ) / 1000.0
    return PlantSeries(
        time_s=cols["sim_time_s"],
        speed_kmh=cols["speed_kmh"],
        motor_torque_nm=cols["motor_torque_nm"],
        motor_torque_peak_abs_nm=cols["motor_torque_peak_abs_nm"],
        iq_a=cols["iq_a"],
        iq_peak_abs_a=cols["iq_peak_abs_a"],
        iq_ref_a=cols["iq_ref_a"],
        case_temp_k=cols["case_temp_k"],
        winding_temp_k=cols["winding_temp_k"],
        pack_temp_k=cols["pack_temp_k"],
        soc_pct=cols["soc_pct"],
        pack_voltage_v=cols["pack_voltage_v"],
        safe_state=np.fromiter((p.safe_state for p in periods), dtype=np.bool_,
                               count=len(periods)),
        cross_up_time_s=np.asarray(cross_t, dtype=np.float64),
        cross_up_speed_kmh=np.asarray(cross_v, dtype=np.float64),
        tick_lateness_us=lateness,
        frame_lateness_us=np.fromiter(
            (ns for p in periods for ns in p.frame_lateness_ns), dtype=np.float64) / 1000.0,
    )


def _is_valid_command(f: FrameRecord) -> bool:
    return (f.message == COMMAND_MESSAGE and f.direction == DIRECTION_RX
            and not f.errors and f.signals is not None
            and "AssistState" in f.signals and "IqRequest" in f.signals)


def command_series(frames: Iterable[FrameRecord]) -> CommandSeries:
    """AssistState and IqRequest of every valid ``MCU_Command`` the bench received.

    Frames with decode errors (bad CRC, stale counter) are left out: they are
    what ``e2e_integrity`` counts, not what the controller meant.
    """
    t: list[float] = []
    state: list[int] = []
    iq: list[float] = []
    for f in frames:
        if _is_valid_command(f):
            assert f.signals is not None
            t.append(f.sim_time_s)
            state.append(int(f.signals["AssistState"]))
            iq.append(float(f.signals["IqRequest"]))
    return CommandSeries(time_s=np.asarray(t, dtype=np.float64),
                         assist_state=np.asarray(state, dtype=np.int64),
                         iq_request_a=np.asarray(iq, dtype=np.float64))


def firmware_version(frames: Iterable[FrameRecord]) -> int | None:
    """The last ``FirmwareVersion`` the controller reported in ``MCU_Status``, or None."""
    version: int | None = None
    for f in frames:
        if (f.message == STATUS_MESSAGE and not f.errors and f.signals is not None
                and "FirmwareVersion" in f.signals):
            version = int(f.signals["FirmwareVersion"])
    return version


def state_intervals(time_s: FloatArray, states: IntArray,
                    end_s: float | None = None) -> list[tuple[float, float, int]]:
    """Runs of equal state as ``(start_s, end_s, state)``; the last run ends at ``end_s``.

    Each command holds until the next one, so a run ends where the next starts.
    """
    if time_s.size == 0:
        return []
    change = np.flatnonzero(np.diff(states) != 0) + 1
    starts = np.concatenate(([0], change))
    ends = np.concatenate((change, [time_s.size]))
    last_s = float(time_s[-1]) if end_s is None else max(float(end_s), float(time_s[-1]))
    out: list[tuple[float, float, int]] = []
    for a, b in zip(starts, ends, strict=True):
        stop = float(time_s[b]) if b < time_s.size else last_s
        out.append((float(time_s[a]), stop, int(states[a])))
    return out


# which state a coarsened bucket shows when several occur in it: the rarer and more
# important one wins, so a short FAULT or CUTOFF never disappears from the plot
STATE_PRIORITY: dict[int, int] = {4: 5, 2: 4, 3: 3, 1: 2, 0: 1}


def coarsen_intervals(intervals: list[tuple[float, float, int]], max_intervals: int
                      ) -> list[tuple[float, float, int]]:
    """At most about ``max_intervals`` state intervals, for drawing.

    When there are more, the time axis is cut into ``max_intervals`` equal
    buckets; each bucket takes the highest-priority state (see
    ``STATE_PRIORITY``) that occurs in it, and equal neighbours merge.
    """
    if len(intervals) <= max_intervals:
        return intervals
    start_s, end_s = intervals[0][0], intervals[-1][1]
    width = (end_s - start_s) / max_intervals
    best = np.full(max_intervals, -1, dtype=np.int64)
    for a, b, state in intervals:
        i0 = min(int((a - start_s) / width), max_intervals - 1)
        i1 = min(int((b - start_s) / width), max_intervals - 1)
        pr = STATE_PRIORITY.get(state, 0)
        seg = best[i0:i1 + 1]
        current = np.array([STATE_PRIORITY.get(int(x), 0) if x >= 0 else -1 for x in seg])
        seg[current < pr] = state
    out: list[tuple[float, float, int]] = []
    for k, state in enumerate(best.tolist()):
        a, b = start_s + k * width, start_s + (k + 1) * width
        if out and out[-1][2] == state:
            out[-1] = (out[-1][0], b, state)
        else:
            out.append((a, b, state))
    return out


def minmax_decimate(t: FloatArray, y: FloatArray,
                    max_points: int = 4000) -> tuple[FloatArray, FloatArray]:
    """At most ``max_points`` samples of ``(t, y)`` that keep every bucket's min and max.

    The series is cut into ``max_points // 2`` buckets of consecutive samples;
    each bucket contributes its minimum and its maximum, in time order. A
    series short enough is returned unchanged. NaN samples are ignored inside
    a bucket (a bucket of only NaN yields NaN, so gaps stay visible).
    """
    if max_points < 2:
        raise ValueError(f"max_points must be >= 2, got {max_points}")
    n = int(t.size)
    if n <= max_points:
        return t, y
    buckets = max_points // 2
    edges = np.linspace(0, n, buckets + 1).astype(np.int64)
    t_out = np.empty(2 * buckets, dtype=np.float64)
    y_out = np.empty(2 * buckets, dtype=np.float64)
    for k in range(buckets):
        a, b = int(edges[k]), int(edges[k + 1])
        seg = y[a:b]
        if np.all(np.isnan(seg)):
            i_min = i_max = 0
        else:
            i_min = int(np.nanargmin(seg))
            i_max = int(np.nanargmax(seg))
        first, second = sorted((i_min, i_max))
        t_out[2 * k], y_out[2 * k] = t[a + first], seg[first]
        t_out[2 * k + 1], y_out[2 * k + 1] = t[a + second], seg[second]
    return t_out, y_out
