"""A live Foxglove view: the Foxglove SDK's WebSocket server streaming the flight's topics as they come.

``uavfdd monitor|replay|demo --foxglove [HOST:]PORT`` starts it (loopback, ``127.0.0.1``, unless a
host is given); Foxglove connects with "Open connection → Foxglove WebSocket → ws://HOST:PORT" and
shows the same topics the MCAP file holds (:mod:`~uavfdd.sinks.topics`), on the vehicle clock.
The server is Foxglove's own (``foxglove-sdk``, the ``foxglove.websocket.v1`` protocol): it
advertises the channels, sends only what a client subscribed to, and keeps at most ``backlog``
messages per slow client (dropping the oldest), so a stalled viewer never holds the monitor up.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import foxglove

from .. import __version__
from ..samples import RawMessage
from .base import BaseSink
from .topics import Topics

_ADDRESS_RE = re.compile(r"^(?:(?P<host>\[[0-9a-fA-F:.]+\]|[^:\s]+):)?(?P<port>\d{1,5})$")


@dataclass(frozen=True)
class FoxgloveSettings:
    """``[foxglove]`` settings: the live WebSocket server. ``listen`` empty: no server.

    ``listen``: ``[HOST:]PORT`` (``8765``, ``127.0.0.1:8765``, ``0.0.0.0:8765`` for every interface;
    port 0 picks a free one). ``backlog``: messages queued per client at most. ``raw_telemetry``:
    stream the raw ``/mavlink/<NAME>`` topics too.
    """

    listen: str = ""
    backlog: int = 1024
    raw_telemetry: bool = True

    def __post_init__(self) -> None:
        if self.listen:
            self.address()
        if self.backlog < 1:
            raise ValueError(f"[foxglove].backlog must be >= 1, got {self.backlog}")

    def address(self) -> tuple[str, int]:
        """``(host, port)`` of :attr:`listen` (host ``127.0.0.1`` when only a port is given)."""
        m = _ADDRESS_RE.match(self.listen.strip())
        port = int(m.group("port")) if m else -1
        if m is None or not 0 <= port <= 65535:
            raise ValueError(f"[foxglove].listen: expected [HOST:]PORT, e.g. 8765 or 127.0.0.1:8765, got {self.listen!r}")
        host = (m.group("host") or "127.0.0.1").strip("[]")
        return host, port


class FoxgloveLiveSink(BaseSink):
    """Stream the monitor's outputs to Foxglove over WebSocket (see the module docstring).

    :attr:`port` is the port listened on (the one picked when ``listen`` asked for port 0).
    """

    def __init__(self, settings: FoxgloveSettings) -> None:
        host, port = settings.address()
        self.settings = settings
        self._context = foxglove.Context()
        self.topics = Topics(self._context)
        self._server = foxglove.start_server(name=f"uavfdd {__version__}", host=host, port=port,
                                             context=self._context, message_backlog_size=settings.backlog)
        self.host = host
        self.port = self._server.port
        self._closed = False

    @property
    def url(self) -> str:
        """Where Foxglove connects: ``ws://HOST:PORT``."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    @property
    def stats(self) -> dict[str, Any]:
        return dict(self.topics.stats)

    def on_estimate(self, payload: dict[str, Any]) -> None:
        if not self._closed:
            self.topics.estimate(payload)

    def on_alert(self, payload: dict[str, Any]) -> None:
        if not self._closed:
            self.topics.alert(payload)

    def on_status(self, payload: dict[str, Any]) -> None:
        if not self._closed:
            self.topics.status(payload)

    def on_sample(self, sample: Any) -> None:
        if not self._closed:
            self.topics.sample(sample)

    def on_raw(self, message: RawMessage) -> None:
        if self.settings.raw_telemetry and not self._closed:
            self.topics.raw(message)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._server.stop()
        self.topics.close()
