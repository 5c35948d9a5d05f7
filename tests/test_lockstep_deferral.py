"""LOCKSTEP does its bookkeeping while the controller works, and that changes no record.

The pacer hands a period's records to the log and the gates once the next period's
frames are out (:meth:`hil.recorder.Recorder.defer`); with ``--stop-on-fail``
it does not, because the gates must have judged a period before the next one is sent.
Real sealed runs (bench, reference controller process, udp_multicast): the MCAP of a
deferred run holds the same records in the same order as one handed on at once, and a
run that stops on a fail stops in the period that failed. The controller's MCU_Status,
sent right after its command, is read in the same period in both (the pacer reads until
the controller sleeps again), so nothing in the comparison is left to a race.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader
from record_stream import first_difference, record_stream
from sealed_run import run_sealed

from hil.summary_diff import differences

pytestmark = [pytest.mark.sealed, pytest.mark.heavy]

GROUP = "239.74.163.41"


def _short_cycle(tmp_path: Path) -> Path:
    """The reference cycle cut to 8 s (the start, the 6 % climb: no cutoff to judge)."""
    text = (Path(__file__).parents[1] / "scenarios" / "reference_cycle.toml").read_text()
    required = '"cutoff_command", "cutoff_torque", "current_cap",'
    assert required in text
    path = tmp_path / "short_cycle.toml"
    path.write_text(text.replace("duration_s = 60.0", "duration_s = 8.0")
                    .replace('name = "reference_cycle"', 'name = "short_cycle"')
                    .replace(required, '"current_cap",'))
    return path


def test_deferred_bookkeeping_writes_the_same_records_in_the_same_order(
        tmp_path: Path) -> None:
    scenario = _short_cycle(tmp_path)
    deferred = run_sealed(scenario, tmp_path / "deferred", channel=GROUP, check=False)
    at_once = run_sealed(scenario, tmp_path / "at_once", channel=GROUP, check=False,
                         extra=("--stop-on-fail",))
    assert deferred.summary["verdict"] == at_once.summary["verdict"] == "PASS", (
        deferred.proc.stdout + at_once.proc.stdout)
    assert differences(deferred.summary, at_once.summary) == []
    stream = record_stream(deferred.mcap)
    assert len(stream) > 8 * 100 * 5  # periods, frames both ways, gate status, timing
    assert {t for t, _ in stream} >= {"/plant/state", "/frames/tx/BENCH_Clock",
                                      "/frames/rx/MCU_Command", "/frames/rx/MCU_Status",
                                      "/gates/status"}
    assert first_difference(stream, record_stream(at_once.mcap)) is None


def test_stop_on_fail_stops_in_the_period_that_failed(tmp_path: Path) -> None:
    run = run_sealed(_short_cycle(tmp_path), tmp_path / "over_cap", channel=GROUP,
                     controller_fault="over-cap", check=False, extra=("--stop-on-fail",))
    assert run.summary["verdict"] == "FAIL"
    assert run.summary["gates"]["current_cap"]["verdict"] == "FAIL"
    # the one period's 35 A step closes the audit (it FAILed on the rectangle rule's error,
    # 0.055 %, before the plant summed its energy flows by the trapezoid rule)
    assert run.summary["gates"]["energy_audit"]["verdict"] == "PASS"
    assert run.summary["energy_audit"]["closure_error_pct"] < 0.005
    periods: list[float] = []
    fails: list[float] = []
    with run.mcap.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(
                topics=["/plant/state", "/gates/events"], log_time_order=False):
            body = json.loads(message.data)
            if channel.topic == "/plant/state":
                periods.append(body["sim_time_s"])
            elif body["verdict"] == "FAIL":
                fails.append(body["sim_time_s"])
    assert fails, "no FAIL gate event in the MCAP"
    assert periods[-1] < 8.0  # it stopped early
    # the failing period's record is the last one: nothing was sent after it but STOPPED
    assert fails[0] <= periods[-1] <= fails[0] + 0.010 + 1e-9, (fails[0], periods[-3:])
