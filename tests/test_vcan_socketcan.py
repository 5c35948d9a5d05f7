"""SocketCAN on vcan0 with tools we did not write: python-can, can-utils, cantools.

Marked ``vcan``: they run where vcan0 exists, which scripts/test arranges through
scripts/with-vcan (vcan0 in a user-mode Linux kernel when this kernel has no CAN).
Frames are encoded and decoded with the project codec (``hil.codec``) and the DBC.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from hil.codec import Codec, FrameError, default_dbc_path
from hil.transport import BENCH_RCVBUF_BYTES, SocketDropCounter, enlarge_receive_buffer

pytestmark = pytest.mark.vcan

CHANNEL = "vcan0"
RX_TIMEOUT_S = 5.0
PROBE_ID = 0x7FF  # not in the DBC: used to see that candump is listening
END_ID = 0x7FE  # not in the DBC: marks the end of a capture


def needs(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        pytest.skip(f"needs {tool} from Debian's can-utils (scripts/bootstrap installs it as root)")
    return path


@pytest.fixture
def codec() -> Codec:
    return Codec.load()


@pytest.fixture
def bus() -> Iterator[can.BusABC]:
    with can.Bus(interface="socketcan", channel=CHANNEL, receive_own_messages=False) as b:
        yield b


def sample_signals(codec: Codec, name: str) -> dict[str, float]:
    """Valid, non-trivial physical values for every payload signal of ``name``.

    30 % of the way through each signal's DBC range, snapped to its scale; enums take
    the largest value of their value table.
    """
    message = codec.db.get_message_by_name(name)
    values: dict[str, float] = {}
    for sig in message.signals:
        if sig.name in (f"{name}_CRC", f"{name}_Counter"):
            continue
        if sig.choices:
            values[sig.name] = float(max(int(k) for k in sig.choices))
            continue
        lo = sig.minimum if sig.minimum is not None else 0.0
        hi = sig.maximum if sig.maximum is not None else lo
        raw = round((lo + 0.3 * (hi - lo) - sig.offset) / sig.scale)
        values[sig.name] = sig.offset + raw * sig.scale
    return values


def recv_id(bus: can.BusABC, arbitration_id: int, timeout_s: float = RX_TIMEOUT_S) -> can.Message:
    """The next frame with ``arbitration_id`` (others are skipped), or fail after the timeout."""
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(timeout=left)
        if msg is not None and msg.arbitration_id == arbitration_id:
            return msg
    raise AssertionError(f"no frame 0x{arbitration_id:X} on {CHANNEL} within {timeout_s} s")


def assert_signals_close(decoded: dict[str, float], sent: dict[str, float], codec: Codec,
                         name: str) -> None:
    message = codec.db.get_message_by_name(name)
    for sig_name, value in sent.items():
        # the codec rounds to the signal's scale: half a step is the tolerance
        tol = 0.5 * abs(message.get_signal_by_name(sig_name).scale) + 1e-9
        assert math.isclose(decoded[sig_name], value, abs_tol=tol), (name, sig_name)


def test_python_can_socketcan_round_trip_of_every_dbc_message(codec: Codec) -> None:
    with can.Bus(interface="socketcan", channel=CHANNEL) as tx, \
            can.Bus(interface="socketcan", channel=CHANNEL) as rx:
        rx_codec = Codec.load()
        for name in codec.message_names:
            sent = sample_signals(codec, name)
            tx.send(codec.encode(name, sent))
            got = recv_id(rx, codec.frame_id(name))
            assert got.channel == CHANNEL
            assert got.dlc == 8 and not got.is_extended_id
            decoded = rx_codec.decode(got)
            assert decoded.ok, (name, decoded.errors)
            assert decoded.message == name
            assert decoded.signals is not None
            assert_signals_close(decoded.signals, sent, codec, name)


def test_cansend_frames_are_received_and_classified(codec: Codec, bus: can.BusABC) -> None:
    cansend = needs("cansend")
    good = codec.encode("BENCH_Wheel", {"WheelSpeed": 21.37, "WheelPulseCount": 1234})
    bad_crc = codec.encode("BENCH_Wheel", {"WheelSpeed": 21.37, "WheelPulseCount": 1235},
                           crc_override=good.data[0] ^ 0x5A)
    cases: list[tuple[str, int, tuple[FrameError, ...]]] = [
        (f"{good.arbitration_id:03X}#{bytes(good.data).hex().upper()}", 0x200, ()),
        (f"{bad_crc.arbitration_id:03X}#{bytes(bad_crc.data).hex().upper()}", 0x200,
         (FrameError.BAD_CRC,)),
        ("201#0102", 0x201, (FrameError.WRONG_DLC,)),  # BENCH_Pedal with 2 bytes, not 8
        ("123#0011223344556677", 0x123, (FrameError.UNKNOWN_ID,)),
        ("12345678#DEADBEEF", 0x12345678, (FrameError.EXTENDED_ID,)),
        ("110#R", 0x110, (FrameError.REMOTE_FRAME,)),
    ]
    rx_codec = Codec.load()
    received = []
    for frame, arbitration_id, errors in cases:
        subprocess.run([cansend, CHANNEL, frame], check=True, stdin=subprocess.DEVNULL,
                       timeout=30)
        got = recv_id(bus, arbitration_id)
        decoded = rx_codec.decode(got)
        assert decoded.errors == errors, frame
        received.append(decoded)
    # the good frame, sent by cansend, decodes to what the codec encoded
    assert received[0].message == "BENCH_Wheel" and received[0].signals is not None
    assert math.isclose(received[0].signals["WheelSpeed"], 21.37, abs_tol=0.005)
    assert received[0].signals["WheelPulseCount"] == pytest.approx(1234, abs=0.5)


def test_candump_log_of_python_can_frames_decodes_with_cantools(codec: Codec,
                                                                tmp_path: Path) -> None:
    candump = needs("candump")
    log_path = tmp_path / "capture.log"
    with log_path.open("w") as log_file:
        dump = subprocess.Popen([candump, "-L", CHANNEL], stdout=log_file,
                                stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
    sent: list[tuple[str, dict[str, float]]] = []
    try:
        with can.Bus(interface="socketcan", channel=CHANNEL) as tx:
            # candump prints no "ready": send probes until one shows up in its log
            deadline = time.monotonic() + 30.0
            while f"{PROBE_ID:03X}#" not in log_path.read_text():
                assert dump.poll() is None, dump.stderr.read() if dump.stderr else ""
                assert time.monotonic() < deadline, "candump never logged a probe frame"
                tx.send(can.Message(arbitration_id=PROBE_ID, is_extended_id=False, data=b"\0"))
                time.sleep(0.05)
            for _ in range(3):  # three rounds: counters 0, 1, 2 of every message
                for name in codec.message_names:
                    signals = sample_signals(codec, name)
                    tx.send(codec.encode(name, signals))
                    sent.append((name, signals))
            tx.send(can.Message(arbitration_id=END_ID, is_extended_id=False, data=b"\0"))
            deadline = time.monotonic() + 30.0
            while f"{END_ID:03X}#" not in log_path.read_text():
                assert time.monotonic() < deadline, "candump never logged the end frame"
                time.sleep(0.05)
    finally:
        dump.terminate()
        dump.wait(timeout=10)
        if dump.stderr:
            dump.stderr.close()

    lines = log_path.read_text().splitlines()
    ours = [ln for ln in lines if not re.search(rf" {CHANNEL} 7F[EF]#", ln)]
    # candump -L: "(seconds.micro) vcan0 ID#HEX"
    assert all(re.fullmatch(rf"\(\d+\.\d{{6}}\) {CHANNEL} [0-9A-F]{{3}}#[0-9A-F]{{16}}", ln)
               for ln in ours), ours[:5]
    assert [int(ln.split()[2].split("#")[0], 16) for ln in ours] == \
        [codec.frame_id(name) for name, _ in sent]

    # The log, as candump wrote it, through cantools' own command line (a tool we did not write)
    with log_path.open() as log_in:
        res = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line",
                              "--no-decode-choices", str(default_dbc_path())],
                             stdin=log_in, capture_output=True, text=True, timeout=120,
                             check=False)
    assert res.returncode == 0, res.stderr
    decoded_lines = [ln for ln in res.stdout.splitlines() if " :: " in ln]
    ours_decoded = [ln for ln in decoded_lines if not re.search(rf" {CHANNEL} 7F[EF]#", ln)]
    assert len(ours_decoded) == len(sent)
    for line, (name, signals) in zip(ours_decoded, sent, strict=True):
        body = line.split(" :: ", 1)[1]
        assert body.startswith(f"{name}("), line
        fields = dict(re.findall(r"(\w+): (-?[0-9.e+-]+)", body))
        assert_signals_close({k: float(v) for k, v in fields.items() if k in signals},
                             signals, codec, name)
        assert set(signals) <= set(fields), (name, body)


def _flood(tx: can.BusABC, n: int) -> None:
    for i in range(n):
        tx.send(can.Message(arbitration_id=0x100, data=i.to_bytes(8, "little"),
                            is_extended_id=False))


def _read_all(rx: can.BusABC) -> list[int]:
    time.sleep(0.2)  # the loopback delivers in softirq context: let it finish
    got = []
    while (msg := rx.recv(0.0)) is not None:
        got.append(int.from_bytes(msg.data, "little"))
    return got


def test_the_bench_socket_counts_its_drops_and_its_larger_buffer_holds_a_backlog() -> None:
    """A CAN socket with the default receive buffer holds a few hundred frames (278 on
    vcan in user-mode Linux 6.1); the kernel drops the rest and counts them at that
    socket, which ``SocketDropCounter`` reads exactly. With the bench's buffer
    (``enlarge_receive_buffer``, forced as root) a backlog of 5000 frames is kept whole.
    """
    with can.Bus(interface="socketcan", channel=CHANNEL) as rx, \
            can.Bus(interface="socketcan", channel=CHANNEL) as tx:
        counter = SocketDropCounter(rx.fileno())
        assert counter.read().own == 0
        _flood(tx, 2000)
        got = _read_all(rx)
        assert 0 < len(got) < 2000
        assert got == list(range(len(got)))  # the oldest kept, the newest dropped
        assert counter.read() == (2000 - len(got), 0)

        granted = enlarge_receive_buffer(rx)
        assert granted is not None and granted >= BENCH_RCVBUF_BYTES
        before = counter.read().own
        _flood(tx, 5000)
        assert _read_all(rx) == list(range(5000))
        assert counter.read().own == before
        counter.close()
