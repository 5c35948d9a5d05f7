"""CLI bus set-up, following python-can's own configuration conventions.

Only the CLI builds a bus; bench objects take a ``can.BusABC``. The
configuration is resolved exactly as ``can.Bus()`` resolves it
(``can.util.load_config``): the ``--interface``/``--channel``/``--bus-config``
flags first, then ``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_BITRATE``/``CAN_CONFIG``
(JSON), then python-can's config files (``~/.canrc``, ``~/.can``,
``/etc/can.conf``). Before python-can is asked to open it, the bus is checked
for the common failures, each reported as a :class:`BusSetupError` that says
how to fix it:

- ``socketcan`` on a kernel without SocketCAN (``AF_CAN`` unsupported, as on
  most CI runners, WSL2, Docker Desktop);
- ``socketcan`` on a network device that does not exist or is down (with the
  ``ip link`` commands for ``vcan*`` and for hardware ``can*``);
- ``udp_multicast`` without ``msgpack``;
- ``udp_multicast`` outside a sealed (loopback-only) network namespace: refused,
  because python-can joins its group on the default interface and the frames
  would leave the machine; and IPv6 groups (they do not work over loopback).

A ``udp_multicast`` bus receives its own group only (``IP_MULTICAST_ALL`` off on its
socket): Linux's default hands a socket bound to the group's port the datagrams of
every group joined by anyone in the namespace, so two buses on different groups in one
namespace heard each other (measured: two LOCKSTEP runs side by side on 239.74.163.21
and .22, three tries: one or both FAILed ``command_timing`` each time, ``e2e_integrity``
too in two, each controller answering the other bench's clocks; with it off both PASS).

:func:`bus_env` gives a child process (a controller started by the bench) the
environment under which a plain ``can.Bus()`` joins the same bus.
"""

from __future__ import annotations

import argparse
import errno
import fcntl
import importlib
import ipaddress
import json
import logging
import os
import socket
import struct
from collections.abc import Mapping, Sequence
from typing import Any

import can
import can.util

from hil import netns
from hil.errors import BusSetupError

log = logging.getLogger(__name__)

SIOCGIFFLAGS = 0x8913  # linux/sockios.h
IFF_UP = 0x1
ENV_INTERFACE = "CAN_INTERFACE"
ENV_CHANNEL = "CAN_CHANNEL"
ENV_CONFIG = "CAN_CONFIG"
UNSHARE_COMMAND = ("unshare -n sh -c 'ip link set lo up; ip route add 224.0.0.0/4 dev lo; "
                   "exec CMD'")
NO_INTERFACE_HINT = ("pass --interface/--channel (e.g. -i socketcan -c vcan0), set "
                     "CAN_INTERFACE/CAN_CHANNEL, or write a python-can config file (~/.canrc); "
                     "without SocketCAN use `hil run --sealed` (udp_multicast in a private "
                     "loopback-only namespace)")


class _KeyValueAction(argparse.Action):
    """Collect ``KEY=VALUE`` words into a dict, values cast as python-can casts config strings."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: str | Sequence[Any] | None, option_string: str | None = None) -> None:
        current = dict(getattr(namespace, self.dest, None) or {})
        words = [values] if isinstance(values, str) else list(values or [])
        for word in words:
            key, sep, value = str(word).partition("=")
            if not sep or not key:
                parser.error(f"{option_string}: expected KEY=VALUE, got {word!r}")
            current[key] = can.util.cast_from_string(value)
        setattr(namespace, self.dest, current)


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--interface/-i``, ``--channel/-c`` and ``--bus-config KEY=VALUE...``.

    After parsing, ``args.interface`` and ``args.channel`` are ``None`` unless given, and
    ``args.bus_config`` is a dict: call ``open_bus(args.interface, args.channel,
    **args.bus_config)``.
    """
    group = parser.add_argument_group(
        "CAN bus", "python-can configuration: these flags, else CAN_INTERFACE / CAN_CHANNEL / "
                   "CAN_CONFIG, else python-can's config files (~/.canrc)")
    group.add_argument("--interface", "-i", default=None, metavar="NAME",
                       help="python-can interface: socketcan, udp_multicast, virtual, pcan, ...")
    group.add_argument("--channel", "-c", default=None, metavar="CHANNEL",
                       help="channel: vcan0, can0, an IPv4 multicast group, ...")
    group.add_argument("--bus-config", nargs="+", action=_KeyValueAction, default={},
                       metavar="KEY=VALUE",
                       help="extra python-can bus arguments, e.g. bitrate=500000 fd=False")


