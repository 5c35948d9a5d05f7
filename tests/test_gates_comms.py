"""sensor_timeout_reaction, e2e_integrity and command_timing on LOCKSTEP record streams."""

from __future__ import annotations

import pytest
from gate_streams import evaluate as run_gates
from gate_streams import simulate

from hil.gates import Verdict
from hil.records import FrameRecord, Injection

WHEEL_LOSS = (Injection(message="BENCH_Wheel", from_s=2.0, to_s=2.5),)


# ---------------------------------------------------------------- sensor_timeout_reaction
@pytest.fixture(scope="module")
def dropout_reference():
    return run_gates(simulate(duration_s=3.5, injections=WHEEL_LOSS))


def test_sensor_timeout_reaction_pass(dropout_reference):
    result, _, _ = dropout_reference
    g = result.gates["sensor_timeout_reaction"]
    assert g.verdict is Verdict.PASS
    inj = g.figures["injections"][0]
    assert inj["message"] == "BENCH_Wheel" and inj["frames_sent_during_loss"] == 0
    # last wheel frame at 1.99 s; the controller faults once it is more than 50 ms old
    assert inj["fault_command_time_s"] == pytest.approx(2.05, abs=1e-9)
    assert inj["reaction_time_s"] == pytest.approx(0.05, abs=1e-9)
    assert g.figures["worst_reaction_s"] == pytest.approx(0.05, abs=1e-9)
    assert inj["fault_code"] == 1  # SENSOR_TIMEOUT, from MCU_Status
    # the drop-out's missing frames are not taken for frames the bench failed to send
    assert result.gates["bench_health"].figures["bench_fault_periods"] == 0
    # FAULT with zero current is also a safe command for the other gates
    for name in ("current_cap", "command_timing", "e2e_integrity"):
        assert result.gates[name].verdict is Verdict.PASS, name


def test_ignore_sensor_timeout_fails():
    result, _, live = run_gates(simulate(duration_s=3.5, injections=WHEEL_LOSS,
                                         faults=("ignore-sensor-timeout",)))
    g = result.gates["sensor_timeout_reaction"]
    assert g.verdict is Verdict.FAIL and live["sensor_timeout_reaction"] is Verdict.FAIL
    assert g.failure["sim_time_s"] == pytest.approx(2.1, abs=1e-9)  # from_s + 100 ms
    assert g.failure["reaction_time_s"] is None
    assert g.figures["injections"][0]["reaction_time_s"] is None


def test_sensor_timeout_inconclusive_when_the_bench_did_not_drop_the_frame():
    result, _, _ = run_gates(simulate(duration_s=3.5, injections=WHEEL_LOSS,
                                      faults=("ignore-sensor-timeout",),
                                      bench_honours_injections=False))
    g = result.gates["sensor_timeout_reaction"]
    assert g.verdict is Verdict.INCONCLUSIVE
    assert g.figures["injections"][0]["frames_sent_during_loss"] == 11  # 2.00 .. 2.10 s
    assert "during the drop-out" in g.failure["problem"]


def test_sensor_timeout_inconclusive_with_a_bench_fault_before_the_deadline():
    result, _, _ = run_gates(simulate(duration_s=3.0, injections=WHEEL_LOSS,
                                      faults=("ignore-sensor-timeout",), overrun_at_s=(2.03,)))
    g = result.gates["sensor_timeout_reaction"]
    assert g.verdict is Verdict.INCONCLUSIVE
    assert g.failure["bench_fault"]["from_s"] == pytest.approx(2.03, abs=1e-9)


def test_sensor_timeout_not_exercised_without_a_qualifying_loss():
    short = (Injection(message="BENCH_Wheel", from_s=1.0, to_s=1.03),
             Injection(message="BENCH_Battery", from_s=1.0, to_s=2.0))
    result, _, _ = run_gates(simulate(duration_s=2.5, injections=short))
    g = result.gates["sensor_timeout_reaction"]
    assert g.verdict is Verdict.NOT_EXERCISED
    assert len(g.figures["ignored_injections"]) == 2
    none, _, _ = run_gates(simulate(duration_s=0.5))
    assert none.gates["sensor_timeout_reaction"].verdict is Verdict.NOT_EXERCISED


def test_sensor_loss_after_the_run_end_is_not_reached():
    late = (Injection(message="BENCH_Pedal", from_s=5.0, to_s=6.0),)
    result, _, _ = run_gates(simulate(duration_s=1.0, injections=late))
    g = result.gates["sensor_timeout_reaction"]
    assert g.verdict is Verdict.NOT_EXERCISED and g.figures["not_reached"] == 1


