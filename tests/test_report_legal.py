"""The report's Legal section (hil.report.legal, hil.report.legalplots): the legal gates'
rows, the type-test sentence, a run-on plot per stop, from a summary the bench's own gates
made; the JP assist-ratio plot (the ceiling at 5, 10, 17 and 24 km/h) and the walk plot
(its limit lines) on crafted summaries, and no plot where the gate is absent or not
exercised."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from test_legal_gates import Stream, _stop_with_run_on
from test_ratio_gate import judge

from hil.gates import GateSet
from hil.records import PeriodRecord, RunEnd, RunInfo
from hil.report.legal import legal_section
from hil.report.legalplots import ratio_plot_data, walk_plot_data
from hil.report.series import PlantSeries, SeriesBuilder
from hil.summary import build_summary


def _summary_and_plant(s: Stream) -> tuple[dict[str, Any], Any]:
    info = RunInfo(scenario="legal", time_mode="LOCKSTEP", time_scale=1, tick_hz=1000.0,
                   duration_s=s.k * 0.01, required_gates=("run_on",), thresholds={},
                   hmi={"profile": "EU"})
    gs = GateSet(info)
    series = SeriesBuilder()
    for rec in s.records:
        gs.on_record(rec)
        if isinstance(rec, PeriodRecord):
            series.add_period(rec)
    end = RunEnd(s.seq + 1, s.k * 0.01, 1.0, 0, 0, 0, 0, "completed")
    summary = build_summary(info, end, gs.finish(end), dut_command="hil-controller",
                            firmware_version=0x0100, mcap_path="x.mcap")
    return summary, series.plant()


def test_the_section_lists_each_clause_with_its_figure_and_the_type_test_sentence() -> None:
    summary, plant = _summary_and_plant(_stop_with_run_on(1.5))
    html = legal_section(summary, plant)
    assert '<h2 id="legal">Legal</h2>' in html
    assert "EN 15194 4.2.13.1 b, c" in html and "EN 15194 4.2.11" in html
    assert "worst run-on 1.5 m &lt;= 2 m, margin 0.5 m" in html
    assert "not exercised by this scenario" in html  # activation, cutoff_tolerance here
    assert "evidence toward, not a substitute for, the type test" in html
    assert "market profile <b>EU</b>" in html
    assert "met every clause this run checked for EU (run_on" in html
    assert html.count('<figure id="stop-') == 1 and "<svg" in html
    assert "run-on limit 2 m" in html and "no-load reached 1.50 m" in html


def test_a_failed_run_on_claims_nothing_and_a_run_without_legal_gates_has_no_section() -> None:
    summary, plant = _summary_and_plant(_stop_with_run_on(3.0))
    html = legal_section(summary, plant)
    assert "met every clause" not in html
    assert 'class="v FAIL">FAIL' in html
    assert legal_section({"gates": {"current_cap": {"verdict": "PASS"}}}) == ""


# --- the JP assist-ratio plot ------------------------------------------------------------

def _ratio_summary(verdict: str = "PASS", **figures: Any) -> dict[str, Any]:
    return {"profile": "JP", "gates": {"assist_ratio": {
        "verdict": verdict, "required": True, "figures": figures,
        "thresholds": {"window_s": 0.5, "margin": 0.05, "min_rider_w": 20.0}}}}


def test_the_ratio_plot_draws_the_gates_own_table_against_the_ceiling() -> None:
    out = judge(17.0, 1.02)  # the assist_ratio gate itself, at 17 km/h, 0.02 over the ceiling
    assert out["verdict"] == "PASS"
    html = legal_section(_ratio_summary(**out["figures"]))
    assert html.count('<figure id="assist-ratio">') == 1 and "<svg" in html
    assert "Assist ratio against the JP ceiling - PASS" in html
    assert "ceiling + margin 0.05" in html and "largest ratio per 1 km/h bin" in html
    assert "worst window: 1.02 at 17.0 km/h, +0.02 against the ceiling" in html
    data = ratio_plot_data(out["figures"], 0.05)
    assert data is not None
    assert list(data.bin_from_kmh) == [17.0]
    assert data.max_ratio[0] == pytest.approx(1.02, rel=1e-9)


def test_the_ceiling_curve_is_legal_md_s_at_5_10_17_and_24_kmh() -> None:
    data = ratio_plot_data({"ratio_by_speed": [{"speed_kmh": 5, "max_ratio": 1.5}]}, 0.05)
    assert data is not None
    assert data.curve_kmh[0] == 0.0 and data.curve_kmh[-1] >= 26.0
    for speed_kmh, ceiling in ((5.0, 2.0), (10.0, 2.0), (17.0, 1.0), (24.0, 0.0)):
        i = int(np.flatnonzero(np.isclose(data.curve_kmh, speed_kmh))[0])  # a point of it
        assert data.ceiling[i] == pytest.approx(ceiling, abs=1e-12)
        assert data.ceiling_plus_margin[i] == pytest.approx(ceiling + 0.05, abs=1e-12)
    assert np.all(data.ceiling[data.curve_kmh >= 24.0] == 0.0)
    assert np.all(np.diff(data.ceiling) <= 0.0)  # flat, falling, flat: never rising


def test_no_ratio_plot_when_the_gate_is_absent_not_exercised_or_has_no_table() -> None:
    table = [{"speed_kmh": 12, "max_ratio": 1.2, "ceiling": 1.64}]
    assert 'id="assist-ratio"' not in legal_section(
        _ratio_summary("NOT_EXERCISED", ratio_by_speed=table, windows=0))
    assert 'id="assist-ratio"' not in legal_section(_ratio_summary("PASS"))
    summary, plant = _summary_and_plant(_stop_with_run_on(1.5))
    assert 'id="assist-ratio"' not in legal_section(summary, plant)


# --- the walk plot -----------------------------------------------------------------------

def _walking() -> Stream:
    """Walk 1 s at 4 km/h, hold walk assist 2 s at 5.8 km/h (torque on), 1.5 s at 3 km/h."""
    s = Stream()
    s.periods(100, step_m=4.0 / 360.0, speed_kmh=4.0, torque_nm=0.0, pedal_nm=0.0,
              cadence_rpm=0.0)
    s.periods(200, step_m=5.8 / 360.0, speed_kmh=5.8, torque_nm=3.0, pedal_nm=0.0,
              cadence_rpm=0.0)
    s.periods(150, step_m=3.0 / 360.0, speed_kmh=3.0, torque_nm=0.0, pedal_nm=0.0,
              cadence_rpm=0.0)
    return s


def _walk_summary(verdict: str = "PASS", **figures: Any) -> dict[str, Any]:
    return {"gates": {"walk_assist": {
        "verdict": verdict, "required": True, "figures": figures,
        "thresholds": {"max_kmh": 6.0, "margin_kmh": 0.2, "release_s": 0.1}}}}


def _walk_plant() -> PlantSeries:
    series = SeriesBuilder()
    for rec in _walking().records:
        if isinstance(rec, PeriodRecord):
            series.add_period(rec)
    return series.plant()


def test_the_walk_plot_shows_each_hold_with_the_limit_and_the_limit_plus_margin() -> None:
    plant = _walk_plant()
    holds: list[dict[str, Any]] = [
        {"from_s": 1.5, "to_s": 3.0, "peak_driven_kmh": 5.8},
        {"from_s": 4.0, "to_s": None, "peak_driven_kmh": None}]  # still held at the end
    html = legal_section(_walk_summary(holds=holds), plant)
    assert "EN 15194 4.2.12" in html  # the clause's row
    assert html.count('<figure id="walk-') == 2
    assert "Walk assist held 1.5-3.0 s, peak speed under drive 5.80 km/h" in html
    assert "Walk assist held 4.0-4.5 s" in html
    assert "walk limit 6 km/h" in html and "limit + margin 6.2 km/h" in html
    assert "sim time [s]" in html and "speed [km/h]" in html
    data = walk_plot_data(plant, holds[0], 6.0, 0.2)
    assert data is not None
    assert data.max_kmh == 6.0 and data.limit_kmh == pytest.approx(6.2, abs=1e-12)
    assert data.time_s[0] == pytest.approx(0.5, abs=1e-9)  # 1 s before the hold
    assert data.time_s[-1] == pytest.approx(4.0, abs=1e-9)  # 1 s after it
    assert float(data.speed_kmh.max()) == pytest.approx(5.8)


def test_no_walk_plot_when_the_gate_is_absent_not_exercised_or_has_no_holds() -> None:
    plant = _walk_plant()
    holds = [{"from_s": 1.0, "to_s": 3.0, "peak_driven_kmh": 5.8}]
    assert 'id="walk-' not in legal_section(_walk_summary("NOT_EXERCISED", holds=holds), plant)
    assert 'id="walk-' not in legal_section(_walk_summary("PASS"), plant)  # no holds key
    assert 'id="walk-' not in legal_section(_walk_summary("PASS", holds=None), plant)
    assert 'id="walk-' not in legal_section(_walk_summary("PASS", holds=holds))  # no plant
    summary, run_on_plant = _summary_and_plant(_stop_with_run_on(1.5))
    assert 'id="walk-' not in legal_section(summary, run_on_plant)
