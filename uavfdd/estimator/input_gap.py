"""What the kinematic model does not know when IMU samples are lost on the link.

The IMU drives the model's time update (eq. 41), its input going linearly from one sample to the
next. A lost sample is a stretch of input the model never saw: the interpolation across it misses
whatever the input did there, and the state moves by the integral of that miss. On an airframe whose
accelerations change a lot from one sample to the next (a real ArduPlane SITL loiter: ``a_z`` moves
21 m/s² rms in 20 ms) one lost sample puts α 0.7° off (σ), a few lost samples several degrees: a vane
fault, to a model that takes its own prediction as exact. So the model says it does not know: over the
stretch not covered by the IMU it adds the variance of the missed integral to the states it drives
(README, "Lost samples").

The same holds, on a smaller scale, between any two samples that did come: the input goes on moving
between them, and an input that moves a lot from one sample to the next (the IMU streamed at half
its rate, or a real SITL airframe whose accelerations jump by tens of m/s² per sample) moves a lot
between them too. :attr:`InputGaps.between` is that miss as input noise, for the model's ``Q``
(:func:`between_intensity`).

The miss is measured, not assumed: :class:`InputGaps` keeps the vehicle's recent IMU samples, and for
a gap of ``k`` lost samples takes the variance of the miss that interpolating across ``k`` of them
would have made on those samples (:func:`miss_variance`). For an input whose samples are independent
that is ``T² σ_Δ² (k/2 + k²/4)`` (``σ_Δ²``: the variance of the change per period ``T``); an input that
is correlated from sample to sample (the SITL loiter's) misses more over a run of lost samples and
less over one. :func:`missing_input_variance` turns it into state variance.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .epochs import median

MISSING_AFTER = 1.5
"""Periods: an interval between IMU samples longer than this has lost at least one sample."""
HOLD_PERIODS = 10.0
"""Periods: measurements wait this long at most for the next IMU sample (and never longer than half
the estimator's ``max_imu_gap_s``): past it the IMU has stopped, and the model goes on with its
latest input held, its uncertainty growing with the stretch it has not seen."""
NOMINAL_WITHIN = 0.25
"""An interval within this fraction of a period of it is a nominal one, whose input teaches the miss."""
LEARN_SAMPLES = 500
"""The miss is measured over the last this many IMU samples (10 s at 50 Hz)..."""
FAST_SAMPLES = 25
"""...and over the last this many gaps' worth (0.5 s at 50 Hz), the larger of the two taken: when the
air turns rough (on the SITL flight the accelerometers' change per sample went from 0.08 to 21 m/s²
rms within a second, 45 s after boot), a lost sample is charged for the input as it is, not as it was."""
BETWEEN_FAST_SAMPLES = 5
"""The input between samples (:attr:`InputGaps.between`) is measured as the larger of its running means
over about :data:`LEARN_SAMPLES` and over about this many (0.1 s at 50 Hz): the model must loosen
before the next air-data reading, not a second later. Where the real SITL airframe's accelerations
jump from calm to tens of m/s² per sample, with 30 % of the frames lost, a 25-sample mean let a
healthy AoA be raised at +2.4°, 0.6 s in; on the tests' calm-to-rough flights with the IMU at half
rate and motion to 20 Hz it left 4 alerts in 5 flights, this 1."""
MAX_RUN = 50
"""Lost samples in a row the miss is measured for; a longer run is charged as this many, scaled up
with the square of its length (as a white input's miss grows)."""
INTERVALS = 31
"""Recent IMU intervals the period is measured from."""
PERIOD_EVERY = 8
"""The period is measured again every this many IMU samples."""
NOMINAL_SHARE = 0.6
"""The period is the median of the intervals near the lower quartile only while they are at least this
share of all: else the intervals are jittered, not lost, and the period is their plain median."""
V_MIN = 5.0
"""m/s: the airspeed below which the accelerations' effect on the angles is not scaled up further."""


def nominal_period(intervals: list[float]) -> float | None:
    """s: an IMU's period from its recent ``intervals`` (s), lost samples or not: the median of the
    intervals no longer than 1.5 times their lower quartile (an interval across a lost sample is at
    least two periods; with a third of the samples lost, a plain median is one such at times), while
    those are at least :data:`NOMINAL_SHARE` of all; else (timestamps jittered, 10 and 30 ms in turn,
    say) the plain median. None with fewer than 3 intervals or a period under 1 ms."""
    if len(intervals) < 3:
        return None
    d = sorted(intervals)
    q1 = d[len(d) // 4]
    near = [x for x in d if x <= 1.5 * q1]
    period = median(near) if len(near) >= NOMINAL_SHARE * len(d) else median(d)
    return period if period > 1e-3 else None


def interpolation_miss(u: np.ndarray, nominal: np.ndarray, k: int, period: float) -> np.ndarray:
    """The miss (one row per run, 6 columns: m/s for accelerations, rad for rates) of interpolating the
    input linearly across ``k`` lost samples, on every run of ``k + 2`` consecutive samples of ``u``
    (``(n, 6)``) whose ``k + 1`` intervals are all ``nominal`` (bool, ``n − 1``): the trapezoid's integral
    over the run with every sample, less the one with the middle ``k`` left out,
    ``T (Σ_{i=1..k} u_i − k (u_0 + u_{k+1}) / 2)``."""
    n = len(u)
    if n < k + 2:
        return np.zeros((0, 6))
    c = np.concatenate((np.zeros((1, 6)), np.cumsum(u, axis=0)))
    inner = c[k + 1:n] - c[1:n - k]  # Σ u_{j+1..j+k} for each start j
    ends = u[:n - k - 1] + u[k + 1:]
    ok_c = np.concatenate(([0], np.cumsum(nominal, dtype=np.int64)))
    ok = ok_c[k + 1:] - ok_c[:n - k - 1] == k + 1
    return (period * (inner - 0.5 * k * ends))[ok]


def miss_variance(u: np.ndarray, nominal: np.ndarray, k: int, period: float) -> np.ndarray:
    """Variance (6) of :func:`interpolation_miss` across ``k`` lost samples: the larger of its mean square
    over every run and over the last :data:`FAST_SAMPLES` runs (zeros without a run)."""
    m = interpolation_miss(u, nominal, k, period)
    if not len(m):
        return np.zeros(6)
    m *= m
    return np.maximum(m.mean(axis=0), m[-FAST_SAMPLES:].mean(axis=0))


def between_intensity(mid_var: np.ndarray, period: float) -> np.ndarray:
    """Noise intensity (6: m²/s³ for accelerations, rad²/s for rates) of what the input does between two
    samples ``period`` (s) apart, from the variance ``mid_var`` of the miss across one lost sample
    (:func:`interpolation_miss` with ``k = 1``, ``T (u₁ − (u₀ + u₂)/2)``).

    The input between its samples is taken as a Brownian path of the diffusion its samples show. Over
    an interval ``L`` the linear interpolation of such a path misses its integral by the integral of a
    Brownian bridge, of variance ``D L³ / 12``; the miss across one lost sample is ``D T³ / 2`` (the
    midpoint's bridge variance ``D T / 2`` times ``T²``). So an interval ``T`` between two samples misses
    ``mid_var / 6``: as input noise of intensity ``mid_var / (6 T)``, which the time update (eq. 41)
    takes through ``G Q Gᵀ Δt``. A gap of ``k`` lost samples then holds ``k + 1`` such intervals and the
    miss across the gap itself (:meth:`InputGaps.variance`); the two add up to the path's ``D L³ / 12``
    with ``L = (k + 1) T``. For an input whose samples are independent (white sensor noise) it is
    ``T σ_Δ² / 8``, more than a white input misses: conservative there."""
    return np.asarray(mid_var, dtype=float) / (6.0 * period)


@njit(cache=True)
def _learn_between(t, u, i, period, tol, acc, n_slow, n_fast, out):  # pragma: no cover - compiled
    """The miss across the middle one of samples ``i − 2, i − 1, i`` of the rings ``t``, ``u`` (their
    two intervals nominal) into the running means ``acc`` (rows: slow, fast; ``acc[2, 0]``: how many),
    and :func:`between_intensity` of their larger into ``out``. False where an interval is not nominal."""
    if abs(t[i - 1] - t[i - 2] - period) > tol or abs(t[i] - t[i - 1] - period) > tol:
        return False
    acc[2, 0] += 1.0
    c = acc[2, 0]
    ws = 1.0 / min(c, n_slow)
    wf = 1.0 / min(c, n_fast)
    for j in range(6):
        m = period * (u[i - 1, j] - 0.5 * (u[i - 2, j] + u[i, j]))
        m *= m
        acc[0, j] += ws * (m - acc[0, j])
        acc[1, j] += wf * (m - acc[1, j])
        out[j] = max(acc[0, j], acc[1, j]) / (6.0 * period)
    return True


def missing_input_variance(miss_var: np.ndarray, v: float) -> np.ndarray:
    """Variance (6: V in m²/s², α, β, φ, θ, ψ in rad²) that a miss of the integrated input of variance
    ``miss_var`` (6: ``a_x, a_y, a_z`` in m²/s², ``p, q, r`` in rad²) adds to the kinematic state at
    airspeed ``v`` (m/s), through the kinematics of eqs. (13)–(18) at small angles: ``V̇ ≈ a_x``,
    ``α̇ ≈ q + a_z / V``, ``β̇ ≈ −r + a_y / V``, ``φ̇ ≈ p``, ``θ̇ ≈ q``, ``ψ̇ ≈ r``; the two inputs of an
    angle are taken as independent."""
    m = np.asarray(miss_var, dtype=float)
    v2 = max(abs(v), V_MIN) ** 2 if math.isfinite(v) else V_MIN**2
    return np.array((m[0], m[4] + m[2] / v2, m[5] + m[1] / v2, m[3], m[4], m[5]))


class InputGaps:
    """The IMU's period and its recent samples (whose nominal intervals teach the miss of a gap), and
    how much of the time since its latest sample the input has not covered.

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
        """s: the stretch not covered by the IMU has been charged up to here (it never goes back but with
        the clock)."""
        self._miss: dict[int, np.ndarray] = {}
        """The miss's variance per run of lost samples, measured once per gap."""
        self.lost_s = 0.0
        """s: the time not covered by the IMU charged so far."""
        self._between = np.zeros((3, 6))  # running means of the miss across one sample: slow, fast; count
        self.between = np.zeros(6)
        """Noise intensity (6: m²/s³, rad²/s) of what the input does between its samples
        (:func:`between_intensity` of the miss across one sample: the larger of its running means over
        about the last :data:`LEARN_SAMPLES` and the last :data:`BETWEEN_FAST_SAMPLES`); zeros until
        measured."""

    @property
    def period(self) -> float | None:
        """s: the IMU's period (:func:`nominal_period`; None while unknown)."""
        return self._period

    def imu(self, t: float, u: np.ndarray) -> None:
        """An IMU sample ``u`` (6) at ``t`` (s), after the model has moved to ``t``."""
        if not t > self.t_last and math.isfinite(self.t_last):  # time went back (a reboot): learn anew
            self._count = 0
            self._period = None
            self._charged = t
            self._between[:] = 0.0
            self.between[:] = 0.0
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
        if self._period is not None and self._count >= 3:
            _learn_between(self._t, self._u, k + n, self._period, NOMINAL_WITHIN * self._period, self._between,
                           LEARN_SAMPLES, BETWEEN_FAST_SAMPLES, self.between)
        self.t_last = t
        if not self._charged > t:
            self._charged = t
        self._miss = {}

    def _window(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        """The times (s) and inputs of the last ``m`` samples (at most those kept), oldest first (views)."""
        end = self._newest + self._size + 1
        m = min(m, self._count)
        return self._t[end - m:end], self._u[end - m:end]

    def _nominal(self, t: np.ndarray) -> np.ndarray:
        period = self._period
        assert period is not None
        return np.abs(np.diff(t) - period) <= NOMINAL_WITHIN * period

    def miss_var(self, k: int) -> np.ndarray:
        """Variance (6) of the integrated input's miss across ``k`` lost samples (:func:`miss_variance`)
        on the recent samples (zeros while the period is unknown)."""
        if k <= 0 or self._period is None:
            return np.zeros(6)
        got = self._miss.get(k)
        if got is None:
            t, u = self._window(self._size)
            run = min(k, MAX_RUN)
            got = miss_variance(u, self._nominal(t), run, self._period) if t.size >= 2 else np.zeros(6)
            if k > run:
                got = got * (k / run) ** 2
            self._miss[k] = got
        return got

    def _charge(self, lost: float) -> np.ndarray:
        """The miss's variance for ``lost`` samples (fractional: linear between whole numbers)."""
        lo = math.floor(lost)
        w = lost - lo
        out = self.miss_var(lo) if lo > 0 else np.zeros(6)
        return out + w * (self.miss_var(lo + 1) - out) if w > 0.0 else out

    def overdue(self, t: float) -> bool:
        """An IMU sample is missing by ``t`` (s): more than :data:`MISSING_AFTER` periods since the latest."""
        period = self._period
        return period is not None and t - self.t_last > MISSING_AFTER * period

    def beyond_hold(self, t: float, max_s: float = math.inf) -> bool:
        """More than :data:`HOLD_PERIODS` periods (or ``max_s`` seconds, if fewer) since the latest IMU
        sample at ``t`` (s)."""
        period = self._period
        return period is None or not t - self.t_last <= min(HOLD_PERIODS * period, max_s)

    def _lost_by(self, t: float) -> float:
        """Samples lost by ``t`` (s) since the latest (fractional; 0 within :data:`MISSING_AFTER` periods)."""
        period = self._period
        if period is None or self._count < 2 or not t - self.t_last > MISSING_AFTER * period:
            return 0.0
        return (t - self.t_last) / period - 1.0

    def uncovered(self, t: float) -> tuple[float, float]:
        """Samples lost by ``t`` (s) since the latest IMU sample, as ``(already charged, now)``: the stretch
        is charged once, whatever the calls that split it, and never again once the model has moved past
        it (an IMU sample that comes behind the filter does not open it again)."""
        before = self._lost_by(self._charged)
        now = self._lost_by(t)
        if t > self._charged:
            self._charged = t
        if now > before:
            self.lost_s += (now - before) * (self._period or 0.0)
        return before, now

    def variance(self, t: float, v: float) -> np.ndarray | None:
        """State variance to add for the samples lost by ``t`` (s) not charged yet (None: nothing to add),
        at airspeed ``v`` (m/s): the miss's variance for all of them less that for those charged
        already, through :func:`missing_input_variance`."""
        before, now = self.uncovered(t)
        if not now > before:
            return None
        d = self._charge(now) - self._charge(before)
        return missing_input_variance(np.maximum(d, 0.0), v)
