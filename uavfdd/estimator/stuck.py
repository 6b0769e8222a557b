"""Stuck sensors: a reading that stops moving while its sensor and the model say it should move.

A live reading moves by what the true value does plus its own noise. With the sensor's learned
white noise σ, its random walk ``w`` against the model per reading and its lag ``τ``
(:mod:`uavfdd.estimator.sensors`), over the last ``window_s`` (``n`` increments a live sensor
makes) the reading is **stuck** when either

- **its noise vanished**: its roughness, the sum of squared second differences ``O₂ = Σ (Δ²y)²``,
  falls below ``tol²`` of what its white noise alone gives, ``E₂ = 6 σ² (n − 1)``, where that
  noise is more than its resolution allows (``σ ≥ k_res · resolution``) and makes most of the
  reading's roughness (``6σ² ≥ 2w²``). A smooth sensor (σ small: an air-data computer's filtered
  output, whose roughness follows the flight, not the sensor) is never judged this way; or
- **the model says it moved**: the model's predicted change over the window, lagged like the
  sensor (``D = ℓ_last − ℓ_first``), exceeds ``k_sigma`` σ of the model's prediction over the window,
  ``σ_D = √(n (w² + 2σ²))``, plus ``k_res`` resolution steps, while the reading's range stays below
  ``tol |D|``, and no other air-data channel is alerting (a faulty sensor fused elsewhere makes the
  model's prediction of this one wrong). A smooth sensor that tracks the model is healthy.

Until the sensor has been learned (its first fit) the test does not judge: the uncertainty of the
model's prediction is unknown. A frozen reading is no longer fused (the estimator follows the IMU
instead); the finding carries the evidence: the predicted and the observed change over the window,
and the observed against the expected RMS movement per reading.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence

from .counters import Tally
from .findings import Finding
from .sensors import Learned
from .settings import StuckSettings


def roughness(y: Sequence[float]) -> float:
    """``Σ (Δ²y)²``: the sum of squared second differences of the readings ``y``."""
    o2 = 0.0
    for k in range(len(y) - 2):
        d = y[k + 2] - 2.0 * y[k + 1] + y[k]
        o2 += d * d
    return o2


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

    def observe(self, c: int, t: float, y: float, m: float, sensor: Learned, model_ok: bool = True) -> bool:
        """A reading ``y`` of channel ``c`` at ``t`` (copies of the last one included) with the model's
        running prediction ``m``, the channel's learned sensor, and whether the model's prediction
        may be trusted (no other channel alerting); returns whether the channel is frozen now."""
        h = self._hist[c]
        w = self.settings.window_s
        # the model lagged like the sensor: ℓ_k = a ℓ_{k−1} + (1 − a) m_k
        ell = m
        if h and sensor.lag_s > 0:
            a = math.exp(-(t - h[-1][0]) / sensor.lag_s)
            ell = a * h[-1][2] + (1.0 - a) * m
        h.append((t, y, ell))
        while len(h) > 2 and t - h[1][0] >= w:
            h.popleft()
        frozen = False
        self.evidence[c] = {}
        if t - h[0][0] >= 0.9 * w and len(h) >= 5:
            frozen = self._test(c, h, sensor, model_ok)
        if frozen and not self.stuck[c]:
            self.tally.add("stuck_detected")
        self.stuck[c] = frozen
        return frozen

    def _test(self, c: int, h: deque[tuple[float, float, float]], sensor: Learned, model_ok: bool) -> bool:
        s = self.settings
        if sensor.n == 0 or not math.isfinite(sensor.noise):
            return False
        span = h[-1][0] - h[0][0]
        rate = sensor.update_hz if math.isfinite(sensor.update_hz) else len(h) / max(span, 1e-3)
        steps = min(len(h) - 1, int(round(span * rate)))  # the new values a live sensor gives (copies aside)
        y = [e[1] for e in h]
        res = sensor.resolution if math.isfinite(sensor.resolution) else 0.0
        s2 = sensor.noise ** 2
        walk = sensor.walk if math.isfinite(sensor.walk) else 0.0
        o2 = roughness(y)
        e2 = 6.0 * s2 * (steps - 1)
        noisy = sensor.noise >= s.k_res * res and 3.0 * s2 >= walk * walk
        quiet = steps >= 5 and noisy and e2 > 0 and o2 <= s.tol ** 2 * e2
        d, dy = h[-1][2] - h[0][2], y[-1] - y[0]
        sigma_d = math.sqrt(steps * (walk * walk + 2.0 * s2))
        moved = model_ok and abs(d) >= s.k_sigma * sigma_d + s.k_res * res and max(y) - min(y) <= s.tol * abs(d)
        if quiet or moved:
            self.evidence[c] = {"predicted_change": d, "observed_change": dy, "predicted_sigma": sigma_d,
                                "expected_rms": math.sqrt(2.0 * s2 + walk * walk + d * d / steps / steps),
                                "observed_rms": math.sqrt(sum((b - a) ** 2 for a, b in zip(y[:-1], y[1:], strict=True)) / steps),
                                "window_s": span}
            return True
        return False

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
