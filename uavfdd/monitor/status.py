"""Status payloads as the pipeline publishes them: the estimator's status plus what only the pipeline knows.

Merged in: ``counters.queue_depth``, ``counters.dropped``, ``counters.rate_hz`` (IMU samples per
second of vehicle time), a ``pipeline`` table (queue and drop counters, samples and raw records
taken, sink errors), the ``link`` table with the vehicle's link statistics (``link.stats``: packets
received, lost from MAVLink sequence gaps, % loss, rate; :mod:`uavfdd.ingest.link_stats`), the
``ingest`` statistics with the ``sources`` chosen per channel, and ``provenance``: who signs the
payloads (``payloads``: algorithm, key id and public key, or None when unsigned) and the MAVLink
signing state of the link (``link``, see :meth:`uavfdd.ingest.signing.LinkSigning.as_dict`), so an
MCAP records both with every status.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from ..estimator.online import VehicleEstimator
from .feed import Feed
from .link import LinkWatch
from .sinkset import SinkSet
from .summary import Summary

RATE_WINDOW_S = 0.5
"""Vehicle seconds at least between the two IMU counts that ``rate_hz`` is measured from."""


class StatusDecorator:
    """Adds the pipeline's counters, the link state and the ingest statistics to a vehicle's status.

    ``ingest_stats(sysid)``: the ingest statistics of that vehicle, as a dict.
    """

    def __init__(self, feed: Feed, summary: Summary, sinks: SinkSet, link: LinkWatch,
                 ingest_stats: Callable[[int | None], dict[str, Any]],
                 payload_signature: dict[str, str] | None = None) -> None:
        self._payload_signature = payload_signature
        self._feed = feed
        self._summary = summary
        self._sinks = sinks
        self._link = link
        self._ingest_stats = ingest_stats
        self._rate_ref: dict[int, tuple[float, int]] = {}  # system id → (vehicle time s, IMU samples)

    def decorate(self, est: VehicleEstimator, payload: dict[str, Any],
                 message: str | None = None) -> dict[str, Any]:
        """``payload`` (a status of ``est``) with the pipeline's tables merged in, and ``message`` if
        given."""
        q = self._feed
        rate = self._imu_rate(est, float(payload.get("t_boot") or 0.0))
        counters = dict(payload.get("counters") or {})
        counters["queue_depth"] = q.depth
        counters["dropped"] = q.dropped
        counters["rate_hz"] = round(rate, 2) if math.isfinite(rate) else None
        out = dict(payload)
        out["counters"] = counters
        if message is not None:
            out["message"] = message
        out["pipeline"] = {
            "queue_depth": counters["queue_depth"],
            "queue_size": q.maxsize,
            "queue_max_depth": q.max_depth,
            "dropped": counters["dropped"],
            "dropped_raw": q.dropped_raw,
            "drop_policy": "drop-oldest" if q.drop else "block",
            "samples": self._summary.samples,
            "raw": self._summary.raw_messages,
            "sink_errors": dict(self._sinks.error_counts),
        }
        stats = self._ingest_stats(est.sysid)
        out["link"] = self._link.payload(est.sysid)
        out["link"]["stats"] = (stats.get("link_stats") or {}).get("total")
        out["ingest"] = stats
        out["sources"] = stats.get("sources", {})
        link_signing = (stats.get("link") or {}).get("signing") or {"state": "off"}
        out["provenance"] = {"payloads": self._payload_signature, "link": link_signing}
        return out

    def _imu_rate(self, est: VehicleEstimator, t: float) -> float:
        """IMU samples per second of vehicle time since the reference count (NaN without one); the
        reference moves to ``t`` (s) once it is :data:`RATE_WINDOW_S` old."""
        imu = est.counters.imu
        ref = self._rate_ref.get(est.sysid)
        rate = math.nan
        if ref is not None and t > ref[0]:
            rate = (imu - ref[1]) / (t - ref[0])
        if ref is None or t - ref[0] >= RATE_WINDOW_S:
            self._rate_ref[est.sysid] = (t, imu)
        return rate
