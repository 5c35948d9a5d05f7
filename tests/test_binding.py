"""The ICD binding: which signal carries which plant quantity, checked against its DBC."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hil.binding import SENSOR_QUANTITIES, BindingError, default_binding_path, load
from hil.cli.main import EXIT_OK, EXIT_USAGE, main
from hil.codec import Codec, default_dbc_path
from hil.txschedule import SignalMapper
from hil.units import ZERO_C_K, conversion


def _copy(tmp_path: Path, binding_text: str | None = None, dbc_text: str | None = None) -> Path:
    """The default binding and DBC copied into ``tmp_path``, optionally rewritten."""
    dbc = tmp_path / "ebike.dbc"
    dbc.write_text(dbc_text if dbc_text is not None else default_dbc_path().read_text())
    binding = tmp_path / "ebike.binding.toml"
    binding.write_text(binding_text if binding_text is not None
                       else default_binding_path().read_text())
    return binding


def _edited(tmp_path: Path, old: str, new: str) -> Path:
    text = default_binding_path().read_text()
    assert old in text
    return _copy(tmp_path, text.replace(old, new))


def test_the_default_binding_binds_every_sensor_quantity_of_the_icd() -> None:
    b = load()
    assert b.bench_node == "BENCH" and b.controller_node == "MCU"
    assert b.unbound() == []
    assert {s.quantity for s in b.sensors} == set(SENSOR_QUANTITIES)
    case = next(s for s in b.sensors if s.quantity == "case_temp")
    assert (case.message, case.signal, case.unit) == ("BENCH_Motor", "MotorCaseTemp", "degC")
    assert (case.scale, case.offset) == (1.0, -ZERO_C_K)


@pytest.mark.parametrize(("old", "new", "key", "fragment"), [
    ('"BENCH_Wheel.WheelSpeed"', '"BENCH_Wheels.WheelSpeed"', "sensors.wheel_speed.signal",
     "message 'BENCH_Wheels' is not in the DBC"),
    ('"BENCH_Pedal.Cadence"', '"BENCH_Pedal.Cadense"', "sensors.cadence.signal",
     "BENCH_Pedal has no signal 'Cadense'"),
    ('unit = "rpm" }\nmotor', 'unit = "furlong" }\nmotor', "sensors.cadence.unit",
     "unknown unit 'furlong'"),
    ('"BENCH_Battery.PackVoltage", unit = "V"', '"BENCH_Battery.PackVoltage", unit = "A"',
     "sensors.pack_voltage.unit", "pack_voltage is a voltage; 'A' is a current"),
    ('"BENCH_Wheel.WheelSpeed", unit = "km/h"', '"BENCH_Wheel.WheelSpeed", unit = "mph"',
     "sensors.wheel_speed.unit", "carries 'km/h' in the DBC, not 'mph'"),
    ('"BENCH_Pedal.Cadence"', '"MCU_Command.IqRequest"', "sensors.cadence.signal",
     "MCU_Command is sent by MCU, not by BENCH"),
    ("wheel_speed = {", "wheel_speeed = {", "sensors.wheel_speeed",
     "not a quantity the bench sends"),
    ('bench_node = "BENCH"', 'bench_node = "RIG"', "binding.bench_node",
     "node 'RIG' is not in ebike.dbc"),
    ("version = 1", "version = 7", "binding.version", "this bench reads version 1"),
    ('dbc = "ebike.dbc"', 'dbc = "other.dbc"', "binding.dbc", "other.dbc"),
    # the controller's side and the clock
    ('"MCU_Command.AssistState"', '"MCU_Cmd.AssistState"', "command.assist_state.signal",
     "message 'MCU_Cmd' is not in the DBC"),
    ('"MCU_Status.FaultCode"', '"MCU_Status.ErrorCode"', "status.fault_code.signal",
     "MCU_Status has no signal 'ErrorCode'"),
    ('"MCU_Command.IqRequest", unit = "A"', '"MCU_Command.IqRequest", unit = "amps"',
     "command.current_request.unit", "unknown unit 'amps'"),
    ('"MCU_Command.IqRequest", unit = "A"', '"MCU_Command.IqRequest", unit = "mA"',
     "command.current_request.unit", "carries 'A' in the DBC, not 'mA'"),
    ('"MCU_Command.IqRequest", unit = "A"', '"MCU_Command.IqRequest", unit = "Nm"',
     "command.current_request.unit", "current_request is a current; 'Nm' is a torque"),
    ('current_request = { signal = "MCU_Command.IqRequest", unit = "A" }',
     'torque_request = { signal = "MCU_Command.AssistTorqueRequest", unit = "Nm" }',
     "command.torque_request.nm_per_a", "must be a number > 0"),
    ('current_request = { signal = "MCU_Command.IqRequest", unit = "A" }', '',
     "command", "needs exactly one of current_request (A) and torque_request"),
    ('assist_state = "MCU_Command.AssistState"',
     'assist_state = { signal = "MCU_Command.AssistState", values = { CUTOFF = "CUT" } }',
     "command.assist_state.values.CUTOFF", "AssistState has no value named 'CUT'"),
    ('assist_state = "MCU_Command.AssistState"',
     'assist_state = { signal = "MCU_Command.AssistState", values = { TURBO = "X" } }',
     "command.assist_state.values.TURBO", "not a state the bench knows"),
    ('assist_state = "MCU_Command.AssistState"', 'assist_state = "MCU_Command.IqRequest"',
     "command.assist_state.signal", "IqRequest has no value table in the DBC"),
    ('clock_echo = "MCU_Command.ClockCounterEcho"', 'clock_echo = "MCU_Status.FaultCode"',
     "command", "they must share one"),
    ('run_state = "BENCH_Clock.RunState"', 'run_state = "MCU_Status.FaultCode"',
     "clock.run_state.signal", "MCU_Status is sent by MCU, not by BENCH"),
    ('sim_time = { signal = "BENCH_Clock.SimTime", unit = "ms" }', '',
     "clock.sim_time", "missing; the bench needs it"),
    ('[clock]\nrun_state', '[clock]\nspeed = "BENCH_Clock.SimTime"\nrun_state', "clock.speed",
     "not a [clock] quantity"),
    # the HMI (ICD 1.1)
    ('assist_level = "BENCH_HMI.AssistLevel"', 'assist_level = "BENCH_HMI.WalkAssist"',
     "hmi.assist_level.signal", "WalkAssist has no value table in the DBC"),
    ('walk_assist = "BENCH_HMI.WalkAssist"', 'walk_assist = "BENCH_Wheel.WheelPulseCount"',
     "hmi", "they must share one"),
    ('system_enable = "BENCH_HMI.SystemEnable"\n', '', "hmi.system_enable",
     "missing; the bench needs it"),
    ('brake_lever = "BENCH_HMI.BrakeLever"', 'horn = "BENCH_HMI.BrakeLever"', "hmi.horn",
     "not a [hmi] quantity"),
    ('profile = "BENCH_HMI.Profile"', 'profile = { signal = "BENCH_HMI.Profile", '
     'values = { JP = "JAPAN" } }', "hmi.profile.values.JP", "Profile has no value named"),
    ('"MCU_Status.FaultCode"', '{ signal = "MCU_Status.FaultCode", values = '
     '{ HMI_TIMEOUT = "HMI_LOST" } }', "status.fault_code.values.HMI_TIMEOUT",
     "FaultCode has no value named 'HMI_LOST'"),
    # E2E
    ('# E2E: every message', '[e2e.MCU_Command]\nprofile = "autosar_p5"\n# E2E: every message',
     "e2e.MCU_Command.profile",
     "'autosar_p5' is not one of autosar_p1, autosar_p2, crc8_sae_j1850, none"),
    ('# E2E: every message', '[e2e.MCU_Cmd]\nprofile = "none"\n# E2E: every message',
     "e2e.MCU_Cmd", "message 'MCU_Cmd' is not in the DBC"),
    ('# E2E: every message', '[e2e.MCU_Command]\nprofile = "crc8_sae_j1850"\n'
     'crc = "MCU_Command_CRC"\nbytes = [0, 1, 2]\n# E2E: every message',
     "e2e.MCU_Command", "byte 0 is not a byte of MCU_Command other than its CRC byte 0"),
    ('# E2E: every message', '[e2e.MCU_Command]\nprofile = "crc8_sae_j1850"\n'
     'crc = "AssistState"\nbytes = [1, 2]\n# E2E: every message',
     "e2e.MCU_Command", "must be one whole unsigned byte"),
    ('# E2E: every message', '[e2e.MCU_Command]\nprofile = "autosar_p2"\n'
     'crc = "IqRequest"\n# E2E: every message',
     "e2e.MCU_Command", "E2E signal IqRequest must be 0|8@1+"),
    ('# E2E: every message', '[e2e.BENCH_Clock]\nprofile = "none"\n# E2E: every message',
     "clock", "BENCH_Clock has no alive counter"),
])
def test_a_wrong_binding_names_the_key_and_what_it_could_not_find(
        tmp_path: Path, old: str, new: str, key: str, fragment: str,
        capsys: pytest.CaptureFixture[str]) -> None:
    path = _edited(tmp_path, old, new)
    with pytest.raises(BindingError, match=re.escape(key)) as caught:
        load(path)
    assert caught.value.key == key
    assert fragment in str(caught.value)
    assert main(["dbc", "--binding", str(path), "--no-signals"]) == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0] and fragment in err[0]


def test_a_file_that_is_not_a_binding_is_refused(tmp_path: Path) -> None:
    with pytest.raises(BindingError, match="not valid TOML"):
        load(_copy(tmp_path, "this is [not toml"))
    with pytest.raises(BindingError, match="unknown table"):
        load(_copy(tmp_path, default_binding_path().read_text() + "\n[extras]\nx = 1\n"))
    with pytest.raises(BindingError, match="cannot be read"):
        load(tmp_path / "missing.toml")


def test_the_bench_converts_to_the_unit_the_binding_names(tmp_path: Path) -> None:
    """A DBC whose wheel speed is in m/s and case temperature in K: the bench converts."""
    dbc = default_dbc_path().read_text()
    dbc = dbc.replace('WheelSpeed : 16|16@1+ (0.01,0) [0|655.34] "km/h"',
                      'WheelSpeed : 16|16@1+ (0.01,0) [0|655.34] "m/s"')
    dbc = dbc.replace('MotorCaseTemp : 48|16@1+ (0.1,-40) [-40|250] "degC"',
                      'MotorCaseTemp : 48|16@1+ (0.1,0) [0|600] "K"')
    text = (default_binding_path().read_text()
            .replace('"BENCH_Wheel.WheelSpeed", unit = "km/h"',
                     '"BENCH_Wheel.WheelSpeed", unit = "m/s"')
            .replace('"BENCH_Motor.MotorCaseTemp", unit = "degC"',
                     '"BENCH_Motor.MotorCaseTemp", unit = "K"'))
    binding = load(_copy(tmp_path, text, dbc))
    codec = Codec.load(binding.dbc_path)
    columns = ["wheel_speed_kmh", "wheel_pulse_count", "pedal_torque_nm", "cadence_rpm",
               "motor_speed_rpm", "iq_a", "case_temp_k", "pack_voltage_v", "pack_current_a",
               "soc_pct", "pack_temp_k"]
    index = {c: i for i, c in enumerate(columns)}
    row = np.zeros(len(columns))
    row[index["wheel_speed_kmh"]] = 27.0
    row[index["wheel_pulse_count"]] = 70000.0
    row[index["case_temp_k"]] = 330.5
    mapped = SignalMapper(codec, index, binding)
    wheel = mapped.signals("BENCH_Wheel", row)
    assert wheel["WheelSpeed"] == pytest.approx(7.5, rel=1e-12)  # 27 km/h in m/s
    assert wheel["WheelPulseCount"] == 70000 % 65536
    assert mapped.signals("BENCH_Motor", row)["MotorCaseTemp"] == 330.5
    default = SignalMapper(Codec.load(), index)
    assert default.signals("BENCH_Motor", row)["MotorCaseTemp"] == 330.5 - ZERO_C_K
    assert conversion("rpm", "rad/s")[0] == pytest.approx(2 * np.pi / 60)


def test_hil_dbc_binding_shows_the_sensor_table() -> None:
    exe = shutil.which("hil") or f"{sys.executable} -m hil.cli.main"
    out = subprocess.run([*exe.split(), "dbc", "--binding", str(default_binding_path()),
                          "--no-signals"], capture_output=True, text=True, timeout=60)
    assert out.returncode == EXIT_OK, out.stderr
    assert "Binding " in out.stdout
    assert "BENCH_Motor.MotorCaseTemp" in out.stdout and "value - 273.15" in out.stdout


def test_a_scenario_drop_out_must_name_a_bound_sensor_message(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """sensor_dropout names BENCH_Wheel: with the customer ICD's binding that is no sensor."""
    binding = Path(__file__).resolve().parent.parent / "examples" / "customer_dbc" / \
        "drive.binding.toml"
    out = tmp_path / "run"
    assert main(["run", "--scenario", "sensor_dropout", "--binding", str(binding),
                 "--controller", "hil-controller", "--out", str(out)]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "dropout[0].message" in err and "HIL_Speed, HIL_Crank" in err and "BENCH_Wheel" in err
    assert not out.exists()


def test_the_hmi_is_bound_and_a_dbc_with_an_hmi_message_needs_it(tmp_path: Path) -> None:
    b = load()
    assert b.hmi_message == "BENCH_HMI" and b.icd.hmi is not None
    assert (b.icd.hmi.frame_id, b.icd.hmi.cycle_ms) == (0x204, 20)
    assert b.hmi is not None and b.hmi["profile"].values == {"EU": 0, "US1": 1, "US3": 2,
                                                             "JP": 3}
    assert b.status["fault_code"].values is not None
    assert b.status["fault_code"].values["SIGNAL_INVALID"] == 9  # ICD 1.1's codes bound
    text = default_binding_path().read_text()
    start, end = text.index("[hmi]"), text.index("# E2E: every message")
    with pytest.raises(BindingError, match="BENCH_HMI carry no bound sensor"):
        load(_copy(tmp_path, text[:start] + text[end:]))


def test_a_1_0_fault_code_table_still_binds(tmp_path: Path) -> None:
    """A controller DBC of ICD 1.0 (six fault codes) binds; the 1.1 codes are left out."""
    dbc = default_dbc_path().read_text()
    old = ('VAL_ 273 FaultCode 9 "SIGNAL_INVALID" 8 "TORQUE_PLAUSIBILITY" 7 '
           '"SPEED_PLAUSIBILITY" 6 "HMI_TIMEOUT" 5 "INTERNAL"')
    assert old in dbc
    b = load(_copy(tmp_path, None, dbc.replace(old, 'VAL_ 273 FaultCode 5 "INTERNAL"')))
    assert b.status["fault_code"].values == {
        "NONE": 0, "SENSOR_TIMEOUT": 1, "E2E_ERROR": 2, "OVERTEMP": 3, "UNDERVOLTAGE": 4,
        "INTERNAL": 5}
