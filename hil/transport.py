"""Frames the kernel dropped before a process read them: UDP receive-buffer overflows.

``udp_multicast`` carries each CAN frame as one datagram to every socket in the group.
A process that falls behind lets its socket's receive buffer fill; the kernel then
drops the datagrams that do not fit and counts them per socket, in the ``drops`` column
of ``/proc/net/udp`` (and ``udp6``) of the network namespace.

The bench samples those counts once per control period and splits them in two:

- ``own``: drops at the bench's own sockets (its process's file descriptors): frames
  the *bench* lost. A period with such drops is a bench fault (``hil.gates.context``),
  and ``bench_health`` counts them with the frames it failed to send.
- ``peers``: drops at every other socket in the namespace, in a sealed run the
  controller's. Reported (``bench_health`` figure ``peer_drops``), never excused: a
  controller that stops reading its bus loses frames the same way whether it hung or
  was starved of CPU, and the bench cannot tell which; the figure says why a
  controller gate failed, the verdict stands.

SocketCAN has no such table: a CAN socket's drops are read off the socket itself,
``SO_MEMINFO``'s ``SK_MEMINFO_DROPS`` (the count ``SO_RXQ_OVFL`` would report with each
frame, which python-can does not read), so only the bench's own are known there
(:class:`SocketDropCounter`; ``peers`` is 0).

The bench's socket gets a receive buffer of ``BENCH_RCVBUF_BYTES`` (forced as root, like
``candump -r``; :func:`enlarge_receive_buffer`): the default one (212 992 bytes) holds
278 CAN frames (measured on vcan in user-mode Linux 6.1), a backlog the controller's
answers after a stall of the bench can exceed.
"""

from __future__ import annotations

import logging
import os
import socket
import struct
from collections.abc import Callable
from typing import NamedTuple

import can

from hil.errors import BusSetupError

log = logging.getLogger(__name__)

UDP_TABLES = ("/proc/net/udp", "/proc/net/udp6")
INODE_COLUMN = "inode"
DROPS_COLUMN = "drops"
# linux/asm-generic/socket.h, not in Python's socket module
SO_RCVBUFFORCE = 33
SO_MEMINFO = 55
SK_MEMINFO_FIELDS = 9  # linux/sock_diag.h: SK_MEMINFO_VARS
SK_MEMINFO_DROPS = 8
BENCH_RCVBUF_BYTES = 4 << 20  # the kernel doubles it: 8 MiB, some 10 000 CAN frames


class DropCounts(NamedTuple):
    own: int  # at the bench's own sockets
    peers: int  # at every other UDP socket of the namespace


def own_socket_inodes(fd_dir: str = "/proc/self/fd") -> frozenset[int]:
    """Inodes of the sockets this process holds open."""
    inodes = set()
    for name in os.listdir(fd_dir):
        try:
            target = os.readlink(os.path.join(fd_dir, name))
        except OSError:  # closed meanwhile (the listing's own descriptor, for one)
            continue
        if target.startswith("socket:[") and target.endswith("]"):
            inodes.add(int(target[8:-1]))
    return frozenset(inodes)


class UdpDropCounter:
    """Per-socket UDP drop counts of this namespace; :meth:`read` costs a ``pread`` a table.

    The tables stay open: re-reading from offset 0 regenerates them. ``own_inodes``
    names the bench's sockets (default: this process's, when the counter is made).
    """

    def __init__(self, own_inodes: frozenset[int] | None = None,
                 tables: tuple[str, ...] = UDP_TABLES) -> None:
        self.own_inodes = own_socket_inodes() if own_inodes is None else own_inodes
        self._fds: list[tuple[str, int]] = []
        for path in tables:
            try:
                self._fds.append((path, os.open(path, os.O_RDONLY)))
            except FileNotFoundError:
                continue  # no IPv6 in this kernel: nothing to count there
            except OSError as exc:
                self.close()
                raise BusSetupError(f"cannot read the UDP drop counters: {path}: {exc}") from exc
        if not self._fds:
            raise BusSetupError(f"cannot read the UDP drop counters: none of {', '.join(tables)}")
        self._columns = [self._header_columns(path, fd) for path, fd in self._fds]

    def _text(self, fd: int) -> str:
        chunks: list[bytes] = []
        offset = 0
        while True:  # one read in a sealed namespace (a few sockets, 128 bytes each)
            chunk = os.pread(fd, 65536, offset)
            chunks.append(chunk)
            offset += len(chunk)
            if len(chunk) < 65536:
                return b"".join(chunks).decode("ascii", "replace")

    def _header_columns(self, path: str, fd: int) -> tuple[int, int]:
        lines = self._text(fd).splitlines()
        header = lines[0].split() if lines else []
        missing = [c for c in (INODE_COLUMN, DROPS_COLUMN) if c not in header]
        if missing:
            self.close()
            raise BusSetupError(f"{path} has no {' or '.join(missing)} column: "
                                f"{' '.join(header) or '(empty)'}")
        # the header's "tx_queue rx_queue" and "tr tm->when" are one token each in a row
        # ("00000000:00000000", "00:00000000"): shift the later columns left by those
        offset = 1 if "rx_queue" in header else 0
        offset += 1 if "tm->when" in header else 0
        return header.index(INODE_COLUMN) - offset, header.index(DROPS_COLUMN) - offset

    def read(self) -> DropCounts:
        """Datagrams dropped so far, at the bench's sockets and at everyone else's."""
        own = peers = 0
        for (_, fd), (inode_col, drops_col) in zip(self._fds, self._columns, strict=True):
            for line in self._text(fd).splitlines()[1:]:
                parts = line.split()
                if len(parts) <= max(inode_col, drops_col):
                    continue
                drops = int(parts[drops_col])
                if int(parts[inode_col]) in self.own_inodes:
                    own += drops
                else:
                    peers += drops
        return DropCounts(own, peers)

    def close(self) -> None:
        for _, fd in self._fds:
            os.close(fd)
        self._fds = []


