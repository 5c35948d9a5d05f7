"""hil.bus: configuration precedence, the set-up errors, bus_env for child processes."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import can
import pytest

from hil import netns
from hil.bus import (
    add_bus_arguments,
    bus_env,
    check_netdev,
    netdev_fix,
    open_bus,
    resolve_bus_config,
    socketcan_available,
)
from hil.errors import BusSetupError

CAN_VARS = ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG")


@pytest.fixture(autouse=True)
def _clean_can_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """No CAN_* variables and an empty home (no ~/.canrc) unless a test sets them."""
    for var in CAN_VARS:
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    if Path("/etc/can.conf").exists():
        pytest.skip("/etc/can.conf exists and would change python-can's configuration")


# --- configuration precedence --------------------------------------------------------------

def test_flags_open_a_virtual_bus() -> None:
    with open_bus("virtual", "test_bus_flags") as a, open_bus("virtual", "test_bus_flags") as b:
        a.send(can.Message(arbitration_id=0x200, is_extended_id=False, data=b"\x01"))
        got = b.recv(timeout=1.0)
    assert got is not None and got.arbitration_id == 0x200 and bytes(got.data) == b"\x01"


def test_environment_is_used_without_flags(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from_env")
    monkeypatch.setenv("CAN_CONFIG", json.dumps({"receive_own_messages": True}))
    config = resolve_bus_config()
    assert config["interface"] == "virtual" and config["channel"] == "from_env"
    assert config["receive_own_messages"] is True
    with open_bus() as bus:
        assert bus.channel_info == "Virtual bus channel from_env"
        bus.send(can.Message(arbitration_id=1, is_extended_id=False))
        assert bus.recv(timeout=1.0) is not None  # receive_own_messages reached the bus


def test_flags_override_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    monkeypatch.setenv("CAN_CHANNEL", "vcan0")
    config = resolve_bus_config("virtual", "flagged")
    assert (config["interface"], config["channel"]) == ("virtual", "flagged")


def test_config_file_is_used_last(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / ".canrc").write_text("[default]\ninterface = virtual\nchannel = from_file\n"
                                     "bitrate = 500000\n")
    config = resolve_bus_config()
    assert (config["interface"], config["channel"], config["bitrate"]) == (
        "virtual", "from_file", 500000)
    monkeypatch.setenv("CAN_CHANNEL", "env_wins")
    assert resolve_bus_config()["channel"] == "env_wins"


def test_extra_kwargs_pass_through() -> None:
    config = resolve_bus_config("virtual", "x", receive_own_messages=True, bitrate=500000)
    assert config["receive_own_messages"] is True and config["bitrate"] == 500000


def test_no_interface_anywhere_is_a_clear_error() -> None:
    with pytest.raises(BusSetupError, match=r"no CAN interface configured.*--interface"):
        open_bus()


def test_unknown_interface_lists_the_valid_ones() -> None:
    with pytest.raises(BusSetupError, match=r"unknown python-can interface 'sockcan'.*socketcan"):
        open_bus("sockcan", "vcan0")


def test_bad_can_config_json(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CONFIG", "{not json")
    with pytest.raises(BusSetupError, match="CAN_CONFIG is not valid JSON"):
        open_bus()


def test_bad_port_value_is_a_setup_error() -> None:
    with pytest.raises(BusSetupError, match=r"bad python-can bus configuration.*Port"):
        open_bus("virtual", "x", port="eighty")


# --- argparse -------------------------------------------------------------------------------

def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="t", exit_on_error=False)
    add_bus_arguments(parser)
    return parser


def test_bus_arguments_parse() -> None:
    args = _parser().parse_args(["-i", "virtual", "-c", "ch", "--bus-config", "bitrate=500000",
                                 "fd=false", "--bus-config", "name=x=y"])
    assert (args.interface, args.channel) == ("virtual", "ch")
    assert args.bus_config == {"bitrate": 500000, "fd": False, "name": "x=y"}
    with open_bus(args.interface, args.channel, **args.bus_config) as bus:
        assert bus.channel_info == "Virtual bus channel ch"


def test_bus_arguments_default_to_none() -> None:
    args = _parser().parse_args([])
    assert (args.interface, args.channel, args.bus_config) == (None, None, {})


def test_bus_config_word_without_equals_is_rejected(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        _parser().parse_args(["--bus-config", "bitrate"])
    assert info.value.code == 2
    assert "expected KEY=VALUE, got 'bitrate'" in capsys.readouterr().err


# --- SocketCAN errors ----------------------------------------------------------------------

@pytest.mark.skipif(socketcan_available()[0], reason="this kernel has SocketCAN")
@pytest.mark.parametrize("channel", ["vcan0", "can0"])
def test_kernel_without_socketcan(channel: str) -> None:
    """Real here: this kernel has no AF_CAN."""
    with pytest.raises(BusSetupError) as info:
        open_bus("socketcan", channel)
    text = str(info.value)
    assert "AF_CAN unsupported" in text
    assert "scripts/with-vcan" in text and "hil run --sealed" in text


@pytest.mark.skipif(socketcan_available()[0], reason="this kernel has SocketCAN")
def test_kernel_without_socketcan_via_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    monkeypatch.setenv("CAN_CHANNEL", "vcan0")
    with pytest.raises(BusSetupError, match="AF_CAN unsupported"):
        open_bus()


def test_missing_vcan_device_names_the_ip_link_commands() -> None:
    with pytest.raises(BusSetupError) as info:
        check_netdev("vcan7")
    text = str(info.value)
    assert "'vcan7' does not exist" in text
    assert "ip link add dev vcan7 type vcan" in text and "ip link set up vcan7" in text


def test_missing_hardware_device_names_the_bitrate_command() -> None:
    with pytest.raises(BusSetupError) as info:
        check_netdev("can7")
    text = str(info.value)
    assert "'can7' does not exist" in text
    assert "ip link set can7 type can bitrate 500000" in text


def test_fix_commands_for_a_down_device() -> None:
    assert netdev_fix("vcan0", "down") == "bring it up: sudo ip link set up vcan0"
    assert "sudo ip link set can0 type can bitrate 500000 && sudo ip link set up can0" in \
        netdev_fix("can0", "down")


def test_existing_up_device_passes() -> None:
    check_netdev("lo")  # loopback is up here (it is the only device in a sealed namespace)


def _unshare_prefix() -> list[str] | None:
    if shutil.which("unshare") is None:
        return None
    prefix = ["unshare", "-n"] if os.geteuid() == 0 else ["unshare", "-r", "-n"]
    if subprocess.run([*prefix, "true"], capture_output=True, check=False).returncode != 0:
        return None
    return prefix


def test_down_device_is_reported_with_the_fix() -> None:
    """A fresh network namespace has ``lo`` down: a real down device."""
    prefix = _unshare_prefix()
    if prefix is None:
        pytest.skip("cannot make a private network namespace here")
    code = ("from hil.bus import check_netdev\n"
            "from hil.errors import BusSetupError\n"
            "try:\n    check_netdev('lo')\nexcept BusSetupError as e:\n    print(e)\n")
    out = subprocess.run([*prefix, sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True)
    assert "SocketCAN interface 'lo' is down" in out.stdout
    assert "ip link set up lo" in out.stdout


# --- udp_multicast errors ------------------------------------------------------------------

def test_udp_multicast_without_msgpack(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "msgpack", None)  # import msgpack -> ImportError
    with pytest.raises(BusSetupError, match="needs the msgpack package: pip install msgpack"):
        open_bus("udp_multicast", netns.SEALED_GROUP_IPV4)


@pytest.mark.skipif(netns.is_sealed(), reason="inside a sealed namespace udp_multicast is allowed")
def test_udp_multicast_refused_outside_a_sealed_namespace() -> None:
    with pytest.raises(BusSetupError) as info:
        open_bus("udp_multicast", netns.SEALED_GROUP_IPV4)
    text = str(info.value)
    assert "frames would leave this machine" in text
    assert "hil run --sealed" in text and "ip route add 224.0.0.0/4 dev lo" in text


@pytest.mark.sealed
def test_udp_multicast_in_sealed_namespace_between_two_buses() -> None:
    with open_bus("udp_multicast", netns.SEALED_GROUP_IPV4) as a, \
            open_bus("udp_multicast", netns.SEALED_GROUP_IPV4) as b:
        a.send(can.Message(arbitration_id=0x2F0, is_extended_id=False, data=bytes(range(8))))
        got = b.recv(timeout=2.0)
    assert got is not None and got.arbitration_id == 0x2F0 and bytes(got.data) == bytes(range(8))


@pytest.mark.sealed
def test_a_udp_multicast_bus_hears_its_own_group_only() -> None:
    """Two groups in one namespace (the same port): python-can's own socket hears both,
    the bench's (``open_bus``) only its own."""
    group_a, group_b = "239.74.163.44", "239.74.163.45"
    with open_bus("udp_multicast", group_a) as a, \
            open_bus("udp_multicast", group_a) as a_peer, \
            open_bus("udp_multicast", group_b) as b, \
            can.Bus(interface="udp_multicast", channel=group_b) as b_plain:
        a.send(can.Message(arbitration_id=0x2F0, is_extended_id=False, data=b"a"))
        b.send(can.Message(arbitration_id=0x2F1, is_extended_id=False, data=b"b"))
        heard = {}
        for name, bus in (("a_peer", a_peer), ("b", b), ("b_plain", b_plain)):
            ids = []
            while (msg := bus.recv(timeout=0.3)) is not None:
                ids.append(msg.arbitration_id)
            heard[name] = sorted(ids)
    # b hears its own frame looped back, never group a's
    assert heard == {"a_peer": [0x2F0], "b": [0x2F1], "b_plain": [0x2F0, 0x2F1]}