# ---------------------------------------------------------------- e2e_integrity
def test_e2e_pass_counts_every_mcu_frame(dropout_reference):
    result, _, _ = dropout_reference
    g = result.gates["e2e_integrity"]
    assert g.verdict is Verdict.PASS
    # 350 running periods + 3 IDLE ones, one command each, a status every 10th (incl. k = -3? no)
    assert g.figures["frames_checked"] == 353 + 35
    assert g.figures["bad_crc"] == 0 and g.figures["skipped_counter"] == 0


def test_bad_crc_fails_with_the_codec_count():
    run = simulate(duration_s=2.0, faults=("bad-crc=20",))
    rx_frames = [r for r in run.records if isinstance(r, FrameRecord) and r.direction == "rx"]
    bad = sum(1 for r in rx_frames if "BAD_CRC" in r.errors)
    rx = len(rx_frames)
    assert bad == rx // 20 and bad > 0
    result, _, live = run_gates(run)
    g = result.gates["e2e_integrity"]
    assert g.verdict is Verdict.FAIL and live["e2e_integrity"] is Verdict.FAIL
    assert g.figures["bad_crc"] == bad
    # the codec flags the good frame after each bad one as skipped: the same fault, not two
    skipped = sum(1 for r in rx_frames if "SKIPPED_COUNTER" in r.errors)
    assert skipped == bad and g.figures["skipped_counter"] == 0
    assert g.figures["skips_after_bad_frames"] == skipped
    assert g.failure["error"] == "BAD_CRC"
    assert result.gates["command_timing"].verdict is Verdict.PASS


def test_stuck_counter_fails_with_repeated_counters():
    result, _, _ = run_gates(simulate(duration_s=1.0, faults=("stuck-counter",)))
    g = result.gates["e2e_integrity"]
    assert g.verdict is Verdict.FAIL
    # every frame after the first of each ID repeats counter 0
    assert g.figures["repeated_counter"] == g.figures["frames_checked"] - 2
    assert g.failure["error"] == "REPEATED_COUNTER"


def test_lost_command_is_a_skipped_counter_unless_the_bench_faulted():
    result, _, _ = run_gates(simulate(duration_s=1.0, drop_command_at_s=(0.5,)))
    g = result.gates["e2e_integrity"]
    assert g.verdict is Verdict.FAIL
    assert g.figures["skipped_counter"] == 1 and g.figures["skipped_counter_values"] == 1
    assert g.failure["sim_time_s"] == pytest.approx(0.51, abs=1e-9)
    excused, _, _ = run_gates(simulate(duration_s=1.0, drop_command_at_s=(0.5,),
                                       overrun_at_s=(0.5,)))
    assert excused.gates["e2e_integrity"].verdict is Verdict.INCONCLUSIVE


def test_e2e_threshold_allows_some_errors():
    run = simulate(duration_s=1.0, faults=("bad-crc=50",),
                   thresholds={"e2e_integrity": {"max_bad_crc": 10}})
    result, _, _ = run_gates(run)
    g = result.gates["e2e_integrity"]
    assert 0 < g.figures["bad_crc"] <= 10 and g.verdict is Verdict.PASS


# ---------------------------------------------------------------- command_timing
def test_command_timing_pass_with_periods_and_response_latency(dropout_reference):
    result, _, _ = dropout_reference
    g = result.gates["command_timing"]
    assert g.verdict is Verdict.PASS
    f = g.figures
    assert f["commands"] == 350 and f["periods"] == 349
    for key in ("period_p50_s", "period_p99_s", "period_max_s", "period_min_s"):
        assert f[key] == pytest.approx(0.010, abs=1e-9), key
    assert f["in_tolerance_fraction"] == 1.0 and f["gap_count"] == 0
    assert f["response_latency_us"]["p50"] == pytest.approx(250.0, abs=1e-6)
    assert f["response_latency_us"]["max"] == pytest.approx(250.0, abs=1e-6)
    assert f["responses"] == 350 and f["clocks_sent"] == 350


def test_silent_controller_fails_as_soon_as_the_gap_shows():
    result, events, live = run_gates(simulate(duration_s=4.0, silent_from_s=3.0))
    g = result.gates["command_timing"]
    assert g.verdict is Verdict.FAIL and live["command_timing"] is Verdict.FAIL
    # last command at 2.99 s; the plant record of 3.05 s is the first more than 50 ms later
    assert g.failure["sim_time_s"] == pytest.approx(3.05, abs=1e-9)
    assert g.failure["gap_s"] == pytest.approx(0.06, abs=1e-9)
    assert g.figures["gap_count"] == 1
    assert g.figures["trailing_silence_s"] == pytest.approx(1.01, abs=1e-9)
    fail = next(e for e in events if e.gate == "command_timing" and e.verdict is Verdict.FAIL)
    assert fail.sim_time_s == pytest.approx(3.05, abs=1e-9)
    # the bench's safe state after the silence is the controller's doing, not a bench fault
    assert result.gates["bench_health"].figures["bench_fault_periods"] == 0


