"""The Legal section's plots (legal.md): the run-on after each stop of pedalling, the JP
assist ratio against its ceiling, and the speed while the rider holds walk assist.

Each plot is drawn from a gate's summary figures (and, for the run-on and walk plots, the
plant's series). The ratio and walk plots first gather what they draw in a small frozen
record (:func:`ratio_plot_data`, :func:`walk_plot_data`, tested on their own), then draw
it; the limits drawn are the gate's thresholds in force, the JP ceiling is
:func:`hil.profiles.jp_ratio_ceiling` itself.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.profiles import jp_ratio_ceiling
from hil.report.series import FloatArray, PlantSeries
from hil.report.svg import figure_to_inline_svg, new_figure

BEFORE_S = 0.5  # drawn before each stop
AFTER_M = 6.0  # drawn up to this far past the stop (or the run-on, if longer)
HOLD_PAD_S = 1.0  # drawn either side of a walk-assist hold
RATIO_AXIS_KMH = 26.0  # the ratio plot's speed axis reaches at least this far (past 24 km/h)
CURVE_STEP_KMH = 0.5  # the ceiling's sampling (its breakpoints 10 and 24 km/h are on it)
CEILING_BREAKS_KMH = (10.0, 24.0)
LIMIT_RED = "#c00000"
MEASURED_BLUE = "#1f4e79"


def _num(value: Any) -> float | None:
    """``value`` as a finite float, else None (missing, null, a bool, NaN)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    x = float(value)
    return x if math.isfinite(x) else None


# --- run-on ------------------------------------------------------------------------------

def _distance_m(plant: PlantSeries, t0_s: float) -> FloatArray:
    """Distance from the plant's position at ``t0_s`` (the period record at or before it)."""
    pos = plant.position_m
    i = int(np.searchsorted(plant.time_s, t0_s, side="right")) - 1
    return np.asarray(pos - pos[max(i, 0)], dtype=np.float64)


def stop_svg(plant: PlantSeries, stop: Mapping[str, Any], limit_m: float, no_load_nm: float,
             key: str) -> str | None:
    """Speed and motor torque against the distance from one stop of pedalling."""
    t0 = float(stop["stop_s"])
    run_on = stop.get("run_on_m")
    reach = max(AFTER_M, float(run_on) + 1.0 if run_on is not None else AFTER_M)
    d = _distance_m(plant, t0)
    keep = (plant.time_s >= t0 - BEFORE_S) & (d <= reach)
    if int(keep.sum()) < 2:
        return None
    fig = new_figure(10.0, 2.6)
    ax = fig.subplots()
    ax.plot(d[keep], plant.motor_torque_nm[keep], color=MEASURED_BLUE, linewidth=1.0,
            label="motor torque (plant)")
    ax.axhspan(-no_load_nm, no_load_nm, color="#b7e1b0", alpha=0.5, linewidth=0,
               label=f"no-load (|torque| < {no_load_nm:g} Nm)")
    ax.axvline(limit_m, color=LIMIT_RED, linewidth=1.2, label=f"run-on limit {limit_m:g} m")
    if run_on is not None:
        ax.axvline(float(run_on), color="#2e7d32", linestyle="--", linewidth=1.0,
                   label=f"no-load reached {float(run_on):.2f} m")
    ax.set_xlabel("distance from the stop of pedalling [m]")
    ax.set_ylabel("motor torque [Nm]")
    ax.grid(True, linewidth=0.3)
    speed = ax.twinx()
    speed.plot(d[keep], plant.speed_kmh[keep], color="#7f7f7f", linewidth=0.9,
               label="speed")
    speed.set_ylabel("speed [km/h]")
    ax.legend(loc="upper right", fontsize=7, ncols=2)
    return figure_to_inline_svg(fig, f"stop-{key}")


# --- JP assist ratio ---------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class RatioPlotData:
    """What the assist-ratio plot draws: the largest ratio per 1 km/h speed bin
    ``[bin_from_kmh, bin_from_kmh + 1)``, the ceiling sampled at ``curve_kmh``, the
    gate's ``margin`` above it, and the worst window (its mean speed and ratio)."""

    bin_from_kmh: FloatArray
    max_ratio: FloatArray
    curve_kmh: FloatArray
    ceiling: FloatArray
    margin: float
    worst_speed_kmh: float | None = None
    worst_ratio: float | None = None
    worst_excess: float | None = None  # worst_ratio less the ceiling at worst_speed_kmh

    @property
    def ceiling_plus_margin(self) -> FloatArray:
        return self.ceiling + self.margin


