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
from array import array
from collections.abc import Iterable
from dataclasses import dataclass, field
from operator import attrgetter

import numpy as np
import numpy.typing as npt

from hil.gates.quantiles import Quantiles
from hil.icdmap import ASSIST_STATES as ICD_ASSIST_STATES
from hil.icdmap import IcdMap
from hil.limitlines import Thresholds, derating_envelope_a
from hil.records import DIRECTION_RX, FrameRecord, PeriodRecord
from hil.report.thinning import FULL_RESOLUTION_ROWS, RowThinner

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# the canonical assist codes (hil.icdmap.ASSIST_STATES) by name, for the plot legend
ASSIST_STATES: dict[int, str] = dict(enumerate(ICD_ASSIST_STATES))


MAX_CUTOFF_PANELS = 6  # cutoff crossings drawn at full resolution
OVERRUN_NS = 1_000_000  # a paced frame later than this is an overrun (gates.md)
CUTOFF_BEFORE_S = 0.5  # the window drawn around each: from 0.5 s before
CUTOFF_WINDOW_S = 4.0  # to 4 s after


@dataclass(frozen=True, slots=True)
class PlantSeries:
    """The plant's state per 10 ms period: one array element per period kept.

    A run of up to 10 simulated minutes keeps every period; a longer one the
    periods :mod:`hil.report.thinning` keeps (every column's extremes per
    bucket, the cutoff windows whole). ``periods`` is the run's count.
    """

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
    position_m: FloatArray  # distance along the route (the legal section's run-on plots)
    cross_up_time_s: FloatArray  # exact 25 km/h upward crossings, one element per crossing
    cross_up_speed_kmh: FloatArray
    # every tick's lateness, every paced frame's (REALTIME, SCALED), as streaming
    # histograms in ns (hil/gates/quantiles.py: 1 us resolution below 10 ms, max exact)
    tick_lateness_ns: Quantiles = field(default_factory=Quantiles)
    frame_lateness_ns: Quantiles = field(default_factory=Quantiles)
    periods: int = -1  # periods in the run (-1: as many as kept)

    def __len__(self) -> int:
        return int(self.time_s.size)

    @property
    def period_count(self) -> int:
        return self.periods if self.periods >= 0 else len(self)


@dataclass(frozen=True, slots=True)
class CommandSeries:
    """The controller's ``MCU_Command`` assist states as decoded by the bench (valid frames
    only): the first command, each change of state, and the last command (the intervals
    :func:`state_intervals` draws are those of every command)."""

    time_s: FloatArray
    assist_state: IntArray
    iq_request_a: FloatArray

    def __len__(self) -> int:
        return int(self.time_s.size)


_PLANT_COLUMNS = ("sim_time_s", "speed_kmh", "motor_torque_nm", "motor_torque_peak_abs_nm",
                  "iq_a", "iq_peak_abs_a", "iq_ref_a", "case_temp_k", "winding_temp_k",
                  "pack_temp_k", "soc_pct", "pack_voltage_v", "position_m")


