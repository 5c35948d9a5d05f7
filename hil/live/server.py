"""A Foxglove WebSocket server that mirrors the channels of a run's MCAP.

:class:`LiveServer` wraps ``foxglove-sdk``'s server (its own Rust threads, a
private ``foxglove.Context``): a channel is added with the same topic,
message encoding and schema as the MCAP channel it mirrors, and each message
is published with its MCAP log time (the sim time in ns). The SDK queues at
most ``message_backlog`` messages per client and drops the oldest when a
client does not read, so a slow or stuck viewer loses messages and never
holds up the publisher. With the ``time`` capability the server also
broadcasts the sim time, which Foxglove uses as the live playback time.

A known SDK race (foxglove-sdk 0.30, ``advertise_channels`` queues the advertisement
before it records the channel as advertised): a viewer that subscribes within that
instant is refused with a status error "Unknown channel ID: N" and gets nothing of that
channel. :mod:`hil.live.client` subscribes again; in the Foxglove app, re-select the
topic (the app shows the error).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Mapping
from typing import Any

import foxglove
from foxglove.websocket import ServerListener

from hil.errors import LiveError
from hil.live.address import LiveAddress

log = logging.getLogger(__name__)

DEFAULT_BACKLOG = 1024  # messages queued per client before the oldest is dropped (SDK default)


class _Listener(ServerListener):
    """The SDK's ``ServerListener``: notes that a viewer subscribed."""

    def __init__(self, subscribed: threading.Event) -> None:
        self._subscribed = subscribed

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._subscribed.set()


class LiveServer:
    """A Foxglove WebSocket server whose channels mirror MCAP channels (see the module doc).

    Lifecycle: construct (binds the port, or raises :class:`LiveError`), then
    :meth:`add_channel` and :meth:`publish` in any order, :meth:`close` at the end.
    A channel is known by the MCAP channel id it mirrors.
    """

    def __init__(self, address: LiveAddress, *, name: str,
                 message_backlog: int = DEFAULT_BACKLOG) -> None:
        self._context = foxglove.Context()
        self.subscribed = threading.Event()  # set at a viewer's first subscription
        try:
            self._server = foxglove.start_server(
                name=name, host=address.host, port=address.port, context=self._context,
                capabilities=[foxglove.Capability.Time], message_backlog_size=message_backlog,
                server_listener=_Listener(self.subscribed))
        except RuntimeError as exc:  # the SDK's FoxgloveError: bind failures and the like
            raise LiveError(f"--live {address.host}:{address.port}: cannot serve: {exc}") from exc
        self.address = address
        self.port: int = self._server.port
        self.url = address.url(self.port)
        self._channels: dict[int, Any] = {}
        self.messages_published = 0
        self._closed = False

    def add_channel(self, channel_id: int, topic: str, message_encoding: str, *,
                    schema_name: str, schema_encoding: str, schema_data: bytes,
                    metadata: Mapping[str, str] | None = None) -> None:
        """Advertise a channel to every client (and to clients that connect later)."""
        schema = foxglove.Schema(name=schema_name, encoding=schema_encoding,
                                       data=schema_data)
        self._channels[channel_id] = foxglove.Channel(
            topic, schema=schema, message_encoding=message_encoding, context=self._context,
            metadata=dict(metadata or {}))

    def publish(self, channel_id: int, log_time_ns: int, data: bytes) -> None:
        """Send one message to the clients subscribed to its channel (never blocks)."""
        self._channels[channel_id].log(data, log_time=log_time_ns)
        self.messages_published += 1

    def broadcast_time(self, time_ns: int) -> None:
        self._server.broadcast_time(time_ns)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                for channel in self._channels.values():
                    channel.close()
            finally:
                self._server.stop()
