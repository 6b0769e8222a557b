"""Decision epochs: when the coordinator decides, and at what rate it does.

An air-data sample opens an epoch at its time; the decision is taken when vehicle time moves past
it, so channels stamped with the same time are fused into one decision (README, "The method").
The rates (from the median interval of recent sample times) set the warm-up length in decisions.
"""

from __future__ import annotations

import math

import numpy as np


def rate_hz(times: list[float]) -> float | None:
    """Sample rate (Hz) from the median interval of recent sample times (None if unknown)."""
    if len(times) < 3:
        return None
    d = float(np.median(np.diff(times)))
    return 1.0 / d if d > 1e-3 else None


class EpochClock:
    """The open epoch (if any), and the recent airspeed and vane sample times."""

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
        return self.pending and t > self.t + 1e-9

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
