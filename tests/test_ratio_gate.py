"""assist_ratio (hil.gates.ratio) on crafted record streams: the JP ceiling at 5, 10, 17
and 24 km/h, just inside and just outside its margin; the energy at the wheel from the
plant's accumulators; skipped windows; other profiles not judged."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hil.gates import GateSet
from hil.gates.ratio import motor_wheel_j
from hil.profiles import jp_ratio_ceiling
from hil.recorder import PERIOD_COLUMNS, PeriodColumns, period_record
from hil.records import RunEnd, RunInfo

PERIOD_S = 0.01
ENERGY = ("e_human_j", "e_battery_terminal_j", "e_power_stage_j", "e_motor_copper_j",
          "e_motor_core_j", "e_shaft_friction_j", "e_gear_j", "e_magnetic_j")
NAMES = PERIOD_COLUMNS + ENERGY
COLS = PeriodColumns({name: i for i, name in enumerate(NAMES)})
WITHHELD = ("BENCH_Wheel", "BENCH_Pedal", "BENCH_Motor", "BENCH_Battery", "BENCH_HMI",
            "BENCH_Clock")


def judge(speed_kmh: float, ratio: float, *, profile: str = "JP", rider_w: float = 100.0,
          seconds: float = 5.0) -> dict[str, Any]:
    """Constant speed, the rider at ``rider_w``, the motor delivering ``ratio`` times that at
    the wheel (its pack drawing 20 % more: copper and stage losses)."""
    info = RunInfo(scenario="jp", time_mode="LOCKSTEP", time_scale=1, tick_hz=1000.0,
                   duration_s=seconds, required_gates=("assist_ratio",), thresholds={},
                   hmi={"profile": profile})
    gs = GateSet(info)
    e = dict.fromkeys(ENERGY, 0.0)
    n = round(seconds / PERIOD_S)
    for k in range(1, n + 1):
        wheel_w = ratio * rider_w
        e["e_human_j"] += rider_w * PERIOD_S
        e["e_motor_copper_j"] += 0.15 * wheel_w * PERIOD_S
        e["e_power_stage_j"] += 0.05 * wheel_w * PERIOD_S
        e["e_battery_terminal_j"] += 1.2 * wheel_w * PERIOD_S
        row = np.zeros((1, len(NAMES)))
        for name, value in {"speed_kmh": speed_kmh, "position_m": k * speed_kmh / 360.0,
                            "iq_ref_a": 5.0, "motor_torque_nm": 2.0,
                            "motor_torque_peak_abs_nm": 2.0, **e}.items():
            row[0, COLS.col[name] if name in COLS.col else NAMES.index(name)] = value
        for name in ("cross_up_time_s", "cross_up_speed_kmh", "cross_down_time_s",
                     "cross_down_speed_kmh"):
            row[0, COLS.col[name]] = np.nan
        gs.on_record(period_record(COLS, row, seq=k, sim_time_s=round(k * PERIOD_S, 6),
                                   safe_state=False, suppressed=WITHHELD))
    g = gs.finish(RunEnd(n + 1, seconds, 1.0, 0, 0, 0, 0, "completed")).gates["assist_ratio"]
    return {"verdict": str(g.verdict), "figures": g.figures}


@pytest.mark.parametrize("speed_kmh", [5.0, 10.0, 17.0, 24.0])
@pytest.mark.parametrize(("over", "verdict"), [(0.04, "PASS"), (0.06, "FAIL")])
def test_the_jp_ceiling_with_its_margin(speed_kmh: float, over: float, verdict: str) -> None:
    ceiling = jp_ratio_ceiling(speed_kmh)
    assert ceiling == {5.0: 2.0, 10.0: 2.0, 17.0: 1.0, 24.0: 0.0}[speed_kmh]
    out = judge(speed_kmh, ceiling + over)
    assert out["verdict"] == verdict
    f = out["figures"]
    assert f["worst_ratio"] == pytest.approx(ceiling + over, rel=1e-9)
    assert f["worst_excess"] == pytest.approx(over, abs=1e-9)
    assert f["windows"] == 9  # 5 s of 0.5 s windows, the first starting at the first record
    assert f["ratio_by_speed"][0]["speed_kmh"] == int(speed_kmh)


def test_windows_with_a_rider_barely_pushing_are_skipped_and_other_markets_not_judged() -> None:
    out = judge(10.0, 5.0, rider_w=19.0)
    assert out["verdict"] == "NOT_EXERCISED" and out["figures"]["windows_skipped"] == 9
    assert judge(10.0, 5.0, profile="EU")["verdict"] == "NOT_EXERCISED"


def test_the_energy_at_the_wheel_is_the_pack_less_every_drive_loss() -> None:
    e = {"e_battery_terminal_j": 100.0, "e_power_stage_j": 3.0, "e_motor_copper_j": 10.0,
         "e_motor_core_j": 2.0, "e_shaft_friction_j": 1.0, "e_gear_j": 4.0,
         "e_magnetic_j": 0.5, "e_human_j": 50.0, "e_aero_j": 30.0}
    assert motor_wheel_j(e) == pytest.approx(79.5)
