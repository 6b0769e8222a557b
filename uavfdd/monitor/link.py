"""The link as the worker sees it: the transport's own lost / regained events, and each vehicle's
telemetry watched in host time.

TCP reconnects and UDP keeps listening; the ingest side reports ``lost`` / ``regained`` as
:class:`~uavfdd.ingest.LinkEvent` items. Independently, after ``gap_s`` host seconds without
telemetry from a vehicle the worker publishes a status saying ``link lost`` (and takes the pending
decision), and ``link regained`` when data returns (README, "Live monitor"). Times are when the
telemetry *arrived* (the ingest thread notes them, :meth:`LinkWatch.arrived`), not when the worker
got to it, so a backlog (while the estimator's kernels load) neither hides a gap nor makes one.
"""

from __future__ import annotations

import collections
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from ..ingest import LinkEvent


@dataclass(frozen=True, slots=True)
class TelemetryGap:
    """A vehicle's telemetry was silent from host time ``since`` to ``until`` (s), at least ``gap_s``:
    queued by the ingest thread before the first sample after it, so the worker meets it in order."""

    sysid: int
    since: float
    until: float


class LinkWatch:
    """Link state for status payloads, and the status messages that link changes call for.

    ``state`` is the payload's ``link`` table: ``state`` (``up`` / ``lost``), ``lost`` and
    ``regained`` (transport events so far), ``detail``, and ``telemetry_gaps`` once a vehicle's
    telemetry has stopped for ``gap_s`` host seconds.
    """

    def __init__(self, gap_s: float) -> None:
        self.gap_s = gap_s
        self.state: dict[str, Any] = {"state": "up", "lost": 0, "regained": 0, "detail": ""}
        self._events: collections.deque[LinkEvent] = collections.deque(maxlen=1000)
        self._gap: dict[int, float] = {}  # system id → host time (s) last seen, while its telemetry is gone
        self._arrived: dict[int, float] = {}  # system id → host time (s) its latest sample arrived (ingest thread)
        self._closed: dict[int, float] = {}  # system id → start (s) of the gap :meth:`watch` saw end without its item

    # -- the transport (events noted on the ingest thread, taken on the worker) --------------------
    def note(self, event: LinkEvent) -> None:
        """The transport reported a link event (called on the ingest thread)."""
        self._events.append(event)

    @property
    def has_news(self) -> bool:
        return bool(self._events)

    def news(self) -> Iterator[str]:
        """For each lost / regained event since the last call, the status message to publish (the
        state updated before each)."""
        while self._events:
            ev = self._events.popleft()
            if ev.kind == "lost":
                self.state.update(state="lost", lost=self.state["lost"] + 1, detail=ev.detail)
                yield f"link lost ({ev.detail})" if ev.detail else "link lost"
            elif ev.kind == "regained":
                self.state.update(state="up", regained=self.state["regained"] + 1, detail="")
                yield "link regained"
            else:
                self.state.update(state="up", detail=ev.detail)

    # -- each vehicle's telemetry, in host time --------------------------------------------------
    def arrived(self, sysid: int, now: float) -> TelemetryGap | None:
        """A sample of ``sysid`` arrived at host time ``now`` (s) (called on the ingest thread); if it
        ends a silence of at least ``gap_s``, that gap (to be queued before the sample)."""
        prev = self._arrived.get(sysid)
        self._arrived[sysid] = now
        if prev is not None and now - prev >= self.gap_s:
            return TelemetryGap(sysid, prev, now)
        return None

    def watch(self, now: float) -> tuple[list[int], list[tuple[int, float]]]:
        """Called by the worker once the feed holds nothing more: the vehicles whose telemetry has just
        been gone for ``gap_s`` (each is now in a gap), and those in a gap whose telemetry is back
        although no :class:`TelemetryGap` said so (it was dropped from a full queue), with the gap's
        length (s)."""
        lapsed, back = [], []
        for sysid, t in list(self._arrived.items()):
            since = self._gap.get(sysid)
            if since is None and now - t >= self.gap_s:
                self._gap[sysid] = t
                lapsed.append(sysid)
            elif since is not None and t > since:
                del self._gap[sysid]
                self._closed[sysid] = since
                back.append((sysid, t - since))
        return lapsed, back

    def ended(self, gap: TelemetryGap) -> bool | None:
        """A gap ended (its :class:`TelemetryGap` reached the worker): True if :meth:`watch` had reported
        it lost, False if it passed while the worker was behind, None if :meth:`watch` has already reported
        its end too (the sample after it arrived while its item was on the way)."""
        if self._closed.get(gap.sysid) == gap.since:
            del self._closed[gap.sysid]
            return None
        return self._gap.pop(gap.sysid, None) is not None

    def lost_message(self, vehicle: str) -> str:
        """Count one more telemetry gap; the status message saying so."""
        self.state["telemetry_gaps"] = self.state.get("telemetry_gaps", 0) + 1
        return f"link lost: no telemetry from {vehicle} for {self.gap_s:g} s"

    def regained_message(self, vehicle: str, gap_s: float) -> str:
        """Count one more end of a telemetry gap; the status message saying so."""
        self.state["telemetry_regained"] = self.state.get("telemetry_regained", 0) + 1
        return f"link regained: telemetry from {vehicle} again after {gap_s:.1f} s"

    def gaps(self, now: float) -> dict[int, float]:
        """The vehicles whose telemetry is gone now, with host seconds since their last sample."""
        return {sysid: now - since for sysid, since in self._gap.items()}

    def payload(self, sysid: int | None = None) -> dict[str, Any]:
        """The ``link`` table of a status payload (with ``telemetry_gap`` for vehicle ``sysid``)."""
        if sysid is None:
            return dict(self.state)
        return dict(self.state, telemetry_gap=sysid in self._gap)
