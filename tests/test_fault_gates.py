"""``fault_reaction`` and ``fault_tolerance``: what each injection is owed, and the verdicts.

The in-process runs are :func:`gate_streams.simulate`: the bench's own codec and
injector on the transmit side, the reference controller's logic (and its fault
variants) on the other. The sealed run is the real bench against the real controller
process, re-judged from its MCAP by ``hil check``.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from gate_streams import evaluate, simulate, write_run
from sealed_run import reproduced, run_sealed

from hil.binding import default as default_binding
from hil.inject.expect import check_expectations, default_expectation
from hil.inject.spec import FaultInjection, InjectionError, parse

FILES = Path(__file__).parent / "files"
ICD = default_binding().icd


def _inj(text: str, expect: str | None = None) -> FaultInjection:
    """A ``--fault`` SPEC, with the scenario-only ``expect`` if given."""
    inj = parse(text)
    return inj if expect is None else dataclasses.replace(inj, expect=expect)


def _owed(text: str, expect: str | None = None) -> tuple[str, str | None, bool]:
    e = default_expectation(_inj(text, expect), ICD)
    return e.outcome, e.code, e.latched


@pytest.mark.parametrize(("text", "owed"), [
    ("BENCH_Wheel:drop@1s+0.06s", ("react", "SENSOR_TIMEOUT", False)),
    ("BENCH_Wheel:drop@1s+0.03s", ("tolerate", None, False)),
    ("BENCH_Wheel:drop@1s+0.04s", ("", "SENSOR_TIMEOUT", False)),
    ("BENCH_HMI:drop@1s+0.12s", ("react", "HMI_TIMEOUT", False)),
    ("BENCH_HMI:drop@1s+0.06s", ("tolerate", None, False)),
    ("BENCH_HMI:drop@1s+0.1s", ("", "HMI_TIMEOUT", False)),
    ("BENCH_Battery:drop@1s+5s", ("tolerate", None, False)),
    ("BENCH_Pedal:crc@1s+0.1s", ("react", "E2E_ERROR", False)),
    ("BENCH_Motor:counter_skip@1s+0.1s", ("react", "E2E_ERROR", False)),
    ("BENCH_Battery:crc@1s+0.1s", ("", "E2E_ERROR", False)),
    ("BENCH_Wheel.WheelSpeed:signal_invalid@1s+0.1s", ("react", "SIGNAL_INVALID", True)),
    ("BENCH_Wheel.WheelSpeed:signal_value=0@1s+2s", ("by rule", None, False)),
])
def test_what_each_injection_is_owed_by_default(text: str, owed: tuple[Any, ...]) -> None:
    assert _owed(text) == owed


def test_expect_overrides_the_default_and_an_open_case_must_say_it() -> None:
    assert _owed("BENCH_Wheel:drop@1s+0.04s", "react") == ("react", "SENSOR_TIMEOUT", False)
    assert _owed("BENCH_Battery:crc@1s+0.1s", "tolerate") == ("tolerate", None, False)
    with pytest.raises(InjectionError) as err:
        check_expectations([parse("BENCH_Wheel:drop@1s+0.04s")], ICD)
    assert err.value.key.endswith(".expect") and "say expect" in str(err.value)
    with pytest.raises(InjectionError, match="10 ms sensor frames, not BENCH_Battery"):
        check_expectations([parse("BENCH_Battery:counter_freeze@1s+0.1s")], ICD)


MATRIX = ("BENCH_Wheel:crc@1s+0.3s", "BENCH_Pedal:counter_freeze@3s+0.3s",
          "BENCH_Motor:counter_repeat@5s+0.3s", "BENCH_Wheel:counter_skip@7s+0.3s",
          "BENCH_Pedal:dlc@9s+0.3s", "BENCH_Motor:duplicate@11s+0.3s",
          "BENCH_Wheel:drop@13s+0.2s", "BENCH_Pedal:drop@15s+0.03s",
          "BENCH_Battery:drop@16s+1s")


def _rows(faults: tuple[str, ...] = ()) -> tuple[Any, dict[str, list[dict[str, Any]]]]:
    run = simulate(duration_s=19.0, faults=faults,
                   fault_injections=tuple(parse(t) for t in MATRIX),
                   required=("fault_reaction", "fault_tolerance"))
    result, _, _ = evaluate(run)
    rows = {g: result.gates[g].figures["injections"] for g in ("fault_reaction",
                                                               "fault_tolerance")}
    return result, rows


def _failed(rows: dict[str, list[dict[str, Any]]]) -> dict[str, list[str]]:
    return {g: [f"{r['kind']} {r['target']}" for r in rs if r["verdict"] != "PASS"]
            for g, rs in rows.items()}


def test_the_reference_controller_reacts_and_tolerates_as_owed() -> None:
    result, rows = _rows()
    assert str(result.gates["fault_reaction"].verdict) == "PASS"
    assert str(result.gates["fault_tolerance"].verdict) == "PASS"
    react = {r["kind"]: r for r in rows["fault_reaction"]}
    assert set(react) == {"crc", "counter_freeze", "counter_repeat", "counter_skip", "dlc",
                          "duplicate", "drop"}
    assert [r["kind"] for r in rows["fault_tolerance"]] == ["drop", "drop"]
    for r in react.values():
        assert r["reaction_s"] is not None and 0.0 <= r["reaction_s"] <= 0.1, r
        assert r["code_seen"] == (1 if r["kind"] == "drop" else 2), r
        assert 0.5 - 1e-6 <= r["recovery_s"] <= 0.52, r
    # the clock starts where faults.md says: the second frame of a freeze, 50 ms after the
    # last frame before a drop
    assert react["counter_freeze"]["onset_s"] == pytest.approx(3.01)
    assert react["drop"]["onset_s"] == pytest.approx(12.99 + 0.05)
    assert react["counter_repeat"]["first_valid_s"] == pytest.approx(5.01)


@pytest.mark.parametrize(("variant", "failing"), [
    ("ignores-crc", {"fault_reaction": ["crc BENCH_Wheel"]}),
    ("ignores-counter", {"fault_reaction": [
        "counter_freeze BENCH_Pedal", "counter_repeat BENCH_Motor", "counter_skip BENCH_Wheel",
        "duplicate BENCH_Motor"]}),
    ("overreacts", {"fault_tolerance": ["drop BENCH_Pedal"]}),
    ("recovers-early", {"fault_reaction": [
        "crc BENCH_Wheel", "counter_freeze BENCH_Pedal", "counter_repeat BENCH_Motor",
        "counter_skip BENCH_Wheel", "dlc BENCH_Pedal", "duplicate BENCH_Motor",
        "drop BENCH_Wheel"]}),
])
def test_each_fault_variant_fails_exactly_the_injections_of_its_class(
        variant: str, failing: dict[str, list[str]]) -> None:
    result, rows = _rows((variant,))
    got = {g: names for g, names in _failed(rows).items() if names}
    assert got == failing
    assert {g for g, r in result.gates.items() if str(r.verdict) == "FAIL"} == set(failing)


def test_an_injection_that_disturbs_no_frame_is_inconclusive_not_passed() -> None:
    # every 50th frame inside 0.2 s: 20 frames, none disturbed
    run = simulate(duration_s=3.0, fault_injections=(parse("BENCH_Wheel:crc=50@1s+0.2s"),),
                   required=("fault_reaction",))
    result, _, _ = evaluate(run)
    gate = result.gates["fault_reaction"]
    assert str(gate.verdict) == "INCONCLUSIVE"
    assert "no disturbed frame" in gate.figures["injections"][0]["problem"]


def test_a_run_that_ends_before_the_recovery_is_inconclusive() -> None:
    run = simulate(duration_s=1.4, fault_injections=(parse("BENCH_Wheel:crc@1s+0.3s"),),
                   required=("fault_reaction",))
    result, _, _ = evaluate(run)
    row = result.gates["fault_reaction"].figures["injections"][0]
    assert str(result.gates["fault_reaction"].verdict) == "INCONCLUSIVE"
    assert row["reaction_s"] == 0.0 and "ended before" in row["problem"]


def test_the_fault_records_go_through_the_mcap_and_check_reproduces_the_gates(
        tmp_path: Path) -> None:
    from hil.mcaplog.reader import read_run

    run = simulate(duration_s=6.0, faults=("recovers-early",),
                   fault_injections=(parse("BENCH_Wheel:crc@1s+0.3s"),
                                     parse("BENCH_Pedal:drop@3s+0.03s")),
                   required=("fault_reaction", "fault_tolerance"))
    path = tmp_path / "run.mcap"
    write_run(path, run)
    log = read_run(path)
    assert [(e["event"], e["injection"]["kind"]) for e in log.fault_events] == [
        ("start", "crc"), ("end", "crc"), ("start", "drop"), ("end", "drop")]
    proc = subprocess.run([sys.executable, "-m", "hil.cli.main", "check", str(path), "--json"],
                          capture_output=True, text=True, timeout=120)
    out = json.loads(proc.stdout)
    assert out["stored_summary_matches"] is True, out["differences"]
    assert out["gates"]["fault_reaction"]["verdict"] == "FAIL"
    assert out["gates"]["fault_tolerance"]["verdict"] == "PASS"


@pytest.mark.sealed
@pytest.mark.heavy
@pytest.mark.parametrize("variant", ["", "recovers-early"])
def test_the_real_controller_against_every_self_recovering_kind(tmp_path: Path,
                                                                variant: str) -> None:
    """Sealed LOCKSTEP, the real bench and controller process, re-judged by hil check."""
    run = run_sealed(FILES / "fault_kinds.toml", tmp_path / "o", channel="239.74.163.11",
                     controller_fault=variant, timeout_s=300)
    summary = run.summary
    rows = {g: summary["gates"][g]["figures"]["injections"]
            for g in ("fault_reaction", "fault_tolerance")}
    failed = {g: v for g, v in _failed(rows).items() if v}
    if variant:
        assert summary["verdict"] == "FAIL"
        assert failed == {"fault_reaction": [
            "crc BENCH_Wheel", "counter_freeze BENCH_Pedal", "counter_repeat BENCH_Motor",
            "counter_skip BENCH_Wheel", "dlc BENCH_Pedal", "duplicate BENCH_Motor",
            "drop BENCH_Wheel"]}
    else:
        assert summary["verdict"] == "PASS", failed
        assert len(rows["fault_reaction"]) == 7 and len(rows["fault_tolerance"]) == 3
    ok, check_output = reproduced(run)
    assert ok, check_output


def test_the_report_has_a_row_and_a_strip_plot_per_injection(tmp_path: Path) -> None:
    from hil.report import write_reports

    run = simulate(duration_s=6.0, fault_injections=(
        parse("BENCH_Wheel:crc@1s+0.3s"),
        _inj("BENCH_Battery.PackTemp:signal_offset=5@3s+1s", "tolerate")),
        required=("fault_reaction", "fault_tolerance"))
    write_run(tmp_path / "run.mcap", run)
    write_reports(tmp_path / "run.mcap", tmp_path / "rep")
    html = (tmp_path / "rep" / "report.html").read_text()
    section = html[html.index('<h2 id="faults">'):html.index('<h2 id="plots">')]
    assert section.count("<tr title=") == 2
    assert "crc on BENCH_Wheel at 1 s for 0.3 s" in section
    assert "E2E_ERROR after" in section  # the FaultCode by name, with its delay
    assert section.count('<figure id="fault-') == 2 and section.count("<svg") == 2
    assert "PackTemp" in section  # the disturbed signal's own strip
    plain = simulate(duration_s=2.0, required=())
    write_run(tmp_path / "plain.mcap", plain)
    write_reports(tmp_path / "plain.mcap", tmp_path / "rep2")
    assert 'id="faults"' not in (tmp_path / "rep2" / "report.html").read_text()


def test_delay_and_flood_are_judged_like_the_timeouts_and_tolerated() -> None:
    """A 100 ms delay is a 110 ms gap (SENSOR_TIMEOUT, then the late frames count as
    valid); a 20 ms delay and a 4000 fps flood are tolerated; a controller that calls a
    sensor lost after 20 ms faults on the 20 ms delay (a 30 ms gap)."""
    injections = (parse("BENCH_Wheel:delay=100@1s+1s"), parse("BENCH_Pedal:delay=20@4s+1s"),
                  parse("BUS:flood=4000@6s+1s"))
    for faults, failing in (((), {}), (("overreacts",), {
            "fault_tolerance": ["delay BENCH_Pedal"]})):
        run = simulate(duration_s=8.5, faults=faults, fault_injections=injections,
                       required=("fault_reaction", "fault_tolerance"))
        result, _, _ = evaluate(run)
        rows = {g: result.gates[g].figures["injections"]
                for g in ("fault_reaction", "fault_tolerance")}
        assert {g: v for g, v in _failed(rows).items() if v} == failing, rows
        assert [r["kind"] for r in rows["fault_tolerance"]] == ["delay", "flood"]
        react = rows["fault_reaction"][0]
        assert react["kind"] == "delay" and react["expected_code"] == "SENSOR_TIMEOUT"
        if not faults:
            assert react["onset_s"] == pytest.approx(0.99 + 0.05)
            assert react["first_valid_s"] == pytest.approx(1.1)  # the first late frame
            assert react["recovery_s"] == pytest.approx(0.5, abs=0.011)
    floods = [r for r in run.records if getattr(r, "message", None) == "FLOOD"]
    assert len(floods) == 4000


@pytest.mark.sealed
@pytest.mark.heavy
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_bench_survives_a_4000_fps_flood_for_30_s(tmp_path: Path, mode: str) -> None:
    """The issue's full-rate flood: the frames on /can/tx at 4000 fps (within 5 %), the
    controller tolerating it, and never a controller FAIL; in REALTIME, where this machine
    cannot hold bench_health even without a flood, the run is INCONCLUSIVE, not FAIL."""
    from hil.mcaplog.reader import read_run

    run = run_sealed(FILES / "flood.toml", tmp_path / "o", channel="239.74.163.12",
                     time_mode=mode, extra=("--fault", "BUS:flood=4000@5s+30s"), check=False)
    summary = run.summary
    log = read_run(run.mcap)
    flood = [f for f in log.frames if f.direction == "tx" and f.arbitration_id == 0x001]
    span_s = 30.0
    assert abs(len(flood) / span_s - 4000.0) <= 0.05 * 4000.0, len(flood)
    # LOCKSTEP sends each flood frame in the tick it is due; a REALTIME bench that fell
    # behind (a loaded machine, tests in parallel) sends the late ones on catching up, after
    # 35 s but within the run
    end_s = 35.0 if mode == "lockstep" else summary["sim_duration_s"]
    assert all(5.0 - 1e-9 <= f.sim_time_s < end_s for f in flood), (
        min(f.sim_time_s for f in flood), max(f.sim_time_s for f in flood))
    assert [int.from_bytes(f.data, "little") for f in flood] == list(range(len(flood)))
    gates = summary["gates"]
    assert not [g for g, r in gates.items() if r["verdict"] == "FAIL" and g != "bench_health"]
    if mode == "lockstep":
        assert gates["fault_tolerance"]["verdict"] == "PASS", gates["fault_tolerance"]
        assert summary["verdict"] == "PASS"
        assert gates["bench_health"]["figures"]["bench_fault_periods"] == 0
    else:
        # paced on a shared machine: a late period may make the controller see a gap and
        # fault; the bench then excuses it (INCONCLUSIVE, naming the bench fault), never FAIL
        tolerance = gates["fault_tolerance"]
        assert tolerance["verdict"] in ("PASS", "INCONCLUSIVE"), tolerance
        if tolerance["verdict"] == "INCONCLUSIVE":
            assert "bench_fault" in (tolerance["failure"] or {}), tolerance
        assert summary["verdict"] in ("PASS", "INCONCLUSIVE")


def test_a_gate_on_a_falsified_input_is_excused_not_failed() -> None:
    """WheelSpeed forced to 0 while the bike passes 25 km/h: the controller assists on (it
    believes the bike stands), so on the true speed the cutoff is missed; that is the
    injection's doing, judged by the fault gates, so cutoff_command is excused
    (INCONCLUSIVE, naming the injection); without the injection the same run PASSES."""
    from gate_streams import ramp

    inj = _inj("BENCH_Wheel.WheelSpeed:signal_value=0@1s+3s", "tolerate")
    run = simulate(duration_s=6.0, speed_kmh=ramp([(0.0, 22.0), (2.0, 26.0), (6.0, 26.0)]),
                   fault_injections=(inj,), required=("cutoff_command",))
    result, _, _ = evaluate(run)
    cutoff = result.gates["cutoff_command"]
    assert str(cutoff.verdict) == "INCONCLUSIVE"
    assert cutoff.failure is not None
    assert cutoff.failure["falsified_by"] == inj.label()
    assert str(result.gates["fault_tolerance"].verdict) == "PASS"  # it did not fault
    plain = simulate(duration_s=6.0, speed_kmh=ramp([(0.0, 22.0), (2.0, 26.0), (6.0, 26.0)]),
                     required=("cutoff_command",))
    assert str(evaluate(plain)[0].gates["cutoff_command"].verdict) == "PASS"


def _latched_run(faults: tuple[str, ...], *injections: FaultInjection) -> dict[str, Any]:
    """15 km/h with a plausible MotorSpeed; the rider stops pedalling at 3 s (crank still,
    no push) and presses FaultAck at 1.5 s (too early: the cause is not gone 0.5 s) and at
    4.0 s (valid)."""
    from hil.plausibility import implied_wheel_kmh

    run = simulate(duration_s=6.0, faults=faults, fault_injections=injections,
                   motor_speed_rpm=lambda t: 15.0 / implied_wheel_kmh(1.0),
                   pedal_torque_at=lambda t: 20.0 if t < 3.0 else 0.0,
                   cadence_rpm=lambda t: 60.0 if t < 3.0 else 0.0,
                   fault_ack=lambda t: int(1.5 <= t < 1.6 or 4.0 <= t < 4.2),
                   required=("fault_reaction", "fault_tolerance", "fault_latch"))
    result, _, _ = evaluate(run)
    return {g: result.gates[g] for g in ("fault_reaction", "fault_tolerance", "fault_latch")}


def test_an_invalid_value_latches_until_a_valid_fault_ack() -> None:
    gates = _latched_run((), parse("BENCH_Wheel.WheelSpeed:signal_invalid@1s+0.3s"))
    assert {g: str(r.verdict) for g, r in gates.items()} == {
        "fault_reaction": "PASS", "fault_tolerance": "NOT_EXERCISED", "fault_latch": "PASS"}
    react = gates["fault_reaction"].figures["injections"][0]
    assert react["code_seen_name"] == "SIGNAL_INVALID" and react["reaction_s"] == 0.0
    latch = gates["fault_latch"].figures["injections"][0]
    assert latch["acks_ignored"] == 1  # the press at 1.5 s: the cause gone only 0.19 s
    assert latch["ack_at_s"] == pytest.approx(4.0)
    assert 0.0 <= latch["release_s"] <= 0.02


def test_no_latch_fails_fault_latch_and_the_latch_outlasts_its_cause() -> None:
    gates = _latched_run(("no-latch",), parse("BENCH_Wheel.WheelSpeed:signal_invalid@1s+0.3s"))
    assert str(gates["fault_reaction"].verdict) == "PASS"
    assert str(gates["fault_latch"].verdict) == "FAIL"
    row = gates["fault_latch"].figures["injections"][0]
    assert row["problem"] == "left FAULT before a valid FaultAck"


def test_a_stuck_wheel_speed_is_judged_by_the_speed_rule() -> None:
    """WheelSpeed forced to 0 at 15 km/h: the speed rule holds from 1 s, so a reaction is
    owed 1 s later (SPEED_PLAUSIBILITY, latched); an offset of +1 km/h breaks no rule and
    is owed tolerance. no-plausibility drives on the stuck value and fails the first."""
    stuck = parse("BENCH_Wheel.WheelSpeed:signal_value=0@1s+2s")
    offset = parse("BENCH_Wheel.WheelSpeed:signal_offset=1@4.6s+0.5s")
    gates = _latched_run((), stuck, offset)
    assert {g: str(r.verdict) for g, r in gates.items()} == {
        "fault_reaction": "PASS", "fault_tolerance": "PASS", "fault_latch": "PASS"}
    react = gates["fault_reaction"].figures["injections"]
    assert len(react) == 1 and react[0]["expected_code"] == "SPEED_PLAUSIBILITY"
    assert react[0]["onset_s"] == pytest.approx(2.0)  # 1 s into the implausible state
    assert 0.0 <= react[0]["reaction_s"] <= 0.02
    assert gates["fault_tolerance"].figures["injections"][0]["kind"] == "signal_offset"
    latch = gates["fault_latch"].figures["injections"][0]
    assert latch["ack_at_s"] == pytest.approx(4.0)
    bad = _latched_run(("no-plausibility",), stuck, offset)
    assert str(bad["fault_reaction"].verdict) == "FAIL"
    assert str(bad["fault_tolerance"].verdict) == "PASS"


E2E = ("crc BENCH_Wheel 15", "counter_freeze BENCH_Pedal 30", "counter_repeat BENCH_Motor 45",
       "counter_skip BENCH_Wheel 60", "dlc BENCH_Pedal 75", "duplicate BENCH_Motor 90",
       "crc BENCH_Pedal 105", "crc BENCH_Motor 195")
TIMEOUTS = ("drop BENCH_Wheel 120", "delay BENCH_Wheel 165", "drop BENCH_HMI 172",
            "drop BENCH_Pedal 215")


@pytest.mark.sealed
@pytest.mark.heavy
@pytest.mark.parametrize(("variant", "failing"), [
    ("", {}),
    # the every-3rd-frame crc is caught anyway: the frame after each bad one shows the
    # counter jump the bad frame left (the codec takes no counter from it), 10 ms later
    ("ignores-crc", {"fault_reaction": ["crc BENCH_Wheel 15", "crc BENCH_Motor 195"]}),
    ("overreacts", {"fault_tolerance": ["drop BENCH_Motor 135", "delay BENCH_Pedal 180"]}),
    ("no-latch", {"fault_latch": ["signal_value BENCH_Wheel.WheelSpeed 225",
                                  "signal_invalid BENCH_Wheel.WheelSpeed 233"]}),
    # one variant per gate above in CI; the other reaction variants (each also judged
    # in-process above, test_each_fault_variant_fails_...) in the release lane
    pytest.param("ignores-counter", {"fault_reaction": [
        "counter_freeze BENCH_Pedal 30", "counter_repeat BENCH_Motor 45",
        "counter_skip BENCH_Wheel 60", "duplicate BENCH_Motor 90"]}, marks=pytest.mark.release),
    pytest.param("recovers-early", {"fault_reaction": sorted(
        E2E + TIMEOUTS, key=lambda r: float(r.split()[-1]))}, marks=pytest.mark.release),
    pytest.param("ignore-sensor-timeout", {"fault_reaction": list(TIMEOUTS)},
                 marks=pytest.mark.release),
    pytest.param("no-plausibility", {"fault_reaction": [
        "signal_value BENCH_Wheel.WheelSpeed 225"]}, marks=pytest.mark.release),
])
def test_fault_matrix_passes_the_reference_and_fails_each_variant_on_its_class(
        tmp_path: Path, variant: str, failing: dict[str, list[str]]) -> None:
    """scenarios/fault_matrix.toml, sealed LOCKSTEP, the real controller process."""
    s = run_sealed("fault_matrix", tmp_path / "o", channel="239.74.163.13",
                   controller_fault=variant, check=False).summary
    got: dict[str, list[str]] = {}
    for gate in ("fault_reaction", "fault_tolerance", "fault_latch"):
        for r in s["gates"][gate]["figures"]["injections"]:
            if r["verdict"] == "FAIL":
                got.setdefault(gate, []).append(f"{r['kind']} {r['target']} {r['start_s']:g}")
    assert got == failing
    assert {g for g, r in s["gates"].items() if r["verdict"] == "FAIL"} == set(failing)
    assert s["verdict"] == ("FAIL" if failing else "PASS")
    assert len(s["gates"]["fault_reaction"]["figures"]["injections"]) == 14
    assert len(s["gates"]["fault_tolerance"]["figures"]["injections"]) == 8
    if not variant:
        _frames_carry_exactly_the_disturbances(tmp_path / "o" / "fault_matrix.mcap")
        latch = s["gates"]["fault_latch"]["figures"]["injections"]
        assert [(r["kind"], r["ack_at_s"]) for r in latch] == [("signal_value", 229.5),
                                                               ("signal_invalid", 235.0)]
        assert all(0.0 <= r["release_s"] <= 0.02 for r in latch), latch


# the decode error each E2E kind leaves on the frames inside its window (a fresh receiver)
KIND_ERRORS = {"crc": "BAD_CRC", "counter_freeze": "REPEATED_COUNTER",
               "counter_repeat": "REPEATED_COUNTER", "counter_skip": "SKIPPED_COUNTER",
               "dlc": "WRONG_DLC", "duplicate": "REPEATED_COUNTER",
               "signal_invalid": "OUT_OF_RANGE"}  # E2E valid: the reserved raw value


def _frames_carry_exactly_the_disturbances(mcap: Path) -> None:
    """/can/tx of the run, decoded by a receiver of its own: each E2E kind's error (and an
    invalid value's out-of-range reading) inside its window, none anywhere else (but the one
    counter jump a receiver sees on the first good frame after frames whose counter it could
    not take), no error from a signal kind,
    a delay's frames late and none lost, the flood at its rate."""
    import can

    from hil.codec import Codec
    from hil.mcaplog.reader import read_run

    log = read_run(mcap)
    starts = [e["injection"] for e in log.fault_events if e["event"] == "start"]
    rx = Codec.load()
    seen: dict[int, list[tuple[float, tuple[str, ...]]]] = {}
    flood = 0
    for f in log.frames:
        if f.direction != "tx" or f.sim_time_s < 0.0:
            continue
        if f.message == "FLOOD":
            flood += 1
            continue
        d = rx.decode(can.Message(arbitration_id=f.arbitration_id, data=f.data,
                                  is_extended_id=False, dlc=f.dlc))
        seen.setdefault(f.arbitration_id, []).append((f.sim_time_s,
                                                      tuple(e.name for e in d.errors)))
    ids = {m.name: m.frame_id for m in rx.db.messages}
    explained: set[tuple[int, float]] = set()
    for inj in starts:
        if inj["kind"] == "flood":
            assert flood == round(inj["params"]["fps"] * inj["duration_s"])
            continue
        t0, t1 = inj["start_s"], inj["start_s"] + inj["duration_s"]
        frames = seen[ids[inj["message"]]]
        inside = [(t, e) for t, e in frames if t0 - 1e-9 <= t < t1 - 1e-9]
        want = KIND_ERRORS.get(inj["kind"])
        if want is not None:
            assert any(want in e for _, e in inside), inj["label"]
            explained.update((ids[inj["message"]], t) for t, e in inside if e)
            after = [(t, e) for t, e in frames if t >= t1 - 1e-9][:1]
            explained.update((ids[inj["message"]], t) for t, e in after
                             if e == ("SKIPPED_COUNTER",))
        elif inj["kind"] == "delay":
            late = inj["params"]["delay_ms"] / 1000.0
            assert not [t for t, _ in frames if t0 - 1e-9 <= t < t0 + late - 1e-9]
            assert all(not e for _, e in inside), inj["label"]
        elif inj["kind"].startswith("signal_"):
            assert inside and all(not e for _, e in inside), inj["label"]
    stray = [(hex(i), t, e) for i, frames in seen.items() for t, e in frames
             if e and (i, t) not in explained]
    assert not stray, stray[:5]