@pytest.mark.sealed
def test_udp_multicast_default_channel_is_the_ipv4_group() -> None:
    with open_bus("udp_multicast") as default, \
            open_bus("udp_multicast", netns.SEALED_GROUP_IPV4) as explicit:
        default.send(can.Message(arbitration_id=0x201, is_extended_id=False, data=b"\x07"))
        got = explicit.recv(timeout=2.0)
    assert got is not None and got.arbitration_id == 0x201


@pytest.mark.sealed
@pytest.mark.parametrize(("channel", "needle"), [
    ("ff15:7079:7468:6f6e:6465:6d6f:6d63:6173", "IPv6 does not work over loopback"),
    ("127.0.0.1", "must be an IPv4 multicast group"),
    ("vcan0", "is not an IP multicast group"),
])
def test_udp_multicast_bad_channel(channel: str, needle: str) -> None:
    with pytest.raises(BusSetupError, match=needle):
        open_bus("udp_multicast", channel)


@pytest.mark.sealed
def test_bus_env_lets_a_child_process_join_the_bus() -> None:
    """A real child with plain ``can.Bus()`` and bus_env's environment answers on our bus."""
    env = {k: v for k, v in os.environ.items() if k not in CAN_VARS}
    env.update(bus_env("udp_multicast", netns.SEALED_GROUP_IPV4))
    child_code = (
        "import can\n"
        "with can.Bus() as bus:\n"
        "    bus.send(can.Message(arbitration_id=0x110, is_extended_id=False, data=b'ready'))\n"
        "    msg = bus.recv(timeout=20)\n"
        "    while msg is not None and msg.arbitration_id != 0x200:\n"
        "        msg = bus.recv(timeout=20)\n"
        "    bus.send(can.Message(arbitration_id=0x111, is_extended_id=False, data=msg.data))\n")
    with open_bus("udp_multicast", netns.SEALED_GROUP_IPV4) as bus:
        child = subprocess.Popen([sys.executable, "-c", child_code], env=env)
        try:
            ready = bus.recv(timeout=30)
            while ready is not None and ready.arbitration_id != 0x110:
                ready = bus.recv(timeout=30)
            assert ready is not None, "the child never joined the bus"
            bus.send(can.Message(arbitration_id=0x200, is_extended_id=False, data=b"ping"))
            echo = bus.recv(timeout=20)
            while echo is not None and echo.arbitration_id != 0x111:
                echo = bus.recv(timeout=20)
            assert echo is not None and bytes(echo.data) == b"ping"
        finally:
            assert child.wait(timeout=30) == 0


