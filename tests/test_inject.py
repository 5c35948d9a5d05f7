"""Fault injection (hil.inject, faults.md): each kind disturbs exactly its frames, and no more.

The injector is driven period by period as the transmitter drives it, and every frame it
hands out is decoded by a second codec with its own receive counters (what a controller
sees): the injected error appears on exactly the frames inside the injection, and the
frames before and after decode clean, counters included. The end-to-end test reads the
same back from a real run's MCAP (``/can/tx`` as sent, ``/bench/faults``).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import can
import pytest

from hil.codec import Codec
from hil.errors import ConfigError, ScenarioError
from hil.inject.apply import Injector, check_injections
from hil.inject.spec import KINDS, FaultInjection, InjectionError, from_table, parse
from hil.scenario import load

WHEEL = {"WheelSpeed": 20.0, "WheelPulseCount": 7.0}
PERIODS = 40  # 0.00 .. 0.39 s; the injections run from 0.10 s for 0.05 s (5 frames)


def _run(inj: FaultInjection, message: str = "BENCH_Wheel",
         signals: dict[str, float] | None = None) -> list[tuple[int, list[tuple]]]:
    """(period, [(errors, signals, data)]) for each period, as a receiver decodes them."""
    tx, rx = Codec.load(), Codec.load()
    events: list[tuple[float, str]] = []
    injector = Injector([inj], tx, lambda t, e, d: events.append((round(t, 3), e)))
    out = []
    for k in range(PERIODS):
        t = k * 0.01
        injector.update(t, position_m=k * 0.1)
        frames = injector.frames(message, dict(signals or WHEEL), t)
        decoded = []
        for _, msg in frames:
            d = rx.decode(msg)
            decoded.append((tuple(e.name for e in d.errors), d.signals, bytes(msg.data)))
        out.append((k, decoded))
    assert events == [(0.1, "start"), (0.15, "end")], events
    return out


def _inside(k: int) -> bool:
    return 10 <= k < 15


def _fault(kind: str, **kw: object) -> FaultInjection:
    entry = {"kind": kind, "message": kw.pop("message", "BENCH_Wheel"), "at_s": 0.1,
             "duration_s": 0.05, **kw}
    return from_table(entry, "fault[0]")


def _clean_outside(frames: list[tuple[int, list[tuple]]]) -> None:
    for k, decoded in frames:
        if not _inside(k) and k not in (15,):  # 15: the first frame after (checked apart)
            assert len(decoded) == 1 and decoded[0][0] == (), (k, decoded)


def test_crc_breaks_exactly_the_frames_inside_and_every_nth() -> None:
    frames = _run(_fault("crc"))
    _clean_outside(frames)
    for k, decoded in frames:
        if _inside(k):
            assert decoded[0][0] == ("BAD_CRC",), k
    # the counters run on through the injection (the receiver, which ignores the counter
    # of a frame with a bad CRC, then sees a jump: that is its rule, not a second fault)
    codec = Codec.load()
    assert [codec.counter_in("BENCH_Wheel", d[0][2]) for _, d in frames] == [
        k % 16 for k in range(PERIODS)]
    every = _run(_fault("crc", every=2))
    assert [("BAD_CRC" in d[0][0]) for k, d in every if _inside(k)] == [
        False, True, False, True, False]


def test_counter_freeze_runs_on_underneath() -> None:
    frames = _run(_fault("counter_freeze"))
    _clean_outside(frames)
    inside = [d[0] for k, d in frames if _inside(k)]
    assert inside[0][0] == ()  # the first frame carries the counter it would have
    assert all(errors == ("REPEATED_COUNTER",) for errors, _, _ in inside[1:])
    # the frame after the freeze carries the counter as if nothing had happened: 15 % 16
    after = frames[15][1][0]
    assert Codec.load().counter_in("BENCH_Wheel", after[2]) == 15
    assert after[0] == ("SKIPPED_COUNTER",)  # the receiver last saw the frozen value


def test_counter_skip_jumps_on_every_frame_inside() -> None:
    frames = _run(_fault("counter_skip", skip=3))
    _clean_outside(frames)
    assert all(d[0][0] == ("SKIPPED_COUNTER",) for k, d in frames if _inside(k))
    assert frames[15][1][0][0] == ()  # then +1 from the last sent


def test_counter_repeat_and_duplicate_send_twice() -> None:
    rep = _run(_fault("counter_repeat"))
    _clean_outside(rep)
    assert [len(d) for k, d in rep if _inside(k)] == [2, 1, 1, 1, 1]
    assert rep[10][1][1][0] == ("REPEATED_COUNTER",) and rep[10][1][1][2] == rep[10][1][0][2]
    dup = _run(_fault("duplicate"))
    _clean_outside(dup)
    assert all(len(d) == 2 and d[1][0] == ("REPEATED_COUNTER",) for k, d in dup if _inside(k))
    assert dup[15][1][0][0] == ()


def test_dlc_and_drop() -> None:
    short = _run(_fault("dlc", dlc=6))
    _clean_outside(short)
    assert all(len(d[0][2]) == 6 and "WRONG_DLC" in d[0][0] for k, d in short if _inside(k))
    drop = _run(_fault("drop"))
    _clean_outside(drop)
    assert [len(d) for k, d in drop if _inside(k)] == [0] * 5
    assert drop[15][1][0][0] == ()  # a withheld frame consumes no counter


@pytest.mark.parametrize(("kind", "extra", "expect"), [
    ("signal_value", {"value": 0.0}, lambda v: v == 0.0),
    ("signal_offset", {"value": 5.0}, lambda v: v == pytest.approx(25.0)),
    ("signal_gain", {"value": 0.5}, lambda v: v == pytest.approx(10.0)),
    ("signal_freeze", {}, lambda v: v == pytest.approx(20.0)),
    ("signal_noise", {"sigma": 1.0, "seed": 4}, lambda v: v != 20.0 and abs(v - 20) < 6),
])
def test_signal_kinds_keep_e2e_valid(kind: str, extra: dict[str, float], expect: object) -> None:
    frames = _run(_fault(kind, signal="WheelSpeed", **extra))
    _clean_outside(frames)
    for k, decoded in frames:
        errors, signals, _ = decoded[0]
        assert errors == (), (k, errors)  # E2E valid: the CRC covers the disturbed value
        if _inside(k):
            assert expect(signals["WheelSpeed"]), (k, signals)  # type: ignore[operator]
        else:
            assert signals["WheelSpeed"] == pytest.approx(20.0)


def test_signal_invalid_sends_the_reserved_raw_value_with_a_good_crc() -> None:
    frames = _run(_fault("signal_invalid", signal="WheelSpeed"))
    _clean_outside(frames)
    for k, decoded in frames:
        if _inside(k):
            errors, _, data = decoded[0]
            assert errors == ("OUT_OF_RANGE",), errors  # only that: CRC and counter good
            assert int.from_bytes(data[2:4], "little") == 0xFFFF
    motor = _run(_fault("signal_invalid", message="BENCH_Motor", signal="MotorSpeed"),
                 "BENCH_Motor", {"MotorSpeed": 100.0, "IqMeasured": 1.0, "MotorCaseTemp": 30.0})
    data = motor[12][1][0][2]
    assert int.from_bytes(data[2:4], "little", signed=True) == -32768  # most negative


def test_delay_sends_each_frame_late_in_counter_order_and_flushes_at_the_end() -> None:
    """20 ms late from 0.10 s for 0.05 s: nothing at 0.10 and 0.11, then each frame two
    periods late after the period's own; at the end the backlog goes out first."""
    tx, rx = Codec.load(), Codec.load()
    injector = Injector([_fault("delay", delay_ms=20.0)], tx)
    sent: list[tuple[int, float, tuple[str, ...]]] = []  # (period, WheelSpeed, errors)
    for k in range(PERIODS):
        t = k * 0.01
        injector.update(t, 0.0)
        if k in (12, 15):  # withheld on purpose while it runs (not a bench fault)
            assert injector.dropping(t) == (("BENCH_Wheel",) if k == 12 else ())
        frames = injector.frames("BENCH_Wheel", {"WheelSpeed": float(k), "WheelPulseCount": 0},
                                 t)
        frames += [(s, m) for _, s, m in injector.delayed(t, 0.01)]
        for _, msg in frames:
            d = rx.decode(msg)
            assert d.signals is not None
            sent.append((k, d.signals["WheelSpeed"], tuple(e.name for e in d.errors)))
    assert all(not errors for _, _, errors in sent)  # counters in order throughout
    by_period: dict[int, list[float]] = {}
    for k, v, _ in sent:
        by_period.setdefault(k, []).append(v)
    assert 10 not in by_period and 11 not in by_period
    assert by_period[12] == [10.0] and by_period[14] == [12.0]
    assert by_period[15] == [13.0, 14.0, 15.0]  # the backlog flushed, then the new frame
    assert [v for _, v, _ in sent] == [float(k) for k in range(PERIODS)]  # none lost


