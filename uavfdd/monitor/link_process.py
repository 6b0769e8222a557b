"""A live MAVLink link read and decoded in a child process.

With many vehicles on one link the monitor's two pure-Python jobs, decoding MAVLink into samples and
estimating, are each a large share of a core; on two threads of one process they take turns on one
core. Here the **child** holds the link: it binds (or connects), waits for the vehicle's heartbeat,
requests rates, answers with GCS heartbeats, decodes every frame with the
:class:`~uavfdd.ingest.Ingester` onto a bounded drop-oldest queue, and a sender thread ships that
queue's contents to the parent in batches (a batch is whatever has arrived since the last one: one
item on a quiet link, hundreds on a busy one, so batching adds no wait). When the parent falls behind
and the pipe is full, the child's queue drops its oldest items and counts them: the loss is reported,
never silent. Every :data:`STATS_EVERY_S` it also sends its :class:`~uavfdd.ingest.IngestStats`.

The **parent** (:class:`LinkProcess`) reads the child's messages on the intake's thread and puts the
items on the monitor's own queue, as the in-process ingest thread does; :class:`ChildLink` is the
:class:`~uavfdd.ingest.Source` the sinks see (STATUSTEXT goes to the child, which sends it on the link).
Commands travel to the child pickled on its stdin; its end of stdin stops it.
"""

from __future__ import annotations

import collections
import contextlib
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from multiprocessing.connection import Connection
from typing import Any

from ..ingest import Ingester, IngestError, IngestSettings, IngestTimeout, LinkEvent, Source, open_link
from ..ingest.process import ChildHandle, child_env, source_events
from .feed import DropOldestQueue

STATS_EVERY_S = 0.5
"""Host seconds between the child's statistics messages."""
SEND_BATCH = 4096
"""Items the child sends in one message at most."""
POLL_S = 0.1
"""Host seconds the child's sender waits for items before it looks at the stop flag again."""

# Messages from the child, ``(kind, *payload)``:
OPENED = "opened"  # (OPENED, transport description)
ERROR = "error"  # (ERROR, text): the link could not be opened ("open: …"), or ingest failed
WAITING = "waiting"  # (WAITING, seconds waited for the heartbeat so far)
HEARD = "heard"  # (HEARD, heartbeat info dict, seconds waited)
TIMEOUT = "timeout"  # (TIMEOUT, text): no heartbeat within the wait
ITEMS = "items"  # (ITEMS, items, link events, pickled stats or None, depth, dropped, dropped raw)
END = "end"  # (END, items, link events, pickled stats, 0, dropped, dropped raw)


