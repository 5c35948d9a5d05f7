"""The report's Legal section (hil.report.legal): the legal gates' rows, the type-test
sentence, a run-on plot per stop, from a summary the bench's own gates made."""

from __future__ import annotations

from typing import Any

from test_legal_gates import Stream, _stop_with_run_on

from hil.gates import GateSet
from hil.records import PeriodRecord, RunEnd, RunInfo
from hil.report.legal import legal_section
from hil.report.series import SeriesBuilder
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
