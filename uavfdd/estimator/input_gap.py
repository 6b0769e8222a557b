"""What the kinematic model does not know when IMU samples are lost on the link.

The IMU drives the model's time update (eq. 41), its input going linearly from one sample to the
next. A lost sample is a stretch of input the model never saw: the interpolation across it misses
whatever the input did there, and the state moves by the integral of that miss. On an airframe whose
accelerations change a lot from one sample to the next (a real ArduPlane SITL loiter: ``a_z`` moves
21 m/s² rms in 20 ms) one lost sample puts α 0.7° off (σ), a few lost samples several degrees: a vane
fault, to a model that takes its own prediction as exact. So the model says it does not know: over the
stretch not covered by the IMU it adds the variance of the missed integral to the states it drives
(README, "Lost samples").

:class:`InputGaps` learns the IMU's period and how much its input changes per period from the
vehicle's own samples; :func:`missing_input_variance` turns an uncovered stretch into state variance.
"""

from __future__ import annotations

import math

import numpy as np

from .epochs import median

MISSING_AFTER = 1.5
"""Periods: an interval between IMU samples longer than this has lost at least one sample."""
HOLD_PERIODS = 10.0
"""Periods: measurements wait this long at most for the next IMU sample (then the IMU has stopped,
and the model goes on with its latest input held, as it always did)."""
NOMINAL_WITHIN = 0.25
"""An interval within this fraction of a period of it is a nominal one, whose change is learned."""
LEARN_SAMPLES = 500
"""The change's variance is the mean over the last this many IMU intervals (10 s at 50 Hz)..."""
FAST_SAMPLES = 25
"""...and over the last this many (0.5 s at 50 Hz), the larger of the two taken: when the air turns rough
(on the SITL flight the accelerometers' change per sample went from 0.08 to 21 m/s² rms within a
second, 45 s after boot), a lost sample is charged for the input as it is, not as it was."""
WHITE_GAIN = 0.75
"""Variance of the integrated miss per lost sample, in units of ``(change per period · period)²``:
an input whose samples are independent of each other (changes of variance ``σ_Δ²``) misses
``T · (u_k − (u_{k−1} + u_{k+1}) / 2)`` across a lost sample ``k``, of variance ``0.75 σ_Δ² T²``. On the
SITL loiter above the measured miss was 0.6–0.8 of this (its input is correlated from sample to
sample), so the variance is on the safe side."""
INTERVALS = 31
"""Recent IMU intervals the period is measured from."""
PERIOD_EVERY = 8
"""The period is measured again every this many IMU samples."""
V_MIN = 5.0
"""m/s: the airspeed below which the accelerations' effect on the angles is not scaled up further."""


