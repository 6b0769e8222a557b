"""The worker: the one thread that takes the feed's items in batches and routes them.

Raw records go to the sinks, and so do the samples the Foxglove topics show (position and air-data
readings, :data:`~uavfdd.sinks.topics.SAMPLE_TYPES`). Samples go through the :class:`~uavfdd.estimator.fleet.Fleet` (one
estimator per MAVLink system id); every estimate, alert and status it produces goes to every sink,
statuses with the pipeline's tables merged in (:class:`~uavfdd.monitor.status.StatusDecorator`).
The link's news and, on a live link, each vehicle's telemetry gaps become statuses too
(:class:`~uavfdd.monitor.link.LinkWatch`), and notices for the operator; so do the notices other threads
post (:class:`~uavfdd.monitor.notices.NoticeBoard`). The summary's counts are kept up to date as it goes.

Until the estimator's kernels are loaded (``ready``) the worker only passes notices on: the items wait
in the feed, and are estimated once it is set.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from ..estimator.fleet import Fleet
from ..estimator.online import Output, VehicleEstimator
from ..samples import Imu, RawMessage
from ..sinks.topics import SAMPLE_TYPES
from .feed import Feed
from .link import LinkWatch, TelemetryGap
from .notices import INFO, WARNING, Notice, NoticeBoard
from .sinkset import SinkSet
from .status import StatusDecorator
from .summary import Summary

POLL_S = 0.1
"""Host seconds the worker waits for a batch before it looks at the link again."""
GAP_NOTICE_S = 1.0
"""Host seconds between the notices that say how long a vehicle's telemetry has been gone."""


