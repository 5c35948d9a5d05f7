"""hil.controller.rider: the reference controller's reading of BENCH_HMI (ICD 1.1)."""

from __future__ import annotations

import dataclasses

import pytest

from control.law import LawParams
from hil.binding import default as default_binding
from hil.controller.rider import HmiReader, HmiView

SIGNALS = {"AssistLevel": 1.0, "WalkAssist": 1.0, "SystemEnable": 1.0, "FaultAck": 0.0,
           "BrakeLever": 1.0, "Profile": 3.0}


def test_the_frame_sets_the_view_and_the_profile_only_while_idle() -> None:
    reader, view = HmiReader(default_binding()), HmiView()
    reader.apply(view, SIGNALS, idle=False)
    assert (view.assist_level, view.walk_assist, view.brake_lever) == ("ECO", 1, 1)
    assert view.profile == "EU"  # RUNNING: a profile change is ignored
    reader.apply(view, SIGNALS, idle=True)
    assert view.profile == "JP"
    reader.apply(view, {**SIGNALS, "SystemEnable": 0.0}, idle=False)
    assert view.gain() == 0.0
    reader.apply(view, {**SIGNALS, "AssistLevel": 9.0}, idle=False)  # no such level: kept
    assert view.assist_level == "ECO"


@pytest.mark.parametrize(("profile", "cutoff", "ceiling"), [
    ("EU", 25.0, False), ("US1", 32.19, False), ("US3", 45.06, False), ("JP", 24.0, True)])
def test_the_profile_moves_the_cutoff_and_the_fade(profile: str, cutoff: float,
                                                   ceiling: bool) -> None:
    p = HmiView(profile=profile).law_params(LawParams())
    assert p.cutoff_kmh == pytest.approx(cutoff)
    assert p.cutoff_kmh - p.fade_start_kmh == pytest.approx(5.0)
    assert p.ratio_ceiling is ceiling
    assert HmiView(profile=profile).law_params(LawParams(), ceiling=False).ratio_ceiling is False
    late = HmiView(profile=profile).law_params(dataclasses.replace(LawParams(), cutoff_kmh=27.0))
    assert late.cutoff_kmh == pytest.approx(cutoff + 2.0)  # late-cutoff keeps its offset
