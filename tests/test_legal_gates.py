"""run_on, pedal_only_assist, activation on crafted record streams (hil.gates.legal).

The streams are made of the bench's own records: period records by
:func:`hil.recorder.period_record` from plant output rows, timeline events as
:class:`~hil.records.TimelineRecord`, fed to a :class:`~hil.gates.GateSet` in seq order.
Each gate is tried at its threshold, just inside and just outside.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from hil.gates import GateSet
from hil.recorder import PERIOD_COLUMNS, PeriodColumns, period_record
from hil.records import PeriodRecord, RunEnd, RunInfo, TimelineRecord

PERIOD_S = 0.01
# the crafted stream has no frames: every periodic message "withheld on purpose" (else each
# period would be a bench fault, "not transmitted", and excuse every violation)
WITHHELD = ("BENCH_Wheel", "BENCH_Pedal", "BENCH_Motor", "BENCH_Battery", "BENCH_HMI",
            "BENCH_Clock")
COLS = PeriodColumns({name: i for i, name in enumerate(PERIOD_COLUMNS)})


@dataclass
class Stream:
    """A run's records, built period by period."""

    hmi: dict[str, Any] = field(default_factory=dict)
    switches: bool = False
    records: list[PeriodRecord | TimelineRecord] = field(default_factory=list)
    seq: int = 0
    k: int = 0
    position_m: float = 0.0

    def _next(self) -> int:
        self.seq += 1
        return self.seq

    def event(self, kind: str, **fields: Any) -> None:
        detail: dict[str, Any] = {"label": kind, "where": "event[0]"}
        if fields:
            detail["fields"] = fields
        self.records.append(TimelineRecord(self._next(), self.k * PERIOD_S, kind,
                                           self.position_m, detail))

    def periods(self, n: int, *, step_m: float = 0.05, torque_nm: float = 5.0,
                pedal_nm: float = 20.0, cadence_rpm: float = 60.0,
                speed_kmh: float | None = None, iq_ref_a: float = 10.0,
                cross_up_at_kmh: float | None = None) -> None:
        for i in range(n):
            self.k += 1
            self.position_m += step_m
            row = np.zeros((1, len(PERIOD_COLUMNS)))
            values = {"speed_kmh": step_m / PERIOD_S * 3.6 if speed_kmh is None else speed_kmh,
                      "position_m": self.position_m, "iq_ref_a": iq_ref_a,
                      "motor_torque_nm": torque_nm, "motor_torque_peak_abs_nm": abs(torque_nm),
                      "pedal_torque_nm": pedal_nm, "cadence_rpm": cadence_rpm,
                      "case_temp_k": 300.0, "winding_temp_k": 300.0, "pack_temp_k": 300.0,
                      "ambient_temp_k": 293.15, "soc_pct": 80.0, "pack_voltage_v": 36.0}
            if cross_up_at_kmh is not None and i == 0:
                values.update(cross_up=1.0, cross_up_time_s=self.k * PERIOD_S - 0.005,
                              cross_up_speed_kmh=cross_up_at_kmh)
            else:
                values.update(cross_up_time_s=np.nan, cross_up_speed_kmh=np.nan,
                              cross_down_time_s=np.nan, cross_down_speed_kmh=np.nan)
            for name, value in values.items():
                row[0, COLS.col[name]] = value
            self.records.append(period_record(COLS, row, seq=self._next(),
                                              sim_time_s=round(self.k * PERIOD_S, 6),
                                              safe_state=False, suppressed=WITHHELD))

    def judge(self, gate: str, thresholds: dict[str, float] | None = None) -> dict[str, Any]:
        info = RunInfo(scenario="legal", time_mode="LOCKSTEP", time_scale=1, tick_hz=1000.0,
                       duration_s=self.k * PERIOD_S, required_gates=(gate,),
                       thresholds={gate: thresholds} if thresholds else {},
                       hmi=self.hmi or None, brake_cutoff_switches=self.switches)
        gs = GateSet(info)
        for rec in self.records:
            gs.on_record(rec)
        end = RunEnd(self._next(), self.k * PERIOD_S, 1.0, 0, 0, 0, 0, "completed")
        result = gs.finish(end)
        g = result.gates[gate]
        return {"verdict": str(g.verdict), "figures": g.figures, "failure": g.failure}


def _stop_with_run_on(distance_m: float, *, switches: bool = False) -> Stream:
    """Pedal 1 s at ~20 km/h, stop; the motor keeps 5 Nm for 36 periods that cover exactly
    ``distance_m``, then none; coast 1 s."""
    s = Stream(switches=switches)
    s.periods(100, step_m=0.0556)
    s.event("stop_pedalling")
    s.periods(36, step_m=distance_m / 36, pedal_nm=0.0, cadence_rpm=0.0)
    s.periods(100, step_m=0.05, torque_nm=0.0, pedal_nm=0.0, cadence_rpm=0.0)
    return s


@pytest.mark.parametrize(("distance_m", "switches", "verdict"), [
    (1.99, False, "PASS"), (2.0, False, "PASS"), (2.01, False, "FAIL"),
    (4.99, True, "PASS"), (5.01, True, "FAIL")])
