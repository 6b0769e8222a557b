"""What the monitor says about itself while it runs: waiting for a vehicle, compiling the estimator, the
link going and coming back, a sink failing.

A :class:`Notice` is posted from any thread (the ingest thread, the warm-up, the worker) to the run's
:class:`NoticeBoard`; the worker takes them and hands each to the sinks that have an ``on_notice``
(the console prints them: on a terminal ``ongoing`` ones update its status line, other ones are lines
of their own).
"""

from __future__ import annotations

import collections
import threading
from dataclasses import dataclass

INFO = "info"
WARNING = "warning"
ERROR = "error"
LEVELS = (INFO, WARNING, ERROR)


@dataclass(frozen=True)
class Notice:
    """One thing to tell the operator.

    ``kind``: what it is about (``waiting``, ``connected``, ``compiling``, ``ready``, ``link``, ``sink``,
    ``ingest``). ``ongoing``: a state that lasts and is re-posted with fresh text (e.g. the seconds
    spent waiting), shown in place on a terminal rather than as a new line each time.
    """

    kind: str
    text: str
    level: str = INFO
    ongoing: bool = False

    def __post_init__(self) -> None:
        if self.level not in LEVELS:
            raise ValueError(f"notice level must be one of {LEVELS}, got {self.level!r}")


class NoticeBoard:
    """Notices waiting for the worker, posted from any thread (at most ``maxlen`` are kept)."""

    def __init__(self, maxlen: int = 1000) -> None:
        self._items: collections.deque[Notice] = collections.deque(maxlen=maxlen)
        self._lock = threading.Lock()

    def post(self, notice: Notice) -> None:
        with self._lock:
            self._items.append(notice)

    def take(self) -> list[Notice]:
        """Every notice posted since the last call, oldest first."""
        with self._lock:
            out = list(self._items)
            self._items.clear()
        return out