def resolve_bus_config(interface: str | None = None, channel: str | None = None,
                       **kwargs: Any) -> dict[str, Any]:
    """The bus configuration ``can.Bus()`` would use, with the flags taking precedence."""
    given: dict[str, Any] = dict(kwargs)
    if interface:
        given["interface"] = interface
    if channel:
        given["channel"] = channel
    try:
        config = dict(can.util.load_config(config=given))
    except can.CanInterfaceNotImplementedError as exc:
        wanted = given.get("interface")
        if wanted is None:
            raise BusSetupError(f"no CAN interface configured: {NO_INTERFACE_HINT}") from exc
        raise BusSetupError(f"unknown python-can interface {wanted!r}; valid: "
                            f"{', '.join(sorted(can.VALID_INTERFACES))}") from exc
    except json.JSONDecodeError as exc:
        raise BusSetupError(f"{ENV_CONFIG} is not valid JSON ({exc}): e.g. "
                            f"{ENV_CONFIG}='{{\"receive_own_messages\": false}}'") from exc
    except (ValueError, TypeError) as exc:
        raise BusSetupError(f"bad python-can bus configuration: {exc}") from exc
    if config.get("interface") is None:
        raise BusSetupError(f"no CAN interface configured: {NO_INTERFACE_HINT}")
    if config["interface"] == "udp_multicast" and config.get("channel") is None:
        config["channel"] = netns.SEALED_GROUP_IPV4  # python-can's default group is IPv6
        log.info("udp_multicast: no channel given, using group %s", netns.SEALED_GROUP_IPV4)
    return config


# --- SocketCAN --------------------------------------------------------------------------------

def socketcan_available() -> tuple[bool, str]:
    """Whether this kernel can open an ``AF_CAN`` raw socket, and why not."""
    if not hasattr(socket, "AF_CAN"):
        return False, "this Python/OS has no AF_CAN (SocketCAN is Linux only)"
    try:
        sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return False, f"AF_CAN unsupported by this kernel ({exc})"
    sock.close()
    return True, ""


def netdev_flags(name: str) -> int | None:
    """The ``SIOCGIFFLAGS`` flags of a network device in this namespace, None if it is absent."""
    if not name or len(name.encode()) >= 16:
        return None
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            result = fcntl.ioctl(sock.fileno(), SIOCGIFFLAGS,
                                 struct.pack("16sH14x", name.encode(), 0))
        except OSError as exc:
            if exc.errno == errno.ENODEV:
                return None
            raise
    flags: int = struct.unpack("16sH14x", result)[1]
    return flags


def netdev_fix(name: str, problem: str) -> str:
    """The commands that create (``missing``) or bring up (``down``) a CAN network device."""
    virtual = name.startswith("vcan")
    if problem == "missing":
        if virtual:
            return (f"create it: sudo modprobe vcan && sudo ip link add dev {name} type vcan "
                    f"&& sudo ip link set up {name} (or run through scripts/with-vcan)")
        return (f"check that the CAN adapter is plugged in and its driver loaded (ip link show); "
                f"then: sudo ip link set {name} type can bitrate 500000 && "
                f"sudo ip link set up {name}")
    if virtual:
        return f"bring it up: sudo ip link set up {name}"
    return (f"configure and bring it up: sudo ip link set {name} type can bitrate 500000 && "
            f"sudo ip link set up {name}")


def check_netdev(name: str) -> None:
    """BusSetupError (with the fix) unless network device ``name`` exists and is up."""
    flags = netdev_flags(name)
    if flags is None:
        raise BusSetupError(f"SocketCAN interface {name!r} does not exist: "
                            f"{netdev_fix(name, 'missing')}")
    if not flags & IFF_UP:
        raise BusSetupError(f"SocketCAN interface {name!r} is down: {netdev_fix(name, 'down')}")


def _check_socketcan(channel: Any) -> None:
    ok, why = socketcan_available()
    if not ok:
        raise BusSetupError(
            f"the socketcan interface needs SocketCAN, but {why}. Run the command through "
            f"scripts/with-vcan (boots a user-mode Linux kernel that has vcan0), or use "
            f"`hil run --sealed` (udp_multicast in a private loopback-only namespace)")
    if not channel:
        raise BusSetupError("socketcan needs a channel: --channel vcan0 (or can0), or "
                            f"{ENV_CHANNEL}=vcan0")
    check_netdev(str(channel))


# --- udp_multicast ----------------------------------------------------------------------------

