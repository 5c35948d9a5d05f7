"""A long run's report series in bounded memory (hil/report/thinning.py), every figure kept.

A synthetic 15-minute run (past the 10 minutes kept whole) is built twice from the same
records: every period kept, and thinned as a long run is. The thinned series is a
fraction of the periods, and the report's plots draw the same extremes: every caption
(peak winding and its time, the largest excess over the derating envelope, the SOC
change, the voltage range, the crossings) is the same, and the cutoff window is whole.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_report_series import _command, _period

from hil.limitlines import Thresholds, derating_envelope_a
from hil.records import PeriodRecord
from hil.report.plots import all_plots
from hil.report.series import SeriesBuilder, state_intervals
from hil.report.thinning import FULL_RESOLUTION_ROWS, RowThinner

TH = Thresholds()
COMMANDS = [(0.01, 1), (4.0, 1), (300.0, 2), (301.0, 1), (302.0, 1)]  # (time s, AssistState)


def _records(n: int, seed: int = 7) -> list[PeriodRecord]:
    rng = np.random.default_rng(seed)
    spike = int(n * 0.73)  # a winding peak and an iq excess, one period each
    cross = int(n * 0.41)  # one upward 25 km/h crossing
    out = []
    for i in range(n):
        t = (i + 1) * 0.01
        case = 300.0 + 55.0 * i / n
        out.append(_period(
            i + 1, t, 20.0 + 4.0 * math.sin(t / 30.0) + float(rng.normal(0, 0.05)),
            case_temp_k=case, winding_temp_k=case + 30.0 + (9.0 if i == spike else 0.0),
            iq_peak_abs_a=float(derating_envelope_a(np.float64(case), TH)) - 1.0
            + (3.0 if i == spike else float(rng.normal(0, 0.2))),
            iq_ref_a=float(rng.normal(10.0, 5.0)), soc_pct=90.0 - 20.0 * i / n,
            pack_voltage_v=48.0 + float(rng.normal(0, 0.3)),
            motor_torque_peak_abs_nm=max(0.0, 5.0 - (i - cross) * 0.02) if i >= cross else 5.0,
            cross_up_time_s=t - 0.004 if i == cross else math.nan,
            cross_up_speed_kmh=25.0 if i == cross else math.nan))
    return out


def _series(records: list[PeriodRecord], full_rows: int | None) -> SeriesBuilder:
    b = SeriesBuilder(thresholds=TH, full_resolution_rows=full_rows)
    for rec in records:
        b.add_period(rec)
    for k, (t, state) in enumerate(COMMANDS):
        b.add_frame(_command(10**7 + k, t, state, 5.0))
    return b


def test_a_short_run_keeps_every_period() -> None:
    thinner = RowThinner([1], window_before=2, window_after=2, max_windows=1)
    for i in range(FULL_RESOLUTION_ROWS - 1):
        thinner.add((float(i), float(i % 7)))
    assert thinner.rows(2).shape == (FULL_RESOLUTION_ROWS - 1, 2)
    assert thinner.bucket == 1


@pytest.mark.heavy
def test_a_long_run_is_thinned_and_its_plots_show_the_same_figures() -> None:
    n = 90_000  # 15 simulated minutes
    records = _records(n)
    full = _series(records, full_rows=None)  # every period
    thin = _series(records, full_rows=FULL_RESOLUTION_ROWS)
    pf, pt = full.plant(), thin.plant()
    assert len(pf) == n and pt.period_count == n and len(pt) < n / 3
    for name in ("speed_kmh", "winding_temp_k", "case_temp_k", "iq_peak_abs_a", "soc_pct",
                 "pack_voltage_v", "motor_torque_peak_abs_nm"):
        a, b = getattr(pf, name), getattr(pt, name)
        assert (np.nanmax(a), np.nanmin(a)) == (np.nanmax(b), np.nanmin(b)), name
    assert pf.time_s[np.argmax(pf.winding_temp_k)] == pt.time_s[np.argmax(pt.winding_temp_k)]
    excess = [np.nanmax(p.iq_peak_abs_a - derating_envelope_a(p.case_temp_k, TH))
              for p in (pf, pt)]
    assert excess[0] == excess[1] > 1.0
    t0 = float(pf.cross_up_time_s[0])
    window = [(p.time_s >= t0 - 0.5) & (p.time_s <= t0 + 4.0) for p in (pf, pt)]
    np.testing.assert_array_equal(pf.time_s[window[0]], pt.time_s[window[1]])
    np.testing.assert_array_equal(pf.motor_torque_peak_abs_nm[window[0]],
                                  pt.motor_torque_peak_abs_nm[window[1]])
    cf, ct = full.commands(), thin.commands()
    # the commands where the state changes, and the last: the same intervals as all of them
    assert ct.time_s.tolist() == cf.time_s.tolist() == [0.01, 300.0, 301.0, 302.0]
    every = np.asarray([t for t, _ in COMMANDS]), np.asarray([s for _, s in COMMANDS])
    assert state_intervals(*every, 900.0) == state_intervals(ct.time_s, ct.assist_state, 900.0)
    captions = [[p.caption for p in all_plots(s, c, TH, "LOCKSTEP")]
                for s, c in ((pf, cf), (pt, ct))]
    assert captions[0] == captions[1]


@pytest.mark.heavy
def test_the_kept_periods_do_not_grow_with_the_run() -> None:
    kept = {}
    for n in (90_000, 360_000):  # 15 min and 1 h
        b = SeriesBuilder(thresholds=TH)
        rng = np.random.default_rng(3)
        for i, noise in enumerate(rng.normal(0.0, 1.0, n)):
            b.add_period(_period(i + 1, (i + 1) * 0.01, 20.0 + float(noise),
                                 winding_temp_k=330.0 + float(noise)))
        kept[n] = len(b.plant())
    assert kept[360_000] < 1.1 * kept[90_000], kept


def test_the_bucket_adapts_to_the_rows_seen_not_to_a_planned_length() -> None:
    """A run stopped early keeps its detail; a long one doubles its bucket, extremes kept."""
    thinner = RowThinner([1], window_before=2, window_after=2, max_windows=1)
    rng = np.random.default_rng(11)
    values = rng.normal(0.0, 1.0, 8 * FULL_RESOLUTION_ROWS)
    values[123_457] = 9.0  # a spike, in a bucket thinned three times over
    for i, v in enumerate(values.tolist()):
        thinner.add((float(i), v), mark=i == 200_000)
        if i == FULL_RESOLUTION_ROWS // 2:
            assert thinner.rows(2).shape[0] == i + 1  # nothing thinned yet
    rows = thinner.rows(2)
    assert thinner.bucket >= 8 * FULL_RESOLUTION_ROWS // 1500
    assert len(rows) < FULL_RESOLUTION_ROWS
    assert rows[:, 1].max() == 9.0 and rows[:, 1].min() == values.min()
    assert np.all(np.diff(rows[:, 0]) > 0)  # in order, each row once
    # per bucket of the final size, the kept rows hold the bucket's own extremes
    buckets = rows[:, 0].astype(np.int64) // thinner.bucket
    for k in (0, 7, len(values) // thinner.bucket - 1):
        chunk = values[k * thinner.bucket:(k + 1) * thinner.bucket]
        kept = rows[buckets == k, 1]
        assert kept.max() == chunk.max() and kept.min() == chunk.min()
    # the marked row's window is whole: window_before counts the marked row itself
    window = (rows[:, 0] >= 199_999) & (rows[:, 0] <= 200_002)
    assert window.sum() == 4
