"""Each air-data sensor characterised from the vehicle's own data (README, "Real sensors").

A reading ``y`` of channel ``c`` is compared with what the kinematic model predicts for it: ``m``,
the running sum of the no-fault filter's predicted changes of row ``c`` (eq. 21's ``f̄(x, u)``
integrated with the IMU, never corrected by a measurement), so ``Δm`` between two readings is the
change the IMU alone says the true value made. From the pairs ``(Δy, Δm)`` the learner measures:

- **noise σ**: the white part of the reading's disagreement with the model. The residual
  increments ``e = Δy − Δm`` hold the sensor's white noise twice and the turbulence the IMU does not
  see as a random walk: their variogram ``V(L) = Var(Σ_L e) = 2σ² + L g`` (:func:`variogram_fit`),
  from robust (median-based) variances, so a step, a spike or a stuck stretch in the data moves
  it little;
- **resolution**: the smallest step the reading takes (:func:`resolution`);
- **rate**: readings per second, and new values per second (a reading repeated exactly on the next
  message is a copy, not a measurement: SITL sends each 10 Hz airspeed twice at 20 Hz);
- **lag**: the time constant ``τ`` of a first-order lag of the reading behind the model,
  ``y_k = a y_{k−1} + (1 − a) x_k`` with ``a = e^{−h/τ}`` (:func:`fit_lag`): the ``τ`` whose lagged
  model increments best match the reading's, in a robust least-squares sense. Only what the IMU
  sees (manoeuvres) identifies it: turbulence is coloured in ways no sensor model knows (fitting
  the reading's own autocorrelation gave 0.04–0.53 s for a 0.3 s lag in simulated light and
  moderate turbulence), so the share of the reading's movement the lagged model explains is
  :attr:`Learned.lag_info`, and of all fits the best-identified one gives the lag;
- **timing offset**: the pure delay ``d`` that does the same (offline, :func:`fit_delay`): at the
  frequencies of manoeuvres a delay and a first-order lag look alike, so both are reported and the
  lag is the one used: the reading fused is ``y + (m − ℓ)``, the lag error the model predicts added
  back (``ℓ``: the model's prediction lagged like the sensor). Inverting the lag instead,
  ``(y_k − a y_{k−1}) / (1 − a)``, would multiply white noise by ``√(1 + a²) / (1 − a)`` (4.4 for
  τ = 0.3 s at 10 Hz) and sharpen every gust.

:class:`SensorLearner` keeps the recent pairs of one channel and refits every ``every_s``; its
:class:`Learned` says how settled each value is. The online estimator refits one channel at a time,
between epochs (:meth:`SensorBank.refit_one`), so a refit never delays an estimate. The math is pure
functions of arrays, shared by the online learner and ``uavfdd calibrate``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from .columns import Columns
from .periodic import Periodic
from .settings import SensorsSettings

MAD_TO_SIGMA = 1.0 / 0.6744897501960817
"""σ of a zero-mean normal per median of its absolute value."""

LAGS = (1, 2, 3, 4)
"""Variogram lags (readings) of :func:`variogram_fit`."""

TAUS = (0.0, 0.02, 0.05, 0.08, 0.12, 0.16, 0.2, 0.25, 0.3, 0.35, 0.4, 0.5, 0.6, 0.8, 1.0)
"""s: the lag time constants :func:`fit_lag` compares."""


def robust_var(x: np.ndarray) -> float:
    """Variance of zero-mean data from the median of ``|x|``: ``(median|x| / 0.6745)²`` (NaN if empty).
    A few outliers (a fault's step, a spike) move it little, unlike the mean square."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan
    return float((np.median(np.abs(x)) * MAD_TO_SIGMA) ** 2)


def walk_shape(L: int, a: float) -> float:
    """Variogram of a unit random walk seen through a first-order lag ``a`` at lag ``L`` readings:
    ``L − 2a (1 − a^L) / (1 − a²)`` (``L`` without lag): the lag smooths the walk's short scales."""
    return L - 2.0 * a * (1.0 - a**L) / (1.0 - a * a) if a > 0 else float(L)


def variogram_fit(e: np.ndarray, lags: Sequence[int] = LAGS, a: float = 0.0) -> tuple[float, float]:
    """White noise σ² and random-walk growth ``g`` per reading of residual increments ``e``.

    ``V(L) = Var(e_{k−L+1} + … + e_k) = 2σ² + g s(L)`` for white measurement noise of variance σ²
    plus a random walk of variance ``g`` per step (the turbulence the model does not see), which a
    lagged sensor (``a = e^{−h/τ}``) sees smoothed: ``s(L)`` = :func:`walk_shape`. ``V(L)`` by
    :func:`robust_var` of the non-overlapping sums of ``L`` increments, fitted by least squares;
    both results clipped at 0. Returns ``(σ², g)`` (NaN with fewer than 8 sums per lag).
    """
    e = np.asarray(e, dtype=float)
    vs, ls = [], []
    for L in lags:
        n = e.size // L
        if n < 8:
            continue
        s = e[: n * L].reshape(n, L).sum(axis=1)
        vs.append(robust_var(s))
        ls.append(walk_shape(L, a))
    if len(vs) < 2:
        return math.nan, math.nan
    A = np.column_stack([np.full(len(ls), 2.0), np.asarray(ls)])
    (s2, g), *_ = np.linalg.lstsq(A, np.asarray(vs), rcond=None)
    return max(float(s2), 0.0), max(float(g), 0.0)


def own_noise(dy: np.ndarray) -> float:
    """The white noise σ a reading with increments ``dy`` can carry, judged from the reading alone:
    ``√(robust_var(Δ²y) / 6)``. White noise of σ gives its second differences a variance of ``6σ²``
    whatever the reading does, and motion independent of it adds to that, so for continuous,
    symmetric noise this is the noise or more. It is a robust (median-based) estimate, not a strict
    bound: from 100 readings it spreads over 0.8–1.3 σ (5th–95th percentile), a heavy-tailed noise
    reads low (0.86 of a Laplace noise's σ) and a coarsely quantised reading's second differences are
    mostly 0 (the caller floors it as it floors the noise). The noise the variogram measures against
    the model (:func:`variogram_fit`) holds the model's own fast error too: an air-data computer's
    smoothed AoA on an airframe that moves with the gusts measured 0.38–0.62° against the model, when
    its second differences allowed 0.08–0.12° (NaN with fewer than 8 increments)."""
    dy = np.asarray(dy, dtype=float)
    if dy.size < 8:
        return math.nan
    return math.sqrt(robust_var(np.diff(dy)) / 6.0)


def resolution(dy: np.ndarray) -> float:
    """The smallest step a reading takes: the 2nd percentile of its non-zero ``|Δy|`` (so a rare
    rounding artefact does not set it; NaN if it never moved)."""
    d = np.abs(np.asarray(dy, dtype=float))
    d = d[np.isfinite(d) & (d > 0)]
    return float(np.percentile(d, 2.0)) if d.size else math.nan


def lag_coefficient(h: np.ndarray | float, tau: float) -> np.ndarray | float:
    """``a = e^{−h/τ}`` of a first-order lag sampled every ``h`` s (0 for ``τ = 0``: no lag)."""
    if tau <= 0:
        return np.zeros_like(h) if isinstance(h, np.ndarray) else 0.0
    return np.exp(-np.asarray(h) / tau) if isinstance(h, np.ndarray) else math.exp(-h / tau)


def lagged(dm: np.ndarray, h: float, tau: float) -> np.ndarray:
    """Increments of the first-order lag ``τ`` of a signal whose increments are ``dm`` (sampled every
    ``h`` s): the lag is linear, so it lags the increments alike, ``l_k = a l_{k−1} + (1 − a) dm_k``."""
    a = float(lag_coefficient(h, tau))
    if a == 0.0:
        return np.asarray(dm, dtype=float)
    return lag_filter(np.ascontiguousarray(dm, dtype=float), a)


@njit(cache=True)
def lag_filter(dm: np.ndarray, a: float) -> np.ndarray:
    """``l_k = a l_{k−1} + (1 − a) dm_k`` from ``l_{−1} = 0``: ``scipy.signal.lfilter([1 − a], [1, −a], dm)``
    to the last bit, its operations in its order (state ``z = 0·dm_k + a·l_k``, so an infinite ``dm``
    leaves NaN behind, as there), compiled: importing ``scipy.signal`` for it cost every run of the
    monitor 0.6–1.0 s of CPU."""
    out = np.empty(dm.size)
    b = 1.0 - a
    z = 0.0
    for k in range(dm.size):
        y = b * dm[k] + z
        z = 0.0 * dm[k] + a * y
        out[k] = y
    return out


def trimmed_ms(r: np.ndarray, trim: float = 0.02) -> float:
    """Mean square of ``r`` without its largest ``trim`` share: robust to a fault's step or a spike,
    yet (unlike a median) it still weighs the few readings where much happens, such as a manoeuvre."""
    r2 = np.sort(np.asarray(r, dtype=float) ** 2)
    k = max(int(round(r2.size * (1.0 - trim))), 1)
    return float(r2[:k].mean()) if r2.size else math.nan


LAG_WINDOW_S = 1.0
"""s: :func:`fit_lag` compares the reading's and the lagged model's changes over windows this long."""


def moving_sum(x: np.ndarray, L: int) -> np.ndarray:
    """Sums of ``L`` consecutive values (the change over ``L`` readings, for increments)."""
    c = np.concatenate([[0.0], np.cumsum(np.asarray(x, dtype=float))])
    return c[L:] - c[:-L]


@njit(cache=True)
def lag_windows(dy: np.ndarray, dm: np.ndarray, a: np.ndarray, L: int) -> np.ndarray:
    """Per lag coefficient ``a_j``: the squared changes over ``L`` readings of the reading against the
    lagged model, ``(Σ_L (Δy − l))²`` with ``l`` = :func:`lag_filter` of ``Δm`` (``Δm`` itself where
    ``a_j = 0``): :func:`lagged`, :func:`moving_sum` and the square, the same operations in the same
    order, compiled, for all the lags a refit compares. Row ``j``, ``len(dy) − L + 1`` values."""
    n = dy.size
    out = np.empty((a.size, max(n - L + 1, 0)))
    c = np.empty(n + 1)
    for j in range(a.size):
        aj = a[j]
        el = dm if aj == 0.0 else lag_filter(dm, aj)
        c[0] = 0.0
        for k in range(n):
            c[k + 1] = c[k] + (dy[k] - el[k])
        for k in range(n - L + 1):
            r = c[k + L] - c[k]
            out[j, k] = r * r
    return out


def lag_costs(dy: np.ndarray, dm: np.ndarray, h: float, taus: Sequence[float], L: int,
              trim: float = 0.02) -> np.ndarray:
    """``J(τ)`` of :func:`fit_lag` for every ``τ`` of ``taus``: :func:`trimmed_ms` of each row of
    :func:`lag_windows` (0.25 ms for 15 lags of 3,000 readings, against 0.9 ms one ``τ`` at a time)."""
    if len(dy) != len(dm):
        raise ValueError(f"{len(dy)} reading increments against {len(dm)} of the model")
    a = np.array([float(lag_coefficient(h, t)) for t in taus])
    r2 = np.sort(lag_windows(np.ascontiguousarray(dy, dtype=float), np.ascontiguousarray(dm, dtype=float), a, L),
                 axis=1)
    k = max(int(round(r2.shape[1] * (1.0 - trim))), 1)
    return r2[:, :k].mean(axis=1) if r2.shape[1] else np.full(len(taus), math.nan)


def fit_lag(dy: np.ndarray, dm: np.ndarray, h: float, taus: Sequence[float] = TAUS) -> tuple[float, np.ndarray]:
    """The first-order lag ``τ`` (s) of the reading behind the model: the one of ``taus`` that
    minimises ``J(τ) =`` :func:`trimmed_ms` of the difference between the reading's change and the
    lagged model's over :data:`LAG_WINDOW_S` windows (:func:`moving_sum` of ``Δy − lagged(Δm, τ)``,
    all at once by :func:`lag_costs`), refined by a parabola through the best three. Over a window
    the white noise adds ``2σ²`` only while the manoeuvres add up, so small model changes stand out
    of a noisy reading; the turbulence the IMU does not see adds to every ``J`` alike and does not
    bias the choice (it only blurs it). Returns ``(τ, J)``."""
    dy = np.asarray(dy, dtype=float)
    L = max(1, min(int(round(LAG_WINDOW_S / h)), dy.size // 4)) if h > 0 else 1
    J = lag_costs(dy, np.asarray(dm, dtype=float), h, taus, L)
    i = int(np.argmin(J))
    tau = float(taus[i])
    if 0 < i < len(taus) - 1:
        x0, x1, x2 = taus[i - 1], taus[i], taus[i + 1]
        y0, y1, y2 = J[i - 1], J[i], J[i + 1]
        den = (x0 - x1) * (x0 - x2) * (x1 - x2)
        A = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
        B = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / den
        if A > 0:
            tau = float(min(max(-B / (2 * A), x0), x2))
    return tau, J


def fit_delay(dy: np.ndarray, dm: np.ndarray, h: float, max_s: float = 1.0) -> float:
    """The pure delay ``d`` (s, a whole number of readings up to ``max_s``) that best aligns the
    model's increments with the reading's: ``argmin_d median((Δy_k − Δm_{k−d/h})²)``."""
    dy = np.asarray(dy, dtype=float)
    dm = np.asarray(dm, dtype=float)
    best, best_j = 0, math.inf
    for k in range(int(max_s / h) + 1):
        if dy.size - k < 16:
            break
        j = float(np.median((dy[k:] - dm[: dm.size - k]) ** 2))
        if j < best_j:
            best, best_j = k, j
    return best * h


@dataclass(frozen=True, slots=True)
class Learned:
    """What a channel's sensor looks like so far (SI: m/s or rad, s, Hz)."""

    n: int
    """New readings seen."""
    rate_hz: float
    """Readings per second (messages)."""
    update_hz: float
    """New values per second (exact repeats of the previous reading left out)."""
    noise: float
    """White noise σ of the reading against the model."""
    walk: float
    """σ per reading of the random walk between the reading and the model (turbulence the IMU misses)."""
    resolution: float
    """The smallest step the reading takes."""
    lag_s: float
    """First-order lag time constant."""
    lag_info: float
    """Share of the reading's movement the lagged model explains (0–1): how well the lag is identified."""
    settled: float
    """0 (nothing learned) … 1 (settled): ``min(n / n_full, 1)``, the weight the learned values get."""
    own_noise: float = math.nan
    """The white noise σ the reading's own second differences allow, ``√(robust Var(Δ²y) / 6)``
    (:func:`own_noise`): white noise cannot leave a reading smoother than that, while the noise
    against the model can also be the model's (NaN: not measured)."""

    def as_dict(self, scale: float = 1.0) -> dict[str, float | int | None]:
        """For the status payload, in display units (``scale`` per SI unit)."""

        def v(x: float, s: float = 1.0) -> float | None:
            return round(float(x) * s, 6) if math.isfinite(x) else None

        return {"n": int(self.n), "rate_hz": v(self.rate_hz), "update_hz": v(self.update_hz),
                "noise": v(self.noise, scale), "walk": v(self.walk, scale),
                "resolution": v(self.resolution, scale), "lag_s": v(self.lag_s), "lag_info": v(self.lag_info),
                "settled": v(self.settled), "own_noise": v(self.own_noise, scale)}


UNKNOWN = Learned(0, math.nan, math.nan, math.nan, math.nan, math.nan, 0.0, 0.0, 0.0)


class SensorLearner:
    """The recent readings of one air-data channel against the model, and what they say of its sensor."""

    def __init__(self, keep: int = 3000, every_s: float = 10.0, min_n: int = 100, n_full: int = 1200,
                 taus: Sequence[float] = TAUS, phase: float = 0.0) -> None:
        """``keep``: readings kept (5 min at 10 Hz); refit every ``every_s`` of vehicle time once
        ``min_n`` new values are in (the first refit ``phase`` of a period later: :mod:`.periodic`);
        ``n_full``: new values at which the learned values are settled."""
        self._rows = Columns(4, keep)
        """(t, Δy, Δm, h) of the readings kept."""
        self.unused: list[float] = []
        """Times of readings left out of the statistics (frozen or alerting) while ``keep`` holds
        everything (offline calibration)."""
        self.every_s = every_s
        self.n_full = n_full
        self.min_n = min_n
        self.taus = tuple(taus)
        self.learned = UNKNOWN
        self.copies = True
        """An exact repeat of the last reading is a copy, not a measurement. True until the learned
        resolution says the reading is quantised coarsely enough to repeat by itself."""
        self.n = 0
        self.n_msgs = 0
        self._t_first = math.nan
        self._refits = Periodic(every_s, phase)
        self._lag = (0.0, 0.0)  # (τ, share of the movement explained) of the best-identified fit
        self._last: tuple[float, float, float] | None = None  # (t, y, m) of the last reading
        self.due: float | None = None
        """Time of the reading after which a refit is due (None: none is)."""

    def copy_of(self, y: float) -> bool:
        """``y`` is a copy of the last reading (an exact repeat, where repeats are copies)."""
        return self.copies and self._last is not None and y == self._last[1]

    def note(self, t: float, y: float, m: float, use: bool = True) -> None:
        """A reading ``y`` at ``t`` with the model's running prediction ``m``; ``use`` False: count
        it but leave it out of the statistics (a frozen or alerting channel's reading). Where a refit
        is due (every ``every_s`` once ``min_n`` new values are in) :attr:`due` says since when;
        :meth:`refit` does it (0.8–1.1 ms for 3,000 readings: the caller chooses when)."""
        self.n_msgs += 1
        if math.isnan(self._t_first):
            self._t_first = t
        last = self._last
        self._last = (t, y, m)
        if last is None:
            return
        h = t - last[0]
        if not (h > 0):
            return
        if not use:
            if self._rows.keep is not None and self._rows.keep > 10**6:
                self.unused.append(t)
            return
        self.n += int(y != last[1])  # a plain int: it goes into the status payload
        self._rows.append(t, y - last[1], m - last[2], h)
        if self.n >= self.min_n and self._refits.tick(t):
            self.due = t

    def observe(self, t: float, y: float, m: float, use: bool = True) -> None:
        """:meth:`note` the reading and refit at once where a refit is due."""
        self.note(t, y, m, use)
        self.refit()

    def refit(self) -> bool:
        """Refit if a refit is due (:attr:`due`); True if it did."""
        if self.due is None:
            return False
        self.learned = self.fit(self.due)
        self.due = None
        return True

    def restart(self) -> None:
        """The estimator restarted: the model's running prediction starts anew (what was learned stays)."""
        self._last = None

    def pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The readings kept: their times and ``(Δy, Δm, h)``."""
        v = self._rows.view
        return v(0).copy(), v(1).copy(), v(2).copy(), v(3).copy()

    def fit(self, t: float) -> Learned:
        """Refit from the readings kept (:func:`fit_sensor`)."""
        span = t - self._t_first
        rate = self.n_msgs / span if span > 0 else math.nan
        v = self._rows.view
        out, self.copies = fit_sensor(v(1), v(2), v(3), self.taus)
        if out.lag_info >= self._lag[1]:  # the lag is the sensor's: the best-identified fit says it
            self._lag = (out.lag_s, out.lag_info)
        return Learned(self.n, rate, out.update_hz, out.noise, out.walk, out.resolution, self._lag[0],
                       self._lag[1], min(self.n / self.n_full, 1.0), out.own_noise)


def merge_copies(dy: np.ndarray, dm: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Increments between new values only: a run of exact repeats (``Δy = 0``) is folded into the
    next change, its model increments and intervals summed."""
    keep = dy != 0
    if keep.all() or not keep.any():
        return dy, dm, h
    idx = np.flatnonzero(keep)
    cm, ch = np.concatenate([[0.0], np.cumsum(dm)]), np.concatenate([[0.0], np.cumsum(h)])
    start = np.concatenate([[0], idx[:-1] + 1])
    return dy[idx], cm[idx + 1] - cm[start], ch[idx + 1] - ch[start]


def fit_sensor(dy: np.ndarray, dm: np.ndarray, h: np.ndarray,
               taus: Sequence[float] = TAUS) -> tuple[Learned, bool]:
    """One channel's sensor from consecutive readings' increments ``dy``, the model's ``dm`` over
    the same intervals and the intervals ``h`` (s). Returns the values (``n`` and ``settled`` 0) and
    whether exact repeats are copies: they are unless the reading's resolution is coarse, at least
    a tenth of its typical step (then a constant reading is a real one, as a quantised sensor in
    steady flight gives). Noise, walk and lag from the increments between new values where repeats
    are copies, else from every reading."""
    res = resolution(dy)
    nz = np.abs(dy[dy != 0])
    copies = not (nz.size and res >= 0.1 * float(np.median(nz)))
    if copies:
        dy, dm, h = merge_copies(dy, dm, h)
    hm = float(np.median(h)) if h.size else math.nan
    if dy.size < 32 or not hm > 0:
        return Learned(0, math.nan, math.nan, math.nan, math.nan, res, 0.0, 0.0, 0.0), copies
    tau, J = fit_lag(dy, dm, hm, taus)
    move = trimmed_ms(moving_sum(dy, max(1, min(int(round(LAG_WINDOW_S / hm)), dy.size // 4))))
    info = float(min(max(1.0 - float(np.min(J)) / move, 0.0), 1.0)) if move > 0 else 0.0
    if tau >= taus[-1]:  # the best fit at the longest lag compared: a drift of the model, not a lag
        tau, info = 0.0, 0.0
    s2, g = variogram_fit(dy - lagged(dm, hm, tau), a=float(lag_coefficient(hm, tau)))
    own = own_noise(dy)
    if math.isfinite(res) and copies is False:
        s2 = max(s2, res * res / 12.0)  # quantisation is noise too
        own = max(own, res / math.sqrt(12.0))
    return Learned(0, math.nan, 1.0 / hm, math.sqrt(s2) if math.isfinite(s2) else math.nan,
                   math.sqrt(g) if math.isfinite(g) else math.nan, res, tau, info, 0.0, own), copies


class SensorBank:
    """The air-data sensors of one vehicle as the coordinator uses them: a learner per channel, the
    model's running prediction ``m`` per channel, and what the learned values make of ``R`` and the
    reading fused (README, "Real sensors")."""

    def __init__(self, settings: SensorsSettings, start: Sequence[Learned | None] = (None, None, None),
                 phase: float = 0.0) -> None:
        """``start``: per channel, values to start from (a ``VEHICLE.toml``), used as settled;
        ``phase``: the vehicle's share of a refit period (:func:`.periodic.phase_of`)."""
        self.settings = settings
        s = settings
        self.learners = [SensorLearner(s.keep, s.every_s, s.min_n, s.n_full, phase=phase) for _ in range(3)]
        self.start = list(start)
        for c, v in enumerate(self.start):
            if v is not None:
                self.learners[c].copies = v.resolution < 0.1 * max(v.noise, v.walk, 1e-12) or not math.isfinite(v.resolution)
        self.m = [0.0, 0.0, 0.0]
        self.ell = [0.0, 0.0, 0.0]
        """Per channel the model's running prediction lagged like the sensor (at its last reading)."""
        self._x = (0.0, 0.0, 0.0)
        self._t_prev = [math.nan, math.nan, math.nan]
        self.floor = (s.min_noise_airspeed, s.min_noise_deg * math.pi / 180.0, s.min_noise_deg * math.pi / 180.0)
        self.refits_due = False
        """Some channel's refit is due (:meth:`refit_one` does one)."""

    def restart(self, x: tuple[float, float, float]) -> None:
        """The estimator (re)started at state ``x`` (V, α, β)."""
        self._x = x
        for ln in self.learners:
            ln.restart()
        self._t_prev = [math.nan, math.nan, math.nan]
        self.ell = list(self.m)

    def before_predict(self, x: tuple[float, float, float]) -> None:
        self._x = x

    def after_predict(self, x: tuple[float, float, float]) -> None:
        """The filter predicted from the state given to :meth:`before_predict` to ``x``: the model's change."""
        x0, m = self._x, self.m
        m[0] += x[0] - x0[0]
        m[1] += x[1] - x0[1]
        m[2] += x[2] - x0[2]

    def sensor(self, c: int) -> Learned:
        """What is known of channel ``c``'s sensor: learned, else the start values, else nothing."""
        ln = self.learners[c].learned
        st = self.start[c]
        if st is not None and (ln.n == 0 or ln.settled < 1.0):
            return st if ln.n == 0 else _mix(st, ln)
        return ln

    def noise_var(self, c: int, r0: float) -> float:
        """``R`` of channel ``c`` (SI²) from the starting ``r0``: geometrically towards the learned
        noise (de-lagged where the lag is used) as the values settle, never below the floor."""
        v = self.sensor(c)
        if not math.isfinite(v.noise) or v.settled <= 0:
            return r0
        r = max(v.noise, self.floor[c]) ** 2
        w = min(v.settled, 1.0)
        return math.exp((1.0 - w) * math.log(r0) + w * math.log(r))

    def lag(self, c: int) -> float:
        """The lag used for channel ``c`` (s): the learned one once it is identified (the model
        explains at least ``lag_info`` of the reading's movement), else 0."""
        v = self.sensor(c)
        return v.lag_s if v.lag_s > 0 and v.lag_info >= self.settings.lag_info else 0.0

    def lag_used(self, c: int) -> bool:
        return self.lag(c) > 0

    def is_copy(self, c: int, y: float) -> bool:
        """Is ``y`` a copy of channel ``c``'s last reading (an exact repeat, where repeats are copies)?"""
        return self.learners[c].copy_of(y)

    def reading(self, c: int, t: float, y: float, use: bool) -> tuple[bool, float]:
        """A reading of channel ``c``: ``(copy, value to fuse)``. A copy of the last reading is not
        fused. Where the lag is used the value is the reading plus the lag error the model predicts,
        ``y + (m − ℓ)`` (``ℓ``: the model's prediction lagged like the sensor): the manoeuvres the IMU
        sees are taken out of the lag without amplifying the noise, as inverting the lag would.
        ``use``: the reading may teach the learner (not frozen, no alert on the channel)."""
        ln = self.learners[c]
        copy = ln.copy_of(y)
        ln.note(t, y, self.m[c], use)
        if ln.due is not None:
            self.refits_due = True
        tau, t0 = self.lag(c), self._t_prev[c]
        a = math.exp(-(t - t0) / tau) if tau > 0 and t > t0 else 0.0  # NaN t0: False
        self.ell[c] = a * self.ell[c] + (1.0 - a) * self.m[c]
        self._t_prev[c] = t
        return copy, y + (self.m[c] - self.ell[c])

    def refit_one(self) -> int | None:
        """Refit the first channel whose refit is due (one at a time: each takes about 1 ms); its index,
        or None if none was due."""
        for c, ln in enumerate(self.learners):
            if ln.refit():
                self.refits_due = any(o.due is not None for o in self.learners)
                return c
        self.refits_due = False
        return None

    def payload(self, channels: Sequence[int]) -> dict[str, dict[str, object]]:
        """Per channel: the learned values in display units, their settledness, and what is used."""
        from ..channels import CHANNELS

        out: dict[str, dict[str, object]] = {}
        for c in channels:
            ch = CHANNELS[c]
            v = self.sensor(c)
            d: dict[str, object] = dict(v.as_dict(ch.scale))
            d["unit"] = ch.unit
            d["lag_used"] = self.lag_used(c)
            d["copies_skipped"] = self.learners[c].copies
            d["from_vehicle_file"] = self.start[c] is not None
            out[ch.sensor] = d
        return out


def _mix(start: Learned, learned: Learned) -> Learned:
    """Start values moved towards the learned ones by the learned values' settledness (noise, walk and
    own noise geometrically), reported as settled."""
    w = learned.settled

    def g(a: float, b: float) -> float:
        if not (math.isfinite(a) and a > 0):
            return b
        if not (math.isfinite(b) and b > 0):
            return a
        return math.exp((1 - w) * math.log(a) + w * math.log(b))

    return Learned(learned.n, learned.rate_hz, learned.update_hz, g(start.noise, learned.noise),
                   g(start.walk, learned.walk), learned.resolution if math.isfinite(learned.resolution) else start.resolution,
                   (1 - w) * start.lag_s + w * learned.lag_s, max(start.lag_info, learned.lag_info), 1.0,
                   g(start.own_noise, learned.own_noise))