# --- bus_env -------------------------------------------------------------------------------

def test_bus_env_is_what_a_child_can_bus_resolves(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in CAN_VARS}
    env["HOME"] = str(tmp_path)
    env.update(bus_env("socketcan", "vcan0", {"bitrate": 500000, "fd": False,
                                              "interface": "ignored"}))
    assert env["CAN_INTERFACE"] == "socketcan" and env["CAN_CHANNEL"] == "vcan0"
    assert json.loads(env["CAN_CONFIG"]) == {"bitrate": 500000, "fd": False}
    code = ("import can, json\n"
            "c = can.util.load_config()\n"
            "print(json.dumps({k: c[k] for k in ('interface', 'channel', 'bitrate', 'fd')}))")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=60, check=True)
    assert json.loads(out.stdout) == {"interface": "socketcan", "channel": "vcan0",
                                      "bitrate": 500000, "fd": False}


def test_bus_env_from_a_resolved_config(tmp_path: Path) -> None:
    """Interface and channel from a config file still reach the child (run_cmd's case)."""
    (tmp_path / ".canrc").write_text("[default]\ninterface = socketcan\nchannel = vcan0\n"
                                     "bitrate = 500000\n")
    config = resolve_bus_config(None, None)
    assert bus_env(None, None, config) == {
        "CAN_INTERFACE": "socketcan", "CAN_CHANNEL": "vcan0", "CAN_CONFIG": '{"bitrate": 500000}'}
    assert bus_env("virtual", "flag", config)["CAN_CHANNEL"] == "flag"


