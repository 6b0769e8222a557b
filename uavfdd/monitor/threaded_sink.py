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
    The first exception the inner sink raises is raised again on the caller's next call (or at
    ``close``), so the pipeline counts and reports it as it would for the sink on its own thread.
    """

    def __init__(self, sink: Sink, maxsize: int = 65536, name: str = "sink", idle_flush_s: float = 0.5) -> None:
        self.sink = sink
        self.idle_flush_s = idle_flush_s
        self._q = DropOldestQueue(maxsize, drop=True)
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=f"uavfdd-{name}", daemon=True)
        self.errors = 0
        self.idle_flushes = 0
        self._error: BaseException | None = None  # the first failure, until the caller has seen it
        self._error_lock = threading.Lock()
        self._thread.start()

    @property
    def stats(self) -> dict[str, Any]:
        inner = getattr(self.sink, "stats", None)
        return {**(inner if isinstance(inner, dict) else {}), "dropped": self._q.dropped,
                "queue_max_depth": self._q.max_depth, "errors": self.errors, "idle_flushes": self.idle_flushes}

    def on_estimate(self, payload: dict[str, Any]) -> None:
        self._put(Call.ESTIMATE, payload)

    def on_alert(self, payload: dict[str, Any]) -> None:
        self._put(Call.ALERT, payload)

    def on_status(self, payload: dict[str, Any]) -> None:
        self._put(Call.STATUS, payload)

    def on_raw(self, message: RawMessage) -> None:
        self._put(Call.RAW, message)

    def on_sample(self, sample: Any) -> None:
        self._q.put((Call.SAMPLE, sample))

    def flush(self) -> None:
        self._put(Call.FLUSH, None)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._q.close()
        self._thread.join()
        try:
            self.sink.close()
        finally:
            self._raise_failure()

    def _put(self, call: Call, arg: Any) -> None:
        self._raise_failure()
        self._q.put((call, arg))

    def _raise_failure(self) -> None:
        """Raise the inner sink's first failure, once."""
        with self._error_lock:
            exc, self._error = self._error, None
        if exc is not None:
            raise exc

    def _note(self, exc: BaseException, seen: list[bool]) -> None:
        self.errors += 1
        if not seen[0]:
            seen[0] = True
            with self._error_lock:
                self._error = exc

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
        seen = [False]  # the first failure was handed on
        while True:
            batch = q.get_batch(1024, self.idle_flush_s)
            for call, arg in batch:
                try:
                    calls[call](arg)
                except Exception as exc:  # noqa: BLE001 - counted and handed on; the sink keeps going
                    self._note(exc, seen)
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
                except Exception as exc:  # noqa: BLE001
                    self._note(exc, seen)
