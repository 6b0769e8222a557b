"""The worker: the one thread that takes the feed's items in batches and routes them.

Raw records go to the sinks, and so do the samples the Foxglove topics show (position and air-data
readings, :data:`~uavfdd.sinks.topics.SAMPLE_TYPES`). Samples go through the :class:`~uavfdd.estimator.fleet.Fleet` (one
estimator per MAVLink system id); every estimate, alert and status it produces goes to every sink,
statuses with the pipeline's tables merged in (:class:`~uavfdd.monitor.status.StatusDecorator`).
The link's news and, on a live link, each vehicle's telemetry gaps become statuses too
(:class:`~uavfdd.monitor.link.LinkWatch`). The summary's counts are kept up to date as it goes.
"""

from __future__ import annotations

import time

from ..estimator.fleet import Fleet
from ..estimator.online import Output, VehicleEstimator
from ..samples import Imu, RawMessage
from ..sinks.topics import SAMPLE_TYPES
from .feed import Feed
from .link import LinkWatch
from .sinkset import SinkSet
from .status import StatusDecorator
from .summary import Summary

POLL_S = 0.1
"""Host seconds the worker waits for a batch before it looks at the link again."""


class Worker:
    """Routes the feed's items to the fleet and the sinks (see the module docstring).

    ``batch``: items taken from the feed at a time. ``live``: watch each vehicle's telemetry in host time.
    """

    def __init__(self, feed: Feed, fleet: Fleet, sinks: SinkSet, link: LinkWatch, status: StatusDecorator,
                 summary: Summary, *, batch: int, live: bool) -> None:
        self._feed = feed
        self.fleet = fleet
        self._sinks = sinks
        self._link = link
        self._status = status
        self._summary = summary
        self._batch = batch
        self._live = live
        self._error_texts = 0  # how many of the fleet's error texts the summary has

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
            now = time.monotonic()
            raws: list[RawMessage] = []  # handed to the sinks once per batch
            for item in batch:
                if type(item) is RawMessage:
                    raws.append(item)
                    continue
                if live:
                    self._seen(item.sysid, now)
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
            if live:
                self._watch_telemetry(now)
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
        """Each transport link event as a status of every vehicle."""
        for message in self._link.news():
            for est in self.fleet:
                self._status_now(est, message)

    def _seen(self, sysid: int, now: float) -> None:
        """A live sample from ``sysid`` at host time ``now`` (s): say so if its telemetry was gone."""
        gap_s = self._link.seen(sysid, now)
        if gap_s is not None:
            est = self.fleet.get(sysid)
            self._status_now(est, self._link.regained_message(est.vehicle, gap_s))

    def _watch_telemetry(self, now: float) -> None:
        """For each vehicle whose telemetry has just gone: its pending decision, then a status saying so."""
        for sysid in self._link.lapsed(now):
            est = self.fleet.get(sysid)
            self._outputs(est, self.fleet.flush_one(est))
            self._take_errors()
            self._status_now(est, self._link.lost_message(est.vehicle))
