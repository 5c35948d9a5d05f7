"""hil.summary_diff: what two LOCKSTEP summaries are compared on, and what is left out."""

from __future__ import annotations

import copy
import json
import subprocess
from pathlib import Path
from typing import Any

from hil.summary_diff import differences

REPO = Path(__file__).resolve().parent.parent


def _summary() -> dict[str, Any]:
    return {
        "verdict": "PASS", "wall_duration_s": 21.9,
        "bench": {"frames_rx": 6602, "frames_tx": 27609, "frames_paced": 18600},
        "gates": {
            "e2e_integrity": {"verdict": "PASS", "figures": {
                "frames_checked": 6602, "skipped_counter": 0,
                "response_latency_us": {"p50": 310.0}}},
            "bench_health": {"verdict": "PASS", "figures": {
                "frames_rx": 6602, "rx_records": 6602, "frames_invalid": 0,
                "frames_invalid_by_error": {}}},
        },
    }


def test_the_handshakes_frame_counts_and_wall_figures_are_left_out() -> None:
    a = _summary()
    b = copy.deepcopy(a)
    b["wall_duration_s"] = 58.3
    b["gates"]["e2e_integrity"]["figures"]["response_latency_us"]["p50"] = 900.0
    # one more IDLE answer before the first command; two frames lost in its burst
    for figures in (b["bench"], b["gates"]["bench_health"]["figures"]):
        figures["frames_rx"] = 6603
    b["bench"]["frames_tx"] = 27613
    b["gates"]["bench_health"]["figures"].update(
        rx_records=6603, frames_invalid=2, frames_invalid_by_error={"skipped_counter": 2})
    b["gates"]["e2e_integrity"]["figures"]["frames_checked"] = 6603
    assert differences(a, b) == []
    assert differences(a, b, handshake=True) == [
        "/bench/frames_rx: 6602 != 6603 (rel 1.51e-04)",
        "/bench/frames_tx: 27609 != 27613 (rel 1.45e-04)",
        "/gates/bench_health/figures/frames_invalid: 0 != 2 (rel 1.00e+00)",
        "/gates/bench_health/figures/frames_invalid_by_error/skipped_counter: only in B",
        "/gates/bench_health/figures/frames_rx: 6602 != 6603 (rel 1.51e-04)",
        "/gates/bench_health/figures/rx_records: 6602 != 6603 (rel 1.51e-04)",
        "/gates/e2e_integrity/figures/frames_checked: 6602 != 6603 (rel 1.51e-04)",
    ]


def test_the_runs_own_figures_and_verdicts_are_compared() -> None:
    a = _summary()
    b = copy.deepcopy(a)
    b["bench"]["frames_paced"] = 18599
    b["gates"]["e2e_integrity"]["figures"]["skipped_counter"] = 1
    b["gates"]["e2e_integrity"]["verdict"] = "FAIL"
    assert differences(a, b) == [
        "/bench/frames_paced: 18600 != 18599 (rel 5.38e-05)",
        "/gates/e2e_integrity/figures/skipped_counter: 0 != 1 (rel 1.00e+00)",
        "/gates/e2e_integrity/verdict: 'PASS' != 'FAIL'",
    ]


def test_compare_summaries_exits_1_on_a_difference_and_names_it(tmp_path: Path) -> None:
    a = _summary()
    b = copy.deepcopy(a)
    b["bench"]["frames_rx"] = 6603
    (tmp_path / "a.json").write_text(json.dumps(a))
    (tmp_path / "b.json").write_text(json.dumps(b))
    script = str(REPO / "scripts" / "compare-summaries")
    same = subprocess.run([script, str(tmp_path / "a.json"), str(tmp_path / "b.json")],
                          capture_output=True, text=True, timeout=60)
    assert same.returncode == 0 and same.stdout.startswith("0 difference(s)"), same.stderr
    differ = subprocess.run([script, str(tmp_path / "a.json"), str(tmp_path / "b.json"),
                             "--handshake"], capture_output=True, text=True, timeout=60)
    assert differ.returncode == 1
    assert differ.stdout.splitlines() == [
        "/bench/frames_rx: 6602 != 6603 (rel 1.51e-04)",
        f"1 difference(s) between {tmp_path / 'a.json'} and {tmp_path / 'b.json'}"]
