"""The live view: a Foxglove WebSocket server mirroring the run's MCAP, and its replay.

The end-to-end tests run sealed LOCKSTEP ``reference_cycle`` with ``--live 0``
and a real WebSocket client (:mod:`hil.live.client`, speaking the Foxglove
protocol through ``websockets``): what it receives equals what the same run's
MCAP holds at the same log times; a viewer that stops reading changes nothing
in the run's summary (LOCKSTEP is deterministic: compared with a run without
``--live``).
"""

from __future__ import annotations

import json
import re
import struct
import subprocess
import sys
import threading
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from hil.errors import LiveError
from hil.live.address import LiveAddress, parse_address
from hil.live.client import MAX_RESUBSCRIBES, LiveMessage, Session, _read, collect
from hil.live.server import LiveServer
from hil.summary_diff import differences

REPO = Path(__file__).resolve().parent.parent
GROUP = "239.74.163.16"
# a raw frame topic, a decoded frame topic, the plant state, the limit lines
TOPICS = {"/can/tx", "/frames/rx/MCU_Command", "/plant/state", "/bench/limits"}


# --- the address and the server ---------------------------------------------------------

@pytest.mark.parametrize(("text", "expected"), [
    ("8765", LiveAddress("127.0.0.1", 8765)),
    ("0", LiveAddress("127.0.0.1", 0)),
    ("0.0.0.0:9000", LiveAddress("0.0.0.0", 9000)),
    ("localhost:8765", LiveAddress("localhost", 8765)),
    ("[::1]:8765", LiveAddress("::1", 8765)),
])
def test_live_addresses(text: str, expected: LiveAddress) -> None:
    assert parse_address(text) == expected


@pytest.mark.parametrize(("text", "says"), [
    ("abc", "must be a number"), ("70000", "not in 0..65535"), (":8765", "empty host"),
    ("example.com:8765", "not an IP address"), ("[::1]8765", "[ADDR]:PORT"),
])
def test_bad_live_addresses_say_what_is_wrong(text: str, says: str) -> None:
    with pytest.raises(LiveError, match=re.escape(says)):
        parse_address(text)


def test_a_port_in_use_is_a_clear_error() -> None:
    first = LiveServer(LiveAddress("127.0.0.1", 0), name="first")
    try:
        with pytest.raises(LiveError, match="Address already in use"):
            LiveServer(LiveAddress("127.0.0.1", first.port), name="second")
    finally:
        first.close()


def test_the_server_publishes_what_it_is_given_with_its_log_time() -> None:
    server = LiveServer(LiveAddress("127.0.0.1", 0), name="t")
    server.add_channel(7, "/plant/state", "json", schema_name="hil.PlantState",
                       schema_encoding="jsonschema", schema_data=b'{"type":"object"}')
    got: list[Session] = []

    def client() -> None:
        got.append(collect(server.url, {"/plant/state"}, connect_timeout_s=10,
                           idle_timeout_s=10))

    thread = threading.Thread(target=client)
    thread.start()
    try:
        deadline = time.monotonic() + 10
        while server.messages_published < 200 and time.monotonic() < deadline:
            server.publish(7, 1_000_000 * server.messages_published,
                           json.dumps({"n": server.messages_published}).encode())
            server.broadcast_time(1_000_000 * server.messages_published)
            time.sleep(0.01)
    finally:
        server.close()
        thread.join(20)
    session = got[0]
    assert session.channels and next(iter(session.channels.values()))["topic"] == "/plant/state"
    assert len(session.messages) > 100  # the first few go out before the subscription
    for m in session.messages:
        assert json.loads(m.data)["n"] * 1_000_000 == m.log_time_ns
    assert session.times_ns == sorted(session.times_ns) and session.times_ns


class _EndOfScriptError(Exception):
    """The scripted server has said everything."""


class _ScriptedServer:
    """A websocket stand-in: replies from a script, records what the client sends."""

    def __init__(self, script: list[str | bytes]) -> None:
        self.script = list(script)
        self.sent: list[dict[str, Any]] = []

    def recv(self, timeout: float | None = None) -> str | bytes:
        if not self.script:
            raise _EndOfScriptError
        return self.script.pop(0)

    def send(self, text: str) -> None:
        self.sent.append(json.loads(text))