def test_flood_sends_foreign_frames_at_its_rate() -> None:
    tx = Codec.load()
    flood = parse("BUS:flood=4000,id=0x001@0.1s+0.5s")
    injector = Injector([flood], tx)
    frames: list[tuple[float, can.Message]] = []
    for k in range(100):
        t = k * 0.01
        injector.update(t, 0.0)
        frames += [(t, m) for m in injector.flood(t, 0.01)]
    assert len(frames) == 2000  # 4000 fps x 0.5 s
    assert {round(t, 2) for t, _ in frames} == {round(0.1 + 0.01 * i, 2) for i in range(50)}
    assert all(m.arbitration_id == 0x001 and m.dlc == 8 for _, m in frames)
    assert [int.from_bytes(m.data, "little") for _, m in frames] == list(range(2000))
    assert flood.label() == "flood of 0x001 at 4000 fps at 0.1 s for 0.5 s"
    with pytest.raises(InjectionError, match="0x200 is BENCH_Wheel's ID"):
        Injector([parse("BUS:flood,id=0x200@1s+1s")], tx)


def test_a_start_at_a_distance_begins_when_the_plant_gets_there() -> None:
    tx = Codec.load()
    events: list[tuple[float, str]] = []
    inj = from_table({"kind": "drop", "message": "BENCH_Wheel", "at_m": 2.05,
                      "duration_s": 0.03}, "fault[0]")
    injector = Injector([inj], tx, lambda t, e, d: events.append((round(t, 3), e)))
    sent = []
    for k in range(40):
        injector.update(k * 0.01, position_m=k * 0.1)
        sent.append(len(injector.frames("BENCH_Wheel", dict(WHEEL), k * 0.01)))
    assert events == [(0.21, "start"), (0.24, "end")]
    assert [k for k, n in enumerate(sent) if n == 0] == [21, 22, 23]


