"""The scenario's timeline (hil.timeline): events read, validated and applied in order."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hil.errors import ScenarioError
from hil.hmi import HmiState
from hil.mcaplog.reader import read_run
from hil.scenario import load
from hil.timeline import Event, Timeline, from_table

FILES = Path(__file__).parent / "files"
BASE = "name = 't'\nduration_s = 10.0\n[route]\nposition_m = [0.0]\ngrade = [0.0]\n"


def test_events_fire_once_in_order_at_their_time_or_distance() -> None:
    events = (from_table("s", "event[0]", {"kind": "stop_pedalling", "at_s": 1.0}, 10.0),
              from_table("s", "event[1]", {"kind": "hmi", "fault_ack": 1,
                                           "assist_level": 1, "at_m": 20.0}, 10.0),
              from_table("s", "event[2]", {"kind": "resume_pedalling", "at_s": 3.0}, 10.0))
    tl = Timeline(events, HmiState(), pedalling=True)
    assert tl.due(0.99, 0.0) == [] and tl.pedalling
    assert [e.kind for e in tl.due(1.0, 5.0)] == ["stop_pedalling"] and not tl.pedalling
    assert tl.due(1.5, 19.9) == []
    assert [e.kind for e in tl.due(1.51, 20.0)] == ["hmi"]
    assert tl.hmi.fault_ack == 1 and tl.hmi.assist_level == "ECO"
    assert tl.hmi.system_enable == 1  # the fields it does not set stay
    assert [e.kind for e in tl.due(5.0, 50.0)] == ["resume_pedalling"] and tl.pedalling
    assert tl.due(6.0, 60.0) == [] and tl.pending == []
    assert events[1].label() == "hmi (fault_ack = 1, assist_level = ECO) at 20 m"


def test_a_resume_may_aim_at_a_new_speed_that_then_holds() -> None:
    events = (from_table("s", "event[0]", {"kind": "resume_pedalling", "at_s": 1.0,
                                           "target_speed_kmh": 20}, 10.0),
              from_table("s", "event[1]", {"kind": "stop_pedalling", "at_s": 2.0}, 10.0),
              from_table("s", "event[2]", {"kind": "resume_pedalling", "at_s": 3.0}, 10.0))
    tl = Timeline(events, HmiState(), pedalling=False)
    assert tl.target_speed_kmh is None
    tl.due(1.0, 0.0)
    assert tl.pedalling and tl.target_speed_kmh == 20.0
    tl.due(3.0, 0.0)
    assert tl.pedalling and tl.target_speed_kmh == 20.0  # a plain resume keeps the aim
    assert events[0].label() == "resume_pedalling (toward 20 km/h) at 1 s"
    assert events[0].record_detail()["target_speed_kmh"] == 20.0


@pytest.mark.parametrize(("table", "key", "fragment"), [
    ("kind = 'brake'\nat_s = 1.0\n", "event[0].kind", "needs rider and brake states"),
    ("kind = 'jump'\nat_s = 1.0\n", "event[0].kind", "one of stop_pedalling"),
    ("kind = 'stop_pedalling'\n", "event[0]", "exactly one of at_s and at_m"),
    ("kind = 'stop_pedalling'\nat_s = 11.0\n", "event[0].at_s", "before the end of the run"),
    ("kind = 'stop_pedalling'\nat_s = 1.0\nfault_ack = 1\n", "event[0].fault_ack",
     "takes no field"),
    ("kind = 'hmi'\nat_s = 1.0\n", "event[0]", "sets at least one"),
    ("kind = 'hmi'\nat_s = 1.0\nfault_ack = 2\n", "event[0].fault_ack", "must be 0 or 1"),
    ("kind = 'hmi'\nat_s = 1.0\nassist_level = 'WARP'\n", "event[0].assist_level", "one of OFF"),
    ("kind = 'hmi'\nat_s = 1.0\nhorn = 1\n", "event[0].horn", "unknown key"),
    ("kind = 'hmi'\nat_m = -1.0\nfault_ack = 1\n", "event[0].at_m", "a number >= 0"),
    ("kind = 'resume_pedalling'\nat_s = 1.0\ntarget_speed_kmh = 0.0\n",
     "event[0].target_speed_kmh", "must be a speed in (0, 60]"),
    ("kind = 'resume_pedalling'\nat_s = 1.0\ntarget_speed_kmh = 20.0\ngear = 3\n",
     "event[0].gear", "unknown key"),
    ("kind = 'stop_pedalling'\nat_s = 1.0\ntarget_speed_kmh = 20.0\n",
     "event[0].target_speed_kmh", "takes no field"),
    ("brake_cutoff_switches = 1\n", "brake_cutoff_switches", "must be bool"),
])
def test_a_bad_event_names_its_key(tmp_path: Path, table: str, key: str, fragment: str) -> None:
    path = tmp_path / "s.toml"
    top = table.startswith("brake_cutoff")  # a top-level key, not an event's
    path.write_text(table + BASE if top else BASE + "[[event]]\n" + table)
    with pytest.raises(ScenarioError) as err:
        load(str(path))
    assert err.value.key == key and fragment in str(err.value), (key, str(err.value))


def test_a_scenario_carries_its_events(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(BASE + "[[event]]\nkind = 'stop_pedalling'\nat_s = 2.0\n"
                    "[[event]]\nkind = 'hmi'\nsystem_enable = 0\nat_s = 3.0\n")
    sc = load(str(path))
    assert sc.events == (Event("stop_pedalling", 2.0, None, {}, "event[0]"),
                         Event("hmi", 3.0, None, {"system_enable": 0}, "event[1]"))


@pytest.mark.sealed
@pytest.mark.heavy
def test_a_run_applies_its_timeline_and_logs_each_event(tmp_path: Path) -> None:
    """Sealed LOCKSTEP, the real bench and controller: each event is a numbered record on
    /bench/timeline at the period it was applied in; the plant's cadence is 0 while the rider
    does not pedal; BENCH_HMI says ECO from the hmi event on; hil check reproduces the run."""
    argv = [sys.executable, "-m", "hil.cli.main", "run", "--scenario",
            str(FILES / "timeline.toml"), "--controller", "hil-controller", "--interface",
            "udp_multicast", "--channel", "239.74.163.12", "--time-mode", "lockstep", "--out",
            str(tmp_path / "o"), "--quiet", "--no-report"]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=300,
                          stdin=subprocess.DEVNULL)
    mcap = tmp_path / "o" / "timeline.mcap"
    assert mcap.exists(), proc.stdout + proc.stderr
    run = read_run(mcap)
    events = [(e.kind, e.sim_time_s) for e in run.timeline]
    assert [k for k, _ in events] == ["stop_pedalling", "hmi", "resume_pedalling"]
    assert events[0][1] == pytest.approx(2.0) and events[2][1] == pytest.approx(5.0)
    hmi = run.timeline[1]
    assert hmi.position_m >= 4.0 and hmi.detail["fields"] == {"assist_level": "ECO"}
    assert 2.0 < hmi.sim_time_s < 5.0  # coasting at about 20 km/h from 1.6 m at 2 s
    assert run.timeline[2].detail["where"] == "event[2]"
    seqs = [e.seq for e in run.timeline]
    assert seqs == sorted(seqs) and len(set(seqs)) == 3
    for p in run.periods:  # a period's record is its end state: (2 s, 5 s] coasts
        if 2.0 < p.sim_time_s <= 5.0:
            assert p.cadence_rpm == 0.0, p.sim_time_s
        elif p.sim_time_s > 0.0:
            assert p.cadence_rpm > 0.0, p.sim_time_s
    levels = [(f.sim_time_s, f.signals["AssistLevel"]) for f in run.frames
              if f.direction == "tx" and f.message == "BENCH_HMI" and f.sim_time_s >= 0.0]
    assert levels, "no BENCH_HMI frame sent"
    assert {lvl for t, lvl in levels if t < hmi.sim_time_s} == {2}  # TOUR
    assert {lvl for t, lvl in levels if t >= hmi.sim_time_s} == {1}  # ECO
    check = subprocess.run([sys.executable, "-m", "hil.cli.main", "check", str(mcap)],
                           capture_output=True, text=True, timeout=300)
    assert "stored summary reproduced" in check.stdout, check.stdout + check.stderr
