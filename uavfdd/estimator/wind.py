"""Wind-triangle check of the airspeed sensor: GNSS ground velocity against measured air velocity.

Slow airspeed faults (a drifting, icing pitot) have no onset for DMAE to see: the no-fault filter
follows them as it follows turbulence. An independent reference makes them observable: with
ground velocity ``v_g`` (GNSS, NED), measured true airspeed ``V_m`` and the air-velocity direction
``d = R_nb [cos α cos β, sin β, sin α cos β]`` (attitude and the estimator's α, β), the apparent
wind ``w_app = v_g − V_m d = w − b d + n`` holds the true wind ``w`` (slowly varying in NED) and the
airspeed bias ``b`` along ``d``, which turns with the heading. A linear Kalman filter on
``[w_n, w_e, w_d, b]`` separates the two over heading changes (pure functions below, arrays in,
arrays out).

Turbulence makes ``n`` coloured (correlation time ``τ ≈ L/V``, several seconds), so the filter
takes each sample as worth ``Δt / (2τ)`` of an independent one — its measurement variance is the
windowed residual variance times ``2τ/Δt`` — otherwise it would be confident far too soon.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np


def rot_nb(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body → NED rotation ``R_nb(φ, θ, ψ)`` (3×3)."""
    cf, sf, ct, st, cp, sp = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
    return np.array([
        [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
        [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
        [-st, sf * ct, cf * ct],
    ])


def air_direction_ned(phi: float, theta: float, psi: float, alpha: float, beta: float) -> np.ndarray:
    """Unit air-velocity direction in NED: ``R_nb(φ, θ, ψ) [cα cβ, sβ, sα cβ]``."""
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    return rot_nb(phi, theta, psi) @ np.array([ca * cb, sb, sa * cb])


def body_y_ned(phi: float, theta: float, psi: float) -> np.ndarray:
    """The body y axis in NED, ``R_nb(φ, θ, ψ) [0, 1, 0]``: ``∂d/∂β`` of :func:`air_direction_ned` at β = 0."""
    return rot_nb(phi, theta, psi)[:, 1]


def path_alpha(phi: float, theta: float, v_down: float, V: float) -> float:
    """Angle of attack (rad) from attitude and the flight path, for a vehicle without an AoA vane.

    With no sideslip and no vertical wind the air velocity's climb angle is ``γ = asin(−v_d / V)``
    (GNSS vertical velocity ``v_d``, m/s down; airspeed ``V``, m/s), and the NED vertical component
    of ``R_nb [cos α, 0, sin α]`` gives ``sin γ = sin θ cos α − cos θ cos φ sin α``, so
    ``α = atan2(A, B) − asin(sin γ / √(A² + B²))`` with ``A = sin θ``, ``B = cos θ cos φ``
    (``α = θ − γ`` wings level). Of the equation's two solutions the one nearer 0 (inverted, with
    ``|φ| > 90°``, the other is the flight's). The estimator's own α is no substitute there: with
    no vane to correct it, the kinematic model's α random-walks (10–30° on simulated airspeed-only
    flights). An error in γ grows by ``1/√(A² + B²)`` in the α it gives: 2× at 60° of bank and
    level pitch. (Lengthening the time constant by ``A² + B²`` in banks, which that suggests, raised
    a healthy airspeed in the real SITL loiter without vanes; not adopted.)"""
    A, B = math.sin(theta), math.cos(theta) * math.cos(phi)
    h = math.hypot(A, B)
    sin_gamma = -v_down / max(V, 1.0)
    delta, e = math.atan2(A, B), math.asin(max(-1.0, min(1.0, sin_gamma / h)))
    a1, a2 = _wrap(delta - e), _wrap(delta - math.pi + e)
    return a1 if abs(a1) <= abs(a2) else a2


def _wrap(a: float) -> float:
    """``a`` (rad) in [−π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def noise_sq(r: np.ndarray, d: np.ndarray, gust_angles: bool) -> Any:
    """Per-sample estimate of the apparent-wind noise variance (m²/s²) from residuals ``r`` (``(3,)``
    or ``(n, 3)``) along air directions ``d``. Where ``d`` carries the gust angles (vanes measured
    α and β), every gust component stays in ``r`` and ``|r|²/3`` is the per-axis variance. Where it
    does not (a direction from attitude and flight path), the gust's cross components cancel out of
    the apparent wind and only ``(r·d)²``, the component that looks like an airspeed bias, measures
    it; ``|r|²/3`` would be a third of it, and the filter three times too sure."""
    if r.ndim == 1:
        return float(r @ r) / 3.0 if gust_angles else float(r @ d) ** 2
    if gust_angles:
        return np.einsum("ij,ij->i", r, r) / 3.0
    return np.einsum("ij,ij->i", r, d) ** 2


def kf_step(x: np.ndarray, P: np.ndarray, z: np.ndarray, d: np.ndarray, R: float, q: np.ndarray,
            dt: float, lateral: np.ndarray | None = None,
            R_lat: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random-walk prediction and update of ``[w (3), b]`` with ``z = w − b d + n``, ``n ~ N(0, R I₃)``,
    or ``n ~ N(0, R I₃ + R_lat l lᵀ)`` with ``lateral`` = ``l`` (unit, NED): the direction an error of
    the sideslip moves ``V d`` (``∂d/∂β``, the body y axis at β = 0), for a sideslip no vane measures.

    Returns the new state, covariance and innovation (Cholesky solve; short form kept symmetric).
    """
    P = P + np.diag(q * dt)
    H = np.empty((3, 4))
    H[:, :3] = _EYE3
    H[:, 3] = -d
    gamma = z - H @ x
    HP = H @ P
    S = HP @ H.T
    S.flat[::4] += R
    if lateral is not None:
        S += R_lat * np.outer(lateral, lateral)
    L = np.linalg.cholesky(S)
    K = np.linalg.solve(L.T, np.linalg.solve(L, HP)).T
    x = x + K @ gamma
    P = P - K @ HP
    return x, 0.5 * (P + P.T), gamma


_EYE3 = np.eye(3)


def wind_fit(z: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Least-squares ``[w (3), b]`` of ``z_k = w − b d_k + n_k`` over a window: the apparent winds
    ``z`` ``(n, 3)`` (m/s) and air-velocity directions ``d`` ``(n, 3)`` (unit). The normal equations
    ``HᵀH x = Hᵀz`` with ``HᵀH = [[n I, −Σd], [−Σdᵀ, Σ|d|²]]`` and ``Hᵀz = [Σz, −Σ d·z]``.

    Returns ``x``, ``(HᵀH)⁻¹`` (the covariance per unit noise variance), the residual mean square per
    axis ``Σ|z − H x|² / 3n`` (m²/s²) and the condition number of ``H`` (``√(λmax/λmin)`` of ``HᵀH``):
    near 1 when the heading went round, large when it held (wind and bias not separable)."""
    n = z.shape[0]
    A, cond = normal_matrix(d)
    rhs = np.empty(4)
    rhs[:3] = z.sum(axis=0)
    rhs[3] = -float(np.einsum("ij,ij->", d, z))
    if not math.isfinite(cond):
        return np.full(4, math.nan), np.full((4, 4), math.nan), math.nan, cond
    x = np.linalg.solve(A, rhs)
    r = residuals(z, d, x)
    return x, np.linalg.inv(A), float(np.einsum("ij,ij->", r, r)) / (3 * n), cond


def normal_matrix(d: np.ndarray) -> tuple[np.ndarray, float]:
    """``HᵀH`` of :func:`wind_fit` for the air directions ``d`` ``(n, 3)`` and ``H``'s condition number
    ``√(λmax/λmin)``: how far the heading went round over them, whatever the winds measured."""
    A = np.empty((4, 4))
    A[:3, :3] = d.shape[0] * _EYE3
    A[:3, 3] = A[3, :3] = -d.sum(axis=0)
    A[3, 3] = float(np.einsum("ij,ij->", d, d))
    lam = np.linalg.eigvalsh(A)
    return A, (math.sqrt(lam[-1] / lam[0]) if lam[0] > 0.0 else math.inf)


def residuals(z: np.ndarray, d: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The apparent-wind residuals ``z − (w − b d)`` ``(n, 3)`` (m/s) of the state ``x = [w, b]``."""
    return z - (x[:3] - d * x[3])


RES_MIN = 20
"""Samples the noise window (``WindTriangle.window_s``) keeps however old: after a GNSS gap, and at rates
below ``RES_MIN / window_s``."""


def _spans(q: deque, span_s: float) -> bool:
    """Does a window of ``(t, ...)`` entries hold enough to judge: 20 of them over 80 % of ``span_s``?"""
    return len(q) >= 20 and q[-1][0] - q[0][0] >= 0.8 * span_s


@dataclass
class WindTriangle:
    """Online wind-triangle filter of one vehicle (the state of :class:`~uavfdd.estimator.drift.DriftCheck`)."""

    tau_s: float = 3.0
    """Effective correlation time of the apparent-wind noise (s): each sample counts as ``Δt/(2τ)`` of an
    independent one (calibrated on fault-free flights: README, "Calibration over many seeds")."""
    q_wind: float = 0.01**2
    """Random walk of the steady wind (m²/s³)."""
    q_bias: float = 0.2**2
    """Random walk of the airspeed bias (m²/s³): loose enough to follow a drifting pitot."""
    window_s: float = 30.0
    """s of residuals whose mean square is the noise variance behind ``R``. A span, not a count: the
    turbulence it measures is a matter of seconds, and the GNSS rate is the vehicle's (150 samples were
    15 s on a 10 Hz SITL, 75 s on a real Citation II's 2 Hz, 225 s on a third of that: there the
    variance of a 180° turn, 3 m/s RMS on the Citation, was averaged with minutes of straight leg and
    the bias taken for 6.2σ against a level of 4.6, a false drift alert). At least ``RES_MIN``
    samples stay in it, so after a GNSS gap longer than it the noise is not one sample's."""
    min_samples: int = 150
    rms_tau_s: float = 180.0
    """Time constant of the slow residual RMS (:attr:`turbulence`): a running mean from the moment
    the filter is ready until ``rms_tau_s``, then an exponential one."""
    fit_window_s: float = 30.0
    """The window of the least-squares check of the filter (:func:`wind_fit`), s."""
    fit_every_s: float = 10.0
    """How often it runs, s."""
    fit_cond_max: float = 3.0
    """It judges only a window whose heading went round enough: ``H``'s condition number at most this."""
    fit_ratio: float = 3.0
    """The filter is re-seeded from the fit when its residuals over the window (each sample's before
    it was taken in) had this many times the fit's RMS ..."""
    fit_wind_diff: float = 1.0
    """... and the two winds differ by at least this (m/s)."""
    gust_angles: bool = True
    """The air directions come from measured α and β, so they carry the gust angles (false: from the
    attitude and flight path, :func:`path_alpha`; the noise that sets ``R`` is then measured along
    them, :func:`noise_sq`, while the re-seed test of :meth:`_check_fit` compares all three axes, as
    a fit absorbs the along-``d`` part of a long gust into its bias)."""

    sideslip_sigma: float = math.radians(5.0)
    """rad: how far the sideslip may be from the 0 taken for it where no vane measures it (a
    coordinated fixed wing's gust sideslip of a degree or two, and the heading's own error, which turns
    ``d`` the same way): the apparent wind's component along ``∂d/∂β`` then carries ``(V σ_β)²`` more
    variance (:func:`kf_step`'s ``lateral``)."""

    def __post_init__(self) -> None:
        self._q = np.array([self.q_wind] * 3 + [self.q_bias])
        self.reset()

    def reset(self) -> None:
        self.x = np.zeros(4)
        self.P = np.diag([25.0, 25.0, 4.0, 1.0])
        self.t = math.nan
        self.n = 0
        self._res: deque[float] = deque()
        """The samples' noise variances (m²/s²) over ``window_s``, at the times ``_res_t``."""
        self._res_t: deque[float] = deque()
        self.initialised = False
        self._mean_sq = math.nan  # windowed residual variance (m²/s²)
        self._slow = math.nan  # its slow mean
        self._t_slow = math.nan  # when it started
        self._window: deque[tuple[float, np.ndarray, np.ndarray, float]] = deque()
        """(t, z, d, the filter's residual mean square before the sample) over the fit window."""
        self._dirs: deque[tuple[float, np.ndarray]] = deque()
        """(t, d) of every sample over the fit window, taught or not: whether the heading went round."""
        self._t_fit = math.nan
        self.circled_t = -math.inf
        """s: when the air directions of the last fit window went round (``H``'s condition number ≤
        ``fit_cond_max``, :func:`normal_matrix`)."""
        self.reseeds = 0
        """Times the filter was re-seeded from the least-squares fit (:meth:`_check_fit`)."""

    def update(self, t: float, v_g: np.ndarray, V_m: float, d: np.ndarray, teach: bool = True,
               lateral: np.ndarray | None = None) -> None:
        """One apparent-wind sample; ``teach``: no airspeed alert, so it may go into the fit's window;
        ``lateral``: ``∂d/∂β`` (unit, NED) where no vane measures the sideslip (``d`` taken at β = 0)."""
        z = v_g - V_m * d
        if not np.all(np.isfinite(z)):
            return
        if not self.initialised:
            self.x[:3] = z
            self.t = t
            self.initialised = True
            return
        dt = t - self.t
        if not dt > 0:
            return
        self.t = t
        # windowed residual variance of the apparent wind about the current estimate
        r = z - (self.x[:3] - self.x[3] * d)
        res, res_t = self._res, self._res_t
        res.append(noise_sq(r, d, self.gust_angles))
        res_t.append(t)
        while t - res_t[0] > self.window_s and len(res) > RES_MIN:
            res.popleft()
            res_t.popleft()
        self._mean_sq = mean_sq = sum(res) / len(res)
        var = max(mean_sq, 0.05)
        R = var * 2.0 * self.tau_s / dt  # coloured noise: one sample is worth dt/(2τ) of an independent one
        R_lat = (V_m * self.sideslip_sigma) ** 2 * 2.0 * self.tau_s / dt
        self.x, self.P, _ = kf_step(self.x, self.P, z, d, R, self._q, dt, lateral, R_lat)
        self.n += 1
        if self.n >= self.min_samples:
            if math.isnan(self._slow):
                self._slow, self._t_slow = mean_sq, t
            else:
                self._slow += min(1.0, dt / min(self.rms_tau_s, max(t - self._t_slow, dt))) * (mean_sq - self._slow)
        if teach:
            self._window.append((t, z, d, float(r @ r) / 3.0))
        self._dirs.append((t, d))
        for q in (self._window, self._dirs):
            while q and t - q[0][0] > self.fit_window_s:
                q.popleft()
        if not t - self._t_fit < self.fit_every_s:
            self._t_fit = t
            self._check_fit(t)

    def _check_fit(self, t: float) -> None:
        """Re-seed the filter from a least-squares fit of the last ``fit_window_s`` where the fit explains
        the window far better (``fit_ratio``) and the heading went round (``fit_cond_max``).

        Whether the heading went round (:attr:`circling`) is judged first, on every sample's direction:
        it is the geometry, not the data, so an airspeed alert, whose samples are not taught, does not
        end it (it did, 20 s after a drift alert was raised, and a vane bias the drifting pitot caused
        was raised under that alert on a real SITL loiter).

        A random-walk filter whose wind converged on wrong data stays wrong: on a takeoff roll the
        aircraft cannot crab, so the air direction from heading and sideslip is not the air's, and
        after it the residual that the wrong wind leaves inflates ``R`` and slows any correction (in a
        SITL loiter in a 6 m/s wind the filter's residual stayed at 3 m/s RMS for minutes, against
        0.6 m/s for a fit over one circle). The test is on the filter's own residuals as it went (each
        before its sample was taken in), so a filter that followed a bias step is not judged on the
        step; and the winds must differ, as a wrong wind is what it mends. On a consistent filter the
        fit changes nothing."""
        dirs = self._dirs
        if _spans(dirs, self.fit_window_s) and normal_matrix(np.array([e[1] for e in dirs]))[1] <= self.fit_cond_max:
            self.circled_t = t
        w = self._window
        if not _spans(w, self.fit_window_s):
            return
        z = np.array([e[1] for e in w])
        d = np.array([e[2] for e in w])
        x, A_inv, ms, cond = wind_fit(z, d)
        if not (cond <= self.fit_cond_max and ms >= 0.0):
            return
        own = sum(e[3] for e in w) / len(w)
        if own <= self.fit_ratio**2 * max(ms, 0.05) or np.linalg.norm(x[:3] - self.x[:3]) < self.fit_wind_diff:
            return
        span = w[-1][0] - w[0][0]
        dt = span / (len(w) - 1)
        self.x = x
        r = residuals(z, d, x)
        res = np.einsum("ij,ij->i", r, r) / 3.0
        for k, e in enumerate(w):  # the window's residuals are now the fit's (no second re-seed on the old ones)
            w[k] = (e[0], e[1], e[2], float(res[k]))
        if not self.gust_angles:  # the noise that sets R is measured along d (the test above is on all three axes)
            # The four parameters are fitted to this one component, of span/(2τ) independent looks,
            # so its mean square is short by the degrees of freedom they took: E = σ²(1 − 4/n_eff).
            n_eff = span / (2.0 * self.tau_s)
            res = noise_sq(r, d, False) * (n_eff / max(n_eff - 4.0, 1.0))
            ms = float(np.mean(res))
        # the fit is of the window's mean; the random walks move the state over half the window since
        self.P = A_inv * (max(ms, 0.05) * 2.0 * self.tau_s / dt) + np.diag(self._q * (0.5 * span))
        keep = [k for k, e in enumerate(w) if t - e[0] <= self.window_s] or list(range(len(w)))[-RES_MIN:]
        self._res = deque(float(res[k]) for k in keep)
        self._res_t = deque(w[k][0] for k in keep)
        self._mean_sq = sum(self._res) / len(self._res)
        if self.n >= self.min_samples:
            self._slow, self._t_slow = ms, t
        self.reseeds += 1

    @property
    def circling(self) -> bool:
        """The heading went round in one of the last two fit windows: wind and airspeed bias are told
        apart by the data now, not only by the filter's memory (on straight legs they are not: a
        filter's bias can then sit for minutes metres per second from home with nothing to mend it)."""
        return self.t - self.circled_t <= 2.0 * self.fit_every_s

    def release_bias(self, var: float) -> None:
        """A step in the airspeed bias seen by a faster detector (a fault ending): widen the bias
        variance by ``var`` (m²/s²), so the filter re-estimates the bias from the next samples instead
        of holding the old one for the seconds its random walk needs (which kept a healed pitot's
        alert up as a "drift"). At that moment it can only lower ``|b̂|/σ_b``."""
        self.P[3, 3] += var

    @property
    def ready(self) -> bool:
        return self.n >= self.min_samples

    @property
    def residual_rms(self) -> float:
        """RMS of the apparent-wind residual over the window (m/s): the turbulence the check sees."""
        return math.sqrt(self._mean_sq) if self._mean_sq >= 0.0 else math.nan

    @property
    def turbulence(self) -> float:
        """Slow RMS of the apparent-wind residual (m/s; NaN until ready): the turbulence level the
        check has seen over the last minutes, which sets its alert level (``WindCheckSettings.level``)."""
        return math.sqrt(self._slow) if self._slow >= 0.0 else math.nan

    @property
    def bias(self) -> tuple[float, float]:
        """Airspeed bias estimate and its σ (m/s)."""
        return float(self.x[3]), float(math.sqrt(max(self.P[3, 3], 0.0)))