def _check_udp_multicast(config: dict[str, Any]) -> None:
    try:
        importlib.import_module("msgpack")
    except ImportError as exc:
        raise BusSetupError("the udp_multicast interface needs the msgpack package: "
                            "pip install msgpack (it is a dependency of ebike-hil: "
                            "pip install -e .)") from exc
    if not netns.is_sealed():
        raise BusSetupError(
            "refusing udp_multicast outside a sealed network namespace: python-can joins the "
            "group on the default interface, so the frames would leave this machine. Use "
            f"`hil run --sealed`, scripts/sealed CMD, or {UNSHARE_COMMAND}")
    channel = config.get("channel")
    try:
        group = ipaddress.ip_address(str(channel))
    except ValueError as exc:
        raise BusSetupError(f"udp_multicast channel {channel!r} is not an IP multicast group; "
                            f"use an IPv4 group such as {netns.SEALED_GROUP_IPV4}") from exc
    if group.version != 4 or not group.is_multicast:
        raise BusSetupError(f"udp_multicast channel {channel} must be an IPv4 multicast group "
                            f"(IPv6 does not work over loopback): e.g. {netns.SEALED_GROUP_IPV4}")


# --- opening ----------------------------------------------------------------------------------

def open_bus(interface: str | None = None, channel: str | None = None,
             **kwargs: Any) -> can.BusABC:
    """Open the bus configured by the flags, else the environment, else python-can's files.

    Raises BusSetupError with the fix spelled out when it cannot be opened.
    """
    config = resolve_bus_config(interface, channel, **kwargs)
    name = config["interface"]
    if name == "socketcan":
        _check_socketcan(config.get("channel"))
    elif name == "udp_multicast":
        _check_udp_multicast(config)
    where = f"{name}:{config.get('channel')}"
    try:
        bus = can.Bus(ignore_config=True, **config)
    except can.CanInterfaceNotImplementedError as exc:
        raise BusSetupError(f"cannot open {where}: {exc} (is the interface's Python package "
                            f"or vendor driver installed?)") from exc
    except (can.CanError, OSError, ValueError, TypeError, ImportError, NotImplementedError,
            RuntimeError) as exc:
        raise BusSetupError(f"cannot open {where}: {exc}") from exc
    if name == "udp_multicast":
        _own_group_only(bus, where)
    log.info("opened CAN bus %s (%s)", where, bus.channel_info)
    return bus


IP_MULTICAST_ALL = getattr(socket, "IP_MULTICAST_ALL", 49)  # <linux/in.h>; not in Python 3.11


def _own_group_only(bus: can.BusABC, where: str) -> None:
    """Turn ``IP_MULTICAST_ALL`` off on ``bus``'s socket: its own group's datagrams only."""
    try:
        with socket.socket(fileno=os.dup(bus.fileno())) as sock:
            sock.setsockopt(socket.IPPROTO_IP, IP_MULTICAST_ALL, 0)
    except OSError as exc:
        bus.shutdown()
        raise BusSetupError(f"cannot open {where}: the socket would hear every multicast "
                            f"group of the namespace (IP_MULTICAST_ALL: {exc})") from exc


def bus_env(interface: str | None, channel: str | None,
            config: Mapping[str, Any] | None = None) -> dict[str, str]:
    """The ``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_CONFIG`` a child needs to join this bus.

    A child that calls plain ``can.Bus()`` with this environment opens the same bus.
    ``config`` holds the other bus arguments (JSON-serialisable), e.g. the dict from
    :func:`resolve_bus_config`; its ``interface``/``channel`` are used only where the
    arguments are empty. Without a channel, ``CAN_CHANNEL`` is left out.
    """
    given = dict(config or {})
    interface = interface or given.get("interface")
    channel = channel or given.get("channel")
    if not interface:
        raise BusSetupError(f"bus_env needs an interface; {NO_INTERFACE_HINT}")
    if interface == "virtual":
        log.warning("the virtual interface is in-process only: a child process given %s=virtual "
                    "gets a bus of its own", ENV_INTERFACE)
    env = {ENV_INTERFACE: str(interface)}
    if channel is not None and channel != "":
        env[ENV_CHANNEL] = str(channel)
    extra = {k: v for k, v in given.items()
             if k not in ("interface", "channel") and v is not None}
    if extra:
        try:
            env[ENV_CONFIG] = json.dumps(extra, sort_keys=True)
        except (TypeError, ValueError) as exc:
            raise BusSetupError(f"bus configuration {extra!r} cannot be passed to a child in "
                                f"{ENV_CONFIG} (not JSON): {exc}") from exc
    return env