def test_a_start_on_a_condition_begins_in_the_first_period_it_holds() -> None:
    tx = Codec.load()
    events: list[tuple[float, str]] = []
    inj = from_table({"kind": "drop", "message": "BENCH_Wheel", "when": "speed_kmh >= 24.5",
                      "duration_s": 0.03}, "fault[0]")
    assert inj.when is not None and str(inj.when) == "speed_kmh >= 24.5"
    assert inj.label() == "drop on BENCH_Wheel at speed_kmh >= 24.5 for 0.03 s"
    injector = Injector([inj], tx, lambda t, e, d: events.append((round(t, 3), e)))
    assert injector.condition_outputs == ("speed_kmh",)
    sent = []
    for k in range(40):
        speed = 20.0 + 0.25 * k  # 24.5 km/h at k = 18; falling back later changes nothing
        injector.update(k * 0.01, 0.0, {"speed_kmh": speed if k < 25 else 0.0})
        sent.append(len(injector.frames("BENCH_Wheel", dict(WHEEL), k * 0.01)))
    assert events == [(0.18, "start"), (0.21, "end")]
    assert [k for k, n in enumerate(sent) if n == 0] == [18, 19, 20]
    assert parse("BENCH_Wheel:drop@speed_kmh>24+0.2s").when == inj.when.__class__(
        "speed_kmh", ">", 24.0)


