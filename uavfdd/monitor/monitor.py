"""The live monitor pipeline: source → ingest thread → bounded queue → estimator worker → sinks.

``uavfdd monitor``, ``uavfdd replay`` and ``uavfdd demo`` all run this one pipeline:

- an **ingest thread** reads the source (a live MAVLink link or a log), turns records into typed
  samples with :class:`~uavfdd.ingest.Ingester`, and puts samples and raw records (for MCAP) on a
  **bounded queue**. On a live link a full queue drops its *oldest* item (counted as ``dropped``;
  memory never grows). For a log the ingest thread waits instead, so a replay is lossless;
- one **worker thread** takes items in batches, routes samples by system id to one
  :class:`~uavfdd.estimator.online.VehicleEstimator` per vehicle, and hands every estimate, alert,
  status and raw record to every sink. Status payloads get the pipeline's counters merged in
  (``counters.queue_depth``, ``counters.dropped``, ``counters.rate_hz``, plus ``pipeline``,
  ``link``, ``ingest`` and ``sources``);
- a sink that raises is counted (``sink_errors``) and never stops the worker.

Link loss: the ingest side reports ``lost`` / ``regained`` (TCP reconnects, UDP keeps listening);
the worker also watches each vehicle's telemetry in host time, and after ``link_gap_s`` without
data it publishes a status saying ``link lost``, takes the pending decision, and says
``link regained`` when data returns. The estimator restarts cleanly on the vehicle-time gap it
then sees (``max_imu_gap_s``).

Stopping: :meth:`Monitor.stop` (also ``__exit__``) stops ingest, lets the worker drain the queue,
flushes every estimator, then flushes and closes **every** sink, even if one raises. It is
idempotent. Signal handlers only set an event; :func:`~uavfdd.monitor.runner.run_pipeline` does the
stop on the main thread.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import math
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from ..estimator.online import VehicleEstimator
from ..ingest import (
    Ingester,
    IngestError,
    LinkEvent,
    Source,
    open_source,
)
from ..ingest.process import ProcessFeed, source_events
from ..samples import Imu, RawMessage
from ..settings import MonitorSettings, validate
from ..sinks.base import Sink
from ..sinks.mcap_sink import McapSettings
from .feed import DropOldestQueue, Feed
from .summary import Summary
from .threaded_sink import ThreadedSink
from .warm_up import warm_up_estimator


def mcap_enabled(settings: McapSettings) -> bool:
    """An empty path or ``none`` means no recording."""
    return bool(settings.path) and settings.path.strip().lower() != "none"


class _SinkEntry:
    __slots__ = ("name", "sink")

    def __init__(self, name: str, sink: Sink) -> None:
        self.name, self.sink = name, sink


class Monitor:
    """The pipeline as a context manager (see the module docstring).

    ``source``: a connection string for :func:`~uavfdd.ingest.open_source`, or an open
    :class:`~uavfdd.ingest.Source`. ``sinks``: use these instead of building them from ``settings``;
    ``extra_sinks`` are added to the built ones. ``stop_event`` may be shared with a signal handler.
    """

    def __init__(
        self,
        source: str | Source,
        settings: MonitorSettings | None = None,
        *,
        sinks: Sequence[Sink] | None = None,
        extra_sinks: Sequence[Sink] = (),
        stop_event: threading.Event | None = None,
        console_stream: IO[str] | None = None,
    ) -> None:
        self.settings = settings or MonitorSettings()
        opts = self.settings.monitor
        ing = self.settings.ingest
        if mcap_enabled(self.settings.mcap) and self.settings.mcap.raw_telemetry and not ing.keep_raw:
            ing = dataclasses.replace(ing, keep_raw=True)
        self.ingest_settings = ing
        self._source_arg = source
        self.source: Source | None = source if isinstance(source, Source) else None
        self.connection = source if isinstance(source, str) else getattr(source, "connection", "<source>")
        self._given_sinks = list(sinks) if sinks is not None else None
        self._extra_sinks = list(extra_sinks)
        self._console_stream = console_stream
        self.stop_event = stop_event or threading.Event()
        self.finished = threading.Event()  # ingest ended and the queue is drained
        self.ingester = Ingester(ing)
        self.queue: Feed | None = None
        self._feed: ProcessFeed | None = None
        self.sinks: list[_SinkEntry] = []
        self.estimators: dict[int, VehicleEstimator] = {}
        self._progress = math.nan
        self._opts = opts
        self._link_events: collections.deque[LinkEvent] = collections.deque(maxlen=1000)
        self._link = {"state": "up", "lost": 0, "regained": 0, "detail": ""}
        self._last_seen: dict[int, float] = {}
        self._gap: dict[int, float] = {}
        self._rate_ref: dict[int, tuple[float, int]] = {}
        self._ingest_thread: threading.Thread | None = None
        self._worker_thread: threading.Thread | None = None
        self._started = False
        self._stopped = False
        self._stop_lock = threading.Lock()
        self._t0 = time.monotonic()
        self._t_end: float | None = None
        self._reason = ""
        self.summary_data = Summary(source=str(self.connection))
        self._dispatch: dict[str, list[tuple[str, Callable[[Any], None]]]] = {}
        self._error_seen: set[tuple[str, str]] = set()

    # -- lifecycle -------------------------------------------------------------------------------
    def __enter__(self) -> Monitor:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        """Open the source (live: waits for a heartbeat) and the sinks, then start both threads."""
        if self._started:
            return
        validate(self.settings)
        is_log = _is_log(str(self._source_arg))
        if self.source is None and self._opts.fast and self._opts.ingest_process and is_log:
            feed = ProcessFeed(str(self._source_arg), self.ingest_settings, on_stats=self._set_ingest_stats)
            try:
                feed.launch()
                self._feed = feed
            except IngestError as exc:  # no child process here (e.g. no pass_fds): ingest on the thread
                self.summary_data.errors.append(f"{exc}; ingesting on a thread instead")
        try:
            if self.source is None and self._opts.warm_up and (not is_log or self._feed is not None):
                # live: before the link opens, so loading the kernels does not delay the first estimates;
                # fast replay: while the ingest process starts, so the two overlap
                warm_up_estimator(self.settings.estimator, self.settings.alerts)
            if self._feed is not None:
                self._feed.wait_opened()  # an unreadable log raises IngestError here, before any sink exists
        except BaseException:
            self._end_feed()
            raise
        if self._feed is None and self.source is None:
            self.source = open_source(str(self._source_arg), self.ingest_settings, stop=self.stop_event)
        try:
            self._build_sinks()
        except BaseException:
            self._close_sinks()
            if self.source is not None:
                self.source.close()
            self._end_feed()
            raise
        live = bool(getattr(self.source, "live", False))
        drop = self._opts.drop_when_full if self._opts.drop_when_full is not None else live
        self.queue = self._feed or DropOldestQueue(self._opts.queue_size, drop=drop)
        self._started = True
        self._t0 = time.monotonic()
        self._worker_thread = threading.Thread(target=self._worker_loop, name="uavfdd-worker", daemon=True)
        self._worker_thread.start()
        if self._feed is None:
            self._ingest_thread = threading.Thread(target=self._ingest_loop, name="uavfdd-ingest", daemon=True)
            self._ingest_thread.start()

    def _end_feed(self) -> None:
        """Stop the ingest process (if any) and wait for it to exit."""
        if self._feed is not None:
            self._feed.close()
            self._feed.join(self._opts.join_timeout_s)

    @property
    def progress(self) -> float:
        """Fraction of a log read so far (NaN for a live link)."""
        return self._feed.progress if self._feed is not None else self._progress

    def _set_progress(self, p: float) -> None:
        self._progress = p

    def _set_ingest_stats(self, stats: Any) -> None:
        self.ingester.stats = stats

    def request_stop(self) -> None:
        """Signal-safe: only sets the stop event (the thread that waits calls :meth:`stop`)."""
        self.stop_event.set()

    def stop(self) -> Summary:
        """Stop ingest, drain the queue, flush estimators, flush and close every sink. Idempotent."""
        with self._stop_lock:
            if self._stopped:
                return self.summary()
            self._stopped = True
        if not self._reason:
            self._reason = "stopped"
        self.stop_event.set()
        if self.source is not None:
            with contextlib.suppress(Exception):
                self.source.close()
        timeout = self._opts.join_timeout_s
        if self._ingest_thread is not None:
            self._ingest_thread.join(timeout)
            if self._ingest_thread.is_alive():
                self.summary_data.errors.append("ingest thread did not stop in time")
        if self._feed is not None:
            self._feed.close()  # a no-op once the log has been read to the end
        elif self.queue is not None:
            if self._ingest_thread is not None and self._ingest_thread.is_alive():
                self.queue.abort()
            else:
                self.queue.close()
        if self._worker_thread is not None:
            self._worker_thread.join(timeout)
            if self._worker_thread.is_alive():
                self.summary_data.errors.append("worker did not drain the queue in time")
        if self._feed is not None:
            self._feed.join(timeout)
        self._close_sinks()
        self._t_end = time.monotonic()
        return self.summary()

    # -- sinks -----------------------------------------------------------------------------------
    def _build_sinks(self) -> None:
        s = self.settings
        entries: list[_SinkEntry] = []
        if self._given_sinks is not None:
            entries = [_SinkEntry(type(k).__name__, k) for k in self._given_sinks]
        else:
            self.sinks = entries  # so a failure below closes what was opened
            if s.monitor.console and not s.monitor.quiet:
                from ..sinks.console import ConsoleSink

                entries.append(_SinkEntry("console", ConsoleSink(self._console_stream)))
            if mcap_enabled(s.mcap):
                from ..sinks.mcap_sink import McapSink

                Path(s.mcap.path).parent.mkdir(parents=True, exist_ok=True)
                mcap: Sink = McapSink(s.mcap)
                if getattr(self.source, "live", False) and s.monitor.mcap_thread:
                    mcap = ThreadedSink(mcap, name="mcap")
                entries.append(_SinkEntry("mcap", mcap))
                self.summary_data.mcap_path = s.mcap.path
            if s.zenoh.enabled:
                from ..sinks.zenoh_sink import ZenohSink

                entries.append(_SinkEntry("zenoh", ZenohSink(s.zenoh)))
            if s.monitor.statustext and getattr(self.source, "live", False):
                from ..sinks.statustext import StatustextSink

                assert self.source is not None
                entries.append(_SinkEntry("statustext", StatustextSink(self.source.send_statustext)))
        for k in self._extra_sinks:
            entries.append(_SinkEntry(type(k).__name__, k))
        # unique names for the counters
        seen: dict[str, int] = {}
        for e in entries:
            n = seen.get(e.name, 0)
            seen[e.name] = n + 1
            if n:
                e.name = f"{e.name}{n + 1}"
        self.sinks = entries
        self.summary_data.sink_errors = {e.name: 0 for e in entries}
        self._dispatch = {
            kind: [(e.name, getattr(e.sink, f"on_{kind}")) for e in entries]
            for kind in ("estimate", "alert", "status", "raw")
        }

    def _close_sinks(self) -> None:
        for e in self.sinks:
            for op in ("flush", "close"):
                try:
                    getattr(e.sink, op)()
                except Exception as exc:  # noqa: BLE001 - every sink must get its close
                    self._sink_error(e.name, op, exc)
        for e in self.sinks:
            stats = getattr(e.sink, "stats", None)
            if isinstance(stats, dict):
                self.summary_data.sink_stats[e.name] = dict(stats)

    def _sink_error(self, name: str, op: str, exc: BaseException) -> None:
        """Count a sink failure; the first one of each (sink, operation) is kept as text."""
        errs = self.summary_data.sink_errors
        errs[name] = errs.get(name, 0) + 1
        key = (name, op)
        if key not in self._error_seen:
            self._error_seen.add(key)
            self.summary_data.errors.append(f"sink {name} {op}: {type(exc).__name__}: {exc}")

    def _emit(self, kind: str, payload: Any) -> None:
        for name, fn in self._dispatch.get(kind, ()):
            try:
                fn(payload)
            except Exception as exc:  # noqa: BLE001 - a sink must never stop the worker
                self._sink_error(name, kind, exc)

    # -- ingest thread ---------------------------------------------------------------------------
    def _events(self) -> Iterator[Any]:
        """The source's events; for logs also tracks :attr:`progress` (fraction read)."""
        assert self.source is not None
        return source_events(self.source, self.stop_event, self._set_progress)

    def _ingest_loop(self) -> None:
        q = self.queue
        src = self.source
        assert isinstance(q, DropOldestQueue) and src is not None  # the ingest thread fills a queue
        self.ingester.attach(src)
        pace = not getattr(src, "live", False) and not self._opts.fast
        speed = self._opts.speed
        anchor: tuple[float, float] | None = None  # (vehicle t, wall time)
        t_prev = -math.inf
        stop = self.stop_event
        process = self.ingester.process
        try:
            for ev in self._events():
                if stop.is_set():
                    break
                if isinstance(ev, LinkEvent):
                    self._link_events.append(ev)
                for item in process(ev):
                    if pace and not isinstance(item, RawMessage):
                        t = item.t
                        if math.isfinite(t):
                            if anchor is None or t < t_prev - 1e-6 or t - t_prev > 5.0:
                                anchor = (t, time.monotonic())
                            t_prev = t
                            delay = anchor[1] + (t - anchor[0]) / speed - time.monotonic()
                            if delay > 0 and stop.wait(delay):
                                break
                    if not q.put(item):
                        return
        except Exception as exc:  # noqa: BLE001 - report, then end cleanly
            self.summary_data.errors.append(f"ingest: {type(exc).__name__}: {exc}")
        finally:
            if not stop.is_set():
                self._reason = self._reason or "end of log"
            q.close()

    # -- worker thread ---------------------------------------------------------------------------
    def _estimator(self, sysid: int) -> VehicleEstimator:
        est = self.estimators.get(sysid)
        if est is None:
            est = VehicleEstimator(sysid, self.settings.estimator, self.settings.alerts)
            self.estimators[sysid] = est
        return est

    def _worker_loop(self) -> None:
        q = self.queue
        assert q is not None
        batch_n = self._opts.batch
        live = bool(getattr(self.source, "live", False))
        emit = self._emit
        raw_sinks = self._dispatch.get("raw", [])
        sd = self.summary_data
        try:
            while True:
                batch = q.get_batch(batch_n, 0.1)
                now = time.monotonic()
                for item in batch:
                    if isinstance(item, RawMessage):
                        sd.raw_messages += 1
                        if raw_sinks:
                            emit("raw", item)
                        continue
                    sysid = item.sysid
                    est = self.estimators.get(sysid) or self._estimator(sysid)
                    if live:
                        if sysid in self._gap:
                            self._regained(est, now)
                        self._last_seen[sysid] = now
                    sd.samples += 1
                    if type(item) is Imu:
                        sd.imu_samples += 1
                    try:
                        outs = est.feed(item)
                    except Exception as exc:  # noqa: BLE001 - bad data must never stop the monitor
                        sd.estimator_errors += 1
                        if sd.estimator_errors <= 3:
                            sd.errors.append(f"estimator sys{sysid}: {type(exc).__name__}: {exc}")
                        continue
                    if outs:
                        self._outputs(est, outs)
                if self._link_events:
                    self._on_link_events()
                if live:
                    self._watchdog(now)
                if not batch and q.finished:
                    break
        finally:
            feed = self._feed
            if feed is not None:
                sd.errors.extend(feed.errors)
                if not self.stop_event.is_set():
                    self._reason = self._reason or ("end of log" if feed.ended_normally else "ingest failed")
            for est in list(self.estimators.values()):
                try:
                    self._outputs(est, est.flush())
                except Exception as exc:  # noqa: BLE001
                    sd.errors.append(f"estimator flush: {type(exc).__name__}: {exc}")
            self.finished.set()

    def _outputs(self, est: VehicleEstimator, outs: list[tuple[str, dict[str, Any]]]) -> None:
        sd = self.summary_data
        for kind, payload in outs:
            if kind == "estimate":
                sd.estimates += 1
            elif kind == "alert":
                sd.alerts.append(payload)
            elif kind == "status":
                payload = self._decorate(est, payload)
                sd.statuses += 1
                sd.vehicles[est.vehicle] = payload
            self._emit(kind, payload)

    def _decorate(self, est: VehicleEstimator, payload: dict[str, Any], message: str | None = None) -> dict[str, Any]:
        """Merge pipeline counters, link state and ingest statistics into a status payload."""
        q = self.queue
        t = float(payload.get("t_boot") or 0.0)
        imu = est.counters.imu
        ref = self._rate_ref.get(est.sysid)
        rate = math.nan
        if ref is not None and t > ref[0]:
            rate = (imu - ref[1]) / (t - ref[0])
        if ref is None or t - ref[0] >= 0.5:
            self._rate_ref[est.sysid] = (t, imu)
        counters = dict(payload.get("counters") or {})
        counters["queue_depth"] = q.depth if q else 0
        counters["dropped"] = q.dropped if q else 0
        counters["rate_hz"] = round(rate, 2) if math.isfinite(rate) else None
        out = dict(payload)
        out["counters"] = counters
        if message is not None:
            out["message"] = message
        out["pipeline"] = {
            "queue_depth": counters["queue_depth"],
            "queue_size": q.maxsize if q else 0,
            "queue_max_depth": q.max_depth if q else 0,
            "dropped": counters["dropped"],
            "dropped_raw": q.dropped_raw if q else 0,
            "drop_policy": ("drop-oldest" if q.drop else "block") if q else "",
            "samples": self.summary_data.samples,
            "raw": self.summary_data.raw_messages,
            "sink_errors": dict(self.summary_data.sink_errors),
        }
        out["link"] = dict(self._link, telemetry_gap=est.sysid in self._gap)
        stats = self._ingest_stats(est.sysid)
        out["ingest"] = stats
        out["sources"] = stats.get("sources", {})
        return out

    def _ingest_stats(self, sysid: int | None = None) -> dict[str, Any]:
        for _ in range(3):  # the ingest thread may be updating a dict right now
            try:
                return self.ingester.stats.as_dict(sysid)
            except RuntimeError:
                continue
        return {}

    def _status_now(self, est: VehicleEstimator, message: str) -> None:
        payload = self._decorate(est, est.status(), message)
        self.summary_data.statuses += 1
        self.summary_data.vehicles[est.vehicle] = payload
        self._emit("status", payload)

    def _on_link_events(self) -> None:
        while self._link_events:
            ev = self._link_events.popleft()
            if ev.kind == "lost":
                self._link.update(state="lost", lost=self._link["lost"] + 1, detail=ev.detail)
                text = f"link lost ({ev.detail})" if ev.detail else "link lost"
            elif ev.kind == "regained":
                self._link.update(state="up", regained=self._link["regained"] + 1, detail="")
                text = "link regained"
            else:
                self._link.update(state="up", detail=ev.detail)
                continue
            for est in list(self.estimators.values()):
                self._status_now(est, text)

    def _watchdog(self, now: float) -> None:
        gap_s = self._opts.link_gap_s
        for sysid, seen in list(self._last_seen.items()):
            if sysid in self._gap or now - seen < gap_s:
                continue
            self._gap[sysid] = seen
            est = self.estimators[sysid]
            try:
                self._outputs(est, est.flush())
            except Exception as exc:  # noqa: BLE001
                self.summary_data.errors.append(f"estimator flush: {type(exc).__name__}: {exc}")
            self._link["telemetry_gaps"] = self._link.get("telemetry_gaps", 0) + 1
            self._status_now(est, f"link lost: no telemetry from {est.vehicle} for {gap_s:g} s")

    def _regained(self, est: VehicleEstimator, now: float) -> None:
        seen = self._gap.pop(est.sysid)
        self._status_now(est, f"link regained: telemetry from {est.vehicle} again after {now - seen:.1f} s")

    # -- results ---------------------------------------------------------------------------------
    def summary(self) -> Summary:
        sd = self.summary_data
        end = self._t_end if self._t_end is not None else time.monotonic()
        sd.wall_time_s = end - self._t0
        sd.reason = self._reason or sd.reason
        if self.queue is not None:
            sd.dropped = self.queue.dropped
            sd.queue_max_depth = self.queue.max_depth
        sd.ingest = self._ingest_stats()
        sd.link = dict(self._link)
        return sd


def _is_log(connection: str) -> bool:
    return connection.lower().endswith((".tlog", ".mavlink", ".bin")) and Path(connection).is_file()