def test_udp_multicast_default_group_is_resolved_before_opening() -> None:
    config = resolve_bus_config("udp_multicast")
    assert config["channel"] == netns.SEALED_GROUP_IPV4
    assert bus_env(None, None, config) == {"CAN_INTERFACE": "udp_multicast",
                                           "CAN_CHANNEL": netns.SEALED_GROUP_IPV4}


def test_bus_env_without_channel_leaves_can_channel_unset() -> None:
    assert bus_env("pcan", None) == {"CAN_INTERFACE": "pcan"}


def test_bus_env_without_config_has_no_can_config() -> None:
    assert bus_env("udp_multicast", "239.74.163.2") == {
        "CAN_INTERFACE": "udp_multicast", "CAN_CHANNEL": "239.74.163.2"}


def test_bus_env_errors() -> None:
    with pytest.raises(BusSetupError, match="needs an interface"):
        bus_env("", "vcan0")
    with pytest.raises(BusSetupError, match="not JSON"):
        bus_env("socketcan", "vcan0", {"bitrate": object()})


def test_bus_env_warns_that_virtual_is_in_process(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level("WARNING", logger="hil.bus"):
        env = bus_env("virtual", "x")
    assert env["CAN_INTERFACE"] == "virtual"
    assert "in-process only" in caplog.text


# --- on a kernel with SocketCAN (scripts/with-vcan) ---------------------------------------

@pytest.mark.vcan
def test_socketcan_vcan0_opens_and_carries_frames() -> None:
    with open_bus("socketcan", "vcan0") as a, open_bus("socketcan", "vcan0") as b:
        a.send(can.Message(arbitration_id=0x2F0, is_extended_id=False, data=bytes(range(8))))
        got = b.recv(timeout=5.0)
    assert got is not None and got.arbitration_id == 0x2F0 and bytes(got.data) == bytes(range(8))


@pytest.mark.vcan
def test_socketcan_missing_device_for_real() -> None:
    with pytest.raises(BusSetupError, match=r"'vcan9' does not exist.*ip link add dev vcan9"):
        open_bus("socketcan", "vcan9")


@pytest.mark.vcan
def test_socketcan_down_device_for_real() -> None:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("creating a vcan device needs root and iproute2")
    if subprocess.run(["ip", "link", "add", "dev", "vcan8", "type", "vcan"],
                      capture_output=True, check=False).returncode != 0:
        pytest.skip("could not create vcan8")
    try:  # a new device starts down
        with pytest.raises(BusSetupError, match=r"'vcan8' is down.*sudo ip link set up vcan8"):
            open_bus("socketcan", "vcan8")
        subprocess.run(["ip", "link", "set", "up", "vcan8"], check=True)
        with open_bus("socketcan", "vcan8") as bus:
            assert "vcan8" in str(bus.channel_info)
    finally:
        subprocess.run(["ip", "link", "del", "vcan8"], check=False)
