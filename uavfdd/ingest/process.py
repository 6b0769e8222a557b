"""Where the worker's items come from: the source's events, and ingest in a child process.

:func:`source_events` is the ingest side's loop over a source (tracking the fraction of a log read).

:class:`ProcessFeed` runs that loop and the :class:`~uavfdd.ingest.Ingester` in a child process, for
``replay --fast`` of a log file. Decoding MAVLink and running the estimator are both pure-Python
CPU work, so on threads they take turns on one core (and hand the GIL back and forth per item);
in two processes they overlap. The child sends pickled batches of samples over a pipe, which
also bounds memory: when the worker falls behind, the child blocks on a full pipe. Every few
batches, and at the end, it also sends its :class:`~uavfdd.ingest.IngestStats`, so status payloads
and the summary count exactly what a threaded run counts.

The worker reads a :class:`ProcessFeed` as it reads the :class:`~uavfdd.monitor.feed.DropOldestQueue`:
both are a :class:`~uavfdd.monitor.feed.Feed` (``get_batch``, ``finished``, the depth counters), so the
estimator side is the same code.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from . import (
    BytesSource,
    DataFlashSource,
    FrameParser,
    Ingester,
    IngestError,
    IngestSettings,
    Source,
    open_source,
)
from .frames import Event


def source_events(src: Source, stop: threading.Event | None, on_progress: Callable[[float], None]) -> Iterator[Event]:
    """The source's events; for logs also reports the fraction read through ``on_progress``."""
    if isinstance(src, BytesSource):
        data, chunk = src.data, src.chunk
        parser = FrameParser(src.prefix)
        screen = src.signing.screen  # MAVLink signing, as BytesSource.events() applies it
        n = max(len(data), 1)
        for k in range(0, len(data), chunk):
            if stop is not None and stop.is_set():
                return
            on_progress(k / n)
            yield from map(screen, parser.feed(data[k : k + chunk]))
            src.info["signing"] = src.signing.as_dict()
        yield from map(screen, parser.finish())
        src.info["signing"] = src.signing.as_dict()
        on_progress(1.0)
        return
    # DFReader and the ULog source both say how far they are: ``offset`` of ``data_len``
    reader = getattr(src, "_reader", None) if isinstance(src, DataFlashSource) else (
        src if hasattr(src, "data_len") else None)
    total = float(getattr(reader, "data_len", 0) or 0)
    for i, ev in enumerate(src.events()):
        if total > 0 and i % 1024 == 0:
            on_progress(float(getattr(reader, "offset", 0)) / total)
        yield ev
    if total > 0:
        on_progress(1.0)


def child_env() -> dict[str, str]:
    """The environment for a child ``python -m uavfdd…``: ours, with this ``uavfdd`` first on its path."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])  # the directory holding the uavfdd package
    env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
    return env


# Messages from the child: (kind, items, progress, stats, text)
_OPENED, _ITEMS, _END, _ERROR = "opened", "items", "end", "error"


def _child_main() -> None:
    """``python -m uavfdd.ingest.process FD``: the child's entry. Its job (path, settings, batch size)
    arrives pickled on stdin; batches go out on the inherited pipe FD."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle; it stops us
    conn = Connection(int(sys.argv[1]), readable=False)
    path, settings, batch, stats_every = pickle.load(sys.stdin.buffer)
    _child(path, settings, conn, batch, stats_every, _Credits(sys.stdin.buffer))


class _ParentGone(Exception):
    """The pipe to the parent broke: it stopped reading."""