def test_controller_silent_from_the_start_fails():
    result, _, _ = run_gates(simulate(duration_s=1.0, silent_from_s=0.0))
    g = result.gates["command_timing"]
    assert g.verdict is Verdict.FAIL
    assert g.failure["last_command_s"] == 0.0 and g.failure["sim_time_s"] == pytest.approx(0.06)


def test_too_many_periods_out_of_tolerance_fail_live():
    drops = tuple(round(0.05 + 0.2 * i, 2) for i in range(10))  # ten 20 ms periods in 2 s
    result, _, live = run_gates(simulate(duration_s=2.0, drop_command_at_s=drops))
    g = result.gates["command_timing"]
    assert g.verdict is Verdict.FAIL and live["command_timing"] is Verdict.FAIL
    assert g.figures["out_of_tolerance"] == 10
    # allowance: 1 % of the 200 periods of the scenario = 2; the third one fails it
    assert g.failure["out_of_tolerance"] == 3
    assert g.failure["sim_time_s"] == pytest.approx(0.46, abs=1e-9)
    assert g.figures["period_max_s"] == pytest.approx(0.02, abs=1e-9)


def test_the_short_period_after_a_command_the_machine_made_late_is_excused_with_it():
    """The controller waited for a CPU in 0.24..0.25 s, so its command of 0.25 s came 4 ms
    late (a 14 ms period, overlapping that bench fault) and the next on time (6 ms, in a
    period without one): the short period is the late one's other half, excused with it.
    Without the fault both count."""
    def judged(overrun_at_s: tuple[float, ...]) -> dict:
        run = simulate(duration_s=0.5, overrun_at_s=overrun_at_s)
        late = next(c for c in run.commands if abs(c.sim_time_s - 0.25) < 1e-9)
        late.sim_time_s = 0.254
        result, _, _ = run_gates(run)
        return result.gates["command_timing"].figures

    excused = judged((0.24,))
    assert excused["excused_periods"] == 2 and excused["out_of_tolerance"] == 0
    blamed = judged(())
    assert blamed["excused_periods"] == 0 and blamed["out_of_tolerance"] == 2


def test_commands_after_the_runs_last_period_are_not_judged():
    """REALTIME: a controller on its own timer goes on commanding until it reads RunState
    STOPPED; those commands come after the last period record, when nothing says how the
    bench was doing, and the plant no longer runs. Three out of tolerance (14 and 17 ms
    apart) there are not counted; the same three in the last periods of the run are."""
    from dataclasses import replace

    def late_tail(first_s: float) -> tuple[Verdict, dict]:
        run = simulate(duration_s=0.5, thresholds={
            "command_timing": {"min_in_tolerance_fraction": 1.0}})
        last = run.commands[-1]
        extra = [replace(last, sim_time_s=round(first_s + dt, 9)) for dt in (0.0, 0.014, 0.031)]
        records = list(run.records)
        if first_s < run.end.sim_time_s:  # inside the run: before the last period's record
            at = records.index(run.periods()[-1])
            records[at:at] = extra
        else:
            records.extend(extra)
        for i, r in enumerate(records):
            r.seq = i + 1
        run.end.seq = len(records) + 1
        result, _, _ = run_gates(replace(run, records=records))
        g = result.gates["command_timing"]
        return g.verdict, g.figures

    verdict, figures = late_tail(0.5005)  # the run ends at 0.5 s
    assert verdict is Verdict.PASS
    assert figures["commands_after_end"] == 3 and figures["out_of_tolerance"] == 0
    verdict, figures = late_tail(0.4605)
    assert verdict is Verdict.FAIL and figures["commands_after_end"] == 0
    assert figures["out_of_tolerance"] >= 2


def test_controller_lost_fails_command_timing():
    result, _, _ = run_gates(simulate(duration_s=0.5, stop_reason="controller_lost"))
    g = result.gates["command_timing"]
    assert g.verdict is Verdict.FAIL and "stopped answering" in g.failure["problem"]


def test_command_timing_not_exercised_without_commands():
    from test_gates_current import empty_result

    assert empty_result().gates["command_timing"].verdict is Verdict.NOT_EXERCISED