@pytest.mark.parametrize(("text", "fragment"), [
    ("BENCH_Wheel:crc@12s+0.3s", None),
    ("BENCH_Battery.PackTemp:signal_offset=5@0s+60s", None),
    ("BENCH_Pedal:counter_skip=3@40m+0.5s", None),
    ("BENCH_Wheel.WheelSpeed:signal_noise=0.5,seed=3@1s+2s", None),
    ("BENCH_Wheel:crc", "expected MESSAGE"),
    ("BENCH_Wheel:warp@1s+1s", "unknown kind 'warp'"),
    ("BENCH_Wheel:flood@1s+1s", "its target is BUS"),
    ("BUS:crc@1s+1s", "acts on a bench message"),
    ("BUS:flood=30000@1s+1s", "at most 20000"),
    ("BUS:flood,id=0x800@1s+1s", "11-bit CAN ID"),
    ("BUS:flood=4000,id=0x7F0@1s+30s", None),
    ("BENCH_Wheel:delay=0@1s+1s", "must be above 0"),
    ("BENCH_Wheel:delay@1s+1s", "delay needs it"),
    ("BENCH_Wheel:drop=3@1s+1s", "drop takes no value"),
    ("BENCH_Wheel:signal_value@1s+1s", "acts on a signal"),
    ("BENCH_Wheel.WheelSpeed:crc@1s+1s", "acts on the whole frame"),
    ("BENCH_Wheel:dlc=9@1s+1s", "0..8 bytes"),
    ("BENCH_Wheel:crc=x@1s+1s", "'x' is not an integer"),
    ("BENCH_Wheel:crc@1s+0s", "must be above 0"),
    ("BENCH_Wheel:drop@speed_kmh>24+0.2s", None),
    ("BENCH_Motor:crc@case_temp_k>=340.5+1s", None),
    ("BENCH_Wheel:drop@speed_kmh=24+0.2s", "expected MESSAGE"),
    ("BENCH_Wheel:drop@warp>24+0.2s", "'warp' is not a plant output"),
])
def test_the_command_line_grammar(text: str, fragment: str | None) -> None:
    if fragment is None:
        inj = parse(text)
        assert inj.where == f"--fault {text!r}"
        return
    with pytest.raises(InjectionError, match=fragment):
        parse(text)


def test_faults_are_checked_against_the_dbc() -> None:
    codec = Codec.load()
    good = parse("BENCH_Wheel.WheelSpeed:signal_value=0@1s+1s")
    check_injections([good], codec, "BENCH", "BENCH_Clock")
    for text, fragment in (("BENCH_Clock:crc@1s+1s", "is the clock"),
                           ("MCU_Command:crc@1s+1s", "is not a bench message"),
                           ("BENCH_Wheel.Speed:signal_value=1@1s+1s", "has no signal 'Speed'")):
        with pytest.raises(ConfigError, match=fragment):
            check_injections([parse(text)], codec, "BENCH", "BENCH_Clock")
    with pytest.raises(ConfigError, match=r"outside BENCH_Wheel\.WheelSpeed's range"):
        Injector([parse("BENCH_Wheel.WheelSpeed:signal_value=700@1s+1s")], codec)
    with pytest.raises(ConfigError, match="8 bytes long already"):
        Injector([parse("BENCH_Wheel:dlc=8@1s+1s")], codec)
    assert set(KINDS) >= {"drop", "crc", "counter_freeze", "signal_invalid"}
    for specs, fragment in (
            (["BENCH_Wheel.WheelPulseCount:signal_invalid@1s+1s"], "reserves no invalid value"),
            (["BENCH_Wheel:counter_skip=16@1s+1s"], "counts to 15"),
            (["BENCH_Wheel:crc@1s+1s", "BENCH_Wheel:crc@1.5s+1s"], "one injection at a time"),
            (["BENCH_Wheel:crc@1s+1s", "BENCH_Wheel:drop@5m+1s"], "could overlap")):
        with pytest.raises(ConfigError, match=fragment):
            Injector([parse(t) for t in specs], codec)
    Injector([parse("BENCH_Wheel:crc@1s+1s"), parse("BENCH_Wheel:drop@2s+1s")], codec)


