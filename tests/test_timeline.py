"""The scenario's timeline (hil.timeline): events read, validated and applied in order."""

from __future__ import annotations

from pathlib import Path

import pytest
from sealed_run import reproduced, run_sealed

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


def test_the_rider_states_set_the_plant_inputs() -> None:
    """walk, ride, backpedal, brake: the plant's rider mode and brake force, per event."""
    from hil.pacers.base import PlantInputs
    from hil.timeline import RIDER_MODES

    kinds = [("stop_pedalling", {}), ("walk", {}), ("brake", {"force_n": 150}),
             ("ride", {}), ("release_brake", {}), ("resume_pedalling", {}), ("backpedal", {}),
             ("brake", {})]
    events = tuple(from_table("s", f"event[{i}]", {"kind": k, "at_s": float(i + 1), **f}, 20.0)
                   for i, (k, f) in enumerate(kinds))
    tl = Timeline(events, HmiState(), pedalling=True, target_speed_mps=5.0)
    inputs = PlantInputs(293.15, 0.0, 5.0)
    seen = []
    for i in range(len(kinds)):
        tl.due(float(i + 1), 0.0)
        tl.drive(inputs)
        seen.append((inputs.target_speed_mps, inputs.rider_mode, inputs.brake_force_n))
    walk, ride, back = RIDER_MODES["walk"], RIDER_MODES["ride"], RIDER_MODES["backpedal"]
    assert seen == [(0.0, ride, 0.0), (0.0, walk, 0.0), (0.0, walk, 150.0), (0.0, ride, 150.0),
                    (0.0, ride, 0.0), (5.0, ride, 0.0), (0.0, back, 0.0), (0.0, back, 100.0)]
    assert tl.hmi.brake_lever == 0  # no cut-off switches: the lever's state is not sent
    assert events[2].label() == "brake (150 N) at 3 s"
    assert events[2].record_detail()["force_n"] == 150.0


def test_with_cut_off_switches_the_brake_lever_is_sent() -> None:
    pull = from_table("s", "event[0]", {"kind": "brake", "at_s": 1.0}, 10.0,
                      brake_cutoff_switches=True)
    let_go = from_table("s", "event[1]", {"kind": "release_brake", "at_s": 2.0}, 10.0,
                        brake_cutoff_switches=True)
    tl = Timeline((pull, let_go), HmiState(), pedalling=True)
    tl.due(1.0, 0.0)
    assert tl.hmi.brake_lever == 1 and tl.brake_force_n == 100.0
    assert pull.record_detail()["fields"] == {"brake_lever": 1}
    tl.due(2.0, 0.0)
    assert tl.hmi.brake_lever == 0 and tl.brake_force_n == 0.0


def test_the_rider_modes_are_the_plants() -> None:
    from hil.timeline import RIDER_MODES
    from plant.rider import MODES

    assert RIDER_MODES == MODES


@pytest.mark.parametrize(("table", "key", "fragment"), [
    ("kind = 'brake'\nat_s = 1.0\nforce_n = 0\n", "event[0].force_n", "a force in (0, 1000]"),
    ("kind = 'brake'\nat_s = 1.0\nforce_n = true\n", "event[0].force_n", "a force in"),
    ("kind = 'release_brake'\nat_s = 1.0\nforce_n = 50\n", "event[0].force_n",
     "valid keys: kind, at_s, at_m)"),
    ("kind = 'walk'\nat_s = 1.0\nspeed = 5\n", "event[0].speed", "takes no field"),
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
    sealed = run_sealed(FILES / "timeline.toml", tmp_path / "o", channel="239.74.163.12",
                        timeout_s=300)
    run = read_run(sealed.mcap)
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
    ok, check_output = reproduced(sealed)
    assert ok, check_output
