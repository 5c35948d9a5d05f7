"""``hil export``: a run's MCAP (the real RunLogWriter's) as BLF, ASC and CSV, read back."""

from __future__ import annotations

import math
from pathlib import Path

import can
import pytest
from gate_streams import ramp, simulate, write_run
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from hil.cli.main import EXIT_OK, EXIT_USAGE, main
from hil.export import read_csv
from hil.mcaplog.reader import read_run


@pytest.fixture(scope="module")
def mcap_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = simulate(duration_s=2.0, speed_kmh=ramp([(0.0, 20.0), (2.0, 27.0)]),
                   required=("cutoff_command",))
    path = tmp_path_factory.mktemp("export") / "run.mcap"
    write_run(path, run)
    return path


def _mcap_frames(path: Path) -> list[tuple[int, str, int, bytes]]:
    """(log time ns, direction, id, data) of every raw frame, straight from the mcap library."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(m.log_time, c.topic.rsplit("/", 1)[1], int(d.id), bytes(d.data[:d.dlc]))
                for _s, c, m, d in reader.iter_decoded_messages(topics=["/can/rx", "/can/tx"])]


@pytest.mark.parametrize(("fmt", "reader"), [("blf", can.BLFReader), ("asc", can.ASCReader)])
def test_every_frame_reads_back_with_its_id_data_direction_and_log_time(
        tmp_path: Path, mcap_file: Path, fmt: str, reader: type) -> None:
    out = tmp_path / f"run.{fmt}"
    assert main(["export", str(mcap_file), "--format", fmt, "--out", str(out)]) == EXIT_OK
    expected = _mcap_frames(mcap_file)
    got = list(reader(str(out)))
    assert len(got) == len(expected) > 300
    directions = {"rx": 0, "tx": 0}
    for msg, (log_ns, direction, arb_id, data) in zip(got, expected, strict=True):
        assert msg.arbitration_id == arb_id and bytes(msg.data) == data
        assert msg.is_rx == (direction == "rx")
        # BLF keeps nanoseconds; ASC writes microseconds
        assert msg.timestamp == pytest.approx(log_ns / 1e9, abs=1e-9 if fmt == "blf" else 1e-6)
        directions[direction] += 1
    assert directions["rx"] > 0 and directions["tx"] > 0


def test_the_mf4_is_a_bus_log_that_asammdf_decodes_with_the_attached_dbc(
        tmp_path: Path, mcap_file: Path) -> None:
    pytest.importorskip("asammdf")  # in the dev extra, so CI runs this
    from asammdf import MDF

    out = tmp_path / "run.mf4"
    assert main(["export", str(mcap_file), "--format", "mf4", "--out", str(out)]) == EXIT_OK
    expected = _mcap_frames(mcap_file)
    got = list(can.MF4Reader(str(out)))
    assert [(round(m.timestamp * 1e9), m.arbitration_id, bytes(m.data), m.is_rx)
            for m in got] == [(t, i, d, direction == "rx") for t, direction, i, d in expected]
    mdf = MDF(str(out))
    data, name, _md5 = mdf.extract_attachment(0)
    assert Path(name).name == "ebike.dbc" and data == read_run(mcap_file).attachments[
        "ebike.dbc"]
    dbc = tmp_path / "attached.dbc"
    dbc.write_bytes(data)
    decoded = mdf.extract_bus_logging({"CAN": [(str(dbc), 0)]})
    speed = decoded.get("WheelSpeed")
    sent = [f for f in read_run(mcap_file).frames if f.message == "BENCH_Wheel"]
    assert len(speed.samples) == len(sent)
    assert speed.samples.tolist() == pytest.approx([f.signals["WheelSpeed"] for f in sent],
                                                   abs=0.005)  # the DBC's 0.01 km/h step
    assert speed.timestamps.tolist() == pytest.approx(
        [max(f.sim_time_s, 0.0) for f in sent], abs=1e-9)
    mdf.close()


def test_the_decoded_mf4_has_a_channel_per_signal_equal_to_the_mcap(
        tmp_path: Path, mcap_file: Path) -> None:
    pytest.importorskip("asammdf")
    from asammdf import MDF

    out = tmp_path / "decoded.mf4"
    assert main(["export", str(mcap_file), "--format", "mf4", "--decoded", "--out",
                 str(out)]) == EXIT_OK
    assert sorted(p.name for p in tmp_path.iterdir()) == ["decoded.mf4"]  # no leftovers
    log = read_run(mcap_file)
    mdf = MDF(str(out), process_bus_logging=False)
    groups = {g.channel_group.acq_name: i for i, g in enumerate(mdf.groups)}
    assert {"/frames/tx/BENCH_Wheel", "/frames/rx/MCU_Command"} <= set(groups)
    for message, signal, unit in (("BENCH_Wheel", "WheelSpeed", "km/h"),
                                  ("MCU_Command", "IqRequest", "A")):
        frames = [f for f in log.frames if f.message == message and f.signals]
        got = mdf.get(f"{message}.{signal}")
        assert got.unit == unit
        assert got.samples.tolist() == [f.signals[signal] for f in frames]  # bit for bit
        assert got.timestamps.tolist() == pytest.approx(
            [max(f.sim_time_s, 0.0) for f in frames], abs=1e-9)
    assert len(list(can.MF4Reader(str(out)))) == len(_mcap_frames(mcap_file))  # frames kept
    mdf.close()
    assert main(["export", str(mcap_file), "--format", "blf", "--decoded", "--out",
                 str(tmp_path / "x.blf")]) == EXIT_USAGE


def test_the_csv_holds_every_decoded_signal_and_plant_state(tmp_path: Path,
                                                            mcap_file: Path) -> None:
    out = tmp_path / "run.csv"
    assert main(["export", str(mcap_file), "--format", "csv", "--out", str(out)]) == EXIT_OK
    rows = read_csv(out)
    run = read_run(mcap_file)
    wheel = [r for r in rows if r["topic"] == "/frames/tx/BENCH_Wheel"
             and r["name"] == "WheelSpeed"]
    sent = [f for f in run.frames if f.message == "BENCH_Wheel"]
    assert len(wheel) == len(sent)
    for row, rec in zip(wheel, sent, strict=True):
        assert float(row["value"]) == rec.signals["WheelSpeed"]
        assert float(row["time_s"]) == pytest.approx(max(rec.sim_time_s, 0.0), abs=1e-9)
    speeds = [r for r in rows if r["topic"] == "/plant/state" and r["name"] == "speed_kmh"]
    assert [float(r["value"]) for r in speeds] == [p.speed_kmh for p in run.periods]
    assert all(math.isfinite(float(r["time_s"])) for r in rows)


def test_bad_input_is_refused_and_leaves_no_partial_file(tmp_path: Path, mcap_file: Path,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    out = tmp_path / "out.blf"
    assert main(["export", str(tmp_path / "none.mcap"), "--format", "blf", "--out",
                 str(out)]) == EXIT_USAGE
    assert "no such file" in capsys.readouterr().err
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(mcap_file.read_bytes()[: mcap_file.stat().st_size // 2])
    assert main(["export", str(cut), "--format", "blf", "--out", str(out)]) == EXIT_USAGE
    assert "cannot be read" in capsys.readouterr().err
    assert list(tmp_path.glob("*out.blf*")) == []
    with pytest.raises(SystemExit) as usage:
        main(["export", str(mcap_file), "--format", "mdf", "--out", str(out)])
    assert usage.value.code == EXIT_USAGE
    assert main(["export", str(mcap_file), "--format", "csv", "--out",
                 str(mcap_file)]) == EXIT_USAGE
    assert "overwrite the MCAP" in capsys.readouterr().err
