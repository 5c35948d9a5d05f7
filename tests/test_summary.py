"""summary.json: the gates.md schema exactly, strict JSON, and the comparison ``hil check`` uses."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from gate_streams import evaluate as run_gates
from gate_streams import ramp, simulate

from hil.gates import GATE_NAMES
from hil.summary import SUMMARY_KEYS, build_summary, compare_summaries, write_summary


@pytest.fixture(scope="module")
def run_and_summary():
    run = simulate(duration_s=4.0, speed_kmh=ramp([(0.0, 20.0), (4.0088, 28.0)]),
                   faults=("late-cutoff",), frame_lateness_ns=lambda t, i: 2000 * i,
                   time_mode="REALTIME")
    result, _, _ = run_gates(run)
    summary = build_summary(run.info, run.end, result, dut_command="hil-controller --fault "
                            "late-cutoff", firmware_version=0x8001, mcap_path="out/run.mcap")
    return run, result, summary


def test_top_level_keys_are_the_gates_md_schema(run_and_summary):
    _, _, s = run_and_summary
    assert tuple(s)[:len(SUMMARY_KEYS)] == SUMMARY_KEYS
    assert set(s) - set(SUMMARY_KEYS) == {"schema_version", "time_scale", "stop_reason",
                                          "required_gates", "profile"}
    assert s["profile"] == "EU"
    assert s["verdict"] == "FAIL" and s["scenario"] == "synthetic"
    assert s["time_mode"] == "REALTIME"
    assert s["sim_duration_s"] == pytest.approx(4.0, abs=1e-12)
    assert isinstance(s["wall_duration_s"], float)
    assert s["dut"] == {"command": "hil-controller --fault late-cutoff",
                        "firmware_version": 0x8001}
    assert s["mcap"] == "out/run.mcap"


def test_gate_entries(run_and_summary):
    _, result, s = run_and_summary
    assert list(s["gates"]) == list(GATE_NAMES)
    for name, g in s["gates"].items():
        assert set(g) == {"verdict", "required", "figures", "thresholds", "failure"}, name
        assert g["verdict"] in ("PASS", "FAIL", "NOT_EXERCISED", "INCONCLUSIVE")
        assert g["verdict"] == str(result.gates[name].verdict)
        assert isinstance(g["required"], bool)
        assert g["thresholds"] == result.gates[name].thresholds
    assert s["gates"]["cutoff_command"]["failure"]["sim_time_s"] == pytest.approx(
        5.0 / 8.0 * 4.0088 + 0.03, abs=1e-9)
    assert s["gates"]["current_cap"]["failure"] is None


def test_bench_and_energy_sections(run_and_summary):
    run, _, s = run_and_summary
    b = s["bench"]
    assert set(b) == {"tick_hz", "lateness_us", "overruns", "frames_rx", "frames_tx",
                      "frames_dropped", "transport_drops", "peer_drops", "frames_invalid",
                      "frames_invalid_by_error"}
    assert b["tick_hz"] == 1000.0
    assert b["transport_drops"] == 0 and b["peer_drops"] == 0
    # the frames that open each period 0, 2, 4, 6 us late (and 8 us the battery's, 1 in 10)
    lat = np.array([2.0 * i for k in range(400) for i in range(5 if k % 10 == 0 else 4)])
    assert b["lateness_us"] == {"p50": pytest.approx(np.percentile(lat, 50)),
                                "p99": pytest.approx(np.percentile(lat, 99)),
                                "max": pytest.approx(8.0)}
    assert b["overruns"] == 0
    assert b["frames_rx"] == run.end.frames_rx and b["frames_tx"] == run.end.frames_tx
    # no energy accumulators in this stream: the audit is empty but its key is there
    assert s["energy_audit"] == {"closure_error_pct": None}


def test_summary_is_strict_json(run_and_summary, tmp_path):
    _, _, s = run_and_summary
    path = tmp_path / "summary.json"
    write_summary(path, s)
    back = json.loads(path.read_text())
    assert back == json.loads(json.dumps(s))
    # NaN never reaches the file: the NaN crossing fields became null
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    with pytest.raises(ValueError):
        write_summary(tmp_path / "bad.json", {"x": math.nan})


def test_compare_summaries_names_every_difference(run_and_summary):
    _, _, s = run_and_summary
    same = json.loads(json.dumps(s))
    same["mcap"] = "elsewhere.mcap"  # not a reproducible part
    same["wall_duration_s"] = 0.0
    assert compare_summaries(same, s) == []
    changed = json.loads(json.dumps(s))
    changed["gates"]["current_cap"]["verdict"] = "FAIL"
    changed["gates"]["cutoff_command"]["figures"]["latency_s"] = 0.0
    del changed["bench"]["overruns"]
    diffs = compare_summaries(changed, s)
    assert len(diffs) == 3
    assert any(d.startswith("gates.current_cap.verdict: stored 'FAIL', recomputed 'PASS'")
               for d in diffs)
    assert any(d.startswith("gates.cutoff_command.figures.latency_s:") for d in diffs)
    assert any(d.startswith("bench.overruns: missing from the stored summary") for d in diffs)


def test_timing_percentiles_compare_to_their_stated_resolution():
    """Files written before the streaming percentiles hold numpy's interpolated values."""
    from hil.summary import compare_summaries, event_differences

    def summary(p99: float, overruns: float) -> dict:
        return {"verdict": "PASS", "gates": {"bench_health": {"verdict": "PASS", "figures": {
            "lateness_us": {"p50": 10.0, "p99": p99, "max": 300.0}, "overruns": overruns}}}}

    assert compare_summaries(summary(150.2, 0), summary(150.9, 0)) == []  # within 1 us
    assert len(compare_summaries(summary(150.2, 0), summary(155.0, 0))) == 1
    assert len(compare_summaries(summary(150.2, 0), summary(150.2, 0.5))) == 1  # not timing
    event = {"seq": 1, "gate": "bench_health", "detail": {"lateness_p99_us": 201.4}}
    assert event_differences(event, {**event, "detail": {"lateness_p99_us": 202.0}}) == []