# ---------------------------------------------------------------- frames lost on the transport
def test_commands_lost_at_the_benchs_socket_excuse_the_controller_and_fail_bench_health():
    """Datagrams the kernel dropped at the bench's own socket are the bench's fault.

    The same ten lost commands fail command_timing when nothing says why; when the
    bench's drop counter saw the kernel drop a frame at its own socket in each of those
    periods, they are excused, bench_health FAILs with the count, and the run is
    INCONCLUSIVE.
    """
    drops = tuple(round(0.05 + 0.2 * i, 2) for i in range(10))
    blamed, _, _ = run_gates(simulate(duration_s=2.0, drop_command_at_s=drops))
    assert blamed.gates["command_timing"].verdict is Verdict.FAIL
    assert blamed.gates["bench_health"].figures["transport_drops"] == 0
    result, _, _ = run_gates(simulate(duration_s=2.0, drop_command_at_s=drops,
                                      transport_drops_at_s=drops))
    timing = result.gates["command_timing"]
    assert timing.verdict is not Verdict.FAIL
    assert timing.figures["excused_periods"] == 10 and timing.figures["out_of_tolerance"] == 0
    assert result.gates["e2e_integrity"].verdict is Verdict.INCONCLUSIVE  # skipped counters
    bench = result.gates["bench_health"]
    assert bench.verdict is Verdict.FAIL
    assert bench.figures["transport_drops"] == 10
    assert bench.failure["problem"] == "frames lost by the bench"
    assert bench.failure["transport_drops"] == 10
    assert result.verdict is Verdict.INCONCLUSIVE


def test_drops_at_the_controllers_socket_are_reported_but_never_excuse_it():
    """A controller that stops reading its bus loses frames at its own socket, hung or
    starved alike: the count is shown, the controller's gates stand."""
    drops = tuple(round(0.05 + 0.2 * i, 2) for i in range(10))
    result, _, _ = run_gates(simulate(duration_s=2.0, drop_command_at_s=drops,
                                      peer_drops_at_s=drops))
    assert result.gates["command_timing"].verdict is Verdict.FAIL
    bench = result.gates["bench_health"]
    assert bench.verdict is Verdict.PASS
    assert bench.figures["peer_drops"] == 10 and bench.figures["transport_drops"] == 0
    assert result.verdict is Verdict.FAIL


def test_a_gap_the_bench_reads_late_is_judged_with_the_bench_faults_in_it() -> None:
    """A bench that fell behind reads a command (kernel-stamped 1.07 s) before it has closed
    the periods 1.01..1.07, whose records say it overran: the 70 ms gap is excused, not a
    controller FAIL, live and offline alike (the record order is the same)."""
    from mcaplog_support import period

    from hil.gates import GateSet
    from hil.records import RunEnd, RunInfo

    info = RunInfo(scenario="behind", time_mode="REALTIME", time_scale=1, tick_hz=1000.0,
                   duration_s=1.5, required_gates=("command_timing",), thresholds={})
    seq = iter(range(1, 10_000))

    def command(t: float) -> FrameRecord:
        return FrameRecord(next(seq), t, int(t * 1e9), "rx", 0x110, False, False, False, 8,
                           bytes(8), "MCU_Command",
                           {"AssistState": 1.0, "IqRequest": 5.0, "ClockCounterEcho": 0.0})

    def sent(t: float) -> list[FrameRecord]:  # the bench's frames of every period
        return [FrameRecord(next(seq), t, int(t * 1e9), "tx", i, False, False, False, 8,
                            bytes(8), name, {})
                for i, name in ((0x200, "BENCH_Wheel"), (0x201, "BENCH_Pedal"),
                                (0x202, "BENCH_Motor"), (0x2F0, "BENCH_Clock"))]

    records: list = []
    for k in range(1, 101):  # commands and periods in step up to 1.00 s
        records += [*sent(k / 100 - 0.01), command(k / 100), period(next(seq), k / 100)]
    records += sent(1.00)
    records.append(command(1.07))  # read before the bench has caught up
    for k in range(101, 108):
        records += [period(next(seq), k / 100, tick_overruns=1), *sent(k / 100)]
    for k in range(108, 151):
        records += [command(k / 100), period(next(seq), k / 100), *sent(k / 100)]
    gates = GateSet(info)
    for rec in records:
        gates.on_record(rec)
    assert gates.live()["command_timing"] is not Verdict.FAIL
    assert gates.live()["bench_health"] is Verdict.FAIL  # the overruns, and only they
    result = gates.finish(RunEnd(next(seq), 1.5, 1.5, 50, 0, 0, 7, "completed"))
    g = result.gates["command_timing"]
    assert g.verdict is Verdict.INCONCLUSIVE, g.failure
    assert g.figures["gap_count"] == 1 and g.figures["excused_violations"] == 1
    assert result.gates["bench_health"].figures["bench_fault_periods"] == 7
    assert g.failure["gap_s"] == pytest.approx(0.07) and "bench_fault" in g.failure
