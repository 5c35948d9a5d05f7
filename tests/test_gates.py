"""GateSet: registry, thresholds, the run-verdict rule, live/offline agreement, feeding rules."""

from __future__ import annotations

import json
import time

import pytest
from gate_streams import ALL_GATES, ramp, simulate
from gate_streams import evaluate as run_gates

from hil.errors import ConfigError, HilError
from hil.gates import (
    GATE_NAMES,
    GateResult,
    GateSet,
    Verdict,
    default_thresholds,
    gate_class,
    run_verdict,
)
from hil.records import FrameRecord, PeriodRecord, RunEnd, RunInfo
from hil.scenario import load as load_scenario

GATES_MD_ORDER = ("cutoff_command", "cutoff_torque", "reengage_hysteresis", "current_cap",
                  "derating", "winding_limit", "sensor_timeout_reaction", "fault_reaction",
                  "fault_tolerance", "fault_latch", "run_on", "brake_cutoff",
                  "pedal_only_assist", "activation", "walk_assist", "cutoff_tolerance",
                  "assist_ratio",
                  "e2e_integrity",
                  "command_timing", "energy_audit", "bench_health")


def info(**kw) -> RunInfo:
    base = dict(scenario="t", time_mode="LOCKSTEP", time_scale=1, tick_hz=1000.0,
                duration_s=1.0, required_gates=(), thresholds={})
    base.update(kw)
    return RunInfo(**base)


def test_registry_holds_every_gate_of_gates_md_in_order():
    assert GATE_NAMES == GATES_MD_ORDER == ALL_GATES
    defaults = default_thresholds()
    assert tuple(defaults) == GATES_MD_ORDER
    assert defaults["current_cap"] == {"cap_a": 28.57, "margin_a": 0.5}
    assert defaults["cutoff_torque"] == {"torque_max_nm": 0.5, "settle_s": 1.0, "bin_s": 0.5}
    assert defaults["derating"]["response_s"] == 1.0
    assert defaults["bench_health"]["lateness_p99_max_us"] == 200.0
    with pytest.raises(ConfigError, match=r"unknown gate 'speed'.*valid gates: cutoff_command"):
        gate_class("speed")


@pytest.mark.parametrize("name", ["reference_cycle", "sensor_dropout", "soak_6pct",
                                  "hot_day_soak"])
def test_shipped_scenarios_name_known_gates(name):
    sc = load_scenario(name, known_gates=default_thresholds())
    assert set(sc.required_gates) <= set(GATE_NAMES)
    GateSet(info(required_gates=tuple(sc.required_gates), thresholds=sc.thresholds))


@pytest.mark.parametrize(("kw", "message"), [
    ({"required_gates": ("cutoff", )}, r"required gate 'cutoff' is unknown; valid gates: "),
    ({"thresholds": {"speed": {"x": 1.0}}}, r"unknown gate 'speed'; valid gates: "),
    ({"thresholds": {"derating": {"response": 2.0}}},
     r"gate 'derating' has no threshold 'response'; valid: derate_start_k, derate_end_k"),
    ({"thresholds": {"derating": {"response_s": "2"}}}, r"derating.response_s must be a number"),
    ({"thresholds": {"derating": {"response_s": float("nan")}}}, r"not a finite number"),
    ({"thresholds": {"derating": {"derate_end_k": 330.0}}}, r"derate_end_k must be above"),
    ({"thresholds": {"cutoff_torque": {"bin_s": 0.0}}}, r"bin_s = 0.0 must be > 0"),
    ({"thresholds": {"current_cap": {"margin_a": -1.0}}}, r"margin_a = -1.0 must be >= 0"),
])
def test_bad_gate_configuration_is_a_clear_config_error(kw, message):
    with pytest.raises(ConfigError, match=message):
        GateSet(info(**kw))


def test_overrides_merge_with_defaults_and_are_reported():
    gs = GateSet(info(thresholds={"current_cap": {"margin_a": 1}}))
    res = gs.finish(RunEnd(1, 0.0, 0.0, 0, 0, 0, 0, "completed"))
    assert res.gates["current_cap"].thresholds == {"cap_a": 28.57, "margin_a": 1.0}
    assert res.gates["derating"].thresholds == default_thresholds()["derating"]


def result(verdict: Verdict, required: bool = True, name: str = "g") -> GateResult:
    return GateResult(name=name, verdict=verdict, required=required, figures={}, thresholds={})


@pytest.mark.parametrize(("gates", "want"), [
    ({"a": (Verdict.PASS, True), "bench_health": (Verdict.PASS, True)}, Verdict.PASS),
    ({"a": (Verdict.FAIL, False), "b": (Verdict.INCONCLUSIVE, True),
      "bench_health": (Verdict.PASS, True)}, Verdict.FAIL),
    ({"a": (Verdict.NOT_EXERCISED, True), "bench_health": (Verdict.PASS, True)},
     Verdict.INCONCLUSIVE),
    ({"a": (Verdict.INCONCLUSIVE, True), "bench_health": (Verdict.PASS, True)},
     Verdict.INCONCLUSIVE),
    ({"a": (Verdict.NOT_EXERCISED, False), "b": (Verdict.INCONCLUSIVE, False),
      "bench_health": (Verdict.PASS, False)}, Verdict.PASS),
    ({"a": (Verdict.PASS, True), "bench_health": (Verdict.NOT_EXERCISED, False)},
     Verdict.INCONCLUSIVE),
    # a bench fault alone never fails the controller: the run is INCONCLUSIVE
    ({"a": (Verdict.PASS, True), "bench_health": (Verdict.FAIL, True)}, Verdict.INCONCLUSIVE),
    ({"a": (Verdict.FAIL, True), "bench_health": (Verdict.FAIL, True)}, Verdict.FAIL),
])
def test_run_verdict_rule(gates, want):
    results = {n: result(v, r, n) for n, (v, r) in gates.items()}
    assert run_verdict(results) is want


