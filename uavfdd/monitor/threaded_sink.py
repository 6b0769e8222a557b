"""A sink on its own thread: a slow sink's calls are queued and replayed in order, off the worker's path.

On live links the monitor wraps the MCAP sink in :class:`ThreadedSink`, so JSON encoding and zstd
chunks never delay an estimate.
"""

from __future__ import annotations

import enum
import threading
from collections.abc import Callable
from typing import Any

from ..samples import RawMessage
from ..sinks.base import Sink
from .feed import DropOldestQueue


class Call(enum.Enum):
    """A sink call waiting in the queue: which of the sink's methods it is."""

    ESTIMATE = enum.auto()
    ALERT = enum.auto()
    STATUS = enum.auto()
    RAW = enum.auto()
    SAMPLE = enum.auto()
    FLUSH = enum.auto()


class ThreadedSink:
    """Run a slow sink (MCAP: JSON encoding, zstd chunks) on its own thread, off the latency path.

    Calls are queued in a :class:`~uavfdd.monitor.feed.DropOldestQueue` (``maxsize`` calls; when full
    the oldest is dropped and counted in ``stats["dropped"]``) and replayed in order on the sink's thread.
    ``flush`` is queued like any call; ``close`` drains the queue, then closes the inner sink.
    When no call has come for ``idle_flush_s`` (s) after some did, the inner sink is flushed once, so an
    MCAP holds what a link sent before it went quiet without waiting for the next message.
    """

    def __init__(self, sink: Sink, maxsize: int = 65536, name: str = "sink", idle_flush_s: float = 0.5) -> None:
        self.sink = sink
        self.idle_flush_s = idle_flush_s
        self._q = DropOldestQueue(maxsize, drop=True)
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=f"uavfdd-{name}", daemon=True)
        self.errors = 0
        self.idle_flushes = 0
        self._thread.start()

    @property
    def stats(self) -> dict[str, Any]:
        inner = getattr(self.sink, "stats", None)
        return {**(inner if isinstance(inner, dict) else {}), "dropped": self._q.dropped,
                "queue_max_depth": self._q.max_depth, "errors": self.errors, "idle_flushes": self.idle_flushes}

    def on_estimate(self, payload: dict[str, Any]) -> None:
        self._q.put((Call.ESTIMATE, payload))

    def on_alert(self, payload: dict[str, Any]) -> None:
        self._q.put((Call.ALERT, payload))

    def on_status(self, payload: dict[str, Any]) -> None:
        self._q.put((Call.STATUS, payload))

    def on_raw(self, message: RawMessage) -> None:
        self._q.put((Call.RAW, message))

    def on_sample(self, sample: Any) -> None:
        self._q.put((Call.SAMPLE, sample))

    def flush(self) -> None:
        self._q.put((Call.FLUSH, None))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._q.close()
        self._thread.join()
        self.sink.close()

    def _run(self) -> None:
        s = self.sink
        calls: dict[Call, Callable[[Any], None]] = {
            Call.ESTIMATE: s.on_estimate,
            Call.ALERT: s.on_alert,
            Call.STATUS: s.on_status,
            Call.RAW: s.on_raw,
            Call.SAMPLE: s.on_sample,
            Call.FLUSH: lambda _: s.flush(),
        }
        q = self._q
        dirty = False  # calls since the last flush
        while True:
            batch = q.get_batch(1024, self.idle_flush_s)
            for call, arg in batch:
                try:
                    calls[call](arg)
                except Exception:  # noqa: BLE001 - counted; the sink keeps going
                    self.errors += 1
            if batch:
                dirty = batch[-1][0] is not Call.FLUSH
            elif q.finished:
                return
            elif dirty:
                # the link went quiet: what came last reaches the file now, not at the next message
                dirty = False
                self.idle_flushes += 1
                try:
                    s.flush()
                except Exception:  # noqa: BLE001
                    self.errors += 1
