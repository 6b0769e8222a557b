"""Onset persistence: a step stays in the reading, a gust goes out of it.

Without the vanes the airspeed hypothesis cannot tell its airspeed from its bias once its fault
filter has won (README, "The method"), so a single gust reading it took for a step's onset is held
as a bias for seconds: its fault estimate no longer says whether the reading is still off. The
reading against the model's open-loop prediction says it. With ``r = y − ℓ`` (the reading minus
the model's running prediction lagged like the sensor, :mod:`uavfdd.estimator.sensors`), a bias
``f`` that began at the onset moves ``r`` by ``f`` and keeps it there; a gust moves it and lets go
within the sensor's lag. So while an onset is being confirmed, a bias finding of size ``f`` stands
only while the reading's displacement since the onset, ``d = r_now − r₀``, is nearer ``f`` than
none: ``d f > f² / 2``. ``r₀`` is the median of ``r`` over the ``window_s`` before the model's win
(the readings before the one that won it); the turbulence the IMU does not see moves ``d`` as a
random walk over the few readings of a confirmation only. A bias the reading has let go of for
``rearm_s`` returns the hypothesis to no-fault, as an insignificant one does: left to win, the
fault filter holds the gust's bias for seconds while the turbulence carries ``d`` across ``f/2``
now and then, and one such streak raised it (``sitl_nofault.tlog``'s loiter: +2.0 m/s, 4.4 s).
"""

from __future__ import annotations

import math
import statistics
from collections import deque


def persists(d: float, f: float) -> bool:
    """The displacement ``d`` since the onset is nearer the fault estimate ``f`` than none: ``d f > f²/2``."""
    return d * f > 0.5 * f * f


class OnsetAnchor:
    """One channel's recent residuals against the model, and the one from before the running onset."""

    def __init__(self, window_s: float = 1.0) -> None:
        self.window_s = window_s
        self._r: deque[tuple[float, float]] = deque()
        self.r0 = math.nan
        """The residual before the onset being confirmed (NaN: no onset running)."""
        self.t_let_go = math.nan
        """When the reading first let go of the running onset's bias (NaN: it has not)."""

    def note(self, t: float, r: float) -> None:
        """A reading's residual ``r`` (units of the reading) at ``t``."""
        self._r.append((t, r))
        while len(self._r) > 2 and t - self._r[1][0] >= self.window_s:
            self._r.popleft()

    def follow(self, winning: bool) -> None:
        """The model that calls the channel wins (its fault hypothesis) at this decision: anchor at the
        first such decision, forget the anchor when it lets go."""
        if not winning:
            self.r0 = math.nan
            self.t_let_go = math.nan
        elif math.isnan(self.r0) and len(self._r) >= 2:
            self.r0 = statistics.median(r for _, r in list(self._r)[:-1])

    def stands(self, f: float) -> bool:
        """A bias finding ``f`` stands: no anchor to judge by, or the reading still holds it."""
        if math.isnan(self.r0) or not self._r:
            return True
        return persists(self._r[-1][1] - self.r0, f)

    def let_go_for(self, t: float) -> float:
        """The reading let go of the running onset's bias at ``t`` (s of vehicle time): how long since
        it first did (0 the first time). A step that stays in the reading is raised within its
        confirmation; a gust's bias that the fault filter keeps is not in the reading, which only
        wanders across ``f/2`` with the turbulence now and then."""
        if math.isnan(self.t_let_go):
            self.t_let_go = t
        return t - self.t_let_go

    def restart(self) -> None:
        self._r.clear()
        self.r0 = math.nan
        self.t_let_go = math.nan
