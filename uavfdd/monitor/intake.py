"""The ingest side of the pipeline: where the worker's items come from.

Either an **ingest thread** reads the source (a live MAVLink link or a log), turns records into typed
samples with :class:`~uavfdd.ingest.Ingester`, and puts samples and raw records (for MCAP) on a
bounded :class:`~uavfdd.monitor.feed.DropOldestQueue`: on a live link a full queue drops its
*oldest* item (counted as ``dropped``; memory never grows), for a log the thread waits instead, so
a replay is lossless, and a replay that is not ``fast`` is paced on the vehicle clock. Or, for a
``fast`` replay of a log file, a child process decodes it (:class:`~uavfdd.ingest.process.ProcessFeed`).
The worker reads either as a :class:`~uavfdd.monitor.feed.Feed`.

A live link is opened (bound, listening) at once and read from then on; the ingest thread then waits
for the vehicle's heartbeat for as long as it takes (or ``wait_timeout_s``), saying so, and keeps
what arrives meanwhile. A live link named by its connection string is read and decoded in a child
process (:class:`~uavfdd.monitor.link_process.LinkProcess`, ``[monitor] link_process``): the ingest
thread then only moves the child's batches onto the queue, so that decoding and estimating run on
two cores.
"""

from __future__ import annotations

import contextlib
import math
import pickle
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..ingest import (
    Ingester,
    IngestError,
    IngestSettings,
    IngestTimeout,
    LinkEvent,
    LiveSource,
    Source,
    open_link,
)
from ..ingest.process import ProcessFeed, source_events
from ..samples import RawMessage
from .feed import DropOldestQueue, Feed
from .link import LinkWatch, TelemetryGap
from .link_process import END, HEARD, ITEMS, TIMEOUT, WAITING, ChildLink, LinkProcess
from .link_process import ERROR as CHILD_ERROR
from .notices import ERROR as ERROR_LEVEL
from .notices import Notice, NoticeBoard
from .options import MonitorOptions

LOG_SUFFIXES = (".tlog", ".mavlink", ".bin", ".ulg")


def connection_name(source: str | Source) -> str:
    """What a source is called: its connection string."""
    return source if isinstance(source, str) else getattr(source, "connection", "<source>")


def is_log(connection: str) -> bool:
    """True if ``connection`` names a log file (rather than a link)."""
    return connection.lower().endswith(LOG_SUFFIXES) and Path(connection).is_file()


class Pace:
    """Holds a replay's samples back until their vehicle time is due in wall time, at ``speed``
    vehicle seconds per wall second. Vehicle time going back (a reboot) or jumping ahead by more than
    :data:`MAX_JUMP_S` starts the reckoning again from that sample."""

    MAX_JUMP_S = 5.0

    def __init__(self, speed: float, stop: threading.Event) -> None:
        self.speed = speed
        self._stop = stop
        self._anchor: tuple[float, float] | None = None  # (vehicle time s, host monotonic time s)
        self._t_prev = -math.inf

    def wait(self, t: float) -> bool:
        """Wait until vehicle time ``t`` (s) is due; False if stopped meanwhile."""
        if not math.isfinite(t):
            return True
        if self._anchor is None or t < self._t_prev - 1e-6 or t - self._t_prev > self.MAX_JUMP_S:
            self._anchor = (t, time.monotonic())
        self._t_prev = t
        delay = self._anchor[1] + (t - self._anchor[0]) / self.speed - time.monotonic()
        return not (delay > 0 and self._stop.wait(delay))


