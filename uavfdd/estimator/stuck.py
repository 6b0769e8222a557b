"""Stuck sensors: a reading that stops moving while its sensor and the model say it should move.

Over the last ``window_s`` a live reading moves by what the true value does plus its own noise.
With the sensor's learned white noise σ, random walk ``w`` and lag ``τ``
(:mod:`uavfdd.estimator.sensors`) and the model's predicted increments ``Δm`` lagged by ``τ``
(``Δℓ``), a live reading's movement over ``n`` increments is expected to be about

- ``E₁ = Σ Δℓ² + n (2σ² + w²)`` in its first differences (what the model says the value did, plus
  noise and the turbulence the IMU does not see), and
- ``E₂ = Σ (Δ²ℓ)² + n (6σ² + 2w²)`` in its second differences (its roughness: a noisy sensor is
  rough however smooth the flight).

The reading is **stuck** when its observed movement ``O₁ = Σ Δy²`` or roughness ``O₂ = Σ (Δ²y)²``
falls below ``tol²`` of the expected one, and the expected one is more than the sensor's
resolution allows: ``E ≥ n (k_res · resolution)²``. A quantised, smooth sensor in steady flight
(expected movement below its resolution) is never stuck; one that tracks the model is healthy.
Until the sensor's noise has been learned the test uses the model alone (σ = w = 0).

A frozen reading is no longer fused (the estimator follows the IMU instead); the finding carries
the evidence: the model's predicted change and the observed change over the window, and the
expected and observed RMS movement per increment.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence

from .counters import Tally
from .findings import Finding
from .sensors import Learned
from .settings import StuckSettings


def movement(y: Sequence[float], ell: Sequence[float], noise: float,
             walk: float) -> tuple[float, float, float, float, int]:
    """``(O₁, E₁, O₂, E₂, n)`` of readings ``y`` against the lagged model ``ell`` (same times), for
    white noise σ = ``noise`` and random walk ``walk`` per increment (module docstring)."""
    o1 = e1 = o2 = e2 = 0.0
    dy0 = dl0 = math.nan
    n = len(y) - 1
    for k in range(n):
        dy, dl = y[k + 1] - y[k], ell[k + 1] - ell[k]
        o1 += dy * dy
        e1 += dl * dl
        if k:
            a, b = dy - dy0, dl - dl0
            o2 += a * a
            e2 += b * b
        dy0, dl0 = dy, dl
    s2, w2 = noise * noise, walk * walk
    return o1, e1 + n * (2 * s2 + w2), o2, e2 + max(n - 1, 0) * (6 * s2 + 2 * w2), n


class StuckDetector:
    """Frozen-reading test of the air-data channels of one vehicle (it lives as long as the vehicle)."""

    def __init__(self, settings: StuckSettings, tally: Tally) -> None:
        self.settings = settings
        self.tally = tally
        self.stuck = [False, False, False]
        self.evidence: list[dict[str, float]] = [{}, {}, {}]
        self._hist: list[deque[tuple[float, float, float]]] = [deque(), deque(), deque()]

    def restart(self) -> None:
        """The model's running prediction starts anew: forget the readings against the old one."""
        for h in self._hist:
            h.clear()

    def observe(self, c: int, t: float, y: float, m: float, sensor: Learned, copy: bool) -> bool:
        """A reading ``y`` of channel ``c`` at ``t`` with the model's running prediction ``m``, the
        channel's learned sensor, and whether ``y`` is a copy of the last reading; returns whether
        the channel is frozen now."""
        h = self._hist[c]
        w = self.settings.window_s
        # the model lagged like the sensor: ℓ_k = a ℓ_{k−1} + (1 − a) m_k
        ell = m
        if h and sensor.lag_s > 0:
            a = math.exp(-(t - h[-1][0]) / sensor.lag_s)
            ell = a * h[-1][2] + (1.0 - a) * m
        if copy and len(h) > 1 and h[-1][1] == y and h[-2][1] == y:
            h.pop()  # a run of copies keeps its first and its latest reading
        h.append((t, y, ell))
        while len(h) > 2 and t - h[1][0] >= w:
            h.popleft()
        frozen = False
        self.evidence[c] = {}
        if t - h[0][0] >= 0.9 * w and (len(h) >= 5 or copy):
            frozen = self._test(c, h, sensor)
        if frozen and not self.stuck[c]:
            self.tally.add("stuck_detected")
        self.stuck[c] = frozen
        return frozen

    def _test(self, c: int, h: deque[tuple[float, float, float]], sensor: Learned) -> bool:
        s = self.settings
        span = h[-1][0] - h[0][0]
        rate = sensor.update_hz if math.isfinite(sensor.update_hz) else len(h) / max(span, 1e-3)
        y = [e[1] for e in h]
        ell = [e[2] for e in h]
        learned = sensor.n > 0 and math.isfinite(sensor.noise)
        noise = sensor.noise if learned else 0.0
        walk = sensor.walk if learned and math.isfinite(sensor.walk) else 0.0
        o1, e1, o2, e2, n = movement(y, ell, noise, walk)
        steps = max(n, int(round(span * rate)))  # the increments a live sensor makes (copies folded)
        per = 2 * noise * noise + walk * walk
        e1 += (steps - n) * per
        e2 *= steps / max(n, 1)
        res = sensor.resolution if math.isfinite(sensor.resolution) else 0.0
        bar = steps * (s.k_res * res) ** 2
        tol2 = s.tol * s.tol
        frozen = (e1 > bar and e1 > 0 and o1 <= tol2 * e1) or (n >= 4 and e2 > bar and e2 > 0 and o2 <= tol2 * e2)
        if frozen:
            self.evidence[c] = {"predicted_change": ell[-1] - ell[0], "observed_change": y[-1] - y[0],
                                "expected_rms": math.sqrt(e1 / steps), "observed_rms": math.sqrt(o1 / steps),
                                "window_s": span}
        return frozen

    def findings(self, latest: Mapping[int, tuple[float, float]], x: Sequence[float],
                 innovation_var: Sequence[float]) -> dict[int, Finding]:
        """One finding per frozen channel: the reading minus the estimate ``x``, with the no-fault
        innovation σ, and the evidence (predicted and observed change over the window)."""
        return {c: Finding(c, "stuck", latest[c][1] - x[c], math.sqrt(innovation_var[c]), dict(self.evidence[c]))
                for c in range(3) if self.stuck[c] and c in latest}

    @property
    def names(self) -> list[int]:
        """The frozen channels."""
        return [c for c in range(3) if self.stuck[c]]
