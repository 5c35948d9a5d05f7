"""Scenario files: every shipped one loads; every malformed one is an error that names the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.errors import ScenarioError
from hil.hmi import HmiState
from hil.scenario import load, shipped_names

GOOD = """
name = "t"
duration_s = 10.0
required_gates = ["cutoff_command"]
[route]
position_m = [0.0, 25.0]
grade = [0.0, 0.06]
"""
KNOWN = {"cutoff_command": {"latency_s": 0.03}, "current_cap": {"margin_a": 0.5}}


def write(tmp_path: Path, text: str) -> str:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return str(p)


def test_shipped_scenarios_load() -> None:
    names = shipped_names()
    assert {"reference_cycle", "soak_6pct", "sensor_dropout", "hot_day_soak"} <= set(names)
    ref = load("reference_cycle")
    assert ref.duration_s == pytest.approx(60.0)
    assert ref.route_position_m == (0.0, 25.0, 90.0)
    assert ref.route_grade == (0.0, 0.06, -0.03)
    drop = load("sensor_dropout")
    assert [(i.message, i.from_s, i.to_s) for i in drop.dropouts] == [("BENCH_Wheel", 12.0, 12.5)]
    assert "sensor_timeout_reaction" in drop.required_gates
    assert load("hot_day_soak").ambient_temp_k == pytest.approx(308.15)
    assert load("soak_6pct").duration_s == pytest.approx(1800.0)


def test_good_file_and_hash(tmp_path: Path) -> None:
    sc = load(write(tmp_path, GOOD), known_gates=KNOWN)
    assert sc.name == "t" and sc.time_mode == "lockstep" and len(sc.sha256) == 64
    assert sc.ambient_temp_k == pytest.approx(293.15)


@pytest.mark.parametrize(("text", "key", "words"), [
    ("colour = 'red'\n" + GOOD, "colour", "unknown key"),
    (GOOD.replace("duration_s = 10.0", "duration_s = 'long'"), "duration_s", "must be float"),
    (GOOD.replace("duration_s = 10.0", "duration_s = -1.0"), "duration_s", "must be in"),
    (GOOD + "[rider]\ntarget_speed_kmh = 80.0\n", "rider.target_speed_kmh", "must be in"),
    (GOOD + "[rider]\nspeed = 3.0\n", "rider.speed", "unknown key"),
    (GOOD.replace("grade = [0.0, 0.06]", "grade = [0.0]"), "route", "entries"),
    (GOOD.replace("grade = [0.0, 0.06]", "grade = [0.0, 'x']"), "route.grade[1]", "number"),
    (GOOD.replace("position_m = [0.0, 25.0]", "position_m = [0.0, 0.0]"),
     "route.position_m", "increase"),
    (GOOD.replace('"cutoff_command"', '"no_such_gate"'), "required_gates", "unknown gate"),
    (GOOD + "[gates.cutoff_command]\nlatency = 0.1\n", "gates.cutoff_command.latency",
     "unknown threshold"),
    (GOOD + "[gates.bogus]\nx = 1.0\n", "gates.bogus", "unknown gate"),
    (GOOD + "[[dropout]]\nmessage = 'MCU_Command'\nfrom_s = 1.0\nto_s = 2.0\n",
     "dropout[0].message", "must be one of"),
    (GOOD + "[[dropout]]\nmessage = 'BENCH_Wheel'\nfrom_s = 2.0\nto_s = 1.0\n",
     "dropout[0].to_s", "after"),
    ("time_mode = 'fast'\n" + GOOD, "time_mode", "must be one of"),
    ("this is = = not toml", "file", "not valid TOML"),
    ("profile = 'CN'\n" + GOOD, "profile", "must be one of EU, US1, US3, JP"),
    ("profile = 'UK'\n" + GOOD, "profile", "must be one of EU, US1, US3, JP"),
    (GOOD + "[hmi]\nassist_level = 'WARP'\n", "hmi.assist_level", "must be one of OFF"),
    (GOOD + "[hmi]\nassist_level = 5\n", "hmi.assist_level", "(or 0..4)"),
    (GOOD + "[hmi]\nwalk_assist = 2\n", "hmi.walk_assist", "must be in 0..1"),
    (GOOD + "[hmi]\nsystem_enable = true\n", "hmi.system_enable", "must be an integer"),
    (GOOD + "[hmi]\nhorn = 1\n", "hmi.horn", "unknown key"),
    (GOOD + "[log]\nstate_hz = 0\n", "log.state_hz", "must be in"),
    (GOOD + "[log]\nframes = false\n", "log.frames", "unknown key"),
])
def test_bad_files_name_the_key(tmp_path: Path, text: str, key: str, words: str) -> None:
    with pytest.raises(ScenarioError) as err:
        load(write(tmp_path, text), known_gates=KNOWN)
    assert err.value.key == key
    assert words in str(err.value)


def test_unknown_name_lists_shipped() -> None:
    with pytest.raises(ScenarioError, match="reference_cycle"):
        load("no_such_scenario")


def test_the_hmi_state_defaults_to_icd_1_1_and_is_set_by_the_scenario(tmp_path: Path) -> None:
    sc = load(write(tmp_path, GOOD), known_gates=KNOWN)
    assert sc.profile == "EU"
    assert sc.hmi == HmiState(assist_level="TOUR", system_enable=1, walk_assist=0,
                              fault_ack=0, brake_lever=0, profile="EU")
    sc = load(write(tmp_path, "profile = 'EU'\n" + GOOD
                    + "[hmi]\nassist_level = 3\nsystem_enable = 0\nbrake_lever = 1\n"),
              known_gates=KNOWN)
    assert (sc.hmi.assist_level, sc.hmi.system_enable, sc.hmi.brake_lever) == ("SPORT", 0, 1)
    assert load(write(tmp_path, GOOD + "[hmi]\nassist_level = 'ECO'\n"),
                known_gates=KNOWN).hmi.assist_level == "ECO"


def test_log_state_hz_must_divide_the_control_rate(tmp_path: Path) -> None:
    from hil.bench import log_state_every
    from hil.errors import ConfigError

    assert load(write(tmp_path, GOOD), known_gates=KNOWN).log_state_hz is None
    sc = load(write(tmp_path, GOOD + "[log]\nstate_hz = 25\n"), known_gates=KNOWN)
    assert sc.log_state_hz == 25.0
    assert log_state_every(None, 0.01) == 1
    assert [log_state_every(hz, 0.01) for hz in (100.0, 50.0, 25.0, 10.0, 1.0, 0.5)] == [
        1, 2, 4, 10, 100, 200]
    for hz in (30.0, 200.0, 99.0):
        with pytest.raises(ConfigError, match="control rate divided by a whole number"):
            log_state_every(hz, 0.01)


def test_the_payload_is_the_cargo_of_plant_md_by_default_and_checked(tmp_path: Path) -> None:
    assert load(write(tmp_path, GOOD)).payload_kg == 60.0  # plant.md: 180 kg with 60 of cargo
    assert load(write(tmp_path, GOOD + "[vehicle]\npayload_kg = 0\n")).payload_kg == 0.0
    for text, words in (("[vehicle]\npayload_kg = 151\n", "must be in 0.0..150.0"),
                        ("[vehicle]\nmass_kg = 100\n", "unknown key")):
        with pytest.raises(ScenarioError) as err:
            load(write(tmp_path, GOOD + text))
        assert words in str(err.value) and "vehicle." in err.value.key
