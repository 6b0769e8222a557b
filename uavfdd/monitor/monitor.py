"""The live monitor pipeline: source → ingest → bounded feed → estimator worker → sinks.

``uavfdd monitor``, ``uavfdd replay`` and ``uavfdd demo`` all run this one pipeline. :class:`Monitor`
wires its parts, starts and stops them; each part is one idea in its own module:

- the **intake** (:class:`~uavfdd.monitor.intake.Intake`) reads the source on the ingest thread into
  a bounded queue (on a live link a full queue drops its *oldest* item, counted as ``dropped``; for a
  log it waits, so a replay is lossless), or has a child process decode a log for ``replay --fast``;
- one **worker** thread (:class:`~uavfdd.monitor.worker.Worker`) takes items in batches, routes
  samples through the :class:`~uavfdd.estimator.fleet.Fleet` (one estimator per MAVLink system id),
  and hands every estimate, alert, status and raw record to every sink; status payloads get the
  pipeline's counters merged in (:class:`~uavfdd.monitor.status.StatusDecorator`);
- the **sinks** (:class:`~uavfdd.monitor.sinkset.SinkSet`): a sink that raises is counted
  (``sink_errors``) and never stops the worker;
- the **link watch** (:class:`~uavfdd.monitor.link.LinkWatch`): the transport's ``lost`` /
  ``regained`` events (TCP reconnects, UDP keeps listening), and each vehicle's telemetry in host
  time: after ``link_gap_s`` without data a status says ``link lost`` (the pending decision is
  taken first), and ``link regained`` when data returns. The estimator restarts cleanly on the
  vehicle-time gap it then sees (``max_imu_gap_s``);
- the **warm-up** (:class:`~uavfdd.monitor.warm_up.WarmUp`) loads the estimator's compiled kernels
  (compiling them first, in a child process, when numba's cache is cold) while the link is already
  open: the queue holds what arrives meanwhile, and the worker starts estimating once they are loaded;
- the **notices** (:class:`~uavfdd.monitor.notices.NoticeBoard`): what the monitor tells the operator
  about itself (waiting for a heartbeat, compiling, link lost, a sink failing).

Starting (:meth:`Monitor.start`) opens, in this order, the link (bound and listening; or the log),
then every sink (so a Zenoh port in use fails at once), then starts the ingest thread (which waits
for the vehicle's heartbeat on a live link, for as long as it takes), the warm-up and the worker.

Stopping: :meth:`Monitor.stop` (also ``__exit__``) stops ingest, lets the worker drain the feed,
flushes every estimator, then flushes and closes **every** sink, even if one raises. It is
idempotent. Signal handlers only set an event; :func:`~uavfdd.monitor.runner.run_pipeline` does the
stop on the main thread.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Sequence
from typing import IO

from ..estimator.fleet import Fleet
from ..ingest import IngestSettings, Source
from ..settings import MonitorSettings, validate
from ..sinks.base import Sink
from .intake import Intake, connection_name
from .link import LinkWatch
from .notices import NoticeBoard
from .sinkset import SinkChoice, SinkSet, mcap_enabled
from .status import StatusDecorator
from .summary import Summary
from .warm_up import WarmUp
from .worker import Worker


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
        self.stop_event = stop_event or threading.Event()
        self.finished = threading.Event()  # ingest ended and the feed is drained
        self.summary_data = Summary(source=str(connection_name(source)))
        self.link = LinkWatch(self.settings.monitor.link_gap_s)
        self.notices = NoticeBoard()
        """What the monitor tells the operator about itself (any thread posts, the worker hands on)."""
        self.intake = Intake(source, _ingest_settings(self.settings), self.settings.monitor, self.stop_event,
                             self.link, self.summary_data.errors, self._ended, self.summary_data.fail, self.notices)
        self.sinks = SinkSet(self.summary_data.errors, on_failure=self._sink_failed)
        self.warm_up: WarmUp | None = None
        self.fleet = Fleet(self.settings.estimator, self.settings.alerts, self.settings.vehicle)
        """The vehicles' estimators, by system id."""
        given = None if sinks is None else tuple(sinks)
        self._sink_choice = SinkChoice(given, tuple(extra_sinks), console_stream)
        self._worker: Worker | None = None
        self._worker_thread: threading.Thread | None = None
        self._started = False
        self._stopped = False
        self._stop_lock = threading.Lock()
        self._t0 = time.monotonic()
        self._t_end: float | None = None

    # -- lifecycle -------------------------------------------------------------------------------
    def __enter__(self) -> Monitor:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        """Open the source (a live link binds and listens at once) and the sinks, then start the ingest
        thread (a live link waits for the vehicle's heartbeat there), the warm-up and the worker.
        Raises what cannot be opened (:class:`~uavfdd.ingest.IngestError`, the sinks' errors)."""
        if self._started:
            return
        s = self.settings
        validate(s)
        intake = self.intake
        intake.launch()
        try:
            intake.open()
            self.summary_data.mcap_path = self._sink_choice.open(s, intake.source, self.sinks)
        except BaseException:
            self.sinks.close()
            intake.abandon()
            raise
        feed = intake.feed
        assert feed is not None
        ready = None
        if s.monitor.warm_up:
            self.warm_up = WarmUp(s.estimator, s.alerts, self.notices, self.stop_event, lambda: feed.depth)
            ready = self.warm_up.ready
            if intake.queue is not None:
                intake.queue.hold(s.monitor.warm_up_queue_size)
        signer = next((e.sink.signer for e in self.sinks.entries if getattr(e.sink, "signer", None) is not None), None)
        status = StatusDecorator(feed, self.summary_data, self.sinks, self.link, intake.stats,
                                 None if signer is None else signer.provenance())
        self._worker = Worker(feed, self.fleet, self.sinks, self.link, status, self.summary_data,
                              batch=s.monitor.batch, live=intake.live, notices=self.notices, ready=ready,
                              on_ready=self._warmed_up, t0=time.monotonic(), stopping=self.stop_event.is_set)
        self._started = True
        self._t0 = time.monotonic()
        if self.warm_up is not None:
            self.warm_up.start()
        self._worker_thread = threading.Thread(target=self._work, name="uavfdd-worker", daemon=True)
        self._worker_thread.start()
        intake.start()

    def _warmed_up(self) -> None:
        """The worker is about to estimate: the queue's bound comes back down as it catches up."""
        wu = self.warm_up
        if wu is not None:
            self.summary_data.warm_up_s = round(wu.seconds, 3)
            self.summary_data.compiled = wu.cold
        if self.intake.queue is not None:
            self.intake.queue.release()

    def _sink_failed(self, name: str, op: str, exc: BaseException) -> None:
        """A sink failed for the first time (on the worker thread): the run fails, the operator is told."""
        from .notices import ERROR, Notice

        text = f"sink {name} {op} failed: {type(exc).__name__}: {exc}"
        self.summary_data.fail(1, text)
        self.notices.post(Notice("sink", text, ERROR))

    @property
    def caught_up(self) -> bool:
        """The estimator is ready and the queues are empty (everything received so far is estimated)."""
        feed = self.intake.feed
        ready = self.warm_up is None or self.warm_up.ready.is_set()
        return ready and (feed is None or feed.depth == 0) and self.intake.pending == 0

    @property
    def progress(self) -> float:
        """Fraction of a log read so far (NaN for a live link)."""
        return self.intake.progress

    def request_stop(self) -> None:
        """Signal-safe: only sets the stop event (the thread that waits calls :meth:`stop`)."""
        self.stop_event.set()

    def stop(self) -> Summary:
        """Stop ingest, drain the feed, flush estimators, flush and close every sink. Idempotent."""
        with self._stop_lock:
            if self._stopped:
                return self.summary()
            self._stopped = True
        self._ended("stopped" if self.intake.heard or not self.intake.live else "stopped before a vehicle was seen")
        self.stop_event.set()
        timeout = self.settings.monitor.join_timeout_s
        self.intake.stop(timeout)
        if self.warm_up is not None:
            self.warm_up.join(timeout)
        if self._worker_thread is not None:
            self._worker_thread.join(timeout)
            if self._worker_thread.is_alive():
                self.summary_data.errors.append("worker did not drain the queue in time")
        self.intake.join(timeout)
        self.summary_data.sink_stats.update(self.sinks.close())
        self._t_end = time.monotonic()
        return self.summary()

    def _ended(self, reason: str) -> None:
        """Why the run ended; the first reason given stands."""
        self.summary_data.reason = self.summary_data.reason or reason

    def _work(self) -> None:
        """The worker thread: wait for the estimator, route items until the feed ends, then take every
        vehicle's last outputs. Stopped before the estimator could be loaded, it estimates nothing."""
        worker = self._worker
        assert worker is not None
        try:
            if worker.wait_ready(self.stop_event.is_set) and self._estimator_usable():
                worker.run()
        finally:
            self.intake.drained()
            worker.flush()
            worker.pass_notices()
            self.finished.set()

    def _estimator_usable(self) -> bool:
        """False if the run was stopped while the estimator's kernels were still compiling: what is queued
        is left unestimated (compiling it here would hold up the stop)."""
        wu = self.warm_up
        if wu is None or wu.completed or not self.stop_event.is_set():
            return True
        feed = self.intake.feed
        left = feed.depth if feed is not None else 0
        self.summary_data.errors.append(f"stopped while the estimator was compiling: {left} queued items "
                                        "not estimated")
        return False

    # -- results ---------------------------------------------------------------------------------
    def summary(self) -> Summary:
        """What the run did so far (all of it once stopped)."""
        sd = self.summary_data
        end = self._t_end if self._t_end is not None else time.monotonic()
        sd.wall_time_s = end - self._t0
        feed = self.intake.feed
        if feed is not None:
            sd.dropped = feed.dropped
            sd.queue_max_depth = feed.max_depth
        sd.sink_errors = self.sinks.error_counts
        sd.ingest = self.intake.stats()
        sd.link = self.link.payload()
        return sd

    def finish_summary(self) -> Summary:
        """:meth:`summary` once stopped, with what only the end can tell: a log that held no MAVLink."""
        sd = self.summary()
        if self.intake.live or self.summary_data.reason != "end of log":
            return sd
        from .input_check import unusable_input

        problem = unusable_input(sd.source, sd.ingest, sd.samples)
        if problem:
            sd.fail(2, problem)
        return sd


def _ingest_settings(settings: MonitorSettings) -> IngestSettings:
    """The ingest settings, keeping raw records when the MCAP records raw telemetry."""
    ing = settings.ingest
    if mcap_enabled(settings.mcap) and settings.mcap.raw_telemetry and not ing.keep_raw:
        ing = dataclasses.replace(ing, keep_raw=True)
    return ing