def test_a_short_frame_is_recorded_as_sent() -> None:
    """dlc=0 and dlc=1: no CRC or counter byte to read; the record keeps the bytes sent."""
    from hil.recorder import tx_frame_record

    codec = Codec.load()
    for n in (0, 1):
        injector = Injector([parse(f"BENCH_Wheel:dlc={n}@0s+1s")], codec)
        injector.update(0.0, 0.0)
        [(signals, msg)] = injector.frames("BENCH_Wheel", dict(WHEEL), 0.0)
        rec = tx_frame_record("BENCH_Wheel", signals, msg, 0.0, 0, codec)
        assert rec.data == bytes(n) or len(rec.data) == n
        assert rec.dlc == n and "BENCH_Wheel_CRC" not in (rec.signals or {})


def test_an_injection_running_at_the_end_is_ended_and_one_that_hit_nothing_is_named() -> None:
    codec = Codec.load()
    events: list[tuple[float, str]] = []
    injector = Injector([parse("BENCH_Wheel:crc@0.1s+5s"),
                         parse("BENCH_Battery:drop@0.02s+0.05s"),
                         parse("BENCH_Pedal:crc@100m+1s")], codec,
                        lambda t, e, d: events.append((round(t, 3), e)))
    for k in range(30):
        t = k * 0.01
        injector.update(t, 0.0)
        for name in ("BENCH_Wheel", "BENCH_Pedal") + (("BENCH_Battery",) if k % 10 == 0
                                                      else ()):
            injector.frames(name, dict(WHEEL) if name == "BENCH_Wheel" else {
                "BENCH_Pedal": {"PedalTorque": 1.0, "Cadence": 60.0},
                "BENCH_Battery": {"PackVoltage": 48.0, "PackCurrent": 1.0, "SOC": 80.0,
                                  "PackTemp": 25.0}}[name], t)
    unapplied = injector.finish(0.3)
    assert events == [(0.02, "start"), (0.07, "end"), (0.1, "start"), (0.3, "end")]
    assert unapplied == ["drop on BENCH_Battery at 0.02 s for 0.05 s",
                                  "crc on BENCH_Pedal at 100 m for 1 s"]


def test_a_scenario_fault_table_names_its_key(tmp_path: Path) -> None:
    base = ("name = 't'\nduration_s = 10.0\n[route]\nposition_m = [0.0]\ngrade = [0.0]\n")
    for table, key, fragment in (
            ("kind = 'crc'\nmessage = 'BENCH_Wheel'\nat_s = 1.0\nduration_s = 1.0\nevery = 0\n",
             "fault[0].every", "at least 1"),
            ("kind = 'crc'\nmessage = 'BENCH_Wheel'\nat_s = 1.0\nduration_s = 1.0\nsigma = 1\n",
             "fault[0].sigma", "crc takes every"),
            ("kind = 'crc'\nmessage = 'BENCH_Wheel'\nduration_s = 1.0\n", "fault[0]",
             "exactly one of at_s, at_m and when"),
            ("kind = 'drop'\nmessage = 'BENCH_Wheel'\nwhen = 'speed > 3'\nduration_s = 1.0\n",
             "fault[0].when", "'speed' is not a plant output"),
            ("kind = 'drop'\nmessage = 'BENCH_Wheel'\nwhen = 'speed_kmh = 3'\n"
             "duration_s = 1.0\n", "fault[0].when", "expected OUTPUT OP NUMBER"),
            ("kind = 'drop'\nmessage = 'BENCH_Wheel'\nwhen = 'speed_kmh > 3'\nat_s = 1.0\n"
             "duration_s = 1.0\n", "fault[0]", "exactly one of at_s, at_m and when"),
            ("kind = 'crc'\nmessage = 'BENCH_Wheel'\nat_s = 11.0\nduration_s = 1.0\n",
             "fault[0].at_s", "before the end of the run"),
            ("kind = 'crc'\nmessage = 'BENCH_Wheel'\nat_s = 1.0\nduration_s = 1.0\n"
             "expect = 'maybe'\n", "fault[0].expect", "one of react, tolerate")):
        path = tmp_path / "s.toml"
        path.write_text(base + "[[fault]]\n" + table)
        with pytest.raises(ScenarioError) as err:
            load(str(path))
        assert err.value.key == key and fragment in str(err.value), (key, str(err.value))


