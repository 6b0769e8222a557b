"""A reading that stopped following the model while its noise goes on: stuck behind an air-data computer.

A stuck vane or a trapped pressure behind an air-data computer does not freeze the reading: the
computer goes on adding its own noise and quantisation to the value it holds. The stuck detector's
roughness test (:mod:`.stuck`) sees the noise still there, and its model-moved test sees a range
of a few noise σ, while the model's change over one second rarely passes five σ of its own
prediction in turbulence. Over ten seconds the evidence adds up. For the readings ``y`` of the last
``window_s``, with ``ℓ`` the model's running prediction lagged like the sensor, and increments over
the ``L`` readings of ``span_s``:

- ``V_y = Var(y_{k+L} − y_k)`` and ``V_ℓ = Var(ℓ_{k+L} − ℓ_k)``, each about its mean (a steady
  drift of the model, an accelerometer's bias, is no movement);
- ``q² = robust Var(Δ²y) / 6``, the white noise the reading carries now (white noise of σ gives
  ``Var(Δ²y) = 6σ²`` and ``Var(y_{k+L} − y_k) = 2σ²``), at least the quantisation's ``res²/12``;
- ``S = (V_y − 2q²) / V_ℓ``: how much the reading moved, its noise taken out, against what the model
  predicts. A live reading moves with the truth, whose change the model predicts from the IMU
  (plus what the IMU does not see), so ``S`` is about 1 or more; a held value with noise on gives
  ``S ≈ 0``, within the scatter of ``V_y`` about ``2q²``.

The reading is **still** when all of these hold:

- the model moved well past the noise, ``V_ℓ ≥ gate (2q² + res²)``, and was trusted all through
  the window (no other channel alerting: a pitot that was off moved the model's sideslip by 1° per
  second, and just after its alert cleared a healthy sideslip vane looked held);
- ``S ≤ tol``, and the reading moved no more than its noise, ``V_y − 2q² ≤ noise_k · 2q²`` (a reading
  that plainly moves, only less than a model that moves too much, is alive);
- the same held in the latest window judged at least ``confirm_s`` before (on the real Citation II
  the lowest healthy window gave 0.18 and the lowest such pair 0.47: a low window's neighbours
  overlap it, one half a window away only by half);
- the channel's reading follows its model on this vehicle (below).

It stays still until the mean of its last ``L`` readings moves from the mean of the ``L`` before by
more than ``step_z`` σ of the held noise's mean, ``√(2q²/L)`` (a return seen within a span, one of
0.2 m/s too), or its increments over the last ``release_s`` follow the model's
(:func:`follow_slope` at least ``follow``, where the model moved); the next window is then built
from readings after that. Judged on the whole window instead, a return that barely moved the
reading (a held airspeed 0.2 m/s from the true one) was let go 3–8 s past the fault's end.

**Only where the reading follows the model.** On an airframe that moves with the gusts, the model's
α from the IMU can move more than the vane does (a simulated air-data computer's AoA: the model
0.65° per second, the reading 0.18°, ``S`` 0.08 in the median). So the test measures each channel
on this vehicle first: it judges a channel once ``min_windows`` healthy windows are in (no alert on
the channel, reading live and model trusted all through them, counted once no fault's onset can be
in them: :meth:`StillTest._teach`) and their ``q_low`` quantile of ``S`` (the median) is at least
``release``. The measured values are in the README ("A stuck reading with its noise on").
"""

from __future__ import annotations

import math
from collections import deque
from itertools import islice

import numpy as np

from .sensors import robust_var
from .settings import StillSettings


def still_ratio(y: np.ndarray, ell: np.ndarray, L: int, res: float) -> tuple[float, float, float]:
    """``(S, V_ℓ, q²)`` of one window: readings ``y`` and the lagged model ``ℓ`` (same units),
    increments over ``L`` readings, resolution ``res`` (module docstring; NaN with too few readings)."""
    if y.size < 3 * L or L < 1:
        return math.nan, math.nan, math.nan
    vy = float(np.var(y[L:] - y[:-L]))
    vl = float(np.var(ell[L:] - ell[:-L]))
    q2 = max(robust_var(np.diff(y, 2)) / 6.0, res * res / 12.0)
    if not (math.isfinite(vy) and math.isfinite(vl) and math.isfinite(q2)) or vl <= 0.0:
        return math.nan, vl, q2
    return (vy - 2.0 * q2) / vl, vl, q2


