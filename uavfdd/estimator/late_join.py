"""Late joiners: a channel joins a running fault late only with a bias the monitor could have caught.

While the main model holds a fault, its fault filter runs on for as long as the fault lasts, and
its estimates of the healthy channels wander with the coloured gusts while their σ shrinks as if
the noise were white: over minutes ``|f̂|/σ`` crosses the isolation bar by chance. A channel that
was not a candidate within ``window_s`` of the fault's onset joins later only with a bias of at
least its minimum detectable fault (README, "The method": late joiners).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from .findings import significant
from .settings import LateJoinSettings


class LateJoin:
    """The main model's current fault episode: when it began and which channels joined it."""

    def __init__(self, settings: LateJoinSettings, channels: Sequence[int], z: float, floors: Sequence[float]) -> None:
        self.settings = settings
        self.channels = tuple(channels)
        self.z = z
        self.floors = list(floors)
        self.t0 = math.nan
        """Onset of the current episode (s; NaN without one)."""
        self.joined: set[int] = set()

    def admit(self, t: float, fault: bool, f: list[float], fs: Sequence[float], mdf: Sequence[float],
              idle: Callable[[int], bool]) -> list[float]:
        """``f`` with the channels that may not join the fault yet set to NaN: not candidates within
        ``window_s`` of its onset, not alerting (``idle``), and below their minimum detectable fault."""
        if not fault:
            self.t0 = math.nan
            return f
        if math.isnan(self.t0):
            self.t0 = t
            self.joined = set()
        early = t - self.t0 <= self.settings.window_s
        out = f
        for c in self.channels:
            if c in self.joined or not significant(f[c], fs[c], self.z, self.floors[c]):
                continue
            if early or not idle(c) or abs(f[c]) >= mdf[c]:
                self.joined.add(c)
            else:
                if out is f:
                    out = list(f)
                out[c] = math.nan
        return out