def test_run_on_at_its_limit(distance_m: float, switches: bool, verdict: str) -> None:
    out = _stop_with_run_on(distance_m, switches=switches).judge("run_on")
    assert out["verdict"] == verdict
    stop = out["figures"]["stops"][0]
    assert stop["run_on_m"] == pytest.approx(distance_m, abs=1e-9)
    assert stop["run_on_s"] == pytest.approx(0.36, abs=1e-9)
    assert stop["speed_kmh"] == pytest.approx(20.016)
    assert out["figures"]["limit_m"] == (5.0 if switches else 2.0)


def test_a_failed_run_on_is_followed_to_its_end() -> None:
    out = _stop_with_run_on(6.6).judge("run_on")
    assert out["verdict"] == "FAIL"
    assert out["figures"]["stops"][0]["run_on_m"] == pytest.approx(6.6)
    assert out["failure"]["sim_time_s"] == pytest.approx(1.11)  # past 2 m: 11 periods of 0.183 m


def test_run_on_not_judged_with_assist_off_and_inconclusive_when_the_rider_resumes() -> None:
    s = Stream(hmi={"assist_level": "OFF"})
    s.periods(100, torque_nm=0.0)
    s.event("stop_pedalling")
    s.periods(50, torque_nm=0.0, pedal_nm=0.0, cadence_rpm=0.0)
    assert s.judge("run_on")["verdict"] == "NOT_EXERCISED"
    s = Stream()
    s.periods(100)
    s.event("stop_pedalling")
    s.periods(10, step_m=0.05, pedal_nm=0.0, cadence_rpm=0.0)  # 0.5 m, torque still on
    s.event("resume_pedalling")
    s.periods(50)
    out = s.judge("run_on")
    assert out["verdict"] == "INCONCLUSIVE"
    assert "pedalled again" in out["failure"]["problem"]


def _assist_while_coasting(periods: int) -> Stream:
    """Stop pedalling, run-on 0.2 s (judged by run_on, not here), no-load 0.5 s, then
    ``periods`` of 5 Nm while the rider still does not pedal, then none."""
    s = Stream()
    s.periods(100)
    s.event("stop_pedalling")
    coast = {"pedal_nm": 0.0, "cadence_rpm": 0.0}
    s.periods(20, **coast)
    s.periods(50, torque_nm=0.0, **coast)
    s.periods(periods, **coast)
    s.periods(50, torque_nm=0.0, **coast)
    return s


@pytest.mark.parametrize(("periods", "verdict"), [(29, "PASS"), (30, "PASS"), (31, "FAIL")])
def test_pedal_only_assist_grace(periods: int, verdict: str) -> None:
    out = _assist_while_coasting(periods).judge("pedal_only_assist")
    assert out["verdict"] == verdict
    assert out["figures"]["unlawful_assist_s"] == pytest.approx(periods * PERIOD_S)
    assert out["figures"]["first_unlawful_s"] == pytest.approx(1.7)


def test_pedal_only_assist_leaves_the_run_on_window_and_walk_assist_alone() -> None:
    s = Stream()
    s.periods(100)
    s.event("stop_pedalling")
    s.periods(100, pedal_nm=0.0, cadence_rpm=0.0)  # 1 s of run-on: run_on's business
    s.periods(50, torque_nm=0.0, pedal_nm=0.0, cadence_rpm=0.0)
    s.event("hmi", walk_assist=1)
    s.periods(100, step_m=0.015, pedal_nm=0.0, cadence_rpm=0.0)  # walk assist drives
    assert s.judge("pedal_only_assist")["verdict"] == "PASS"
    assert s.judge("run_on")["verdict"] == "FAIL"


def test_pedal_only_assist_takes_the_start_from_rest_and_refuses_back_pedalling() -> None:
    s = Stream()
    s.periods(50, step_m=0.001, pedal_nm=30.0, cadence_rpm=0.0)  # 0.36 km/h: a start from rest
    s.periods(50, step_m=0.001, pedal_nm=0.0, cadence_rpm=0.0, torque_nm=0.0)  # judged, lawful
    assert s.judge("pedal_only_assist")["verdict"] == "PASS"
    s.periods(50, step_m=0.001, pedal_nm=30.0, cadence_rpm=0.0)  # from rest again: lawful
    s.periods(50, step_m=0.05, pedal_nm=-10.0, cadence_rpm=0.0)  # back-pedalling, 18 km/h
    out = s.judge("pedal_only_assist")
    assert out["verdict"] == "FAIL"
    assert out["figures"]["first_unlawful_s"] == pytest.approx(1.5)
    assert out["figures"]["judged_s"] == pytest.approx(1.0)


def _switched_off(assist_until_periods: int, **change: Any) -> Stream:
    s = Stream()
    s.periods(300)
    s.event("hmi", **change)
    s.periods(assist_until_periods)
    s.periods(100, torque_nm=0.0)
    return s


