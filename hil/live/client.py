"""A minimal Foxglove WebSocket client: the subscribing side of the protocol.

Enough of the protocol (https://github.com/foxglove/ws-protocol) to check and
measure the live view without the Foxglove app: connect with the
``foxglove.sdk.v1`` subprotocol, read ``serverInfo`` and ``advertise``,
subscribe to chosen topics as they are advertised, and collect ``messageData``
(opcode 1: subscription id u32, log time u64, payload) and ``time``
(opcode 2) until the server goes away. The tests and
``benchmarks/live_cost.py`` use it; it speaks through ``websockets``.

A subscription the server refuses with "Unknown channel ID: N" for a channel it has
just advertised is sent again (``RESUBSCRIBE_AFTER_S`` later, at most
``MAX_RESUBSCRIBES`` times): foxglove-sdk 0.30 queues a channel's advertisement before
it records the channel as advertised to that client (``advertise_channels`` in
``connected_client.rs``), so a client that answers quickly, on a loaded machine, can
subscribe in between and be refused. Seen in CI: every message of ``/can/tx`` (once
``/plant/state``) missing from a live run's viewer, the others complete.
"""

from __future__ import annotations

import contextlib
import json
import struct
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from typing import Any

from hil.errors import LiveError

SUBPROTOCOL = "foxglove.sdk.v1"
_OP_MESSAGE_DATA = 1
_OP_TIME = 2
_HEAD = struct.Struct("<BIQ")  # opcode, subscription id, log time
UNKNOWN_CHANNEL = "Unknown channel ID: "  # foxglove-sdk's refusal of a subscription
RESUBSCRIBE_AFTER_S = 0.05
MAX_RESUBSCRIBES = 5


@dataclass(frozen=True)
class LiveMessage:
    topic: str
    log_time_ns: int
    data: bytes


@dataclass
class Session:
    """What one client saw: the advertised channels, the messages, the time broadcasts."""

    channels: dict[int, dict[str, object]] = field(default_factory=dict)
    messages: list[LiveMessage] = field(default_factory=list)
    times_ns: list[int] = field(default_factory=list)
    server_info: dict[str, object] = field(default_factory=dict)
    # the server's other text messages (``status``, ``unadvertise``, ...), as received
    notices: list[dict[str, Any]] = field(default_factory=list)


def connect(url: str, timeout_s: float) -> Any:
    """A ``websockets`` sync connection (use it in ``with``), retried until ``timeout_s``
    (the server may not listen yet)."""
    from websockets.sync.client import connect as ws_connect
    from websockets.typing import Subprotocol

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return ws_connect(url, subprotocols=[Subprotocol(SUBPROTOCOL)], open_timeout=2.0,
                              max_size=None)
        except OSError as exc:
            if time.monotonic() > deadline:
                raise LiveError(f"no Foxglove server at {url} within {timeout_s} s: "
                                f"{exc}") from exc
            time.sleep(0.05)


def collect(url: str, topics: Collection[str] | Callable[[str], bool], *,
            connect_timeout_s: float = 60.0, idle_timeout_s: float = 60.0,
            stuck_until: Callable[[], bool] | None = None) -> Session:
    """Subscribe to ``topics`` (names, or a predicate on the topic) and collect until the
    server closes the connection (the end of the run).

    With ``stuck_until``, a stuck viewer: it subscribes to every wanted topic
    advertised in its first second, then stops reading (``websockets`` stops
    taking data off the socket once its queue is full, so the kernel buffers
    and then the server's queue fill) until ``stuck_until()`` is true.
    """
    from websockets.exceptions import ConnectionClosed

    wanted = topics if callable(topics) else (lambda t: t in topics)
    session = Session()
    # the server closing the connection is the end of the run
    with connect(url, connect_timeout_s) as ws, contextlib.suppress(ConnectionClosed):
        _read(ws, url, wanted, session, idle_timeout_s, stuck_until)
    return session


def _read(ws: Any, url: str, wanted: Callable[[str], bool], session: Session,
          idle_timeout_s: float, stuck_until: Callable[[], bool] | None) -> None:
    subs: dict[int, str] = {}
    sub_of_channel: dict[int, int] = {}
    retries: dict[int, int] = {}
    next_sub = 1
    stop_reading_at = time.monotonic() + 1.0
    while True:
        if stuck_until is not None and time.monotonic() > stop_reading_at:
            while not stuck_until():
                time.sleep(0.1)
            return
        try:
            frame = ws.recv(timeout=idle_timeout_s)
        except TimeoutError:
            raise LiveError(f"{url}: nothing received for {idle_timeout_s} s") from None
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg.get("op") == "serverInfo":
                session.server_info = msg
            elif msg.get("op") == "advertise":
                new = []
                for ch in msg["channels"]:
                    session.channels[ch["id"]] = ch
                    if wanted(ch["topic"]):
                        subs[next_sub] = ch["topic"]
                        sub_of_channel[ch["id"]] = next_sub
                        new.append({"id": next_sub, "channelId": ch["id"]})
                        next_sub += 1
                if new:
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
            else:
                session.notices.append(msg)
                _resubscribe_if_refused(ws, msg, sub_of_channel, retries)
            continue
        if frame[0] == _OP_MESSAGE_DATA:
            _, sub_id, log_ns = _HEAD.unpack_from(frame)
            session.messages.append(LiveMessage(subs[sub_id], log_ns, bytes(frame[_HEAD.size:])))
        elif frame[0] == _OP_TIME:
            session.times_ns.append(struct.unpack_from("<Q", frame, 1)[0])



def _resubscribe_if_refused(ws: Any, msg: dict[str, Any], sub_of_channel: dict[int, int],
                            retries: dict[int, int]) -> None:
    """Subscribe again to a channel the server just refused as unknown (module docstring)."""
    text = str(msg.get("message", ""))
    if msg.get("op") != "status" or not text.startswith(UNKNOWN_CHANNEL):
        return
    try:
        channel_id = int(text[len(UNKNOWN_CHANNEL):])
    except ValueError:
        return
    sub_id = sub_of_channel.get(channel_id)
    if sub_id is None or retries.get(channel_id, 0) >= MAX_RESUBSCRIBES:
        return
    retries[channel_id] = retries.get(channel_id, 0) + 1
    time.sleep(RESUBSCRIBE_AFTER_S)
    ws.send(json.dumps({"op": "subscribe",
                        "subscriptions": [{"id": sub_id, "channelId": channel_id}]}))