class _Credits:
    """Batches the child may send before the parent has taken them: :data:`CREDITS` at first, then one
    more for each byte the parent writes back on the child's stdin as it takes a batch."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream
        self._n = CREDITS

    def take(self) -> None:
        """Wait for a credit and use it (raises :class:`_ParentGone` if the parent has gone)."""
        while self._n <= 0:
            data = self._stream.read1(64)
            if not data:
                raise _ParentGone
            self._n += len(data)
        self._n -= 1


CREDITS = 2
"""Batches the child may send ahead of the parent."""


def _child(path: str, settings: IngestSettings, conn: Connection, batch: int, stats_every: int,
           credits: _Credits | None = None) -> None:
    """Open the log, ingest it, send batches. Ends quietly if the parent goes away; any other error,
    an ``OSError`` reading the log included, is reported to the parent after what was read."""
    ing = Ingester(settings)
    progress = [0.0]

    def set_progress(p: float) -> None:
        progress[0] = p

    def send(msg: tuple) -> None:
        if msg[0] == _ITEMS and credits is not None:
            credits.take()
        try:
            conn.send(msg)
        except (BrokenPipeError, EOFError, OSError) as exc:
            raise _ParentGone from exc

    try:
        try:
            src = open_source(path, settings)
        except IngestError as exc:
            send((_ERROR, [], 0.0, None, f"open: {exc}"))
            return
        ing.attach(src)
        send((_OPENED, [], 0.0, None, ""))
        buf: list[Any] = []
        sent = 0
        process = ing.process
        try:
            for ev in source_events(src, None, set_progress):
                buf.extend(process(ev))
                if len(buf) >= batch:
                    sent += 1
                    send((_ITEMS, buf, progress[0], ing.stats if sent % stats_every == 0 else None, ""))
                    buf = []
        except _ParentGone:
            raise
        except Exception as exc:  # noqa: BLE001 - report what was read, then the error
            send((_ITEMS, buf, progress[0], ing.stats, ""))
            send((_ERROR, [], progress[0], ing.stats, f"ingest: {type(exc).__name__}: {exc}"))
            return
        finally:
            with contextlib.suppress(Exception):
                src.close()
        send((_ITEMS, buf, 1.0, ing.stats, ""))
        send((_END, [], 1.0, ing.stats, ""))
    except _ParentGone:
        pass  # the parent stopped reading: nothing left to do
    finally:
        with contextlib.suppress(Exception):
            conn.close()


class ChildHandle:
    """The parent's hold on a child ``uavfdd`` process (``_proc``, a :class:`subprocess.Popen`)."""

    _proc: Any = None

    def terminate(self) -> None:
        p = self._proc
        if p is not None and p.poll() is None:
            p.terminate()

    def join(self, timeout: float) -> None:
        """Wait up to ``timeout`` s for the child to exit, then kill it."""
        p = self._proc
        if p is None:
            return
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(1.0)

    def exit_detail(self) -> str:
        """Why the child ended, as " (exit code N)" ('' while it runs). Its pipe closes just before it
        can be reaped, so this waits up to 1 s."""
        p = self._proc
        if p is None:
            return ""
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(1.0)
        return f" (exit code {p.returncode})" if p.returncode is not None else ""