def test_a_subscription_refused_as_unknown_is_sent_again() -> None:
    """foxglove-sdk can refuse a subscription to a channel it has just advertised (see
    hil.live.client); the client subscribes again and gets the channel's messages."""
    advertise = json.dumps({"op": "advertise", "channels": [
        {"id": 1, "topic": "/can/tx"}, {"id": 2, "topic": "/plant/state"}]})
    refused = json.dumps({"op": "status", "level": 2, "message": "Unknown channel ID: 1"})
    data = struct.pack("<BIQ", 1, 1, 5_000_000) + b"frame"  # subscription 1: /can/tx
    ws = _ScriptedServer([advertise, refused, data])
    session = Session()
    with pytest.raises(_EndOfScriptError):
        _read(ws, "ws://test", lambda t: True, session, 1.0, None)
    assert ws.sent == [
        {"op": "subscribe",
         "subscriptions": [{"id": 1, "channelId": 1}, {"id": 2, "channelId": 2}]},
        {"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 1}]}]
    assert session.messages == [LiveMessage("/can/tx", 5_000_000, b"frame")]
    assert session.notices == [json.loads(refused)]
    # not for ever: MAX_RESUBSCRIBES times at most
    ws = _ScriptedServer([advertise] + [refused] * (MAX_RESUBSCRIBES + 3))
    with pytest.raises(_EndOfScriptError):
        _read(ws, "ws://test", lambda t: True, Session(), 1.0, None)
    assert len(ws.sent) == 1 + MAX_RESUBSCRIBES


# --- a live run against its own MCAP -------------------------------------------------------

def _mcap_messages(path: Path, topics: set[str]) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
    with path.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(topics=sorted(topics)):
            out[channel.topic].append((message.log_time, message.data))
    return out


def _run(out: Path, live: bool, viewer: str | None = None
         ) -> tuple[subprocess.CompletedProcess[str] | subprocess.Popen[str], dict[str, Any],
                    Session | None]:
    """A sealed LOCKSTEP reference_cycle; with ``viewer`` ("reading" or "stuck") a client."""
    cmd = [sys.executable, "-m", "hil.cli.main", "run", "--scenario", "reference_cycle",
           "--controller", "hil-controller", "--interface", "udp_multicast", "--channel",
           GROUP, "--time-mode", "lockstep", "--out", str(out), "--quiet", "--no-report"]
    if not live:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600,
                              stdin=subprocess.DEVNULL)
        return proc, json.loads((out / "summary.json").read_text()), None
    popen = subprocess.Popen([*cmd, "--live", "0"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    assert popen.stderr is not None
    seen: list[str] = []
    url = None
    for line in popen.stderr:
        seen.append(line)
        match = re.match(r"live: (ws://\S+) ", line)
        if match:
            url = match.group(1)
            break
    assert url is not None, "".join(seen)
    rest: list[str] = []
    drain = threading.Thread(target=lambda: rest.extend(popen.stderr or ()), daemon=True)
    drain.start()
    session = collect(url, TOPICS, stuck_until=(lambda: popen.poll() is not None)
                      if viewer == "stuck" else None)
    popen.wait(600)
    drain.join(10)
    popen.stderr_text = "".join(seen + rest)  # type: ignore[attr-defined]
    return popen, json.loads((out / "summary.json").read_text()), session


@pytest.mark.sealed
@pytest.mark.heavy
def test_a_live_viewer_gets_what_the_mcap_holds_and_a_stuck_one_changes_nothing(
        tmp_path: Path) -> None:
    plain, plain_summary, _ = _run(tmp_path / "plain", live=False)
    assert plain.returncode == 0, plain.stderr
    proc, summary, session = _run(tmp_path / "live", live=True, viewer="reading")
    assert proc.returncode == 0, proc.stderr_text  # type: ignore[union-attr]
    assert session is not None
    mcap = _mcap_messages(Path(summary["mcap"]), TOPICS)
    received = Counter(m.topic for m in session.messages)
    for topic in TOPICS:
        # every topic is served; at least 95 % of the file's messages reached the viewer
        assert received[topic] >= 0.95 * len(mcap[topic]) > 0, (
            topic, received, len(mcap[topic]),
            [n for n in session.notices if n.get("op") != "unadvertise"])
    by_time: dict[tuple[str, int], list[bytes]] = defaultdict(list)
    for topic, messages in mcap.items():
        for log_ns, data in messages:
            by_time[(topic, log_ns)].append(data)
    for m in session.messages:
        # the same payload at the same log time (several /can/tx frames share a period's time)
        assert m.data in by_time[(m.topic, m.log_time_ns)], (m.topic, m.log_time_ns)
    state = [json.loads(m.data) for m in session.messages if m.topic == "/plant/state"]
    assert state[-1]["sim_time_s"] == pytest.approx(60.0)
    limits = [json.loads(m.data) for m in session.messages if m.topic == "/bench/limits"]
    assert limits[0]["cutoff_kmh"] == 25.0 and limits[0]["reengage_kmh"] == pytest.approx(23.92)
    assert session.times_ns and session.times_ns[-1] == 60_000_000_000
    # the run's verdicts and figures are those of the run without --live (the handshake's
    # frame counts aside: hil.summary_diff.HANDSHAKE_KEYS, on the wall clock by design)
    assert differences(plain_summary, summary) == []

    stuck, stuck_summary, stuck_session = _run(tmp_path / "stuck", live=True, viewer="stuck")
    assert stuck.returncode == 0, stuck.stderr_text  # type: ignore[union-attr]
    assert stuck_session is not None
    total = sum(len(v) for v in _mcap_messages(Path(stuck_summary["mcap"]), TOPICS).values())
    assert len(stuck_session.messages) < 0.05 * total  # it really stopped reading
    assert differences(plain_summary, stuck_summary) == []
    assert stuck_summary["gates"]["bench_health"]["verdict"] == "PASS"


@pytest.mark.sealed
@pytest.mark.heavy
def test_live_with_a_port_in_use_stops_before_the_run(tmp_path: Path) -> None:
    taken = LiveServer(LiveAddress("127.0.0.1", 0), name="taken")
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "hil.cli.main", "run", "--scenario", "reference_cycle",
             "--controller", "hil-controller", "--interface", "udp_multicast", "--channel",
             GROUP, "--time-mode", "lockstep", "--out", str(tmp_path / "run"), "--quiet",
             "--live", str(taken.port)], capture_output=True, text=True, timeout=300,
            stdin=subprocess.DEVNULL)
    finally:
        taken.close()
    assert proc.returncode == 3, proc.stderr
    assert "Address already in use" in proc.stderr and f":{taken.port}" in proc.stderr
    assert not (tmp_path / "run" / "summary.json").exists()


def test_live_without_a_log_is_refused(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli.main", "run", "--scenario", "reference_cycle",
         "--no-log", "--live", "8765", "--out", str(tmp_path)], capture_output=True, text=True,
        timeout=120, stdin=subprocess.DEVNULL)
    assert proc.returncode == 3
    assert "--live serves the run's log: it cannot go with --no-log" in proc.stderr


