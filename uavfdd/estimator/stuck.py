"""Stuck sensors: a reading that stops moving while its sensor and the model say it should move.

A live reading moves by what the true value does plus its own noise. With the sensor's learned
white noise σ, its random walk ``w`` against the model per reading and its lag ``τ``
(:mod:`uavfdd.estimator.sensors`), over the last ``window_s`` (``n`` increments a live sensor
makes) the reading is **stuck** when either

- **its noise vanished**: its roughness, the sum of squared second differences ``O₂ = Σ (Δ²y)²``,
  falls below ``tol²`` of what its white noise alone gives, ``E₂ = 6 σ² (n − 1)``, where that
  noise is more than its resolution allows (``σ ≥ k_res · resolution``) and makes most of the
  reading's roughness (``6σ² ≥ 2w²``); σ here is the learned noise, but no more than the reading's
  own second differences allow (:func:`quiet_noise`). A smooth sensor (σ small: an air-data
  computer's filtered output, whose roughness follows the flight, not the sensor) is never judged
  this way; or
- **the model says it moved**: the model's predicted change over the window, lagged like the
  sensor (``D = ℓ_last − ℓ_first``), exceeds ``k_sigma`` σ of the model's prediction over the window,
  ``σ_D = √(n (w² + 2σ²))`` or, where it is larger, the σ of that error measured on the vehicle
  (:class:`PredictionErrors`), plus ``k_res`` resolution steps, while the reading's range stays below
  ``tol |D|``, and no other air-data channel is alerting (a faulty sensor fused elsewhere makes the
  model's prediction of this one wrong). A smooth sensor that tracks the model is healthy.

A reading found frozen **stays frozen until it moves again** (:class:`Window`): until it follows a
change the model calls (its change over the window nearer the predicted one than none), its range
passes :func:`live_range`, or, if its noise vanishing gave it away, its noise is back. The
model-moved test can only judge while the model moves; let go when the model is still, a frozen
reading was fused again and the airspeed hypothesis, which cannot tell its airspeed from its bias
without the vanes, learned the frozen value as the airspeed and held a bias past the fault's end.

A reading that stops following the model while its noise goes on (a stuck vane or a trapped
pressure behind an air-data computer, which keeps adding its own noise) is found by the still test
of :mod:`.still`, where the method has it (part ``still_check``); it is stuck until that test lets
it go.

While a reading is not fused the model is charged for what the IMU does not see in that channel
(:attr:`HeldBack.unseen`), and a vane's reading that moves again is fused once its return
through the sensor's lag has settled (:func:`settled`): it is no longer stuck, and its alert can
clear, in the meantime.

Until the sensor has been learned (its first fit) the test does not judge: the uncertainty of the
model's prediction is unknown. A frozen reading is no longer fused (the estimator follows the IMU
instead); the finding carries the evidence: the predicted and the observed change over the window,
and the observed against the expected RMS movement per reading.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .counters import Tally
from .findings import Finding
from .sag import tail_sigma
from .sensors import Learned
from .settings import StuckSettings
from .still import StillTest


def roughness(y: Sequence[float]) -> float:
    """``Σ (Δ²y)²``: the sum of squared second differences of the readings ``y``."""
    o2 = 0.0
    for k in range(len(y) - 2):
        d = y[k + 2] - 2.0 * y[k + 1] + y[k]
        o2 += d * d
    return o2


@dataclass(frozen=True, slots=True)
class Window:
    """What the readings of one window say against the sensor and the model (units of the reading)."""

    quiet: bool
    """Its noise vanished (the roughness test)."""
    moved: bool
    """The model says it moved and the reading did not (the model-moved test)."""
    noise_back: bool
    """Its roughness is what its white noise gives (where the roughness test can tell)."""
    live: bool
    """It moves as a live sensor does: it followed a change the model calls (its change is nearer
    the predicted one than none), or its range is past :func:`live_range`."""
    evidence: dict[str, float]
    """The predicted and observed change over the window, and the RMS movement per reading (when frozen)."""


def live_range(noise: float, sigma_d: float, res: float, tol: float, k_sigma: float, k_res: float) -> float:
    """The range over the window past which a reading found frozen is moving again:
    ``max(k_sigma √2 σ, tol k_sigma σ_D, k_res resolution)``: more than ``k_sigma`` σ of the white
    noise between two readings, than the model-moved test tolerates of the least change it calls,
    and than the resolution allows. A frozen value that drifts by a conversion (TAS from a stuck EAS
    as the altitude changes) or keeps the sensor's noise stays within it."""
    return max(k_sigma * math.sqrt(2.0) * noise, tol * k_sigma * sigma_d, k_res * res)