def nominal_period(intervals: list[float]) -> float | None:
    """s: an IMU's period from its recent ``intervals`` (s), lost samples or not: the median of the
    intervals no longer than 1.5 times their lower quartile (an interval across a lost sample is at
    least two periods; with a third of the samples lost, a plain median is one such at times). None
    with fewer than 3 intervals or a period under 1 ms."""
    if len(intervals) < 3:
        return None
    d = sorted(intervals)
    q1 = d[len(d) // 4]
    period = median([x for x in d if x <= 1.5 * q1])
    return period if period > 1e-3 else None


def missing_input_variance(change_var: np.ndarray, period: float, uncovered: float, v: float) -> np.ndarray:
    """Variance (6: V in m²/s², α, β, φ, θ, ψ in rad²) that ``uncovered`` seconds of input lost between
    IMU samples add to the kinematic state, for an IMU of ``period`` seconds whose input changes by
    ``change_var`` per period (6: ``a_x, a_y, a_z`` in m²/s⁴, ``p, q, r`` in rad²/s²) at airspeed ``v``.

    The integrated miss of each input is ``WHITE_GAIN · change_var · period · uncovered`` (``uncovered``
    of one period per lost sample), and it reaches the states through the kinematics of eqs. (13)–(18) at
    small angles: ``V̇ ≈ a_x``, ``α̇ ≈ q + a_z / V``, ``β̇ ≈ −r + a_y / V``, ``φ̇ ≈ p``, ``θ̇ ≈ q``,
    ``ψ̇ ≈ r``; the two inputs of an angle are taken as independent."""
    m = WHITE_GAIN * period * uncovered * np.asarray(change_var, dtype=float)
    v2 = max(abs(v), V_MIN) ** 2 if math.isfinite(v) else V_MIN**2
    return np.array((m[0], m[4] + m[2] / v2, m[5] + m[1] / v2, m[3], m[4], m[5]))


class InputGaps:
    """The IMU's period and the variance of its input's change per period (from the recent nominal
    intervals), and how much of the time since its latest sample the input has not covered.

    The recent samples are kept in a ring written twice (slots ``k`` and ``k + N``), so that the last
    ``N`` are one contiguous block, oldest first, read without a copy: a sample costs two row writes
    (about 1.5 µs), and the means are taken only when a gap is charged."""

    def __init__(self) -> None:
        n = LEARN_SAMPLES + 1
        self._size = n
        self._t = np.full(2 * n, math.nan)
        self._u = np.zeros((2 * n, 6))
        self._newest = n - 1
        self._count = 0
        self._period: float | None = None
        self._since_period = 0
        self.t_last = math.nan
        """s: the latest IMU sample's time."""
        self._charged = math.nan
        """s: the stretch after :attr:`t_last` has been charged up to here."""
        self.lost_s = 0.0
        """s: the time not covered by the IMU charged so far."""

    @property
    def period(self) -> float | None:
        """s: the IMU's period (:func:`nominal_period`; None while unknown)."""
        return self._period

    def imu(self, t: float, u: np.ndarray) -> None:
        """An IMU sample ``u`` (6) at ``t`` (s), after the model has moved to ``t``."""
        if not t > self.t_last and math.isfinite(self.t_last):  # time went back (a reboot): learn anew
            self._count = 0
            self._period = None
        n = self._size
        k = self._newest = (self._newest + 1) % n
        self._t[k] = self._t[k + n] = t
        self._u[k] = self._u[k + n] = u
        self._count = min(self._count + 1, n)
        self._since_period += 1
        if self._count >= 4 and (self._period is None or self._since_period >= PERIOD_EVERY):
            times, _ = self._window(INTERVALS + 1)
            self._period = nominal_period(np.diff(times).tolist())
            self._since_period = 0
        self.t_last = t
        self._charged = t

    def _window(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        """The times (s) and inputs of the last ``m`` samples (at most those kept), oldest first (views)."""
        end = self._newest + self._size + 1
        m = min(m, self._count)
        return self._t[end - m:end], self._u[end - m:end]

    def _squared_changes(self) -> np.ndarray:
        """The squared change of the input over each recent nominal interval (one row per interval, oldest
        first): an interval across a lost sample teaches nothing."""
        period = self._period
        t, u = self._window(self._size)
        if period is None or t.size < 2:
            return np.zeros((0, 6))
        d = np.diff(u, axis=0)[np.abs(np.diff(t) - period) <= NOMINAL_WITHIN * period]
        return d * d

    @property
    def n(self) -> int:
        """Nominal intervals among the last :data:`LEARN_SAMPLES`."""
        return len(self._squared_changes())

    @property
    def long_change_var(self) -> np.ndarray:
        """The mean squared change over the last :data:`LEARN_SAMPLES` nominal intervals (units of
        :attr:`change_var`; zeros before the first)."""
        d2 = self._squared_changes()
        return d2.mean(axis=0) if len(d2) else np.zeros(6)

    @property
    def change_var(self) -> np.ndarray:
        """Variance of the input's change over one period (6: m²/s⁴ for accelerations, rad²/s² for
        rates): the larger of the mean squared change over the last :data:`LEARN_SAMPLES` and over the
        last :data:`FAST_SAMPLES` nominal intervals (zeros before the first)."""
        d2 = self._squared_changes()
        if not len(d2):
            return np.zeros(6)
        return np.maximum(d2.mean(axis=0), d2[-FAST_SAMPLES:].mean(axis=0))

    def overdue(self, t: float) -> bool:
        """An IMU sample is missing by ``t`` (s): more than :data:`MISSING_AFTER` periods since the latest."""
        period = self._period
        return period is not None and t - self.t_last > MISSING_AFTER * period

    def beyond_hold(self, t: float) -> bool:
        """More than :data:`HOLD_PERIODS` periods since the latest IMU sample at ``t`` (s)."""
        period = self._period
        return period is None or not t - self.t_last <= HOLD_PERIODS * period

    def uncovered(self, t: float) -> float:
        """Seconds up to ``t`` that no IMU sample covered and that have not been charged yet: nothing
        while the interval since the latest sample is within :data:`MISSING_AFTER` periods, then all of
        it past the first period. Charged once: a later call charges only what came since."""
        period = self._period
        if period is None or self._count < 2 or not t - self.t_last > MISSING_AFTER * period:
            return 0.0
        start = max(self.t_last + period, self._charged)
        self._charged = max(self._charged, t)
        gap = t - start
        if gap <= 0.0:
            return 0.0
        self.lost_s += gap
        return gap

    def variance(self, t: float, v: float) -> np.ndarray | None:
        """State variance to add for the stretch up to ``t`` not covered yet (None: nothing to add),
        at airspeed ``v`` (m/s): see :func:`missing_input_variance`."""
        gap = self.uncovered(t)
        period = self._period
        if gap <= 0.0 or period is None:
            return None
        return missing_input_variance(self.change_var, period, gap, v)
