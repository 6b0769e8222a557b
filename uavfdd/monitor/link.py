"""The link as the worker sees it: the transport's own lost / regained events, and each vehicle's
telemetry watched in host time.

TCP reconnects and UDP keeps listening; the ingest side reports ``lost`` / ``regained`` as
:class:`~uavfdd.ingest.LinkEvent` items. Independently, after ``gap_s`` host seconds without
telemetry from a vehicle the worker publishes a status saying ``link lost`` (and takes the pending
decision), and ``link regained`` when data returns (README, "Live monitor").
"""

from __future__ import annotations

import collections
from collections.abc import Iterator
from typing import Any

from ..ingest import LinkEvent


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
        self._last_seen: dict[int, float] = {}  # system id → host time (s) of its latest sample
        self._gap: dict[int, float] = {}  # system id → host time (s) last seen, while its telemetry is gone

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
    def seen(self, sysid: int, now: float) -> float | None:
        """A sample from ``sysid`` at host time ``now`` (s); if it ends a gap, the gap's length (s)."""
        since = self._gap.pop(sysid, None)
        self._last_seen[sysid] = now
        return None if since is None else now - since

    def lapsed(self, now: float) -> list[int]:
        """The vehicles whose telemetry has just been gone for ``gap_s``: each is now in a gap."""
        out = []
        for sysid, seen in self._last_seen.items():
            if sysid not in self._gap and now - seen >= self.gap_s:
                self._gap[sysid] = seen
                out.append(sysid)
        return out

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