class ProcessFeed(ChildHandle):
    """Ingest a log in a child process; the worker reads it like a queue (a :class:`~uavfdd.monitor.feed.Feed`).

    ``on_stats(stats)`` receives the child's :class:`~uavfdd.ingest.IngestStats` as they arrive
    (called on the reading thread). ``errors`` collects what went wrong on the child's side.
    :meth:`start` raises :class:`~uavfdd.ingest.IngestError` if the log cannot be opened.
    ``queue_size`` bounds the items on their way (the monitor's ``--queue``): the child sends batches
    of at most ``min(batch, queue_size // 4)`` items and at most :data:`CREDITS` batches ahead of the
    worker (it waits for the worker to take one before it sends the next), so with the batch the
    worker holds and the one the child builds no more than ``queue_size`` items are in flight.
    """

    drop = False
    dropped = 0
    dropped_raw = 0
    depth = 0

    def __init__(
        self,
        path: str,
        settings: IngestSettings,
        *,
        on_stats: Callable[[Any], None],
        batch: int = 2048,
        queue_size: int | None = None,
        stats_every: int = 16,
        open_timeout_s: float = 60.0,
    ) -> None:
        self.path = path
        self.settings = settings
        if queue_size is not None:
            batch = max(1, min(batch, queue_size // (CREDITS + 2)))
        self.maxsize = batch if queue_size is None else queue_size
        self.max_depth = 0
        self.progress = 0.0
        self.errors: list[str] = []
        self.ended_normally = False
        self._on_stats = on_stats
        self._batch = batch
        self._stats_every = stats_every
        self._open_timeout = open_timeout_s
        self._proc: Any = None
        self._conn: Connection | None = None
        self._done = False
        self._closed = False

    def start(self) -> None:
        """:meth:`launch`, then :meth:`wait_opened`."""
        self.launch()
        self.wait_opened()

    def launch(self) -> None:
        """Start the child: a fresh interpreter running this module, so nothing of the caller's
        ``__main__`` is re-run (as multiprocessing's spawn would). Returns at once; the caller can
        do its own setup while the child starts, then call :meth:`wait_opened`."""
        r, w = os.pipe()
        env = child_env()
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "uavfdd.ingest.process", str(w)],
                stdin=subprocess.PIPE,
                pass_fds=(w,),
                env=env,
            )
        except OSError as exc:
            os.close(r)
            raise IngestError(f"{self.path}: cannot start the ingest process: {exc}") from exc
        finally:
            os.close(w)  # the child holds the only writer: its exit is our EOF
        reader = Connection(r, writable=False)
        self._conn = reader
        assert self._proc.stdin is not None
        try:  # stdin stays open: one byte back per batch taken is the child's credit for the next
            pickle.dump((self.path, self.settings, self._batch, self._stats_every), self._proc.stdin)
            self._proc.stdin.flush()
        except OSError:
            pass  # it died already: reported by wait_opened

    def wait_opened(self) -> None:
        """Wait for the child to open the log; raises :class:`~uavfdd.ingest.IngestError` if it cannot."""
        reader = self._conn
        assert reader is not None, "launch() first"
        if not reader.poll(self._open_timeout):
            self.terminate()
            raise IngestError(f"{self.path}: ingest process did not start within {self._open_timeout:g} s")
        try:
            kind, _, _, _, text = reader.recv()
        except (EOFError, OSError) as exc:
            self.terminate()
            raise IngestError(f"{self.path}: ingest process ended before opening the log ({exc})") from exc
        if kind == _ERROR:
            self.terminate()
            raise IngestError(text.removeprefix("open: "))

    def get_batch(self, max_items: int, timeout: float) -> list[Any]:
        """The child's next batch (``max_items`` is ignored: batches are the child's size), or [] on
        timeout or at the end."""
        conn = self._conn
        if self._done or conn is None:
            return []
        if self._closed:
            self._finish()
            return []
        try:
            if not conn.poll(timeout):
                return []
            kind, items, progress, stats, text = conn.recv()
        except (EOFError, OSError):
            if not self._closed:
                self.errors.append("ingest process ended unexpectedly" + self.exit_detail())
            self._finish()
            return []
        self.progress = progress
        if kind == _ITEMS:
            self._credit()
        if stats is not None:
            self._on_stats(stats)
        if kind == _END:
            self.ended_normally = True
            self._finish()
        elif kind == _ERROR:
            self.errors.append(text)
            self._finish()
        if len(items) > self.max_depth:
            self.max_depth = len(items)
        return items

    def _credit(self) -> None:
        """Tell the child it may send one more batch."""
        stdin = self._proc.stdin if self._proc is not None else None
        if stdin is None:
            return
        try:
            stdin.write(b"\x01")
            stdin.flush()
        except (OSError, ValueError):
            pass  # the child has ended

    @property
    def finished(self) -> bool:
        return self._done

    def close(self) -> None:
        """No more items wanted (stop): the child is stopped; the reader ends at its next call."""
        self._closed = True
        self.terminate()

    abort = close


    def _finish(self) -> None:
        self._done = True
        if self._proc is not None and self._proc.stdin is not None:
            with contextlib.suppress(OSError):
                self._proc.stdin.close()
        if self._conn is not None:
            with contextlib.suppress(Exception):
                self._conn.close()
            self._conn = None
        self.join(5.0)


if __name__ == "__main__":
    _child_main()