@pytest.fixture(scope="module")
def fault_runs():
    climb = ramp([(0.0, 20.0), (4.0088, 28.0)])
    runs = {
        "reference": simulate(duration_s=5.0, speed_kmh=climb),
        "late-cutoff": simulate(duration_s=5.0, speed_kmh=climb, faults=("late-cutoff",)),
        "over-cap": simulate(duration_s=5.0, speed_kmh=climb, faults=("over-cap",)),
        "bad-crc": simulate(duration_s=5.0, speed_kmh=climb, faults=("bad-crc",)),
        "silent": simulate(duration_s=5.0, speed_kmh=climb, silent_from_s=4.0),
    }
    return runs


def test_live_fail_is_final_and_failed_never_reverts(fault_runs):
    for name, run in fault_runs.items():
        gs = GateSet(run.info)
        ever_failed: set[str] = set()
        was_failed = False
        for rec in run.records:
            gs.on_record(rec)
            ever_failed |= {g for g, v in gs.live().items() if v is Verdict.FAIL}
            assert gs.failed or not was_failed, name
            was_failed = gs.failed
        res = gs.finish(run.end)
        final_failed = {g for g, r in res.gates.items() if r.verdict is Verdict.FAIL}
        assert ever_failed <= final_failed, name
        assert (res.verdict is Verdict.FAIL) == bool(final_failed), name
        assert bool(ever_failed) == (name != "reference"), name


def test_variant_verdicts(fault_runs):
    verdicts = {name: run_gates(run)[0] for name, run in fault_runs.items()}
    failed = {name: {g for g, r in v.gates.items() if r.verdict is Verdict.FAIL}
              for name, v in verdicts.items()}
    assert failed == {"reference": set(), "late-cutoff": {"cutoff_command", "cutoff_torque"},
                      "over-cap": {"current_cap"}, "bad-crc": {"e2e_integrity"},
                      "silent": {"command_timing"}}


def roundtrip(rec: FrameRecord | PeriodRecord) -> FrameRecord | PeriodRecord:
    """What the MCAP log does to a record: JSON out, JSON in."""
    d = json.loads(json.dumps(rec.to_json()))
    return FrameRecord.from_json(d) if isinstance(rec, FrameRecord) else PeriodRecord.from_json(d)


def test_offline_reevaluation_of_json_records_is_identical(fault_runs):
    for name, run in fault_runs.items():
        live = GateSet(run.info)
        live_events = [e for r in run.records for e in live.on_record(r)]
        live_res = live.finish(run.end)
        back_info = RunInfo.from_json(json.loads(json.dumps(run.info.to_json())))
        back_end = RunEnd.from_json(json.loads(json.dumps(run.end.to_json())))
        off = GateSet(back_info)
        off_events = [e for r in run.records for e in off.on_record(roundtrip(r))]
        off_res = off.finish(back_end)
        assert off_res.verdict == live_res.verdict, name
        for g in GATE_NAMES:
            assert json.dumps(off_res.gates[g].to_json()) == json.dumps(
                live_res.gates[g].to_json()), (name, g)
        assert off_events == live_events, name


def test_records_must_come_in_seq_order_and_not_after_finish(fault_runs):
    run = fault_runs["reference"]
    gs = GateSet(run.info)
    gs.on_record(run.records[0])
    gs.on_record(run.records[1])
    with pytest.raises(HilError, match="seq order"):
        gs.on_record(run.records[0])
    gs.finish(run.end)
    with pytest.raises(HilError, match="after the run was finished"):
        gs.on_record(run.records[2])
    with pytest.raises(HilError, match="not a run record"):
        GateSet(run.info).on_record(run.end)  # type: ignore[arg-type]


def test_live_states_start_pending_and_finish_is_idempotent(fault_runs):
    run = fault_runs["reference"]
    gs = GateSet(run.info)
    assert set(gs.live().values()) == {Verdict.PENDING}
    for rec in run.records:
        gs.on_record(rec)
    assert gs.live()["energy_audit"] is Verdict.PENDING
    first = gs.finish(run.end)
    assert gs.finish(run.end) is first
    assert gs.status()["cutoff_command"] == "PASS"


def test_on_record_is_cheap(fault_runs):
    """The bench calls on_record about 600 times a second; it must cost microseconds."""
    run = fault_runs["reference"]
    gs = GateSet(run.info)
    t0 = time.perf_counter()
    for rec in run.records:
        gs.on_record(rec)
    per_record_us = (time.perf_counter() - t0) / len(run.records) * 1e6
    t0 = time.perf_counter()
    gs.finish(run.end)
    finish_ms = (time.perf_counter() - t0) * 1e3
    # measured about 3 us per record here; the bound leaves room for a loaded shared machine
    assert per_record_us < 100.0, per_record_us
    assert finish_ms < 500.0, finish_ms
