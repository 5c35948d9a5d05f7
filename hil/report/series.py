"""Time series for the report's plots, taken from a run's records.

The plant's 100 Hz :class:`~hil.records.PeriodRecord` stream becomes numpy
arrays; the controller's command frames (the binding's ``[command]``:
``MCU_Command`` in the bench's own ICD) become the assist-state series that
shades the speed plot. A long run (the 1800 s soak is 180,000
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

from hil.icdmap import ASSIST_STATES as ICD_ASSIST_STATES
from hil.icdmap import IcdMap
from hil.records import DIRECTION_RX, FrameRecord, PeriodRecord

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# the canonical assist codes (hil.icdmap.ASSIST_STATES) by name, for the plot legend
ASSIST_STATES: dict[int, str] = dict(enumerate(ICD_ASSIST_STATES))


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


def _icd(icd: IcdMap | None) -> IcdMap:
    if icd is not None:
        return icd
    from hil.binding import default

    return default().icd


def command_series(frames: Iterable[FrameRecord], icd: IcdMap | None = None) -> CommandSeries:
    """Assist state (canonical code) and current request (A) of every valid command received.

    Frames with decode errors (bad CRC, stale counter) are left out: they are
    what ``e2e_integrity`` counts, not what the controller meant. ``icd``: the run's
    binding (default: the bench's own ICD).
    """
    m = _icd(icd)
    name, state_signal, current_signal = m.command.name, m.assist_state_signal, m.current_signal
    t: list[float] = []
    state: list[int] = []
    iq: list[float] = []
    for f in frames:
        sig = f.signals
        if (f.message == name and f.direction == DIRECTION_RX and not f.errors
                and sig is not None and state_signal in sig and current_signal in sig):
            t.append(f.sim_time_s)
            state.append(m.assist_code(sig[state_signal]))
            iq.append(m.current_a(sig))
    return CommandSeries(time_s=np.asarray(t, dtype=np.float64),
                         assist_state=np.asarray(state, dtype=np.int64),
                         iq_request_a=np.asarray(iq, dtype=np.float64))


def firmware_version(frames: Iterable[FrameRecord], icd: IcdMap | None = None) -> int | None:
    """The last firmware version the controller reported in its status, or None."""
    m = _icd(icd)
    name, signal = m.status.name, m.firmware_version_signal
    version: int | None = None
    if signal is None:
        return None
    for f in frames:
        if (f.message == name and not f.errors and f.signals is not None
                and signal in f.signals):
            version = int(f.signals[signal])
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
