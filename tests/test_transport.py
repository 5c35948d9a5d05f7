"""hil.transport: the kernel's per-socket counts of UDP datagrams dropped for a full buffer."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import can
import pytest

from hil.bus import open_bus
from hil.errors import BusSetupError
from hil.transport import (
    BENCH_RCVBUF_BYTES,
    DropCounts,
    DropSampler,
    SocketDropCounter,
    UdpDropCounter,
    enlarge_receive_buffer,
    open_drop_counter,
    own_socket_inodes,
)

SENT = 200


def _inode(sock: socket.socket) -> int:
    return os.fstat(sock.fileno()).st_ino


def _overfill(rx: socket.socket, tx: socket.socket) -> int:
    """Send SENT datagrams into ``rx``'s tiny buffer; returns how many it then held."""
    for i in range(SENT):
        tx.sendto(i.to_bytes(2, "big") * 32, rx.getsockname())
    rx.setblocking(False)
    received = 0
    while True:
        try:
            rx.recv(2048)
        except BlockingIOError:
            return received
        received += 1


@pytest.mark.sealed
def test_counter_attributes_every_dropped_datagram_to_its_socket() -> None:
    """Overfill two real sockets on loopback, one named as the bench's: exact counts each.

    Sealed: the namespace then holds this test's sockets alone.
    """
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3)]
    bench_rx, peer_rx, tx = socks
    try:
        for rx in (bench_rx, peer_rx):
            rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # a few datagrams' room
            rx.bind(("127.0.0.1", 0))
        counter = UdpDropCounter(own_inodes=frozenset({_inode(bench_rx)}),
                                 tables=("/proc/net/udp",))
        before = counter.read()
        bench_received = _overfill(bench_rx, tx)
        middle = counter.read()
        peer_received = _overfill(peer_rx, tx)
        after = counter.read()
        counter.close()
    finally:
        for s in socks:
            s.close()
    assert 0 < bench_received < SENT and 0 < peer_received < SENT
    assert middle.own - before.own == SENT - bench_received
    assert middle.peers == before.peers
    assert after.own == middle.own
    assert after.peers - middle.peers == SENT - peer_received


def test_own_sockets_are_this_processes_open_sockets() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        assert _inode(s) in own_socket_inodes()
        counter = UdpDropCounter()  # default: this process's sockets, taken now
        assert _inode(s) in counter.own_inodes
        counter.close()


def test_counter_refuses_tables_it_cannot_read(tmp_path: Path) -> None:
    with pytest.raises(BusSetupError, match="none of"):
        UdpDropCounter(tables=(str(tmp_path / "absent"),))
    no_drops = tmp_path / "udp"
    no_drops.write_text("  sl  local_address rem_address   st tx_queue rx_queue inode\n")
    with pytest.raises(BusSetupError, match="has no drops column"):
        UdpDropCounter(tables=(str(no_drops),))


def test_counter_reads_the_named_columns_and_splits_by_inode(tmp_path: Path) -> None:
    header = ("   sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid"
              "  timeout inode ref pointer drops\n")

    def row(sl: int, inode: int, drops: int) -> str:
        return (f" {sl}: 0100007F:B0E9 00000000:0000 07 00000000:00000000 00:00000000 00000000"
                f"     0        0 {inode} 2 0000000000000000 {drops}\n")

    table = tmp_path / "udp"
    table.write_text(header + row(1, 11, 3) + row(2, 22, 5) + row(3, 33, 7))
    counter = UdpDropCounter(own_inodes=frozenset({11}), tables=(str(table),))
    assert counter.read() == DropCounts(own=3, peers=12)
    table.write_text(header + row(1, 11, 4) + row(2, 22, 9))  # re-read from offset 0
    assert counter.read() == DropCounts(own=4, peers=9)
    counter.close()


def test_only_udp_multicast_gets_a_counter_on_the_groups_table() -> None:
    assert open_drop_counter("socketcan", "vcan0") is None  # no bus: nothing to read
    assert open_drop_counter("virtual", "x") is None
    counter = open_drop_counter("udp_multicast", "239.74.163.2")
    assert counter is not None and counter.read().own >= 0
    counter.close()


@pytest.mark.sealed
def test_the_bench_socket_gets_its_larger_receive_buffer_on_udp_multicast() -> None:
    """As root the buffer is forced past ``net.core.rmem_max``; the kernel doubles it."""
    bus = open_bus("udp_multicast", "239.74.163.2")
    try:
        granted = enlarge_receive_buffer(bus)
        assert granted is not None
        if os.geteuid() == 0:
            assert granted >= BENCH_RCVBUF_BYTES
        with socket.socket(fileno=os.dup(bus.fileno())) as sock:
            assert sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) == granted
    finally:
        bus.shutdown()
    assert enlarge_receive_buffer(can.Bus(interface="virtual", channel="t")) is None


def test_a_socket_drop_counter_reads_its_own_socket_and_refuses_after_close() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        counter = SocketDropCounter(s.fileno())
        assert counter.read() == DropCounts(own=0, peers=0)
        counter.close()
        with pytest.raises(BusSetupError, match="closed"):
            counter.read()


def test_the_handshakes_own_drops_charge_the_first_period_the_others_do_not() -> None:
    counts = iter([(0, 7), (3, 9), (3, 9), (5, 12)])  # (own, peers) as the counter reads them
    sampler = DropSampler(lambda: next(counts))
    sampler.start_run()  # 0 own, 7 at the others' before the run: set aside
    assert sampler.sample() == (3, 2)
    assert sampler.sample() == (0, 0)
    assert sampler.sample() == (2, 3)
    nothing = DropSampler(None)
    nothing.start_run()
    assert nothing.sample() == (0, 0)