# --- replay of a finished run ---------------------------------------------------------------

@pytest.fixture(scope="module")
def run_mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from gate_streams import ramp, simulate, write_run

    run = simulate(duration_s=3.0, speed_kmh=ramp([(0.0, 20.0), (3.0, 27.0)]),
                   required=("cutoff_command",))
    path = tmp_path_factory.mktemp("replay") / "run.mcap"
    write_run(path, run)
    return path


def _replay(path: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "hil.cli.main", "replay", str(path),
                             "--live", "0", *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)


def _url(proc: subprocess.Popen[str]) -> str:
    assert proc.stderr is not None
    for line in proc.stderr:
        match = re.match(r"live: (ws://\S+?)[ ;]", line)
        if match:
            return match.group(1)
    raise AssertionError(f"no live URL; exit {proc.wait()}")


def test_replay_serves_every_message_of_the_file_with_its_schema_and_pace(
        run_mcap: Path) -> None:
    proc = _replay(run_mcap, "--speed", "2")
    session = collect(_url(proc), lambda topic: True, connect_timeout_s=30)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    with run_mcap.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        expected = [(c.topic, m.log_time, m.data)
                    for _s, c, m in reader.iter_messages(log_time_order=True)]
    # it waited for the subscription: every message, in log time order, with its log time
    assert [(m.topic, m.log_time_ns, m.data) for m in session.messages] == expected
    advertised = {c["topic"]: c for c in session.channels.values()}
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        assert advertised[channel.topic]["encoding"] == channel.message_encoding
        assert advertised[channel.topic]["schemaName"] == schema.name
        assert advertised[channel.topic]["schemaEncoding"] == schema.encoding
    assert f"{len(expected)} messages on {len(summary.channels)} channels" in out
    wall_s = float(re.search(r"in ([0-9.]+) s$", out.strip()).group(1))  # type: ignore[union-attr]
    span_s = (expected[-1][1] - expected[0][1]) / 1e9
    assert span_s / 2 * 0.9 <= wall_s  # paced at 2x (never faster; slower on a busy machine)


def test_replay_refuses_what_it_cannot_serve(tmp_path: Path, run_mcap: Path) -> None:
    truncated = tmp_path / "killed.mcap"
    truncated.write_bytes(run_mcap.read_bytes()[: run_mcap.stat().st_size // 2])
    missing = tmp_path / "missing.mcap"
    for path, says in ((truncated, "hil recover"), (missing, "cannot open")):
        proc = _replay(path, "--no-wait")
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 3 and says in err, err
    proc = _replay(run_mcap, "--speed", "0")
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 3 and "--speed 0.0: must be > 0" in err
    proc = _replay(run_mcap, "--wait-timeout", "0.5")
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 3 and "no viewer subscribed" in err and "within 0.5 s" in err
