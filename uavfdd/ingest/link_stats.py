"""Link health as MAVProxy shows it: packets received, packets lost, % loss and rate, per sender.

Every MAVLink frame carries an 8-bit sequence number that its sender (one system id and
component id) increments by one per frame. A step of ``k`` (2 ≤ k ≤ 128, modulo 256) means ``k − 1``
frames of that sender never arrived; a larger step (a step back) or a repeat (0) is a duplicate,
a reordering or a restarted sender, and counts as no loss. DataFlash records carry no sequence
number and are not counted here.

:class:`SenderStats` is one sender's record; further fields (e.g. the signing state of its frames)
join it as plain attributes and appear in :meth:`SenderStats.as_dict`. :class:`LinkStats` holds every
sender's and sums them per vehicle and over the link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

RATE_WINDOW_S = 1.0
"""Host seconds at least between the two counts a sender's rate is measured from."""


@dataclass
class SenderStats:
    """One sender's frames: ``received`` and ``lost`` (from sequence gaps), and its rate (frames per
    host second over the last :data:`RATE_WINDOW_S` or more; NaN until known)."""

    received: int = 0
    lost: int = 0
    rate_hz: float = math.nan
    _seq: int | None = field(default=None, repr=False)
    _ref: tuple[float, int] | None = field(default=None, repr=False)  # (host time s, received) for the rate

    def note(self, seq: int, host_time: float) -> int:
        """A frame with sequence number ``seq`` arrived at ``host_time`` (s, NaN if unknown); returns
        how many frames its sequence number says were lost just before it."""
        gap = 0
        if self._seq is not None:
            step = (seq - self._seq) % 256
            if 1 < step <= 128:
                gap = step - 1
        self._seq = seq
        self.received += 1
        self.lost += gap
        if math.isfinite(host_time):
            ref = self._ref
            if ref is None or host_time < ref[0]:
                self._ref = (host_time, self.received)
            elif host_time - ref[0] >= RATE_WINDOW_S:
                self.rate_hz = (self.received - ref[1]) / (host_time - ref[0])
                self._ref = (host_time, self.received)
        return gap

    def as_dict(self) -> dict[str, Any]:
        """``received``, ``lost``, ``loss_pct`` and ``rate_hz`` (None where unknown), JSON-ready."""
        return summarise(self.received, self.lost, self.rate_hz)


def loss_pct(received: int, lost: int) -> float | None:
    """Lost frames as a percentage of the frames sent (received + lost); None before any frame."""
    sent = received + lost
    return 100.0 * lost / sent if sent else None


def summarise(received: int, lost: int, rate_hz: float) -> dict[str, Any]:
    """The JSON table of a sender, a vehicle or a link."""
    pct = loss_pct(received, lost)
    return {
        "received": received,
        "lost": lost,
        "loss_pct": None if pct is None else round(pct, 3),
        "rate_hz": round(rate_hz, 2) if math.isfinite(rate_hz) else None,
    }


class LinkStats:
    """Every sender seen on a link, by ``(system id, component id)``."""

    def __init__(self) -> None:
        self.senders: dict[tuple[int, int], SenderStats] = {}

    def note(self, sysid: int, compid: int, seq: int, host_time: float) -> int:
        """One frame of sender ``(sysid, compid)``; returns the frames lost just before it."""
        s = self.senders.get((sysid, compid))
        if s is None:
            s = self.senders[(sysid, compid)] = SenderStats()
        return s.note(seq, host_time)

    def total(self, sysid: int | None = None) -> dict[str, Any]:
        """The table summed over the senders of vehicle ``sysid`` (None: every sender)."""
        chosen = [s for (sy, _), s in self.senders.items() if sysid is None or sy == sysid]
        rates = [s.rate_hz for s in chosen if math.isfinite(s.rate_hz)]
        return summarise(sum(s.received for s in chosen), sum(s.lost for s in chosen),
                         sum(rates) if rates else math.nan)

    def as_dict(self, sysid: int | None = None) -> dict[str, Any]:
        """``{"total": …, "senders": {"<sysid>/<compid>": …}}`` of vehicle ``sysid`` (None: every
        sender), JSON-ready."""
        return {
            "total": self.total(sysid),
            "senders": {f"{sy}/{co}": s.as_dict() for (sy, co), s in sorted(self.senders.items())
                        if sysid is None or sy == sysid},
        }