class Intake:
    """Opens the source, or starts the child process that reads a log, and feeds the worker.

    ``source``: a connection string for :func:`~uavfdd.ingest.open_link`, or an open
    :class:`~uavfdd.ingest.Source`. ``link`` gets the transport's link events; ``errors`` (the run's
    error texts) what went wrong while reading; ``on_end(reason)`` why reading ended by itself
    (``end of log``, ``ingest failed``, ``no heartbeat``; not called when stopped); ``on_fail(code, text)``
    a failure that makes the run's exit code non-zero; ``notices`` what the operator is told meanwhile.

    In order: :meth:`launch`, :meth:`open`, :meth:`start`; :meth:`stop`, then :meth:`join` once the
    worker has drained :attr:`feed`. :meth:`abandon` undoes :meth:`launch` and :meth:`open`.
    """

    def __init__(self, source: str | Source, settings: IngestSettings, opts: MonitorOptions, stop: threading.Event,
                 link: LinkWatch, errors: list[str], on_end: Callable[[str], None],
                 on_fail: Callable[[int, str], None], notices: NoticeBoard) -> None:
        self.settings = settings
        self._opts = opts
        self._stop = stop
        self._link = link
        self._errors = errors
        self._on_end = on_end
        self._on_fail = on_fail
        self._notices = notices
        self._target = None if isinstance(source, Source) else str(source)  # what open_source opens
        self.source: Source | None = source if isinstance(source, Source) else None
        self.ingester = Ingester(settings)
        self.process: ProcessFeed | None = None
        """The child process decoding a log, if this replay has one."""
        self.link_process: LinkProcess | None = None
        """The child process reading a live link, if this run has one."""
        self.queue: DropOldestQueue | None = None
        """The ingest thread's queue, if there is an ingest thread."""
        self._progress = math.nan
        self._thread: threading.Thread | None = None
        self.heard = False
        """A live link's vehicle heartbeat has arrived."""

    @property
    def feed(self) -> Feed | None:
        """What the worker reads (None before :meth:`open`)."""
        return self.process if self.process is not None else self.queue

    @property
    def live(self) -> bool:
        return bool(getattr(self.source, "live", False))

    @property
    def pending(self) -> int:
        """Items read but not on :attr:`feed` yet: those waiting in the link process's queue."""
        return self.link_process.depth if self.link_process is not None else 0

    @property
    def progress(self) -> float:
        """Fraction of a log read so far (NaN for a live link)."""
        return self.process.progress if self.process is not None else self._progress

    @property
    def _is_log(self) -> bool:
        return self._target is not None and is_log(self._target)

    def launch(self) -> None:
        """Start the child process for a ``fast`` replay of a log file (unless ``ingest_process`` is off),
        or for a live link (unless ``link_process`` is off); returns at once. If no child can be
        started, the ingest thread reads the source instead."""
        if self._target is None:
            return
        if not self._is_log:
            if self._opts.link_process:
                drop = self._opts.drop_when_full
                lp = LinkProcess(self._target, self.settings, wait_timeout_s=self._opts.wait_timeout_s,
                                 queue_size=self._opts.queue_size, drop=True if drop is None else drop)
                try:
                    lp.launch()
                    self.link_process = lp
                except IngestError as exc:
                    self._errors.append(f"{exc}; reading the link on a thread instead")
            return
        if not (self._opts.fast and self._opts.ingest_process):
            return
        process = ProcessFeed(self._target, self.settings, on_stats=self._set_ingest_stats,
                              queue_size=self._opts.queue_size)
        try:
            process.launch()
            self.process = process
        except IngestError as exc:  # no child process here (e.g. no pass_fds): ingest on the thread
            self._errors.append(f"{exc}; ingesting on a thread instead")

    def open(self) -> None:
        """Wait for the child process to open the log, or open the source (a live link is bound and
        receiving, its heartbeat is waited for on the ingest thread), and make the queue. Raises
        :class:`~uavfdd.ingest.IngestError` if the log or link cannot be opened (a port in use)."""
        if self.process is not None:
            self.process.wait_opened()  # an unreadable log raises IngestError here, before any sink exists
            return
        if self.link_process is not None:
            self.link_process.wait_opened()  # a port in use raises IngestError here
            self.source = ChildLink(self.link_process)
        if self.source is None:
            assert self._target is not None
            self.source = open_link(self._target, self.settings, stop=self._stop)
        drop = self._opts.drop_when_full if self._opts.drop_when_full is not None else self.live
        self.queue = DropOldestQueue(self._opts.queue_size, drop=drop)
        if self.link_process is not None:
            self.start()  # the link process reads already: take its batches while the sinks open

    def start(self) -> None:
        """Start the ingest thread (a child process is running already)."""
        if self.process is None and self._thread is None:
            run = self._run if self.link_process is None else self._run_child
            self._thread = threading.Thread(target=run, name="uavfdd-ingest", daemon=True)
            self._thread.start()

    def abandon(self) -> None:
        """Undo :meth:`launch` and :meth:`open` (the start failed): close the source, end the child
        process."""
        if self.source is not None:
            self.source.close()
        if self.process is not None:
            self.process.close()
            self.process.join(self._opts.join_timeout_s)
        if self.link_process is not None:
            self.link_process.stop()
            self.link_process.join(self._opts.join_timeout_s)

    def stop(self, timeout: float) -> None:
        """Stop reading: close the source, wait up to ``timeout`` s for the ingest thread, and tell
        :attr:`feed` that no more items will come."""
        if self.source is not None:
            with contextlib.suppress(Exception):
                self.source.close()
        thread = self._thread
        if thread is not None:
            thread.join(timeout)
            if thread.is_alive():
                self._errors.append("ingest thread did not stop in time")
        if self.process is not None:
            self.process.close()  # a no-op once the log has been read to the end
        elif self.queue is not None:
            if thread is not None and thread.is_alive():
                self.queue.abort()
            else:
                self.queue.close()

    def join(self, timeout: float) -> None:
        """Wait up to ``timeout`` s for the child process to exit (after :meth:`stop`)."""
        if self.process is not None:
            self.process.join(timeout)
        if self.link_process is not None:
            self.link_process.join(timeout)

    def drained(self) -> None:
        """The worker has read :attr:`feed` to its end: take what the child process reported."""
        process = self.process
        if process is not None:
            self._errors.extend(process.errors)
            if not self._stop.is_set():
                self._on_end("end of log" if process.ended_normally else "ingest failed")
                if not process.ended_normally:
                    self._on_fail(1, "; ".join(process.errors) or "the ingest process failed")

    def stats(self, sysid: int | None = None) -> dict[str, Any]:
        """The ingest statistics (of vehicle ``sysid``, or all), as a dict ({} if unreadable right now)."""
        for _ in range(3):  # the ingest thread may be updating a dict right now
            try:
                return self.ingester.stats.as_dict(sysid)
            except RuntimeError:
                continue
        return {}

    def _wait_heartbeat(self, src: LiveSource) -> bool:
        """Wait for the vehicle's heartbeat, saying so; False if stopped or timed out meanwhile."""
        where = src.connection
        t0 = time.monotonic()
        try:
            src.wait_heartbeat(self._opts.wait_timeout_s, lambda elapsed: self._waiting(where, elapsed))
        except IngestTimeout as exc:
            self._no_heartbeat(str(exc))
            return False
        except IngestError:
            if self._stop.is_set():  # stopped while waiting: a clean stop
                return False
            raise
        self._heard(where, src.info.get("heartbeat") or {}, time.monotonic() - t0)
        return True

    # what the operator is told while the link (on this thread or in the link process) waits
    def _waiting(self, where: str, elapsed: float) -> None:
        self._notices.post(Notice("waiting", f"waiting for a heartbeat on {where}, {elapsed:.0f} s", ongoing=True))

    def _heard(self, where: str, heartbeat: dict[str, Any], elapsed: float) -> None:
        self.heard = True
        self._notices.post(Notice("waiting", f"heartbeat from sys{heartbeat.get('sysid', '?')} on {where} after "
                                  f"{elapsed:.1f} s"))

    def _no_heartbeat(self, text: str) -> None:
        self._on_end("no heartbeat")
        self._on_fail(2, text)
        self._notices.post(Notice("waiting", text, ERROR_LEVEL))

    def _set_ingest_stats(self, stats: Any) -> None:
        self.ingester.stats = stats

    def _set_progress(self, p: float) -> None:
        self._progress = p

    def _put_items(self, items: list[Any], now: float, pace: Pace | None = None) -> int:
        """Items → the queue; on a live link a vehicle's telemetry gap that just ended goes first, with
        ``now`` its host arrival time (s). Returns how many were put: fewer than all if the run stops
        meanwhile."""
        q, live, arrived = self.queue, self.live, self._link.arrived
        assert q is not None
        for k, item in enumerate(items):
            if live and type(item) is not RawMessage:
                gap = arrived(item.sysid, now)
                if gap is not None and not q.put(gap):
                    return k
            if pace is not None and type(item) is not RawMessage and not pace.wait(item.t):
                return k
            if not q.put(item):
                return k
        return len(items)

    def _put_batch(self, items: list[Any], now: float) -> int:
        """A batch from the link process → the queue, ``now`` its host arrival time (s): the first item
        of each vehicle in it notes the arrival, after a telemetry gap that ended with it. Returns how
        many items were put (fewer than all if the run stops meanwhile)."""
        q, arrived = self.queue, self._link.arrived
        assert q is not None
        seen: set[int] = set()
        out: list[Any] = []
        for item in items:
            if type(item) is not RawMessage and item.sysid not in seen:
                seen.add(item.sysid)
                gap = arrived(item.sysid, now)
                if gap is not None:
                    out.append(gap)
            out.append(item)
        put = q.put_many(out)
        return len(items) if put == len(out) else sum(1 for x in out[:put] if type(x) is not TelemetryGap)

    def _run(self) -> None:
        """The ingest thread: source events → samples and raw records → the queue, paced for a replay
        that is not ``fast``."""
        q, src = self.queue, self.source
        assert q is not None and src is not None
        self.ingester.attach(src)
        pace = Pace(self._opts.speed, self._stop) if not self.live and not self._opts.fast else None
        stop = self._stop
        process = self.ingester.process
        try:
            if isinstance(src, LiveSource):
                if src.target is None and not self._wait_heartbeat(src):
                    return
                self.heard = True
            live = self.live
            for ev in source_events(src, stop, self._set_progress):
                if stop.is_set():
                    break
                if isinstance(ev, LinkEvent):
                    self._link.note(ev)
                items = process(ev)
                if self._put_items(items, time.monotonic() if live else 0.0, pace) < len(items):
                    break
        except Exception as exc:  # noqa: BLE001 - report, then end cleanly
            self._failed(f"ingest: {type(exc).__name__}: {exc}")
        finally:
            if not stop.is_set():
                self._on_end("end of log")
            q.close()

    def _failed(self, text: str) -> None:
        self._errors.append(text)
        self._on_end("ingest failed")
        self._on_fail(1, text)

    def _run_child(self) -> None:
        """The ingest thread when a child process reads the link: its messages → notices, link events,
        statistics, and its items → the queue (its own drops are added to the queue's). Once the queue
        refuses items (the run stops), the rest are counted as dropped until the child's end."""
        lp, q = self.link_process, self.queue
        assert lp is not None and q is not None
        where = lp.connection
        child_dropped = child_dropped_raw = 0  # the child's counts so far
        ended = refused = False
        try:
            for msg in lp.messages():
                kind = msg[0]
                if kind == ITEMS or kind == END:
                    items, events, stats, lp.depth, dropped, dropped_raw = msg[1:]
                    if stats is not None:
                        self.ingester.stats = pickle.loads(stats)
                    q.count_dropped(dropped - child_dropped, dropped_raw - child_dropped_raw)
                    child_dropped, child_dropped_raw = dropped, dropped_raw
                    for ev in events:
                        self._link.note(ev)
                    put = 0 if refused else self._put_batch(items, time.monotonic())
                    if put < len(items):
                        refused, rest = True, items[put:]
                        q.count_dropped(len(rest), sum(1 for it in rest if type(it) is RawMessage))
                    if kind == END:
                        ended = True
                        break
                elif kind == WAITING:
                    self._waiting(where, msg[1])
                elif kind == HEARD:
                    self._heard(where, msg[1], msg[2])
                elif kind == TIMEOUT:
                    self._no_heartbeat(msg[1])
                    ended = True
                    break
                elif kind == CHILD_ERROR:
                    self._failed(msg[1])
                    ended = True
                    break
            if not ended and not self._stop.is_set():
                self._failed("the link process ended unexpectedly" + lp.exit_detail())
        except Exception as exc:  # noqa: BLE001 - report, then end cleanly
            self._failed(f"ingest: {type(exc).__name__}: {exc}")
        finally:
            if not self._stop.is_set():
                self._on_end("end of log")
            q.close()
