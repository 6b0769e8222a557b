"""When a vehicle's periodic work falls due: every so many seconds of its own clock, at its own phase.

A refit or a look falls due every ``period_s`` of vehicle time from the first chance it has. A
monitor started on a link with many vehicles in the air sees them all begin at once, so without a
phase every vehicle's refits came in the same few milliseconds: ten vehicles' sensor refits (about
1 ms each) delayed every estimate of that moment by 10 ms. Each vehicle therefore takes its first
turn a fraction :func:`phase_of` of the period after its first chance (0 for system id 1, so the
log of vehicle 1 runs as it always did); after that, every ``period_s``. The phase holds while the
vehicles send at the same rates (each turn comes at the first sample a period after the last); with
different rates they drift apart and back together over tens of minutes.
"""

from __future__ import annotations

import math

GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
"""Steps of this fraction of a period spread any number of vehicles evenly (the golden ratio's)."""
PHASE_SPAN_S = 10.0
"""s: a period longer than this is spread over its first this long only: the turns only have to
miss each other by milliseconds, and a job that runs once (``uavfdd calibrate`` refits its learners
once, with a period of 10¹² s) still runs near its first chance."""


def phase_of(sysid: int) -> float:
    """The share of each period (0 ≤ φ < 1) by which vehicle ``sysid`` takes its turns later than the
    first chance: ``(sysid − 1) · 0.618…`` modulo 1, so vehicles 1, 2, 3 … spread evenly at any count."""
    return ((sysid - 1) * GOLDEN) % 1.0


class Periodic:
    """Falls due at ``t₀ + φ · min(period_s, PHASE_SPAN_S)`` (``t₀``: the first :meth:`tick`), then once
    ``period_s`` (s) has passed since it last fell due."""

    __slots__ = ("period_s", "phase", "_t", "_t_start")

    def __init__(self, period_s: float, phase: float = 0.0) -> None:
        self.period_s = period_s
        self.phase = phase
        self.reset()

    def reset(self) -> None:
        """Start anew: the next :meth:`tick` is a first chance again."""
        self._t = -math.inf
        self._t_start = math.nan

    def tick(self, t: float) -> bool:
        """A chance at vehicle time ``t`` (s): True if the work falls due now."""
        if math.isnan(self._t_start):
            self._t_start = t + self.phase * min(self.period_s, PHASE_SPAN_S) if self.phase > 0.0 else t
        if t >= self._t_start and t - self._t >= self.period_s:
            self._t = t
            return True
        return False