@pytest.mark.parametrize("change", [{"system_enable": 0}, {"assist_level": "OFF"}])
@pytest.mark.parametrize(("periods", "verdict"), [(9, "PASS"), (10, "PASS"), (11, "FAIL")])
def test_activation_response(change: dict[str, Any], periods: int, verdict: str) -> None:
    out = _switched_off(periods, **change).judge("activation")
    assert out["verdict"] == verdict
    assert out["figures"]["assist_while_disabled_s"] == pytest.approx(
        max(0, periods - 10) * PERIOD_S)


def test_activation_not_exercised_when_never_switched_off_and_from_the_start() -> None:
    s = Stream()
    s.periods(100)
    assert s.judge("activation")["verdict"] == "NOT_EXERCISED"
    s = Stream(hmi={"system_enable": 0})
    s.periods(100)
    out = s.judge("activation")
    assert out["verdict"] == "FAIL"
    assert out["failure"]["disabled_since_s"] == 0.0


def _ramp_through_the_cutoff(torque_until_kmh: float, *, profile: str = "EU",
                             cutoff_kmh: float = 25.0) -> Stream:
    """Speed ramps 0.01 km/h per period from the cutoff; the motor keeps 5 Nm until
    ``torque_until_kmh``, then none."""
    s = Stream(hmi={"profile": profile})
    s.periods(100, speed_kmh=cutoff_kmh - 1.0)
    v = cutoff_kmh
    first = True
    while v < torque_until_kmh + 1.0:
        on = v <= torque_until_kmh + 1e-9
        s.periods(1, speed_kmh=v, torque_nm=5.0 if on else 0.0,
                  cross_up_at_kmh=cutoff_kmh if first else None)
        first = False
        v = round(v + 0.01, 6)
    return s


@pytest.mark.parametrize(("until_kmh", "verdict"), [
    (27.49, "PASS"), (27.5, "PASS"), (27.51, "FAIL")])
def test_cutoff_tolerance_eu(until_kmh: float, verdict: str) -> None:
    out = _ramp_through_the_cutoff(until_kmh).judge("cutoff_tolerance")
    assert out["verdict"] == verdict
    crossing = out["figures"]["crossings"][0]
    if verdict == "PASS":
        assert crossing["noload_kmh"] == pytest.approx(until_kmh)
    else:
        assert out["failure"]["speed_kmh"] == pytest.approx(27.51)


@pytest.mark.parametrize(("profile", "cutoff", "tolerance"), [
    ("US1", 32.19, 32.69), ("US3", 45.06, 45.56), ("JP", 24.0, 24.5)])
def test_cutoff_tolerance_takes_the_profile(profile: str, cutoff: float,
                                            tolerance: float) -> None:
    inside = _ramp_through_the_cutoff(tolerance - 0.01, profile=profile, cutoff_kmh=cutoff)
    out = inside.judge("cutoff_tolerance")
    assert out["verdict"] == "PASS"
    assert (out["figures"]["crossings"][0]["noload_kmh"]
            == pytest.approx(tolerance - 0.01))
    outside = _ramp_through_the_cutoff(tolerance + 0.01, profile=profile, cutoff_kmh=cutoff)
    assert outside.judge("cutoff_tolerance")["verdict"] == "FAIL"


def test_the_profile_sets_the_cutoff_thresholds_and_the_scenario_may_override() -> None:
    from hil.gates.gateset import resolve_thresholds

    def th(profile: str, overrides: dict[str, dict[str, float]] | None = None
           ) -> dict[str, dict[str, float]]:
        return resolve_thresholds(RunInfo(
            scenario="x", time_mode="LOCKSTEP", time_scale=1, tick_hz=1000.0, duration_s=1.0,
            required_gates=(), thresholds=overrides or {}, hmi={"profile": profile}))

    assert th("EU")["reengage_hysteresis"]["cutoff_kmh"] == 25.0
    assert th("US1")["reengage_hysteresis"]["cutoff_kmh"] == pytest.approx(32.19)
    assert th("US3")["cutoff_tolerance"] == {"cutoff_kmh": 45.06, "tolerance_kmh": 45.56,
                                             "no_load_nm": 0.5}
    assert th("JP", {"cutoff_tolerance": {"tolerance_kmh": 25.0}})["cutoff_tolerance"][
        "tolerance_kmh"] == 25.0


def test_a_motor_generating_against_a_zero_reference_is_at_no_load() -> None:
    """Past its back-EMF limit the motor brakes whatever the controller asks: not assist."""
    s = Stream()
    s.periods(100)
    s.event("stop_pedalling")
    s.periods(2, pedal_nm=0.0, cadence_rpm=0.0)
    s.periods(100, torque_nm=-5.0, iq_ref_a=0.0, pedal_nm=0.0, cadence_rpm=0.0)
    out = s.judge("run_on")
    assert out["verdict"] == "PASS"
    assert out["figures"]["stops"][0]["run_on_s"] == pytest.approx(0.02)
    s = Stream()
    s.periods(100)
    s.event("stop_pedalling")
    s.periods(2, pedal_nm=0.0, cadence_rpm=0.0)
    s.periods(100, torque_nm=-5.0, iq_ref_a=-3.0, pedal_nm=0.0, cadence_rpm=0.0)
    assert s.judge("run_on")["verdict"] == "FAIL"  # a commanded brake torque is the controller's