@pytest.mark.sealed
@pytest.mark.heavy
def test_a_run_logs_each_injection_and_sends_the_frames_as_disturbed(tmp_path: Path) -> None:
    """A real LOCKSTEP run: /bench/faults has each start and end, /can/tx the frames."""
    from hil.mcaplog.reader import read_run

    scenario = tmp_path / "f.toml"
    scenario.write_text(
        "name = 'f'\nduration_s = 6.0\nrequired_gates = []\n[route]\nposition_m = [0.0]\n"
        "grade = [0.0]\n[rider]\ntarget_speed_kmh = 20.0\n"
        "[[fault]]\nkind = 'crc'\nmessage = 'BENCH_Motor'\nat_s = 2.0\nduration_s = 0.05\n")
    argv = [sys.executable, "-m", "hil.cli.main", "run", "--scenario", str(scenario),
            "--controller", "hil-controller", "--interface", "udp_multicast",
            "--channel", "239.74.163.9", "--time-mode", "lockstep", "--out", str(tmp_path / "o"),
            "--quiet", "--no-report", "--fault", "BENCH_Wheel.WheelSpeed:signal_invalid@3s+0.03s",
            "--fault", "BENCH_Pedal:drop@4s+0.03s",
            "--fault", "BENCH_Battery:drop@speed_kmh>8+0.3s"]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=300,
                          stdin=subprocess.DEVNULL)
    assert (tmp_path / "o" / "summary.json").exists(), proc.stdout + proc.stderr
    log = read_run(tmp_path / "o" / "f.mcap")
    # the condition: the first period whose latest plant record says more than 8 km/h
    on_condition = [e for e in log.fault_events if e["injection"]["message"] == "BENCH_Battery"]
    assert [e["event"] for e in on_condition] == ["start", "end"]
    start = on_condition[0]["sim_time_s"]
    before = [p for p in log.periods if p.sim_time_s <= start + 1e-9]
    assert before[-1].speed_kmh > 8.0 >= before[-2].speed_kmh
    assert on_condition[1]["sim_time_s"] == pytest.approx(start + 0.3)
    assert on_condition[0]["injection"]["when"] == {"output": "speed_kmh", "op": ">",
                                                    "value": 8.0}
    assert [(e["event"], round(e["sim_time_s"], 3), e["injection"]["kind"])
            for e in log.fault_events if e not in on_condition] == [
        ("start", 2.0, "crc"), ("end", 2.05, "crc"),
        ("start", 3.0, "signal_invalid"), ("end", 3.03, "signal_invalid"),
        ("start", 4.0, "drop"), ("end", 4.03, "drop")]
    # a withheld frame is a frame withheld on purpose, not one the bench failed to send
    dropped = [round(p.sim_time_s, 2) for p in log.periods if "BENCH_Pedal" in p.suppressed]
    assert dropped == [4.01, 4.02, 4.03], dropped
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["gates"]["bench_health"]["figures"]["bench_fault_periods"] == 0
    rx = Codec.load()
    bad: dict[str, list[float]] = {}
    for f in log.frames:
        if f.direction != "tx" or f.message not in ("BENCH_Motor", "BENCH_Wheel"):
            continue
        d = rx.decode(can.Message(arbitration_id=f.arbitration_id, data=f.data,
                                  is_extended_id=False))
        if d.errors and f.sim_time_s >= 0:
            bad.setdefault(f"{f.message}:{','.join(e.name for e in d.errors)}", []).append(
                round(f.sim_time_s, 2))
    # after the bad CRCs a receiver (ignoring their counters) sees one jump, at 2.05
    assert bad == {"BENCH_Motor:BAD_CRC": [2.0, 2.01, 2.02, 2.03, 2.04],
                   "BENCH_Motor:SKIPPED_COUNTER": [2.05],
                   "BENCH_Wheel:OUT_OF_RANGE": [3.0, 3.01, 3.02]}, bad
