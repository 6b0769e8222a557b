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

The same holds for a vane's new bias in the main model (part ``vane_onset``): its fault filter cannot
tell an angle from its bias either, and one anchor per vane judges it the same way
(:meth:`~uavfdd.estimator.online.VehicleEstimator._vane_onsets`).
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Sequence


def persists(d: float, f: float) -> bool:
    """The displacement ``d`` since the onset is nearer the fault estimate ``f`` than none: ``d f > f²/2``."""
    return d * f > 0.5 * f * f


def anchor_length(r: Sequence[float]) -> int | None:
    """How many of the latest residuals ``r`` (oldest first) an onset's anchor takes: their median misses
    the level at the onset by about ``σ²/n`` of the residual's white part and ``w² n / 2`` of its walk
    per reading, least at ``n = √2 σ / w`` (at least 1, at most all). ``σ²`` and ``w²`` come from the
    residuals themselves, their variogram at lags 1 and 2: ``γ₁ = 2σ² + w²``, ``γ₂ = 2σ² + 2w²``, so the
    anchor follows the air as it is (a vane in gusts the IMU does not see wanders: the last readings;
    one in a model ringing from reading to reading jitters: all of them). A rough estimate on the
    second's readings: where ``σ ≫ w``, ``w²`` is the small difference of two large terms and it may
    say anything from several readings to all, which is then about as good. None with fewer than 4."""
    n = len(r)
    if n < 4:
        return None
    g1 = sum((b - a) ** 2 for a, b in zip(r[:-1], r[1:], strict=True)) / (n - 1)
    g2 = sum((b - a) ** 2 for a, b in zip(r[:-2], r[2:], strict=True)) / (n - 2)
    w2 = g2 - g1
    s2 = 0.5 * (2.0 * g1 - g2)
    if w2 <= 0.0:
        return n
    if s2 <= 0.0:
        return 1
    return max(1, min(n, round(math.sqrt(2.0 * s2 / w2))))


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
        first such decision (the median of the last :meth:`anchor_readings` residuals before the
        latest), forget the anchor when it lets go."""
        if not winning:
            self.r0 = math.nan
            self.t_let_go = math.nan
        elif math.isnan(self.r0) and len(self._r) >= 2:
            before = [r for _, r in list(self._r)[:-1]]
            last = self.anchor_readings(before)
            self.r0 = statistics.median(before[-last:] if last else before)

    def anchor_readings(self, before: Sequence[float]) -> int | None:
        """How many of the residuals ``before`` an onset the anchor takes: all of them (None)."""
        return None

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


class VaneAnchor(OnsetAnchor):
    """A vane's onset anchor: on as many of the residuals before the onset as their own variogram asks
    (:func:`anchor_length`), for a vane wanders against the model with the gusts the IMU does not see."""

    def anchor_readings(self, before: Sequence[float]) -> int | None:
        return anchor_length(before)
