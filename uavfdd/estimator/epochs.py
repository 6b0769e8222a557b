"""Decision epochs: when the coordinator decides, and at what rate it does.

An air-data sample opens an epoch at its time; the decision is taken when vehicle time moves past
it, so channels stamped with the same time are fused into one decision (README, "The method") —
or as soon as every input expected at that time is in: each input's :class:`Cadence` (its latest
time and its recent intervals) says whether a sample of it is due at the
epoch's time, so the decision need not wait for the next sample (one IMU period later). Where an
input's cadence is not known yet, or a sample it promised does not come, the decision waits for
time to move on as before; a sample that comes at the epoch's time unannounced after an early
decision is fused after it.
The rates (from the median interval of recent sample times) set the warm-up length in decisions.
"""

from __future__ import annotations

import math

SAME_TIME_S = 1e-9
"""s: times this close are the same time stamp (ms and µs stamps of one instant differ in the last bit)."""


def rate_hz(times: list[float]) -> float | None:
    """Sample rate (Hz) from the median interval of recent sample times (None if unknown)."""
    if len(times) < 3:
        return None
    d = median_interval(times)
    return 1.0 / d if d > 1e-3 else None


def median_interval(times: list[float]) -> float:
    """The median of the intervals between consecutive ``times`` (at least two), as ``np.median`` of
    ``np.diff`` gives it, in plain Python: the lists are a few times long and this runs at every
    check of an epoch (numpy's call overhead was a third of the estimator's time)."""
    return median([b - a for a, b in zip(times, times[1:], strict=False)])


def median(values: list[float]) -> float:
    """The median of ``values`` (at least one), as ``np.median`` gives it."""
    d = sorted(values)
    n = len(d)
    return d[n // 2] if n % 2 else (d[n // 2 - 1] + d[n // 2]) / 2.0


def period_of(intervals: list[float]) -> float | None:
    """s: the period :func:`rate_hz` says of the times with these consecutive ``intervals``."""
    if len(intervals) < 2:
        return None
    d = median(intervals)
    return 1.0 / (1.0 / d) if d > 1e-3 else None


class Cadence:
    """When samples of one input arrive: the latest distinct times (s), and from them its period."""

    KEEP = 8
    """Distinct times kept."""
    TOLERANCE = 0.1
    """A sample is due at ``t`` if one of its recent intervals after its latest time lands within this
    fraction of a period of ``t`` (or :data:`MIN_TOLERANCE_S`): samples that share a decision share its
    time stamp exactly."""
    MIN_TOLERANCE_S = 0.002
    """s: twice the 1 ms resolution of ``time_boot_ms``."""
    ACTIVE_PERIODS = 3.0
    """An input whose latest sample is more than this many periods old is no longer expected."""

    def __init__(self) -> None:
        self.times: list[float] = []
        self._period: float | None = None
        self._intervals: list[float] = []
        """The intervals between consecutive :attr:`times` (kept with them: :meth:`blocks` runs at
        every check of an epoch, a note once per sample)."""

    def note(self, t: float) -> None:
        if self.times and t < self.times[-1]:
            self.times = []  # time went back (a reboot): learn the cadence again
            self._period = None
            self._intervals = []
        if not self.times or t > self.times[-1]:
            ts = self.times
            if ts:
                self._intervals.append(t - ts[-1])
                del self._intervals[: -(self.KEEP - 1)]
            ts.append(t)
            del ts[:-self.KEEP]
            self._period = period_of(self._intervals)

    def period(self) -> float | None:
        """s: the median interval of the recent times (None while unknown)."""
        return self._period

    def blocks(self, t: float) -> bool | None:
        """Does an epoch at ``t`` wait for this input? True if a sample of it is due at ``t`` and not in
        yet; False if it is in, or none is due; None if its cadence is not known yet."""
        if not self.times:
            return False
        last = self.times[-1]
        if last >= t - SAME_TIME_S:
            return False
        period = self.period()
        if period is None:
            return None if t - last < 1.0 else False
        gap = t - last
        if gap > self.ACTIVE_PERIODS * period:
            return False  # it has stopped: nothing to wait for
        # due if any recent interval leads from its latest time to ``t``: a schedule need not be regular
        # (AoA on 2 of every 5 IMU ticks comes 40 and 60 ms apart, and at every airspeed time stamp)
        tol = max(self.TOLERANCE * period, self.MIN_TOLERANCE_S)
        for d in self._intervals:
            if abs(d - gap) <= tol:
                return True
        return False


class EpochClock:
    """The open epoch (if any), the recent airspeed and vane sample times, and the cadence of every
    input that feeds a decision (:meth:`seen`), which tells when an epoch is :meth:`complete`."""

    KEEP = 10
    """Sample times kept per kind, for the rates."""

    def __init__(self, vane_epochs: bool) -> None:
        self.vane_epochs = vane_epochs
        """Every AoA/sideslip sample opens its own epoch (else the vanes fold into the airspeed's)."""
        self.pending = False
        """An epoch is open."""
        self.t = math.nan
        """Time of the open epoch (s)."""
        self._air: list[float] = []
        self._vane: list[float] = []
        self._cadence: dict[str, Cadence] = {}

    def seen(self, kind: str, t: float) -> None:
        """A sample of input ``kind`` (attitude, an air-data channel, ground velocity) at ``t`` (s)."""
        c = self._cadence.get(kind)
        if c is None:
            c = self._cadence[kind] = Cadence()
        c.note(t)

    def complete(self) -> bool:
        """An epoch is open and every input due at its time is in: decide now."""
        if not self.pending:
            return False
        t = self.t
        return all(c.blocks(t) is False for c in self._cadence.values())

    def note_airspeed(self, t: float) -> None:
        self._air.append(t)
        del self._air[:-self.KEEP]

    def note_vane(self, t: float) -> None:
        """A vane sample at ``t`` (counted once per time stamp, for the vane epoch rate)."""
        if self.vane_epochs and (not self._vane or t != self._vane[-1]):
            self._vane.append(t)
            del self._vane[:-self.KEEP]

    def open(self, t: float, t_filter: float) -> None:
        """A sample at ``t`` opens (or joins) the epoch; never before the filter time."""
        self.pending = True
        self.t = max(t, t_filter)

    def due(self, t: float) -> bool:
        """Time ``t`` is past the open epoch: decide before integrating on."""
        return self.pending and t > self.t + SAME_TIME_S

    def close(self, t_filter: float) -> float:
        """Close the open epoch; returns its time (the filter time if it had none)."""
        self.pending = False
        return self.t if math.isfinite(self.t) else t_filter

    def cancel(self) -> None:
        """The estimator stopped or restarted: no epoch is open."""
        self.pending = False
        self.t = math.nan

    def airspeed_rate(self) -> float:
        """Air-data epoch rate (Hz) from the recent airspeed sample times (10 Hz if unknown)."""
        r = rate_hz(self._air)
        return 10.0 if r is None else r

    def rate(self) -> float:
        """Decision rate (Hz): the airspeed's, or the vanes' where they open epochs and are faster."""
        a = self.airspeed_rate()
        v = rate_hz(self._vane)
        return a if v is None else max(a, v)