def settled(dy: float, sensor: Learned, s: StuckSettings, since_s: float) -> bool:
    """Has the return of a vane's reading that was frozen settled? Its latest change ``dy`` is within
    ``settle_z`` σ of its own noise between two readings (``√2`` :attr:`~.sensors.Learned.own_noise`,
    at least ``k_res`` resolution steps), or it has moved for ``settle_max_s``. A lagged sensor (an
    air-data computer's) comes back over several readings; fused at its first, the model's variance,
    grown while the reading was not fused, went to the first value and the rest of the return (2.3°
    of a vane's 8°) was taken for a new bias."""
    noise = sensor.own_noise if math.isfinite(sensor.own_noise) else sensor.noise
    res = sensor.resolution if math.isfinite(sensor.resolution) else 0.0
    bar = max(s.settle_z * math.sqrt(2.0) * noise if math.isfinite(noise) else 0.0, s.k_res * res)
    return abs(dy) <= bar or since_s >= s.settle_max_s


def quiet_noise(sensor: Learned) -> float:
    """The white noise σ whose vanishing the roughness test looks for: the learned noise, but no more
    than the reading's own second differences allow (:attr:`~.sensors.Learned.own_noise`). The noise
    against the model holds the model's fast error too; taken for the sensor's, a smooth reading in a
    calm second looked frozen (an air-data computer's AoA on an airframe moving with the gusts: two
    alerts on healthy vanes in the evaluation's 288 flights)."""
    own = sensor.own_noise
    return own if own < sensor.noise else sensor.noise


def judge(h: Sequence[tuple[float, float, float]], sensor: Learned, s: StuckSettings, model_ok: bool,
          sigma_seen: float = math.nan) -> Window:
    """The window ``h`` of ``(t, reading, lagged model)`` of a learned sensor (module docstring).
    ``sigma_seen``: the σ of the model's error over a window measured on this vehicle
    (:class:`PredictionErrors`); the model-moved test takes the larger of it and ``σ_D``."""
    span = h[-1][0] - h[0][0]
    rate = sensor.update_hz if math.isfinite(sensor.update_hz) else len(h) / max(span, 1e-3)
    steps = min(len(h) - 1, int(round(span * rate)))  # the new values a live sensor gives (copies aside)
    y = [e[1] for e in h]
    res = sensor.resolution if math.isfinite(sensor.resolution) else 0.0
    s2 = sensor.noise ** 2
    walk = sensor.walk if math.isfinite(sensor.walk) else 0.0
    o2 = roughness(y)
    q = quiet_noise(sensor)
    e2 = 6.0 * q * q * (steps - 1)
    noisy = steps >= 5 and q >= s.k_res * res and 3.0 * q * q >= walk * walk and e2 > 0
    quiet = noisy and o2 <= s.tol ** 2 * e2
    d, dy = h[-1][2] - h[0][2], y[-1] - y[0]
    sigma_d = math.sqrt(steps * (walk * walk + 2.0 * s2))
    rng = max(y) - min(y)
    sigma_call = sigma_d if not sigma_seen > sigma_d else sigma_seen
    called = model_ok and abs(d) >= s.k_sigma * sigma_call + s.k_res * res
    moved = called and rng <= s.tol * abs(d)
    followed = called and dy * d > 0.5 * d * d  # its change nearer the model's than none
    live = followed or rng > live_range(sensor.noise, sigma_d, res, s.tol, s.k_sigma, s.k_res)
    evidence: dict[str, float] = {}
    if quiet or moved:
        n2 = q * q if quiet and not moved else s2  # the noise the test that fired judged with
        evidence = {"predicted_change": d, "observed_change": dy, "predicted_sigma": sigma_call,
                    "expected_rms": math.sqrt(2.0 * n2 + walk * walk + d * d / steps / steps),
                    "observed_rms": math.sqrt(sum((b - a) ** 2 for a, b in zip(y[:-1], y[1:], strict=True)) / steps),
                    "window_s": span}
    return Window(quiet, moved, noisy and not quiet, live, evidence)