class SeriesBuilder:
    """The report's series, built one record at a time in bounded memory.

    A reader streaming a run (:mod:`hil.mcaplog.stream`) hands each record to
    :meth:`add` and keeps nothing else. Periods go through a
    :class:`~hil.report.thinning.RowThinner` (every period of a run up to 10
    minutes; of a longer one, each column's extremes per bucket, the excess
    over the derating envelope among them when ``thresholds`` are given, and
    the cutoff windows whole); commands are kept where the assist state
    changes; tick and frame lateness go into fixed-size histograms.
    ``full_resolution_rows``: periods kept whole before thinning starts (None:
    every period, for comparisons).
    """

    def __init__(self, icd: IcdMap | None = None, *, thresholds: Thresholds | None = None,
                 full_resolution_rows: int | None = FULL_RESOLUTION_ROWS) -> None:
        m = _icd(icd)
        self._icd = m
        self.icd = m
        self._get = attrgetter(*_PLANT_COLUMNS)
        self._th = thresholds
        period_s = m.control_period_s
        n = len(_PLANT_COLUMNS)
        # row: the plant columns, then safe state, |iq_ref| and the derating excess
        self._thinner = RowThinner(
            range(1, n + 3), full_rows=full_resolution_rows,
            window_before=round(CUTOFF_BEFORE_S / period_s) + 1,
            window_after=round(CUTOFF_WINDOW_S / period_s) + 1,
            max_windows=MAX_CUTOFF_PANELS)
        self._iq_peak = _PLANT_COLUMNS.index("iq_peak_abs_a")
        self._case = _PLANT_COLUMNS.index("case_temp_k")
        self._iq_ref = _PLANT_COLUMNS.index("iq_ref_a")
        self._cross_t, self._cross_v = array("d"), array("d")
        self._tick_lateness_ns = Quantiles()
        self._frame_lateness_ns = Quantiles(count_over_ns=(OVERRUN_NS,))
        self._cmd_t, self._cmd_state, self._cmd_iq = array("d"), array("q"), array("d")
        self._last_cmd: tuple[float, int, float] | None = None
        self.firmware_version: int | None = None
        self._command = (m.command.name, m.assist_state_signal, m.current_signal)
        self._status = (m.status.name, m.firmware_version_signal)

    def add(self, rec: FrameRecord | PeriodRecord) -> None:
        if isinstance(rec, PeriodRecord):
            self.add_period(rec)
        else:
            self.add_frame(rec)

    def add_period(self, p: PeriodRecord) -> None:
        values = self._get(p)
        th = self._th
        excess = (values[self._iq_peak]
                  - float(derating_envelope_a(np.float64(values[self._case]), th))
                  if th is not None else math.nan)
        crossed = not math.isnan(p.cross_up_time_s)
        self._thinner.add((*values, 1.0 if p.safe_state else 0.0, abs(values[self._iq_ref]),
                           excess), mark=crossed)
        if crossed:
            self._cross_t.append(p.cross_up_time_s)
            self._cross_v.append(p.cross_up_speed_kmh)
        self._tick_lateness_ns.extend(p.tick_lateness_ns)
        self._frame_lateness_ns.extend(p.frame_lateness_ns)

    def add_frame(self, f: FrameRecord) -> None:
        """A command (valid frames only: bad CRCs and stale counters are what
        ``e2e_integrity`` counts, not what the controller meant) or a status."""
        sig = f.signals
        if sig is None or f.errors:
            return
        name, state_signal, current_signal = self._command
        if (f.message == name and f.direction == DIRECTION_RX and state_signal in sig
                and current_signal in sig):
            state = self._icd.assist_code(sig[state_signal])
            command = (f.sim_time_s, state, self._icd.current_a(sig))
            if not self._cmd_state or self._cmd_state[-1] != state:
                self._keep_command(command)
                self._last_cmd = None
            else:
                self._last_cmd = command
        status, version_signal = self._status
        if version_signal is not None and f.message == status and version_signal in sig:
            self.firmware_version = int(sig[version_signal])

    def _keep_command(self, command: tuple[float, int, float]) -> None:
        self._cmd_t.append(command[0])
        self._cmd_state.append(command[1])
        self._cmd_iq.append(command[2])

    def plant(self) -> PlantSeries:
        n = len(_PLANT_COLUMNS)
        table = self._thinner.rows(n + 3)
        cols = {name: np.ascontiguousarray(table[:, i]) for i, name in enumerate(_PLANT_COLUMNS)}
        return PlantSeries(
            time_s=cols["sim_time_s"], speed_kmh=cols["speed_kmh"],
            motor_torque_nm=cols["motor_torque_nm"],
            motor_torque_peak_abs_nm=cols["motor_torque_peak_abs_nm"],
            iq_a=cols["iq_a"], iq_peak_abs_a=cols["iq_peak_abs_a"], iq_ref_a=cols["iq_ref_a"],
            case_temp_k=cols["case_temp_k"], winding_temp_k=cols["winding_temp_k"],
            pack_temp_k=cols["pack_temp_k"], soc_pct=cols["soc_pct"],
            pack_voltage_v=cols["pack_voltage_v"],
            safe_state=table[:, n] > 0.5, position_m=cols["position_m"],
            cross_up_time_s=np.asarray(self._cross_t, dtype=np.float64),
            cross_up_speed_kmh=np.asarray(self._cross_v, dtype=np.float64),
            tick_lateness_ns=self._tick_lateness_ns, frame_lateness_ns=self._frame_lateness_ns,
            periods=self._thinner.rows_seen)

    def commands(self) -> CommandSeries:
        if self._last_cmd is not None:  # the last command holds its state to the end
            self._keep_command(self._last_cmd)
            self._last_cmd = None
        return CommandSeries(time_s=np.asarray(self._cmd_t, dtype=np.float64),
                             assist_state=np.asarray(self._cmd_state, dtype=np.int64),
                             iq_request_a=np.asarray(self._cmd_iq, dtype=np.float64))


def plant_series(periods: Iterable[PeriodRecord]) -> PlantSeries:
    """Columns of ``periods`` (in the order given) as float64 arrays."""
    b = SeriesBuilder()
    for p in periods:
        b.add_period(p)
    return b.plant()


def _icd(icd: IcdMap | None) -> IcdMap:
    if icd is not None:
        return icd
    from hil.binding import default

    return default().icd


def command_series(frames: Iterable[FrameRecord], icd: IcdMap | None = None) -> CommandSeries:
    """Assist state (canonical code) and current request (A) of the valid commands received
    where the assist state changed, and of the last one (:class:`CommandSeries`).

    Frames with decode errors (bad CRC, stale counter) are left out. ``icd``:
    the run's binding (default: the bench's own ICD).
    """
    b = SeriesBuilder(icd)
    for f in frames:
        b.add_frame(f)
    return b.commands()


def firmware_version(frames: Iterable[FrameRecord], icd: IcdMap | None = None) -> int | None:
    """The last firmware version the controller reported in its status, or None."""
    b = SeriesBuilder(icd)
    for f in frames:
        b.add_frame(f)
    return b.firmware_version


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
