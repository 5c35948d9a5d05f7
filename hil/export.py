"""A run's MCAP as the files automotive tools open: BLF, ASC, MF4 and CSV.

- **BLF** and **ASC**: every CAN frame of the run, both directions (``/can/rx`` is what
  the bench received from the controller, ``/can/tx`` what it sent), through
  python-can's own writers (:class:`can.BLFWriter`, :class:`can.ASCWriter`). A frame's
  timestamp is its MCAP log time: the run's sim time, 0 s when the scenario clock
  started (frames of the handshake before it are at 0 s), so the tools show the same
  timeline as Foxglove and ``hil check``.
- **MF4**: the same frames as an ASAM MDF 4 bus log (python-can's :class:`can.MF4Writer`,
  on ``asammdf``: ``pip install ebike-hil[mf4]``), with the run's DBC attached, so
  asammdf's bus-logging extraction (``MDF.extract_bus_logging``) decodes the signals.
  Channel times are the same log times (the file's start time is 1970-01-01 00:00 UTC,
  so that a reader adding it gets the sim time back). With ``decoded=True`` (``hil export
  --decoded``) the file also holds the bench's own decoding of every frame: one channel
  group per MCAP topic ``/frames/{rx,tx}/<Message>`` (its name and comment), one channel
  ``<Message>.<Signal>`` per signal with the DBC's unit, at the frames' log times, so an
  MDF tool shows the signals without decoding the bus log itself.
- **CSV**: the decoded signals of every frame and the plant state of every 10 ms period,
  in long form, one value per row: ``time_s,topic,name,value`` (``topic`` is the MCAP
  topic the value came from: ``/frames/tx/BENCH_Wheel``, ``/plant/state``). Long form
  keeps every signal and state of any DBC without a column plan; a spreadsheet or
  pandas pivots it (``df.pivot_table(index="time_s", columns=["topic", "name"])``).

The file is read message by message (``mcap``'s reader, the ROS 2 decoder for
``can_msgs/msg/Frame``), never whole, so an export of a long run needs no more memory
than a short one's.
"""

from __future__ import annotations

import csv
import math
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import can

from hil.errors import ConfigError, McapError
from hil.mcaplog import layout

FORMATS = ("blf", "asc", "mf4", "csv")


def export(mcap_path: Path | str, fmt: str, out_path: Path | str, *,
           decoded: bool = False) -> int:
    """Write ``mcap_path`` as ``fmt`` to ``out_path``; returns the number of items written.

    ``decoded`` (MF4 only): add the decoded signals as channels.
    """
    src, dst = Path(mcap_path), Path(out_path)
    if fmt not in FORMATS:
        raise ConfigError(f"--format {fmt}: not one of {', '.join(FORMATS)}")
    if decoded and fmt != "mf4":
        raise ConfigError(f"--decoded is for --format mf4 (the {fmt} format holds frames only"
                          + (", and the CSV holds the decoded signals already)"
                             if fmt == "csv" else ")"))
    if not src.is_file():
        raise ConfigError(f"{src}: no such file")
    if dst.resolve() == src.resolve():
        raise ConfigError(f"--out {dst}: would overwrite the MCAP itself")
    tmp = dst.with_name(f".{dst.name}.partial")
    try:
        n = _write_csv(src, tmp) if fmt == "csv" else _write_frames(src, fmt, tmp)
        if decoded:
            _append_decoded(src, tmp)
        tmp.replace(dst)  # all or nothing: no half-written export under the final name
    finally:
        tmp.unlink(missing_ok=True)
    return n