ERRORS_N = 600
"""Windows of model error :class:`PredictionErrors` keeps per channel (10 minutes of 1 s windows)."""
ERRORS_MIN = 60
"""Windows it needs before its σ counts."""


class PredictionErrors:
    """What the model's prediction over a stuck window misses on this vehicle, per channel.

    The model-moved test's ``σ_D`` assumes the model's error over the window is the learned walk per
    reading, summed as a random walk. On a real Citation II the error's 99th percentile over 1 s windows
    was 2.1–2.2 times that σ (for the airspeed and the AoA vane alike; on a real SITL loiter 0.6–0.7
    times), and healthy windows reached 11–15 σ_D. With a pitot ramp injected into that flight, a smooth
    healthy vane in a calm second, while the model predicted 0.2–0.3° of change, was raised as stuck
    three times (the flight as recorded raised none). So the error is measured here: once per window,
    on a channel the model may be trusted for (no other channel alerting, past the warm-up), with no
    alert or candidacy, not found frozen by the roughness or the model-moved test, and a new reading,
    ``|D − Δy|``, the predicted change less the reading's; its σ is the normal one with the same 99th
    percentile (as the sag check's drops, :func:`~.sag.tail_scale`), over the last ``ERRORS_N`` windows
    (recomputed every 10 windows, then every window once they are all in). A fault no test calls is
    taken in too: over the injected ramp the σ rose by up to 80 % for the minutes after it, a higher
    bar, not a lower one."""

    def __init__(self, window_s: float) -> None:
        self.window_s = window_s
        self._e: list[deque[float]] = [deque(maxlen=ERRORS_N) for _ in range(3)]
        self._t = [-math.inf, -math.inf, -math.inf]
        self.sigma = [math.nan, math.nan, math.nan]
        """Per channel: the σ the errors' 99th percentile gives (NaN before ``ERRORS_MIN`` windows)."""

    def note(self, c: int, t: float, h: Sequence[tuple[float, float, float]]) -> None:
        """A healthy window ``h`` of channel ``c`` ending at ``t`` (taken once per ``window_s``)."""
        if t - self._t[c] < self.window_s:
            return
        self._t[c] = t
        e = self._e[c]
        e.append(abs((h[-1][2] - h[0][2]) - (h[-1][1] - h[0][1])))
        if len(e) >= ERRORS_MIN and len(e) % 10 == 0:
            self.sigma[c] = tail_sigma(np.fromiter(e, float, len(e)))


class HeldBack:
    """The readings held back from the model, per channel: a vane's return settling after a frozen spell
    (:func:`settled`), and the variance the model is charged for what it did not see meanwhile."""

    def __init__(self, settings: StuckSettings) -> None:
        self.settings = settings
        self.restart()

    def restart(self) -> None:
        """The model starts anew: nothing is held back."""
        self.unseen = [0.0, 0.0, 0.0]
        """Per channel: the variance (units²) the truth may have moved by, unseen, since the last
        observation, while the reading was not fused: the learned walk per reading, ``w²``, times the
        new values a live sensor gives in that time (0 while it is fused)."""
        self._t_obs = [math.nan, math.nan, math.nan]
        self._t_moved = [math.nan, math.nan, math.nan]  # when a frozen reading moved again (settling)
        self._held = [False, False, False]  # not fused at the last observation (frozen or settling)
        self._y_new = [math.nan, math.nan, math.nan]  # the latest new value (copies aside)

    def step(self, c: int, t: float, y: float, frozen: bool, released: bool, copy: bool, sensor: Learned) -> bool:
        """A reading ``y`` of channel ``c`` at ``t``, ``frozen`` now or ``released`` at it (frozen until it),
        flagged ``copy``: is it held back from the model (frozen, or a vane's return settling)? Sets
        :attr:`unseen` for it."""
        if released and c != 0:
            # a vane moving again: not fused until its return has settled. The airspeed's return is fused
            # as it comes, for the wind triangle and the sag check to judge (a stuck pitot's alert clears
            # when the return undoes the triangle's offset; with the return taken in unseen, the offset and
            # the alert stood to the end of a real SITL flight)
            self._t_moved[c] = t
        elif frozen:
            self._t_moved[c] = math.nan
        settling = math.isfinite(self._t_moved[c])
        if settling and not copy:
            settling = not settled(y - self._y_new[c], sensor, self.settings, t - self._t_moved[c])
            if not settling:
                self._t_moved[c] = math.nan
        held = frozen or settling
        if not copy:
            self._y_new[c] = y
        self.unseen[c] = 0.0
        if held and self._held[c] and t > self._t_obs[c]:
            walk, rate = sensor.walk, sensor.update_hz
            if math.isfinite(walk) and math.isfinite(rate):
                self.unseen[c] = walk * walk * (t - self._t_obs[c]) * rate
        self._t_obs[c] = t
        self._held[c] = held
        return held


