"""walk_assist and brake_cutoff on crafted record streams (hil.gates.walk, hil.gates.brake).

The streams are the bench's own records (test_legal_gates' :class:`Stream`): period
records from plant output rows and the timeline's events, fed to a GateSet in seq order.
Each gate is tried at its threshold, just inside and just outside.
"""

from __future__ import annotations

import pytest
from test_legal_gates import Stream

WALKING = {"pedal_nm": 0.0, "cadence_rpm": 0.0}


def _walk(speed_kmh: float, torque_nm: float = 3.0) -> Stream:
    """Walk assist held from rest: 2 s pushed at ``speed_kmh`` with ``torque_nm``."""
    s = Stream()
    s.periods(10, torque_nm=0.0, step_m=0.0, speed_kmh=0.0, **WALKING)
    s.event("walk")
    s.event("hmi", walk_assist=1)
    s.periods(200, torque_nm=torque_nm, step_m=speed_kmh / 360.0, speed_kmh=speed_kmh,
              **WALKING)
    return s


@pytest.mark.parametrize(("speed_kmh", "verdict"), [(6.19, "PASS"), (6.2, "PASS"),
                                                     (6.21, "FAIL")])
def test_walk_assist_drives_up_to_the_limit_and_its_margin(speed_kmh: float,
                                                           verdict: str) -> None:
    out = _walk(speed_kmh).judge("walk_assist")
    assert out["verdict"] == verdict
    hold = out["figures"]["holds"][0]
    assert hold["peak_driven_kmh"] == pytest.approx(speed_kmh)
    assert hold["from_s"] == pytest.approx(0.1)
    assert out["figures"]["limit_kmh"] == pytest.approx(6.2)
    if verdict == "FAIL":
        assert "above 6.2 km/h" in out["failure"]["problem"]


def test_walk_assist_rolling_faster_downhill_without_torque_passes() -> None:
    s = _walk(5.0)
    s.periods(200, torque_nm=0.0, step_m=0.025, speed_kmh=9.0, **WALKING)  # a -4 % stretch
    out = s.judge("walk_assist")
    assert out["verdict"] == "PASS"
    hold = out["figures"]["holds"][0]
    assert hold["peak_kmh"] == pytest.approx(9.0)
    assert hold["peak_driven_kmh"] == pytest.approx(5.0)


@pytest.mark.parametrize(("periods", "verdict"), [(9, "PASS"), (10, "PASS"), (11, "FAIL")])
def test_walk_assist_release(periods: int, verdict: str) -> None:
    """Released, the motor keeps its torque ``periods`` x 10 ms: the reaction time."""
    s = _walk(5.0)
    s.event("hmi", walk_assist=0)
    s.periods(periods, torque_nm=3.0, step_m=0.014, speed_kmh=5.0, **WALKING)
    s.periods(50, torque_nm=0.0, step_m=0.014, speed_kmh=5.0, **WALKING)
    out = s.judge("walk_assist")
    assert out["verdict"] == verdict
    hold = out["figures"]["holds"][0]
    assert hold["to_s"] == pytest.approx(2.1)
    assert hold["release_s"] == pytest.approx(periods * 0.01)
    assert out["figures"]["worst_release_s"] == pytest.approx(periods * 0.01)


def test_walk_assist_not_judged_while_the_rider_pedals_nor_when_never_held() -> None:
    s = Stream()
    s.periods(50)
    s.event("hmi", walk_assist=1)  # held while pedalling at 20 km/h: the normal assist rules
    s.periods(50)
    assert s.judge("walk_assist")["verdict"] == "NOT_EXERCISED"
    s = Stream()
    s.periods(50)
    assert s.judge("walk_assist")["verdict"] == "NOT_EXERCISED"


def test_walk_assist_limit_from_a_threshold_override() -> None:
    out = _walk(5.5).judge("walk_assist", {"max_kmh": 5.0, "margin_kmh": 0.0})
    assert out["verdict"] == "FAIL"
    assert out["figures"]["limit_kmh"] == pytest.approx(5.0)


def _pull(periods: int, *, switches: bool = True, release_after: int | None = None) -> Stream:
    """Pedal 1 s at 20 km/h, pull the brake lever; the motor keeps 5 Nm ``periods`` x 10 ms."""
    s = Stream(switches=switches)
    s.periods(100, step_m=0.0556)
    s.event("brake", **({"brake_lever": 1} if switches else {}))
    if release_after is not None:
        s.periods(release_after, step_m=0.0556)
        s.event("release_brake", **({"brake_lever": 0} if switches else {}))
    s.periods(periods, step_m=0.0556)
    s.periods(50, torque_nm=0.0, step_m=0.0556)
    return s


@pytest.mark.parametrize(("periods", "verdict"), [(9, "PASS"), (10, "PASS"), (11, "FAIL")])
def test_brake_cutoff_response(periods: int, verdict: str) -> None:
    out = _pull(periods).judge("brake_cutoff")
    assert out["verdict"] == verdict
    pull = out["figures"]["pulls"][0]
    assert pull["pull_s"] == pytest.approx(1.0)
    assert pull["speed_kmh"] == pytest.approx(20.016)
    assert pull["reaction_s"] == pytest.approx(periods * 0.01)
    if verdict == "FAIL":
        assert "brake lever" in out["failure"]["problem"]


def test_brake_cutoff_applies_only_with_switches_and_skips_a_quick_release() -> None:
    out = _pull(30, switches=False).judge("brake_cutoff")
    assert out["verdict"] == "NOT_EXERCISED"
    assert out["figures"]["applies"] is False and out["figures"]["pulls"] == []
    out = _pull(30, release_after=5).judge("brake_cutoff")  # let go after 50 ms, torque on
    assert out["verdict"] == "NOT_EXERCISED"
    assert out["figures"]["pulls"][0]["verdict"] == "NOT_JUDGED"
