"""The rider's HMI frame (ICD 1.1 ``BENCH_HMI``): its state, its signals, its schedule."""

from __future__ import annotations

import pytest

from hil.binding import default
from hil.codec import Codec
from hil.hmi import HmiSignals, HmiState
from hil.txschedule import Schedule


def test_the_default_state_is_icd_1_1s() -> None:
    codec = Codec.load()
    hmi = HmiSignals(codec, default())
    signals = hmi.signals(HmiState())
    assert signals == {"AssistLevel": 2.0, "SystemEnable": 1.0, "WalkAssist": 0.0,
                       "FaultAck": 0.0, "BrakeLever": 0.0, "Profile": 0.0}
    decoded = codec.decode(codec.encode("BENCH_HMI", signals))
    assert decoded.ok and decoded.signals is not None
    assert {k: decoded.signals[k] for k in signals} == signals


def test_every_field_reaches_its_signal() -> None:
    codec = Codec.load()
    state = HmiState(assist_level="TURBO", system_enable=0, walk_assist=1, fault_ack=1,
                     brake_lever=1, profile="JP")
    decoded = codec.decode(codec.encode("BENCH_HMI", HmiSignals(codec, default()).signals(state)))
    assert decoded.signals is not None
    values = {k: v for k, v in decoded.signals.items() if not k.startswith("BENCH_HMI_")}
    assert values == {"AssistLevel": 4.0, "SystemEnable": 0.0, "WalkAssist": 1.0,
                      "FaultAck": 1.0, "BrakeLever": 1.0, "Profile": 3.0}


@pytest.mark.parametrize(("kwargs", "words"), [
    ({"assist_level": "WARP"}, "assist level 'WARP'"), ({"profile": "CN"}, "profile 'CN'"),
    ({"walk_assist": 2}, "walk_assist must be 0 or 1")])
def test_a_bad_state_is_refused(kwargs: dict[str, object], words: str) -> None:
    with pytest.raises(ValueError, match=words):
        HmiState(**kwargs)  # type: ignore[arg-type]


def test_the_hmi_is_due_every_other_period_before_the_clock() -> None:
    schedule = Schedule.from_codec(Codec.load(), 1e-3, default())
    assert schedule.due(0) == ["BENCH_Wheel", "BENCH_Pedal", "BENCH_Motor", "BENCH_Battery",
                               "BENCH_HMI", "BENCH_Clock"]
    assert "BENCH_HMI" not in schedule.due(10) and "BENCH_HMI" in schedule.due(20)
    assert default().icd.messages("supervised")[-1].name == "BENCH_Motor"  # not supervised