def ceiling_curve(max_kmh: float) -> tuple[FloatArray, FloatArray]:
    """The JP ceiling (:func:`~hil.profiles.jp_ratio_ceiling`) sampled from 0 to ``max_kmh``
    every :data:`CURVE_STEP_KMH` and at its breakpoints: (speeds in km/h, ceilings)."""
    grid = np.arange(0.0, max_kmh + CURVE_STEP_KMH / 2, CURVE_STEP_KMH)
    breaks = [b for b in CEILING_BREAKS_KMH if b <= max_kmh]
    speeds = np.unique(np.concatenate([grid, np.asarray(breaks, dtype=np.float64)]))
    return speeds, np.array([jp_ratio_ceiling(float(v)) for v in speeds], dtype=np.float64)


def ratio_plot_data(figures: Mapping[str, Any], margin: float) -> RatioPlotData | None:
    """From the ``assist_ratio`` gate's figures (``ratio_by_speed``, ``worst_speed_kmh``,
    ``worst_ratio``, ``worst_excess``); None when its table holds no bin."""
    rows = [(_num(r.get("speed_kmh")), _num(r.get("max_ratio")))
            for r in figures.get("ratio_by_speed") or [] if isinstance(r, Mapping)]
    bins = sorted((v, r) for v, r in rows if v is not None and r is not None)
    if not bins:
        return None
    worst_v, worst_r = _num(figures.get("worst_speed_kmh")), _num(figures.get("worst_ratio"))
    if worst_v is None or worst_r is None:
        worst_v = worst_r = None
    reach = max(RATIO_AXIS_KMH, bins[-1][0] + 2.0, (worst_v or 0.0) + 1.0)
    curve_kmh, ceiling = ceiling_curve(math.ceil(reach))
    return RatioPlotData(bin_from_kmh=np.array([v for v, _ in bins], dtype=np.float64),
                         max_ratio=np.array([r for _, r in bins], dtype=np.float64),
                         curve_kmh=curve_kmh, ceiling=ceiling, margin=margin,
                         worst_speed_kmh=worst_v, worst_ratio=worst_r,
                         worst_excess=_num(figures.get("worst_excess")))


def ratio_svg(data: RatioPlotData, key: str) -> str:
    """The largest ratio per speed bin against the ceiling and the ceiling + margin."""
    fig = new_figure(10.0, 3.4)
    ax = fig.subplots()
    allowed = data.ceiling_plus_margin
    top = max(2.4, float(data.max_ratio.max()) * 1.1 + 0.1, float(allowed.max()) + 0.2)
    bottom = min(0.0, float(data.max_ratio.min()) - 0.1)
    ax.fill_between(data.curve_kmh, allowed, top, color="#f4a6a6", alpha=0.35, linewidth=0,
                    label="above the ceiling + margin")
    ax.plot(data.curve_kmh, data.ceiling, color=LIMIT_RED, linewidth=1.2,
            label="JP ceiling (2; 2 - (v - 10)/7; 0 from 24 km/h)")
    ax.plot(data.curve_kmh, allowed, color=LIMIT_RED, linestyle="--", linewidth=1.0,
            label=f"ceiling + margin {data.margin:g}")
    ax.hlines(data.max_ratio, data.bin_from_kmh, data.bin_from_kmh + 1.0,
              color=MEASURED_BLUE, linewidth=2.0)
    ax.plot(data.bin_from_kmh + 0.5, data.max_ratio, "o", color=MEASURED_BLUE, markersize=3.5,
            label="largest ratio per 1 km/h bin")
    if data.worst_speed_kmh is not None and data.worst_ratio is not None:
        excess = (f", {data.worst_excess:+.2g} against the ceiling"
                  if data.worst_excess is not None else "")
        ax.plot([data.worst_speed_kmh], [data.worst_ratio], "x", color="#000000",
                markersize=7, label=f"worst window: {data.worst_ratio:.3g} at "
                                    f"{data.worst_speed_kmh:.1f} km/h{excess}")
    ax.set_xlim(0.0, float(data.curve_kmh[-1]))
    ax.set_ylim(bottom, top)
    ax.set_xlabel("speed, window mean [km/h]")
    ax.set_ylabel("motor / rider energy [-]")
    ax.grid(True, linewidth=0.3)
    fig.legend(loc="outside lower center", fontsize=7, ncols=3)  # clear of any ratio drawn
    return figure_to_inline_svg(fig, key)