def follow_slope(y: np.ndarray, ell: np.ndarray, L: int) -> tuple[float, float]:
    """``(β, V_ℓ)``: the least-squares slope of the reading's increments over ``L`` readings on the
    model's, ``Cov(Δy, Δℓ) / Var(Δℓ)`` (about 1 for a reading that follows the model, 0 for a held one),
    and ``Var(Δℓ)`` (NaN slope where the model did not move)."""
    dy, dl = y[L:] - y[:-L], ell[L:] - ell[:-L]
    dl = dl - dl.mean()
    vl = float(np.mean(dl * dl))
    if not (vl > 0.0 and math.isfinite(vl)):
        return math.nan, vl
    return float(np.mean((dy - dy.mean()) * dl)) / vl, vl


class StillTest:
    """The still-reading test of one vehicle's air-data channels (module docstring)."""

    def __init__(self, settings: StillSettings) -> None:
        self.settings = settings
        self._hist: list[deque[tuple[float, float, float]]] = [deque(), deque(), deque()]
        self._healthy: list[deque[float]] = [deque(maxlen=settings.keep_windows) for _ in range(3)]
        self._t_judged = [-math.inf] * 3
        self._judged: list[deque[tuple[float, float]]] = [deque(), deque(), deque()]
        """Per channel: ``(t, S)`` of the windows judged in the last ``window_s``."""
        self.still = [False, False, False]
        self._pending: list[deque[tuple[float, float]]] = [deque(), deque(), deque()]
        """Per channel: ``(t, S)`` of the healthy windows not yet counted (:meth:`_teach`)."""
        self._t_doubt = [-math.inf] * 3
        """Per channel: when the model was last not trusted (another channel alerting)."""
        self._t_untaught = [-math.inf] * 3
        """Per channel: when its reading last could not teach (an alert on it, frozen)."""
        self._found_q2 = [0.0, 0.0, 0.0]
        self._found_L = [1, 1, 1]
        self.evidence: list[dict[str, float]] = [{}, {}, {}]

    def restart(self) -> None:
        """The model's running prediction starts anew: the windows against the old one are spent (the
        channels' measured tracking is kept: it is the sensor's and the airframe's)."""
        for h in (*self._hist, *self._judged, *self._pending):
            h.clear()
        self.still = [False, False, False]
        self._t_judged = [-math.inf] * 3

    def tracks(self, c: int) -> bool:
        """Does channel ``c``'s reading follow its model here (enough healthy windows, their ``q_low``
        quantile of ``S`` at least ``release``)?"""
        s = self.settings
        h = self._healthy[c]
        return len(h) >= s.min_windows and float(np.quantile(np.fromiter(h, float), s.q_low)) >= s.release

    def observe(self, c: int, t: float, y: float, ell: float, res: float, rate_hz: float, model_ok: bool,
                teach: bool) -> bool:
        """A reading ``y`` of channel ``c`` at ``t`` with the lagged model ``ell``; ``res`` and ``rate_hz``:
        the learned resolution and rate of new values; ``model_ok``: no other channel alerting;
        ``teach``: the reading may count as healthy (no alert on it, not frozen). Returns whether the
        channel is still now."""
        s = self.settings
        h = self._hist[c]
        h.append((t, y, ell))
        while len(h) > 2 and t - h[1][0] >= s.window_s:
            h.popleft()
        res = res if math.isfinite(res) else 0.0
        if not model_ok:
            self._t_doubt[c] = t
        if not teach:
            self._t_untaught[c] = t
        if self.still[c]:
            if self._moves_again(c, t, y, res):
                self.still[c] = False
                h.clear()  # a new window from here: the held readings are spent
                h.append((t, y, ell))
                self._judged[c].clear()
            return self.still[c]
        if t - self._t_judged[c] < s.every_s or t - h[0][0] < 0.9 * s.window_s:
            return False
        self._t_judged[c] = t
        rate = rate_hz if math.isfinite(rate_hz) and rate_hz > 0 else len(h) / max(t - h[0][0], 1e-3)
        L = max(2, int(round(s.span_s * rate)))
        a = np.array(h, dtype=float)
        S, vl, q2 = still_ratio(a[:, 1], a[:, 2], L, res)
        if not (math.isfinite(S) and self._t_doubt[c] < a[0, 0] and vl >= s.gate * (2.0 * q2 + res * res)):
            return False  # judged where the model moved, and was trusted all through the window
        judged = self._judged[c]
        while judged and t - judged[0][0] > s.window_s:
            judged.popleft()
        before = [S0 for t0, S0 in judged if t - t0 >= s.confirm_s]
        still = S <= s.tol and S * vl <= s.noise_k * 2.0 * q2  # less than the model, no more than its noise
        judged.append((t, S if still else math.inf))
        if still and before and before[-1] <= s.tol and self.tracks(c):
            self.still[c] = True
            self._found_q2[c], self._found_L[c] = q2, L
            self.evidence[c] = {"model_rms": math.sqrt(vl), "reading_rms": math.sqrt(max(S * vl, 0.0)),
                                "noise": math.sqrt(q2), "ratio": S, "span_s": s.span_s,
                                "window_s": float(a[-1, 0] - a[0, 0])}
            self._pending[c].clear()  # the windows of its onset teach nothing
        elif self._t_untaught[c] < a[0, 0]:
            self._teach(c, t, S)
        return self.still[c]

    def _teach(self, c: int, t: float, S: float) -> None:
        """A healthy window's ``S`` above ``tol`` waits ``window_s + confirm_s + every_s`` (every window a
        fault's onset spans, and its confirmation), then counts for the channel's tracking; a low one never
        does (a held reading not yet judged, or one whose confirmation failed, would teach that the
        channel never moves: on a simulated stuck pitot its onset's windows, 0.12–0.3, took the channel's
        10th percentile below ``release`` and the test stopped judging)."""
        s = self.settings
        pend = self._pending[c]
        if S > s.tol:
            pend.append((t, S))
        while pend and t - pend[0][0] > s.window_s + s.confirm_s + s.every_s:
            self._healthy[c].append(pend.popleft()[1])

    def _moves_again(self, c: int, t: float, y: float, res: float) -> bool:
        """Is the still reading of channel ``c`` moving again? The mean of its last ``L`` readings more than
        ``step_z`` σ from the mean of the ``L`` before (``σ = √(2q²/L)`` of the held noise: a return seen
        within a span, a small one too), or, judged every ``every_s`` on the last ``release_s`` of
        readings where the model moved, the reading's increments over half a span following the
        model's (their regression slope at least ``follow``: noise and what the IMU misses only
        scatter it)."""
        s = self.settings
        h = self._hist[c]
        L = self._found_L[c]
        if len(h) >= 2 * L:
            last = [e[1] for e in islice(reversed(h), 2 * L)]
            d = (sum(last[:L]) - sum(last[L:])) / L
            if d * d > s.step_z * s.step_z * 2.0 * self._found_q2[c] / L:
                return True
        if t - self._t_judged[c] < s.every_s:
            return False
        self._t_judged[c] = t
        recent = [e for e in h if t - e[0] <= s.release_s]
        Lr = max(1, L // 2)
        if len(recent) < 3 * Lr or self._t_doubt[c] >= recent[0][0]:
            return False  # too few readings, or the model was not trusted in them
        a = np.array(recent, dtype=float)
        slope, vl = follow_slope(a[:, 1], a[:, 2], Lr)
        return vl >= s.gate * (2.0 * self._found_q2[c] + res * res) and slope >= s.follow
