"""Helpers shared by the sinks: NaN-safe JSON encoding and a close guard that tolerates signal handlers.

Not part of the public API.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from .. import payloads
from ..payloads import json_safe


def encode(payload: dict[str, Any]) -> bytes:
    """``payloads.dumps`` when the payload is already clean (the normal case), else a sanitised copy.

    The bytes are therefore identical on Zenoh and in MCAP, and NaN/inf are written as ``null``.
    """
    try:
        return payloads.dumps(payload)
    except (ValueError, TypeError):
        return payloads.dumps(json_safe(payload))


class CloseGuard:
    """Serialise a sink's operations and make ``close`` idempotent and signal-safe.

    Sinks are driven by one worker thread, but ``close`` may also arrive from a signal handler that
    interrupts that very thread in the middle of a write. Re-entering the writer there would corrupt
    its state, so in that case the close is deferred: it runs as soon as the interrupted operation
    returns. From another thread, ``close`` waits for the running operation to finish.
    """

    def __init__(self, do_close: Callable[[], None]) -> None:
        self._lock = threading.RLock()
        self._do_close = do_close
        self._busy_thread: int | None = None
        self.closed = False
        self._close_pending = False

    def run(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Run one sink operation unless the sink is closed."""
        if self.closed:
            return None
        with self._lock:
            if self._busy_thread is not None:
                return None  # re-entered from a signal handler during an operation
            self._busy_thread = threading.get_ident()
            try:
                if self.closed:  # closed meanwhile (possibly by a signal just before the line above)
                    return None
                return fn(*args)
            finally:
                self._busy_thread = None
                if self._close_pending:
                    self._finish_close()

    def close(self) -> None:
        """Close once; defer if called re-entrantly from inside a running operation."""
        if self.closed:
            return
        with self._lock:
            if self.closed:
                return
            if self._busy_thread == threading.get_ident():
                self._close_pending = True
                return
            self._finish_close()

    def _finish_close(self) -> None:
        self.closed = True
        self._close_pending = False
        self._do_close()
