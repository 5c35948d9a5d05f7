"""The gate table's lead: each gate's requirement in words, its key figure and margin."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.gates import GateSet
from hil.records import RunInfo
from hil.report.keyfigures import REQUIREMENTS, KeyLine, key_line, requirement


def test_the_line_reads_as_the_issue_asks() -> None:
    gate = {"figures": {"worst_latency_s": 0.0034}, "thresholds": {"latency_max_s": 0.030}}
    line = key_line("cutoff_command", gate)
    assert line is not None
    assert line.text() == "cutoff latency 3.4 ms <= 30 ms, margin 26.6 ms"


@pytest.mark.parametrize(("value", "margin_text"), [
    (29.0, "margin 0.07 A"), (29.07, "margin 0 A"), (29.2, "over by 0.13 A")])
def test_at_inside_and_outside_the_threshold(value: float, margin_text: str) -> None:
    gate = {"figures": {"peak_iq_abs_a": value, "limit_a": 29.07}, "thresholds": {}}
    line = key_line("current_cap", gate)
    assert line is not None and line.text().endswith(margin_text), line


def test_a_figure_that_must_stay_above_its_threshold() -> None:
    gate = {"figures": {"in_tolerance_fraction": 0.985, "max_gap_s": 0.012},
            "thresholds": {"min_in_tolerance_fraction": 0.99, "max_gap_s": 0.05}}
    line = key_line("command_timing", gate)
    assert line == KeyLine("periods in tolerance", 98.5, ">=", 99.0, "%")
    assert line.text() == "periods in tolerance 98.5 % >= 99 %, short by 0.5 %"


def test_a_gate_not_exercised_has_no_key_line_and_every_gate_has_its_words() -> None:
    assert key_line("sensor_timeout_reaction", {"figures": {"worst_reaction_s": None},
                                                "thresholds": {"reaction_max_s": 0.1}}) is None
    assert key_line("no_such_gate", {"figures": {}, "thresholds": {}}) is None
    info = RunInfo(scenario="x", time_mode="LOCKSTEP", time_scale=1, tick_hz=1000.0,
                   duration_s=1.0, required_gates=(), thresholds={})
    assert set(GateSet(info).gates) == set(REQUIREMENTS)  # one sentence per gate
    assert all(requirement(n).endswith(".") for n in REQUIREMENTS)


def test_every_gate_of_a_real_summary_gets_its_line() -> None:
    """A LOCKSTEP reference_cycle's summary (tests/files): every exercised gate has a line."""
    summary = json.loads((Path(__file__).parent / "files" / "reference_summary.json")
                         .read_text())
    for name, gate in summary["gates"].items():
        line = key_line(name, gate)
        if gate["verdict"] != "NOT_EXERCISED":
            assert line is not None and line.margin >= 0, name


def test_the_line_never_contradicts_the_verdict() -> None:
    near = KeyLine("cutoff latency", 30.0004, "<=", 30.0, "ms")
    assert near.text() == "cutoff latency 30.0004 ms <= 30 ms, over by 0.0004 ms"
    assert KeyLine("in tolerance", 99.96, ">=", 99.97, "%").text().endswith("short by 0.01 %")
    # e2e: the kind nearest its own limit, not a sum over kinds
    gate = {"figures": {"bad_crc": 1, "repeated_counter": 0, "skipped_counter": 0,
                        "wrong_dlc": 0},
            "thresholds": {"max_bad_crc": 0, "max_repeated_counter": 0,
                           "max_skipped_counter": 3, "max_wrong_dlc": 0}}
    line = key_line("e2e_integrity", gate)
    assert line is not None and line.text() == "bad CRCs 1 <= 0, over by 1"
    # bench health: an overrun shows even when no frame was dropped
    bench = {"figures": {"overruns": 2, "frames_dropped": 0, "lateness_judged": False},
             "thresholds": {"max_overruns": 0, "max_frames_dropped": 0,
                            "lateness_p99_max_us": 200}}
    line = key_line("bench_health", bench)
    assert line is not None and line.text() == "overruns 2 <= 0, over by 2"