def can_messages(mcap_path: Path) -> Iterator[can.Message]:
    """The run's CAN frames in log-time order, as python-can messages."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    topics = list(layout.TOPIC_CAN.values())
    for _schema, channel, message, frame in _decoded(mcap_path, topics, DecoderFactory,
                                                     make_reader):
        yield can.Message(
            timestamp=message.log_time / 1e9, arbitration_id=int(frame.id),
            is_extended_id=bool(frame.is_extended), is_remote_frame=bool(frame.is_rtr),
            is_error_frame=bool(frame.is_error), dlc=int(frame.dlc),
            data=bytes(frame.data[:frame.dlc]), is_rx=channel.topic == layout.TOPIC_CAN["rx"],
            channel=0)  # python-can numbers BLF and ASC channels from 1: this is channel 1


def _decoded(path: Path, topics: list[str], decoder_factory: Any, make_reader: Any
             ) -> Iterator[Any]:
    with open(path, "rb") as f:
        try:
            reader = make_reader(f, decoder_factories=[decoder_factory()])
            yield from reader.iter_decoded_messages(topics=topics)
        except Exception as exc:  # the mcap library raises its own error types
            raise McapError(f"{path}: cannot be read as a run's MCAP ({exc}); "
                            f"`hil recover {path}` rewrites a truncated file") from exc


def _mf4_writer(src: Path, dst: Path) -> can.io.generic.MessageWriter:
    """python-can's MF4 writer with the run's DBC attached and its time origin at 0 s."""
    try:
        import asammdf  # noqa: F401  (python-can's MF4Writer needs it)
    except ImportError as exc:
        raise ConfigError("--format mf4 needs asammdf: pip install 'ebike-hil[mf4]'") from exc
    from datetime import UTC, datetime

    dbc_name, dbc_bytes = _dbc_attachment(src)
    with tempfile.TemporaryDirectory(prefix="hil-export-") as tmp:
        dbc_file = Path(tmp) / dbc_name  # attached under the run's own file name
        dbc_file.write_bytes(dbc_bytes)
        writer = can.MF4Writer(dst, database=dbc_file)
    # MF4Writer stamps channel times relative to "now"; the export's are the MCAP log
    # times, so the file starts at the Unix epoch (tests/test_export.py reads it back)
    writer._mdf.header.start_time = datetime.fromtimestamp(0, UTC)
    writer._start_time = 0.0
    writer.last_timestamp = 0.0
    return writer


def _dbc_attachment(src: Path) -> tuple[str, bytes]:
    """The DBC the run used (the MCAP's ``text/x-dbc`` attachment)."""
    from mcap.reader import make_reader

    with open(src, "rb") as f:
        try:
            for a in make_reader(f).iter_attachments():
                if a.media_type == "text/x-dbc":
                    return a.name, bytes(a.data)
        except Exception as exc:  # the mcap library raises its own error types
            raise McapError(f"{src}: cannot be read as a run's MCAP ({exc})") from exc
    raise McapError(f"{src}: holds no DBC attachment (text/x-dbc) to attach to the MF4")


def _write_frames(src: Path, fmt: str, dst: Path) -> int:
    writer: can.io.generic.MessageWriter
    if fmt == "mf4":
        writer = _mf4_writer(src, dst)
    else:
        writer = can.BLFWriter(dst) if fmt == "blf" else can.ASCWriter(dst)
    n = 0
    try:
        for msg in can_messages(src):
            writer.on_message_received(msg)
            n += 1
    finally:
        writer.stop()
    return n


def _append_decoded(src: Path, mf4: Path) -> None:
    """Add a channel group per decoded-frame topic to the MF4 bus log ``mf4`` (in place).

    The signals are collected per topic (float64 arrays: 8 bytes a value, about 17 MB for
    the 1800 s soak's frames) and appended with asammdf.
    """
    import cantools
    from asammdf import MDF

    dbc_name, dbc_bytes = _dbc_attachment(src)
    units: dict[tuple[str, str], str] = {}
    try:
        db = cantools.database.load_string(dbc_bytes.decode(), database_format="dbc")
        for m in db.messages:  # type: ignore[union-attr]
            for sig in m.signals:
                units[(m.name, sig.name)] = sig.unit or ""
    except Exception as exc:  # cantools raises many types on a broken file
        raise McapError(f"{src}: its DBC attachment {dbc_name} does not load: {exc}") from exc
    times: dict[str, list[float]] = {}
    values: dict[str, dict[str, list[float]]] = {}
    for topic, log_time_ns, record in _json_messages(src):
        signals = record.get("signals") if topic.startswith("/frames/") else None
        if not signals:
            continue
        t = times.setdefault(topic, [])
        columns = values.setdefault(topic, {})
        for name, value in signals.items():
            column = columns.setdefault(name, [math.nan] * len(t))
            column.append(float(value))
        t.append(log_time_ns / 1e9)
        for column in columns.values():  # a signal missing from this frame: NaN
            if len(column) < len(t):
                column.append(math.nan)
    # the frames as they are: asammdf would otherwise decode the bus log on opening
    mdf = MDF(str(mf4), process_bus_logging=False)  # type: ignore[call-arg]
    out = mf4.with_name(f"{mf4.stem}.decoded.mf4")  # asammdf's save wants the .mf4 suffix
    try:
        _add_groups(mdf, times, values, units)
        saved = Path(mdf.save(str(out), overwrite=True))
        mdf.close()
        saved.replace(mf4)
    finally:
        out.unlink(missing_ok=True)


def _add_groups(mdf: Any, times: dict[str, list[float]],
                values: dict[str, dict[str, list[float]]],
                units: dict[tuple[str, str], str]) -> None:
    import numpy as np
    from asammdf import Signal

    for topic, t in times.items():
        message = topic.rsplit("/", 1)[1]
        stamps = np.asarray(t, dtype=np.float64)
        mdf.append([Signal(np.asarray(v, dtype=np.float64), stamps, name=f"{message}.{name}",
                           unit=units.get((message, name), ""))
                    for name, v in values[topic].items()],
                   acq_name=topic, comment=topic)


def _json_messages(src: Path) -> Iterator[tuple[str, int, Any]]:
    from mcap.reader import make_reader

    with open(src, "rb") as f:
        try:
            reader = make_reader(f)
            for _schema, channel, message in reader.iter_messages(log_time_order=True):
                topic = channel.topic
                if topic.startswith("/frames/") or topic == layout.TOPIC_PLANT_STATE:
                    yield topic, message.log_time, layout.loads(message.data)
        except Exception as exc:  # the mcap library raises its own error types
            raise McapError(f"{src}: cannot be read as a run's MCAP ({exc})") from exc


def _csv_rows(topic: str, record: Any) -> Iterator[tuple[str, float]]:
    if topic == layout.TOPIC_PLANT_STATE:
        for name, value in record.items():
            if isinstance(value, int | float) and not isinstance(value, bool):
                yield name, float(value)
            elif name == "energy_j" and isinstance(value, dict):
                for term, joules in value.items():
                    yield f"energy_j.{term}", float(joules)
    else:
        for name, value in (record.get("signals") or {}).items():
            if isinstance(value, int | float) and not isinstance(value, bool):
                yield name, float(value)


def _write_csv(src: Path, dst: Path) -> int:
    n = 0
    with open(dst, "w", newline="") as out:
        w = csv.writer(out)
        w.writerow(["time_s", "topic", "name", "value"])
        for topic, log_time_ns, record in _json_messages(src):
            t = f"{log_time_ns / 1e9:.9f}"
            for name, value in _csv_rows(topic, record):
                w.writerow([t, topic, name, _number(value)])
                n += 1
    return n


def _number(value: float) -> str:
    return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value) else
                                                    ("inf" if value > 0 else "-inf"))


def read_csv(path: Path | str) -> list[dict[str, str]]:
    """The rows of an exported CSV (for tests and quick looks)."""
    f: IO[str]
    with open(path, newline="") as f:
        return list(csv.DictReader(f))