class StuckDetector:
    """Frozen-reading test of the air-data channels of one vehicle (it lives as long as the vehicle)."""

    def __init__(self, settings: StuckSettings, tally: Tally, still: StillTest | None = None) -> None:
        """``still``: the still-reading test, where the method has it."""
        self.settings = settings
        self.tally = tally
        self.still = still
        self.held_back = HeldBack(settings)
        """The readings held back from the model: a vane's return settling, what the model did not see."""
        self._by_still = [False, False, False]  # found by the still test alone
        self.stuck = [False, False, False]
        self.evidence: list[dict[str, float]] = [{}, {}, {}]
        self.released: list[bool] = [False, False, False]
        """Per channel: its reading moved again at the last observation, after it was frozen."""
        self._by_noise = [False, False, False]  # found frozen by its noise vanishing (else by the model)
        self._hist: list[deque[tuple[float, float, float]]] = [deque(), deque(), deque()]
        self.errors = PredictionErrors(settings.window_s)
        """What the model's prediction misses over a window on this vehicle (kept across restarts)."""

    def restart(self) -> None:
        """The model's running prediction starts anew: forget the readings against the old one."""
        for h in self._hist:
            h.clear()
        self.stuck = [False, False, False]
        self.released = [False, False, False]
        self._by_still = [False, False, False]
        self.held_back.restart()
        if self.still is not None:
            self.still.restart()

    def observe(self, c: int, t: float, y: float, m: float, sensor: Learned, model_ok: bool = True,
                idle: bool = True, copy: bool = False) -> bool:
        """A reading ``y`` of channel ``c`` at ``t`` (copies of the last one included, flagged ``copy``) with
        the model's running prediction ``m``, the channel's learned sensor, whether the model's
        prediction may be trusted (no other channel alerting) and whether the channel has no alert
        (``idle``); returns whether the reading is held back from the model now (frozen, or a vane's
        return settling). The still test and the settling see new values only: a copy would shorten
        their spans and read as no noise and no change."""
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
        if t - h[0][0] >= 0.9 * w and len(h) >= 5 and sensor.n > 0 and math.isfinite(sensor.noise):
            win = judge(h, sensor, self.settings, model_ok, self.errors.sigma[c])
            if self.stuck[c]:  # frozen until it moves again: the model need not keep predicting a change
                frozen = not (win.live or (self._by_noise[c] and win.noise_back))
            else:
                frozen = win.quiet or win.moved
                self._by_noise[c] = win.quiet
                self.evidence[c] = win.evidence
                if not frozen and model_ok and idle and not copy:
                    self.errors.note(c, t, h)
        else:
            frozen = self.stuck[c]
        if self.still is not None and sensor.n > 0:  # still: stuck until the still test lets it go
            still = self.still.still[c] if copy else self.still.observe(
                c, t, y, ell, sensor.resolution, sensor.update_hz, model_ok, idle and not self.stuck[c])
            if still and not frozen and not self.stuck[c]:  # found by the still test alone
                self._by_noise[c] = False
                self._by_still[c] = True
                self.evidence[c] = dict(self.still.evidence[c])
            # found by it alone, the still test lets it go: the range test would hold a reading whose
            # noise is on and whose return is small (0.2 m/s) until its range passed 5√2 σ
            frozen = still if self._by_still[c] else frozen or still
        self._by_still[c] = self._by_still[c] and frozen
        held = self.held_back.step(c, t, y, frozen, self.stuck[c] and not frozen, copy, sensor)
        if frozen and not self.stuck[c]:
            self.tally.add("stuck_detected")
        self.released[c] = self.stuck[c] and not frozen
        if self.released[c]:
            self.tally.add("stuck_released")
        self.stuck[c] = frozen
        return held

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
