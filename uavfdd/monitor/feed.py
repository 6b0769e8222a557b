"""What the worker reads its items from: the :class:`Feed` protocol, and the bounded queue.

Two things implement :class:`Feed`: :class:`DropOldestQueue`, which the ingest thread fills, and
:class:`~uavfdd.ingest.process.ProcessFeed`, which reads a child process's batches (``replay --fast``).
The worker takes items in batches and reads the depth counters for status payloads, the same
code for both.
"""

from __future__ import annotations

import collections
import threading
from typing import Any, Protocol

from ..samples import RawMessage


class Feed(Protocol):
    """Items (samples and raw records) in batches, and the counters status payloads report."""

    @property
    def maxsize(self) -> int:
        """Items the feed holds at most (the queue bound, or the child's batch size)."""

    @property
    def drop(self) -> bool:
        """True if a full feed drops its oldest item, False if its producer waits (lossless)."""

    @property
    def depth(self) -> int:
        """Items waiting now."""

    @property
    def max_depth(self) -> int:
        """Most items that were ever waiting at once."""

    @property
    def dropped(self) -> int:
        """Items dropped because the feed was full."""

    @property
    def dropped_raw(self) -> int:
        """Of :attr:`dropped`, the raw records."""

    @property
    def finished(self) -> bool:
        """No item is left and none will come."""

    def get_batch(self, max_items: int, timeout: float) -> list[Any]:
        """The next items (at most ``max_items``); waits up to ``timeout`` s for one ([] on timeout or
        at the end)."""

    def close(self) -> None:
        """No more items will be put (or, for a child process, wanted)."""

    def abort(self) -> None:
        """Stop for good, releasing a producer that waits for room."""


class DropOldestQueue:
    """Bounded FIFO between the ingest thread and the worker (a :class:`Feed`).

    ``put`` on a full queue drops the oldest item (``drop=True``, counted in :attr:`dropped`) or
    waits for room (``drop=False``; returns False if the queue is aborted meanwhile). The consumer
    takes items in batches with :meth:`get_batch`. ``close()`` says no more items will come.

    While the consumer is not ready yet (the estimator's kernels are being compiled), :meth:`hold`
    lets the queue grow to a larger bound, so a live link loses nothing meanwhile; after
    :meth:`release` the bound comes back down to ``maxsize`` as the consumer catches up (never below
    the backlog plus ``maxsize``, so nothing held is dropped).
    """

    def __init__(self, maxsize: int, drop: bool = True) -> None:
        if maxsize < 1:
            raise ValueError("queue size must be >= 1")
        self.maxsize = maxsize
        self.drop = drop
        self._items: collections.deque[Any] = collections.deque()
        self._cond = threading.Condition(threading.Lock())
        self._closed = False
        self._aborted = False
        self._bound = maxsize  # the bound now: maxsize, or larger while held
        self._releasing = False
        self.put_count = 0
        self.dropped = 0
        self.dropped_raw = 0
        self.max_depth = 0

    @property
    def depth(self) -> int:
        return len(self._items)

    def hold(self, bound: int) -> None:
        """Let the queue grow to ``bound`` items (at least ``maxsize``) until :meth:`release`."""
        with self._cond:
            self._bound = max(int(bound), self.maxsize)
            self._releasing = False
            self._cond.notify_all()

    def release(self) -> None:
        """The consumer is ready: the bound returns to ``maxsize`` as it catches up."""
        with self._cond:
            self._releasing = True
            self._shrink()

    def _shrink(self) -> None:
        if self._releasing:
            self._bound = max(self.maxsize, min(self._bound, len(self._items) + self.maxsize))
            if self._bound == self.maxsize:
                self._releasing = False

    def put(self, item: Any) -> bool:
        with self._cond:
            if self._aborted:
                return False
            if len(self._items) >= self._bound:
                if self.drop:
                    self._drop_oldest()
                else:
                    while len(self._items) >= self._bound and not self._aborted:
                        self._cond.wait(0.1)
                    if self._aborted:
                        return False
            self._items.append(item)
            self.put_count += 1
            n = len(self._items)
            if n > self.max_depth:
                self.max_depth = n
            self._cond.notify_all()
        return True

    def put_many(self, items: list[Any]) -> int:
        """:meth:`put` each of ``items`` in order, under one lock; returns how many were put (fewer
        than all only if the queue is aborted meanwhile)."""
        if not self.drop:
            for k, item in enumerate(items):
                if not self.put(item):
                    return k
            return len(items)
        with self._cond:
            if self._aborted:
                return 0
            queue, bound = self._items, self._bound
            for item in items:
                if len(queue) >= bound:
                    self._drop_oldest()
                queue.append(item)
            self.put_count += len(items)
            if len(queue) > self.max_depth:  # the depth only grows within the batch
                self.max_depth = len(queue)
            self._cond.notify_all()
        return len(items)

    def _drop_oldest(self) -> None:
        """Drop the oldest item and count it (the lock held)."""
        if isinstance(self._items.popleft(), RawMessage):
            self.dropped_raw += 1
        self.dropped += 1

    def count_dropped(self, items: int, raw: int = 0) -> None:
        """Items dropped before they reached this queue (a child process's own queue), ``raw`` of them
        raw records: counted with this queue's."""
        if items or raw:
            with self._cond:
                self.dropped += items
                self.dropped_raw += raw

    def get_batch(self, max_items: int, timeout: float) -> list[Any]:
        """Up to ``max_items`` items; waits up to ``timeout`` for the first one ([] on timeout or end)."""
        with self._cond:
            if not self._items and not self._closed:
                self._cond.wait(timeout)
            items = self._items
            n = min(len(items), max_items)
            out = [items.popleft() for _ in range(n)]
            if n:
                self._shrink()
                self._cond.notify_all()
            return out

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def abort(self) -> None:
        """Unblock a waiting producer for good (used when stopping)."""
        with self._cond:
            self._aborted = True
            self._closed = True
            self._cond.notify_all()

    @property
    def finished(self) -> bool:
        return self._closed and not self._items