# ------------------------------------------------------------------------------------ child side
def _child_main() -> None:
    """``python -m uavfdd.monitor.link_process FD``: the job ``(connection, settings, wait_timeout_s,
    queue_size, drop)`` arrives pickled on stdin, then commands; messages go out on the inherited pipe FD."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):  # the parent's to handle: it stops us
        signal.signal(sig, signal.SIG_IGN)
    conn = Connection(int(sys.argv[1]), readable=False)
    connection, settings, wait_timeout_s, queue_size, drop = pickle.load(sys.stdin.buffer)
    _Child(conn, connection, settings, wait_timeout_s, queue_size, drop).run(sys.stdin.buffer)


class _Child:
    """The link, the ingester, the queue and the sender of one child process."""

    def __init__(self, conn: Connection, connection: str, settings: IngestSettings,
                 wait_timeout_s: float | None, queue_size: int, drop: bool = True) -> None:
        self.conn = conn
        self.connection = connection
        self.settings = settings
        self.wait_timeout_s = wait_timeout_s
        self.stop = threading.Event()
        self.queue = DropOldestQueue(queue_size, drop=drop)
        self.ingester = Ingester(settings)
        self.source: Any = None
        self._send_lock = threading.Lock()
        self._events: collections.deque[LinkEvent] = collections.deque()
        """Link events for the parent: never dropped, unlike the items."""
        self._stats: bytes | None = None
        """The latest statistics, pickled on the reader thread (which alone changes them)."""

    def send(self, msg: tuple) -> bool:
        """Send one message; False once the parent has gone (then everything stops)."""
        try:
            with self._send_lock:
                self.conn.send(msg)
            return True
        except (BrokenPipeError, EOFError, OSError):
            self._halt()
            return False

    def _halt(self) -> None:
        """Stop reading: the parent has gone or asked. A reader waiting for room in the queue gives up."""
        self.stop.set()
        self.queue.abort()
        if self.source is not None:
            with contextlib.suppress(Exception):
                self.source.close()

    def run(self, commands: Any) -> None:
        try:
            try:
                self.source = open_link(self.connection, self.settings, stop=self.stop)
            except IngestError as exc:
                self.send((ERROR, f"open: {exc}"))
                return
            self.send((OPENED, self.source.transport.description))
            threading.Thread(target=self._commands, args=(commands,), name="uavfdd-link-commands",
                             daemon=True).start()
            sender = threading.Thread(target=self._sender, name="uavfdd-link-sender", daemon=True)
            sender.start()
            failure = ""
            try:
                if self._heard():
                    self._read()
            except Exception as exc:  # noqa: BLE001 - reported to the parent after what was read
                failure = f"ingest: {type(exc).__name__}: {exc}"
            finally:
                self.queue.close()
            sender.join()
            if failure:
                self.send((ERROR, failure))
            elif not self._sender_failed:
                q = self.queue
                self.send((END, [], self._take_events(), pickle.dumps(self.ingester.stats), 0, q.dropped,
                           q.dropped_raw))
        finally:
            if self.source is not None:
                with contextlib.suppress(Exception):
                    self.source.close()
            with contextlib.suppress(Exception):
                self.conn.close()

    def _heard(self) -> bool:
        """Wait for the vehicle's heartbeat, telling the parent; False if stopped or timed out."""
        src = self.source
        if src.target is not None:
            return True
        t0 = time.monotonic()
        try:
            src.wait_heartbeat(self.wait_timeout_s, lambda elapsed: self.send((WAITING, elapsed)))
        except IngestTimeout as exc:
            self.send((TIMEOUT, str(exc)))
            return False
        except IngestError:
            if self.stop.is_set():
                return False
            raise
        self.send((HEARD, src.info.get("heartbeat") or {}, time.monotonic() - t0))
        return True

    def _read(self) -> None:
        """Link events → samples and raw records → the queue; the link events themselves, and every
        :data:`STATS_EVERY_S` the statistics, to the sender."""
        ing, q, stop = self.ingester, self.queue, self.stop
        ing.attach(self.source)
        process, put = ing.process, q.put
        next_stats = 0.0
        for ev in source_events(self.source, stop, lambda p: None):
            if stop.is_set():
                break
            if isinstance(ev, LinkEvent):
                self._events.append(ev)
            for item in process(ev):
                if not put(item):
                    return
            now = time.monotonic()
            if now >= next_stats:
                self._stats, next_stats = pickle.dumps(ing.stats), now + STATS_EVERY_S

    def _take_events(self) -> list[LinkEvent]:
        events = self._events
        return [events.popleft() for _ in range(len(events))]

    _sender_failed = False

    def _sender(self) -> None:
        """The queue's contents and the link events → the parent, as they come, with the latest statistics.
        Should sending fail for another reason than the parent's going, the parent is told and reading stops."""
        q = self.queue
        try:
            while True:
                items = q.get_batch(SEND_BATCH, POLL_S)
                events = self._take_events()
                stats, self._stats = self._stats, None
                if (items or events or stats is not None) and not self.send(
                        (ITEMS, items, events, stats, q.depth, q.dropped, q.dropped_raw)):
                    return
                if not items and q.finished:
                    return
        except Exception as exc:  # noqa: BLE001 - reported; the queue's items are then lost, and said so
            self._sender_failed = True
            self._halt()
            self.send((ERROR, f"link process: sending to the monitor failed: {type(exc).__name__}: {exc}"))

    def _commands(self, stream: Any) -> None:
        """The parent's commands: ``("statustext", severity, text)``, ``("stop",)``; stdin's end stops."""
        while True:
            try:
                cmd = pickle.load(stream)
            except Exception:  # noqa: BLE001 - EOF or a broken pipe: the parent has gone or stops us
                cmd = ("stop",)
            if cmd[0] == "statustext":
                self.source.send_statustext(cmd[1], cmd[2])
            elif cmd[0] == "stop":
                self._halt()  # what the queue holds is still sent; a reader waiting for room gives up
                return