class SocketDropCounter:
    """Frames the kernel dropped at one socket of this process (``SO_MEMINFO``).

    Holds a duplicate of the socket's descriptor; :meth:`read` costs one
    ``getsockopt``. ``peers`` is always 0: other processes' sockets cannot be read.
    """

    def __init__(self, fileno: int) -> None:
        self._sock: socket.socket | None = socket.socket(fileno=os.dup(fileno))
        try:
            self.read()
        except OSError as exc:
            self.close()
            raise BusSetupError(f"cannot read the socket's drop count (SO_MEMINFO): {exc}"
                                ) from exc

    def read(self) -> DropCounts:
        if self._sock is None:
            raise BusSetupError("the drop counter is closed")
        raw = self._sock.getsockopt(socket.SOL_SOCKET, SO_MEMINFO, 4 * SK_MEMINFO_FIELDS)
        return DropCounts(own=struct.unpack(f"{SK_MEMINFO_FIELDS}I", raw)[SK_MEMINFO_DROPS],
                          peers=0)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def enlarge_receive_buffer(bus: can.BusABC, nbytes: int = BENCH_RCVBUF_BYTES) -> int | None:
    """Give ``bus``'s socket a receive buffer of ``nbytes``; the size granted, or None.

    ``SO_RCVBUFFORCE`` (root, or CAP_NET_ADMIN) goes past ``net.core.rmem_max``; without
    it ``SO_RCVBUF`` is capped there. None for a bus without a socket (``virtual``).
    """
    try:
        fd = bus.fileno()
    except (NotImplementedError, AttributeError, ValueError):
        return None
    if fd < 0:
        return None
    with socket.socket(fileno=os.dup(fd)) as sock:
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, nbytes)
        except OSError:  # not privileged: as far as rmem_max allows
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, nbytes)
        granted = int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))
    if granted < nbytes:
        log.warning("the bench's receive buffer is %d bytes (asked for %d; raise "
                    "net.core.rmem_max or run as root): a backlog of frames may be lost",
                    granted, nbytes)
    return granted


def open_drop_counter(interface: str, channel: str, bus: can.BusABC | None = None
                      ) -> UdpDropCounter | SocketDropCounter | None:
    """The drop counter for runs on ``interface``, or None.

    ``socketcan``: the drops at ``bus``'s socket (:class:`SocketDropCounter`).
    ``udp_multicast``: ``channel`` is the multicast group: an IPv6 group (with a ``:``)
    is counted in ``/proc/net/udp6``, an IPv4 one in ``/proc/net/udp`` (each table costs
    about 20 us a read). Call it with the bench's bus already open (its sockets are then
    the bench's own). An unreadable counter is logged and the run goes on without it.
    """
    if interface == "socketcan" and bus is not None:
        try:
            return SocketDropCounter(bus.fileno())
        except (BusSetupError, OSError, NotImplementedError) as exc:
            log.warning("%s; frames lost at the bench's socket will not be counted", exc)
            return None
    if interface != "udp_multicast":
        return None
    table = UDP_TABLES[1] if ":" in channel else UDP_TABLES[0]
    try:
        return UdpDropCounter(tables=(table,))
    except BusSetupError as exc:
        log.warning("%s; frames lost in the kernel will not be counted", exc)
        return None


class DropSampler:
    """The drops of each period: what ``read`` (a counter's) says was added since the last
    sample. None: nothing to read, every period 0, 0.

    At :meth:`start_run` the others' drops so far are set aside (not the run's); the
    bench's own are not: its socket is the run's, and a frame lost in the IDLE handshake's
    backlog shows as a skipped alive counter once the run has begun, so those drops
    charge the run's first period.
    """

    def __init__(self, read: Callable[[], tuple[int, int]] | None) -> None:
        self._read = read
        self._seen = (0, 0)

    def start_run(self) -> None:
        if self._read is not None:
            self._seen = (0, self._read()[1])

    def sample(self) -> tuple[int, int]:
        """(at the bench's sockets, at the others') since the last sample."""
        if self._read is None:
            return 0, 0
        own, peers = self._read()
        new = (own - self._seen[0], peers - self._seen[1])
        self._seen = (own, peers)
        return new
