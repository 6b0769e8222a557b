"""A minimal Foxglove WebSocket client (the SDK's ``foxglove.sdk.v1`` protocol) for the tests, on the
``websockets`` package, and a decoder for the SDK's protobuf schemas (``foxglove.Log``,
``foxglove.LocationFix``)."""

from __future__ import annotations

import asyncio
import json
import struct
from dataclasses import dataclass, field
from typing import Any

import websockets

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # binary opcode: u8 opcode, u32 subscription id, u64 log time (ns), payload


@dataclass
class Received:
    topic: str
    log_time: int
    data: bytes


@dataclass
class FoxgloveClient:
    """Connects, subscribes to every channel advertised (now and later), and keeps what arrives."""

    url: str
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)
    messages: list[Received] = field(default_factory=list)
    server_info: dict[str, Any] = field(default_factory=dict)
    _subs: dict[int, str] = field(default_factory=dict)

    async def run(self, seconds: float, until_closed: bool = True) -> None:
        """Receive for up to ``seconds`` (less if the server goes away and ``until_closed``)."""
        async with websockets.connect(self.url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            loop = asyncio.get_running_loop()
            end = loop.time() + seconds
            while (left := end - loop.time()) > 0:
                try:
                    frame = await asyncio.wait_for(ws.recv(), left)
                except (asyncio.TimeoutError, websockets.ConnectionClosed):
                    if until_closed:
                        return
                    raise
                if isinstance(frame, bytes):
                    op, sub, t = struct.unpack_from("<BIQ", frame)
                    if op == MESSAGE_DATA:
                        self.messages.append(Received(self._subs[sub], t, frame[13:]))
                    continue
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    self.server_info = msg
                elif msg["op"] == "advertise":
                    new = []
                    for ch in msg["channels"]:
                        self.channels[ch["id"]] = ch
                        sub_id = len(self._subs) + 1
                        self._subs[sub_id] = ch["topic"]
                        new.append({"id": sub_id, "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))

    def topics(self) -> set[str]:
        return {c["topic"] for c in self.channels.values()}

    def on(self, topic: str) -> list[Received]:
        return [m for m in self.messages if m.topic == topic]


def protobuf_class(schema_name: str, schema_data: bytes) -> Any:
    """The message class of a protobuf schema as MCAP / the WebSocket advertise it (a
    FileDescriptorSet)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def decode_sdk(schema_name: str, data: bytes) -> Any:
    """A message of one of the SDK's schemas (``foxglove.Log``, ``foxglove.LocationFix``) decoded."""
    import foxglove.messages as fm

    schema = getattr(fm, schema_name.removeprefix("foxglove.")).get_schema()
    return protobuf_class(schema.name, schema.data).FromString(data)