# ------------------------------------------------------------------------------------ parent side
class LinkProcess(ChildHandle):
    """The parent's handle on the child that reads a live link: :meth:`launch`, :meth:`wait_opened`,
    :meth:`messages` (on one thread), :meth:`send_statustext` (any thread), :meth:`stop`, :meth:`join`.

    ``queue_size`` bounds the child's queue; ``drop``: a full one drops its oldest item (else the
    child stops reading until there is room, and the socket's buffer takes the excess)."""

    def __init__(self, connection: str, settings: IngestSettings, *, wait_timeout_s: float | None,
                 queue_size: int, drop: bool = True, open_timeout_s: float = 60.0) -> None:
        self.connection = connection
        self.settings = settings
        self.description = connection
        self._job = (connection, settings, wait_timeout_s, queue_size, drop)
        self._open_timeout = open_timeout_s
        self._proc: Any = None
        self._conn: Connection | None = None
        self._lock = threading.Lock()
        self._stopping = False
        self.depth = 0
        """Items waiting in the child's queue when it last sent."""

    def launch(self) -> None:
        """Start the child (a fresh interpreter running this module); returns at once."""
        r, w = os.pipe()
        try:
            self._proc = subprocess.Popen([sys.executable, "-m", "uavfdd.monitor.link_process", str(w)],
                                          stdin=subprocess.PIPE, pass_fds=(w,), env=child_env(),
                                          start_new_session=True)  # a terminal's signals are the parent's
        except OSError as exc:
            os.close(r)
            raise IngestError(f"{self.connection}: cannot start the link process: {exc}") from exc
        finally:
            os.close(w)  # the child holds the only writer: its exit is our EOF
        self._conn = Connection(r, writable=False)
        self._command(self._job)

    def wait_opened(self) -> None:
        """Wait for the child to open the link; raises :class:`~uavfdd.ingest.IngestError` if it cannot
        (a port in use, an unknown host)."""
        conn = self._conn
        assert conn is not None, "launch() first"
        try:
            if not conn.poll(self._open_timeout):
                raise IngestError(f"{self.connection}: link process did not start within {self._open_timeout:g} s")
            msg = conn.recv()
        except (EOFError, OSError) as exc:
            self.terminate()
            raise IngestError(f"{self.connection}: link process ended before opening the link ({exc})") from exc
        except IngestError:
            self.terminate()
            raise
        if msg[0] == ERROR:
            self.terminate()
            raise IngestError(msg[1].removeprefix("open: "))
        self.description = msg[1]

    def messages(self) -> Iterator[tuple]:
        """The child's messages after ``opened``, until it ends (its last is ``end``, ``error`` or
        ``timeout``; none if it died, which :meth:`exit_detail` then explains)."""
        conn = self._conn
        assert conn is not None
        while True:
            try:
                yield conn.recv()
            except (EOFError, OSError):
                return

    def send_statustext(self, severity: int, text: str) -> bool:
        """STATUSTEXT on the link, sent by the child (False once it has gone)."""
        return self._command(("statustext", int(severity), str(text)))

    def _command(self, cmd: tuple) -> bool:
        stdin = self._proc.stdin if self._proc is not None else None
        if stdin is None:
            return False
        with self._lock:
            try:
                pickle.dump(cmd, stdin)
                stdin.flush()
                return True
            except (OSError, ValueError):
                return False

    def stop(self) -> None:
        """Ask the child to close the link and send what it holds (idempotent)."""
        if not self._stopping:
            self._stopping = True
            self._command(("stop",))
            with self._lock, contextlib.suppress(OSError, ValueError):
                if self._proc is not None and self._proc.stdin is not None:
                    self._proc.stdin.close()

    def join(self, timeout: float) -> None:
        """Wait up to ``timeout`` s for the child to exit, then kill it; close the pipe."""
        super().join(timeout)
        if self._conn is not None:
            with contextlib.suppress(OSError):
                self._conn.close()


class ChildLink(Source):
    """The :class:`~uavfdd.ingest.Source` the sinks see for a link a child process reads: STATUSTEXT
    goes through the child; closing it stops the child."""

    live = True

    def __init__(self, process: LinkProcess) -> None:
        self.connection = process.connection
        super().__init__()
        self.process = process
        self.info["transport"] = process.description

    def events(self) -> Iterator[Any]:  # pragma: no cover - the intake reads the child, not this
        raise NotImplementedError("a child process reads this link")

    def send_statustext(self, severity: int, text: str) -> bool:
        return self.process.send_statustext(severity, text)

    def close(self) -> None:
        super().close()
        self.process.stop()


if __name__ == "__main__":
    _child_main()