class Worker:
    """Routes the feed's items to the fleet and the sinks (see the module docstring).

    ``batch``: items taken from the feed at a time. ``live``: watch each vehicle's telemetry in host time.
    ``notices``: the run's notice board. ``ready``: set once the estimator may run (None: at once);
    ``on_ready()`` is called then, before the first item. ``t0``: host time the run started (s), for
    the summary's time to the first estimate. ``stopping()``: True once the run is being stopped; the
    silence while the link closes is then no telemetry gap.
    """

    def __init__(self, feed: Feed, fleet: Fleet, sinks: SinkSet, link: LinkWatch, status: StatusDecorator,
                 summary: Summary, *, batch: int, live: bool, notices: NoticeBoard | None = None,
                 ready: threading.Event | None = None, on_ready: Callable[[], None] | None = None,
                 t0: float | None = None, stopping: Callable[[], bool] | None = None) -> None:
        self._feed = feed
        self.fleet = fleet
        self._sinks = sinks
        self._link = link
        self._status = status
        self._summary = summary
        self._batch = batch
        self._live = live
        self._notices = notices or NoticeBoard()
        self._ready = ready
        self._on_ready = on_ready
        self._t0 = time.monotonic() if t0 is None else t0
        self._stopping = stopping or (lambda: False)
        self._error_texts = 0  # how many of the fleet's error texts the summary has
        self._gap_noted: dict[int, float] = {}  # system id → host time of its last gap notice

    def wait_ready(self, stopped: Callable[[], bool]) -> bool:
        """Pass notices on until the estimator is ready; False if the run stopped first (``stopped()``)."""
        ready = self._ready
        while ready is not None and not ready.wait(POLL_S):
            self.pass_notices()
            if stopped():
                return False
        self.pass_notices()
        if self._on_ready is not None:
            self._on_ready()
        return True

    def pass_notices(self) -> None:
        """Hand the notices posted since the last call to the sinks."""
        for n in self._notices.take():
            self._sinks.emit("notice", n)

    def run(self) -> None:
        """Take and route items until the feed is finished."""
        q, fleet, link, sd = self._feed, self.fleet, self._link, self._summary
        feed, errors = fleet.feed, fleet.errors
        emit, emit_raw = self._sinks.emit, self._sinks.emit_raw
        raw_wanted = self._sinks.wants("raw")
        shown = frozenset(SAMPLE_TYPES) if self._sinks.wants("sample") else frozenset()
        batch_n, live = self._batch, self._live
        while True:
            batch = q.get_batch(batch_n, POLL_S)
            raws: list[RawMessage] = []  # handed to the sinks once per batch
            for item in batch:
                if type(item) is RawMessage:
                    raws.append(item)
                    continue
                if type(item) is TelemetryGap:
                    self._gap_ended(item)
                    continue
                sd.samples += 1
                kind = type(item)
                if kind is Imu:
                    sd.imu_samples += 1
                elif kind in shown:
                    emit("sample", item)
                est, outs = feed(item)
                if outs:
                    self._outputs(est, outs)
                elif errors.count != sd.estimator_errors:
                    self._take_errors()
            if raws:
                sd.raw_messages += len(raws)
                if raw_wanted:
                    emit_raw(raws)
            if link.has_news:
                self._link_news()
            if live and q.depth == 0 and not self._stopping():  # a gap counts once the feed holds nothing more
                self._watch_telemetry(time.monotonic())
            self.pass_notices()
            if not batch and q.finished:
                break

    def flush(self) -> None:
        """End of data: every vehicle's pending decision and last status."""
        for est, outs in self.fleet.flush():
            self._outputs(est, outs)
        self._take_errors()

    def _outputs(self, est: VehicleEstimator, outs: list[Output]) -> None:
        sd = self._summary
        for kind, payload in outs:
            if kind == "estimate":
                if not sd.estimates:
                    sd.first_estimate_s = round(time.monotonic() - self._t0, 3)
                sd.estimates += 1
            elif kind == "alert":
                sd.alerts.append(payload)
            elif kind == "status":
                payload = self._status.decorate(est, payload)
                sd.statuses += 1
                sd.vehicles[est.vehicle] = payload
            self._sinks.emit(kind, payload)

    def _status_now(self, est: VehicleEstimator, message: str) -> None:
        """Publish ``est``'s status now, saying ``message``."""
        payload = self._status.decorate(est, est.status(), message)
        self._summary.statuses += 1
        self._summary.vehicles[est.vehicle] = payload
        self._sinks.emit("status", payload)

    def _take_errors(self) -> None:
        """The fleet's error count, and the error texts the summary does not have yet (in the order
        they happened), into the summary."""
        errors = self.fleet.errors
        self._summary.errors.extend(errors.texts[self._error_texts:])
        self._error_texts = len(errors.texts)
        self._summary.estimator_errors = errors.count

    def _link_news(self) -> None:
        """Each transport link event as a status of every vehicle, and a notice."""
        for message in self._link.news():
            self._notices.post(Notice("link", message, WARNING if message.startswith("link lost") else INFO))
            for est in self.fleet:
                self._status_now(est, message)

    def _gap_ended(self, gap: TelemetryGap) -> None:
        """A vehicle's telemetry came back after ``gap``: say so (and, if the worker was behind and never
        saw it go, that it was lost first)."""
        seen = self._link.ended(gap)
        if seen is None:
            return
        est = self.fleet.get(gap.sysid)
        if not seen:
            self._lost(est)
        self._regained(est, gap.until - gap.since)

    def _lost(self, est: VehicleEstimator) -> None:
        """``est``'s telemetry is gone: its pending decision, then a status and a notice saying so."""
        self._outputs(est, self.fleet.flush_one(est))
        self._take_errors()
        message = self._link.lost_message(est.vehicle)
        self._notices.post(Notice(f"link {est.vehicle}", message, WARNING))
        self._status_now(est, message)

    def _regained(self, est: VehicleEstimator, gap_s: float) -> None:
        message = self._link.regained_message(est.vehicle, gap_s)
        self._gap_noted.pop(est.sysid, None)
        self._notices.post(Notice(f"link {est.vehicle}", message))
        self._status_now(est, message)

    def _watch_telemetry(self, now: float) -> None:
        """With nothing left in the feed: the vehicles whose telemetry has just gone (see :meth:`_lost`);
        while it stays gone, a notice every :data:`GAP_NOTICE_S` saying for how long."""
        link = self._link
        lapsed, back = link.watch(now)
        for sysid in lapsed:
            self._lost(self.fleet.get(sysid))
            self._gap_noted[sysid] = now
        for sysid, gap_s in back:
            self._regained(self.fleet.get(sysid), gap_s)
        for sysid, gone_s in link.gaps(now).items():
            if now - self._gap_noted.get(sysid, -float("inf")) >= GAP_NOTICE_S:
                self._gap_noted[sysid] = now
                vehicle = self.fleet.get(sysid).vehicle
                self._notices.post(Notice(f"link {vehicle}", f"LINK LOST: no telemetry from {vehicle} for "
                                          f"{gone_s:.0f} s", WARNING, ongoing=True))
