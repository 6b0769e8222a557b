"""Stuck sensors: a reading that stops moving while a live sensor could not.

Over the last ``window_s`` (at least 5 samples) the reading's range stays below ``tol`` × the
channel's noise σ: impossible for a live sensor, whose noise alone moves it. A frozen reading is
no longer fused (the estimator follows the IMU instead), and it is alerted as ``stuck`` with the
reading's offset from the estimator's IMU-propagated value (README, "The method").
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from .counters import Tally
from .findings import Finding
from .settings import StuckSettings


class StuckDetector:
    """Frozen-reading test of the air-data channels of one vehicle (it lives as long as the vehicle)."""

    def __init__(self, settings: StuckSettings, noise_var: Sequence[float], tally: Tally) -> None:
        """``noise_var``: each air-data channel's measurement noise variance (m²/s², rad²)."""
        self.settings = settings
        self.tol = [settings.tol * math.sqrt(r) for r in noise_var[:3]]
        self.tally = tally
        self.stuck = [False, False, False]
        self._hist: list[list[tuple[float, float]]] = [[], [], []]

    def observe(self, c: int, t: float, v: float) -> bool:
        """A reading ``v`` of channel ``c`` at ``t``; returns whether the channel is frozen now."""
        h = self._hist[c]
        h.append((t, v))
        w = self.settings.window_s
        while len(h) > 2 and t - h[1][0] >= w:
            h.pop(0)
        frozen = False
        if len(h) >= 5 and t - h[0][0] >= 0.9 * w:
            tol = self.tol[c]
            lo = hi = v
            for _, x in reversed(h):  # a live sensor leaves the band within a sample or two
                lo = x if x < lo else lo
                hi = x if x > hi else hi
                if hi - lo > tol:
                    break
            frozen = hi - lo <= tol
        if frozen and not self.stuck[c]:
            self.tally.add("stuck_detected")
        self.stuck[c] = frozen
        return frozen

    def findings(self, latest: Mapping[int, tuple[float, float]], x: Sequence[float],
                 innovation_var: Sequence[float]) -> dict[int, Finding]:
        """One finding per frozen channel: the reading minus the estimate ``x``, with the no-fault
        innovation σ."""
        return {c: Finding(c, "stuck", latest[c][1] - x[c], math.sqrt(innovation_var[c]))
                for c in range(3) if self.stuck[c] and c in latest}

    @property
    def names(self) -> list[int]:
        """The frozen channels."""
        return [c for c in range(3) if self.stuck[c]]