# --- walk assist -------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class WalkPlotData:
    """What one walk-assist plot draws: the plant's speed and motor torque from
    :data:`HOLD_PAD_S` before the hold to as long after it, the hold's span, and the
    gate's ``max_kmh`` and ``max_kmh + margin_kmh``."""

    time_s: FloatArray
    speed_kmh: FloatArray
    motor_torque_nm: FloatArray
    held_from_s: float
    held_to_s: float
    max_kmh: float
    margin_kmh: float

    @property
    def limit_kmh(self) -> float:
        """The speed the motor may not drive past: ``max_kmh + margin_kmh``."""
        return self.max_kmh + self.margin_kmh


def walk_plot_data(plant: PlantSeries, hold: Mapping[str, Any], max_kmh: float,
                   margin_kmh: float) -> WalkPlotData | None:
    """One hold of the ``walk_assist`` gate's ``holds`` (``from_s``, ``to_s``: None or
    missing while still held at the run's end); None without a start or plant samples."""
    t0 = _num(hold.get("from_s"))
    if t0 is None or len(plant) == 0:
        return None
    t1 = _num(hold.get("to_s"))
    t1 = float(plant.time_s[-1]) if t1 is None else t1
    keep = (plant.time_s >= t0 - HOLD_PAD_S) & (plant.time_s <= t1 + HOLD_PAD_S)
    if int(keep.sum()) < 2:
        return None
    return WalkPlotData(time_s=plant.time_s[keep], speed_kmh=plant.speed_kmh[keep],
                        motor_torque_nm=plant.motor_torque_nm[keep], held_from_s=t0,
                        held_to_s=t1, max_kmh=max_kmh, margin_kmh=margin_kmh)


def walk_svg(data: WalkPlotData, key: str) -> str:
    """Speed (and motor torque) against sim time over one hold, the walk limits marked."""
    fig = new_figure(10.0, 2.9)
    ax = fig.subplots()
    ax.axvspan(data.held_from_s, data.held_to_s, color="#fde68a", alpha=0.5, linewidth=0,
               label="walk assist held")
    ax.plot(data.time_s, data.speed_kmh, color=MEASURED_BLUE, linewidth=1.0,
            label="speed (plant)")
    ax.axhline(data.max_kmh, color=LIMIT_RED, linewidth=1.2,
               label=f"walk limit {data.max_kmh:g} km/h")
    ax.axhline(data.limit_kmh, color=LIMIT_RED, linestyle="--", linewidth=1.0,
               label=f"limit + margin {data.limit_kmh:g} km/h")
    top = max(data.limit_kmh + 1.0, float(data.speed_kmh.max()) * 1.1)
    ax.set_ylim(min(0.0, float(data.speed_kmh.min())), top)
    ax.set_xlabel("sim time [s]")
    ax.set_ylabel("speed [km/h]")
    ax.grid(True, linewidth=0.3)
    torque = ax.twinx()
    torque.plot(data.time_s, data.motor_torque_nm, color="#7f7f7f", linewidth=0.8,
                label="motor torque")
    torque.set_ylabel("motor torque [Nm]")
    fig.legend(loc="outside lower center", fontsize=7, ncols=5)  # clear of any speed drawn
    return figure_to_inline_svg(fig, key)


def holds(figures: Mapping[str, Any]) -> Sequence[Mapping[str, Any]]:
    """The gate's ``holds`` figure (empty when missing or not a list of entries)."""
    raw = figures.get("holds")
    if not isinstance(raw, list):
        return []
    return [h for h in raw if isinstance(h, Mapping)]
