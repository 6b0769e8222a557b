"""PX4's airspeed validation as a baseline: ``airspeed_selector``'s ``AirspeedValidator`` on its ``WindEstimator``.

Written from PX4's documented algorithm and parameter defaults (``src/modules/airspeed_selector``,
``src/lib/wind_estimator``; the values are in :class:`~.settings.Px4Settings`). Every 100 ms tick
with new airspeed data:

- **wind estimator**: a Kalman filter on the horizontal wind, fed the TAS (noise
  ``ASPD_TAS_NOISE`` = 1.4 m/s, gate 3σ) and a synthetic sideslip of 0 (noise 0.3 rad, gate 1σ),
  each at most every 100 ms, both only while GNSS is valid; covariance prediction once a second
  (``ASPD_WIND_NSD``); initialised on the first airspeed with the wind that makes the air velocity
  point along the heading (:func:`wind_init`). PX4's third state, the airspeed scale, starts with
  zero variance and grows by ``ASPD_SCALE_NSD``² = 1e-8 per second, so it is left at 1 here;
- **innovation check**: ``I ← I + dt (|TAS − |v − w|| − ASPD_FS_INNOV)`` while the innovation
  exceeds ``ASPD_FS_INNOV`` = 5 m/s, else ``I ← 0``, ``dt`` clamped to 0.01–0.2 s; it fails while
  ``I > ASPD_FS_INTEG`` = 10 m (:func:`innovation_integral`). It rests for 5 s after the wind
  estimator (re)initialises, and while GNSS is invalid its integral is held at 0 (a failure found
  before stays);
- **data-stuck check**: the indicated airspeed exactly constant (within ``FLT_EPSILON``) for
  more than 2 s fails at once;
- **load-factor check** (off by default, ``ASPD_DO_CHECKS`` bit 3): the filtered ratio of the
  measured load factor to the most the indicated airspeed allows above the stall speed exceeds 1.1
  (:func:`load_factor_ratio`);
- **valid → invalid** (:func:`next_valid`) when the checks have not all passed for
  ``ASPD_FS_T_STOP`` = 1 s, at once on a data-stuck failure or when the innovation and load-factor
  checks fail together; back to valid only after ``ASPD_FS_T_START`` with every check passing, and
  never by default (−1). No airspeed sample for 1 s is invalid too (the missing-data check).

A 10 m/s innovation step therefore fails the innovation check 2 s after it starts and makes the
airspeed invalid 1 s later.
"""

from __future__ import annotations

import math
from typing import Any

from ..alerts import AlertSettings
from ..settings import EstimatorSettings
from .airdata import (
    Cov2,
    airspeed_prediction,
    body_axes,
    innovation_variance,
    kalman_update,
    rejected,
    sideslip_prediction,
)
from .base import BaselineEstimator, Inputs, Verdict
from .settings import Px4Settings

LOAD_FACTOR_LIMIT = 1.1
"""The load-factor ratio above which that check fails."""


# ---- pure rules ------------------------------------------------------------------------------
def innovation_integral(integral: float, tas_innov: float, dt: float, threshold: float) -> float:
    """The innovation check's integral after one step: ``I + dt (|ν| − threshold)`` while
    ``|ν| > threshold`` (m/s), else 0 (m)."""
    e = abs(tas_innov)
    return integral + dt * (e - threshold) if e > threshold else 0.0


def load_factor_ratio(ratio: float, accel_z: float, cas: float, stall_speed: float) -> float:
    """The load-factor check's filtered ratio after one step: the measured load factor ``|a_z|/g``
    over the most lift allows, ``(max(CAS, 0.7) / max(V_stall, 1))²``, through a first-order filter
    (0.95 / 0.05), kept in [0.25, 2]."""
    max_lift = (max(cas, 0.7) / max(stall_speed, 1.0)) ** 2
    r = 0.95 * ratio + 0.05 * (abs(accel_z) / 9.81) / max_lift
    return min(max(r, 0.25), 2.0)


def next_valid(valid: bool, t: float, t_passed: float, t_failed: float, innovation_failed: bool,
               load_failed: bool, stuck_failed: bool, t_stop: float, t_start: float) -> bool:
    """The validator's verdict at ``t`` (s): ``t_passed`` / ``t_failed`` are the last times every
    check passed / some check failed. A valid sensor turns invalid at once on a data-stuck failure
    or on the innovation and load-factor checks failing together, else once the checks have not
    all passed for ``t_stop``; an invalid one turns valid after ``t_start`` without a failure
    (``t_start`` ≤ 0: never)."""
    if valid:
        return not ((innovation_failed and load_failed) or stuck_failed or t - t_passed > t_stop)
    return t_start > 0 and t - t_failed > t_start


def wind_init(v: tuple[float, float, float], heading: float, tas: float, v_var: float, heading_var: float,
              beta_var: float, tas_var: float) -> tuple[tuple[float, float], Cov2]:
    """The wind estimator's initial wind ``v_h − TAS (cos ψ, sin ψ)`` (m/s) and its covariance: the
    ground velocity's, heading's, zero sideslip's and airspeed's variances through the Jacobian."""
    c, s = math.cos(heading), math.sin(heading)
    ang = (heading_var + beta_var) * tas * tas
    return ((v[0] - tas * c, v[1] - tas * s),
            (v_var + ang * s * s + tas_var * c * c, -ang * s * c + tas_var * s * c, v_var + ang * c * c + tas_var * s * s))


# ---- state -----------------------------------------------------------------------------------
class Px4WindEstimator:
    """The wind estimator of one airspeed validator: wind ``w`` (m/s, NE) and its covariance."""

    WIND_VAR_MAX = 25.0
    """m²/s²: the wind variances are capped here (its sanity check)."""

    def __init__(self, s: Px4Settings) -> None:
        self.s = s
        self.w = (0.0, 0.0)
        self.P: Cov2 = (0.0, 0.0, 0.0)
        self.initialised = False
        self.reset_at = -math.inf
        """s: when it last (re)initialised."""
        self.tas_innov = math.nan
        self.tas_innov_var = math.nan
        self._t_predict = math.nan
        self._t_tas = -math.inf
        self._t_beta = -math.inf

    def predict(self, t: float) -> None:
        """Covariance prediction, at most once per second: ``P += ASPD_WIND_NSD² dt``."""
        if not self.initialised:
            return
        if math.isnan(self._t_predict):
            self._t_predict = t
            return
        dt = t - self._t_predict
        if dt < 1.0:
            return
        self._t_predict = t
        q = self.s.wind_nsd ** 2 * dt
        self.P = (self.P[0] + q, self.P[1], self.P[2] + q)

    def fuse_airspeed(self, t: float, tas: float, v: tuple[float, float, float], heading: float) -> None:
        s = self.s
        if not self.initialised:
            self._initialise(t, v, heading, tas)
            return
        if t - self._t_tas < s.fuse_interval_s - 1e-9:
            return
        self._t_tas = t
        pred, h = airspeed_prediction(v, self.w)
        S = innovation_variance(self.P, h, s.tas_noise ** 2)
        innov = tas - pred
        self.tas_innov, self.tas_innov_var = innov, S
        if S < 1e-7:
            self._initialise(t, v, heading, tas)
        elif not rejected(innov, S, s.tas_gate):
            self._apply(*kalman_update(self.w, self.P, h, innov, S))

    def fuse_beta(self, t: float, v: tuple[float, float, float], roll: float, pitch: float, yaw: float) -> None:
        s = self.s
        if not self.initialised or t - self._t_beta < s.fuse_interval_s - 1e-9:
            return
        self._t_beta = t
        x_b, y_b = body_axes(roll, pitch, yaw)
        beta, rx, h = sideslip_prediction(v, self.w, x_b, y_b)
        if abs(rx) < 1e-3:
            return
        S = innovation_variance(self.P, h, s.beta_noise ** 2)
        innov = -beta
        if S < 1e-7:
            self._initialise(t, v, yaw, math.nan)
        elif not rejected(innov, S, s.beta_gate):
            self._apply(*kalman_update(self.w, self.P, h, innov, S))

    def _initialise(self, t: float, v: tuple[float, float, float], heading: float, tas: float) -> None:
        s = self.s
        if math.isfinite(tas):
            self.w, self.P = wind_init(v, heading, tas, s.velocity_sigma ** 2, math.radians(s.init_heading_error_deg) ** 2,
                                       math.radians(s.init_beta_error_deg) ** 2, s.tas_noise ** 2)
        else:
            self.w, self.P = (0.0, 0.0), (2.5 ** 2, 0.0, 2.5 ** 2)
        self.initialised = True
        self.reset_at = t
        self._t_predict = math.nan

    def _apply(self, w: tuple[float, float], P: Cov2) -> None:
        if not (P[0] >= 0 and P[2] >= 0 and math.isfinite(w[0]) and math.isfinite(w[1])):
            self.initialised = False  # ill-conditioned: start again on the next airspeed
            return
        self.w = w
        self.P = (min(P[0], self.WIND_VAR_MAX), P[1], min(P[2], self.WIND_VAR_MAX))


class Px4Validator:
    """One ``AirspeedValidator``: the checks' states and the valid flag (README, "Side by side")."""

    def __init__(self, s: Px4Settings, t: float) -> None:
        self.s = s
        self.wind = Px4WindEstimator(s)
        self.valid = True
        self.t_passed = t
        self.t_failed = -math.inf
        self.integral = 0.0
        self.innovation_failed = False
        self.stuck_failed = False
        self.load_failed = False
        self.load_ratio = 0.5
        self.tas_innov = math.nan
        self.cause = ""
        """The check that made the sensor invalid."""
        self._t_check = math.nan
        self._ias_prev = math.nan
        self._t_unequal = math.nan

    def update(self, t: float, tas: float, ias: float, v: tuple[float, float, float] | None,
               att: tuple[float, float, float] | None, accel_z: float) -> None:
        """One run with a new airspeed sample (``v``: the ground velocity if GNSS is valid; ``att``:
        roll, pitch, yaw)."""
        s = self.s
        yaw = att[2] if att is not None else math.nan
        self.wind.predict(t)
        if v is not None and att is not None:
            self.wind.fuse_airspeed(t, tas, v, yaw)
            self.wind.fuse_beta(t, v, *att)
        self._stuck(t, ias)
        if s.load_factor_check and math.isfinite(accel_z):
            self.load_ratio = load_factor_ratio(self.load_ratio, accel_z, ias, s.stall_speed)
            self.load_failed = self.load_ratio > LOAD_FACTOR_LIMIT
        self._innovation(t, tas, v)
        failing = self.stuck_failed or self.innovation_failed or self.load_failed
        if failing:
            self.t_failed = t
        else:
            self.t_passed = t
        was = self.valid
        self.valid = next_valid(was, t, self.t_passed, self.t_failed, self.innovation_failed, self.load_failed,
                                self.stuck_failed, s.t_stop_s, s.t_start_s)
        if was and not self.valid:
            self.cause = ("stuck" if self.stuck_failed else "innovation" if self.innovation_failed
                          else "load_factor" if self.load_failed else "innovation")

    @property
    def failing(self) -> bool:
        return self.stuck_failed or self.innovation_failed or self.load_failed

    def _stuck(self, t: float, ias: float) -> None:
        if not self.s.stuck_check:
            self.stuck_failed = False
            return
        if math.isnan(self._t_unequal) or not abs(ias - self._ias_prev) <= self.s.stuck_epsilon:
            self._t_unequal, self._ias_prev = t, ias
        self.stuck_failed = t - self._t_unequal > self.s.stuck_timeout_s

    def _innovation(self, t: float, tas: float, v: tuple[float, float, float] | None) -> None:
        s, w = self.s, self.wind
        if not s.innovation_check or not w.initialised or t - w.reset_at < s.reset_blackout_s:
            self.innovation_failed = False
            self.integral = 0.0
        elif v is None:  # GNSS invalid: the test does not run, a failure found before stays
            self.integral = 0.0
        else:
            dt = s.dt_max_s if math.isnan(self._t_check) else min(max(t - self._t_check, s.dt_min_s), s.dt_max_s)
            pred, _ = airspeed_prediction(v, w.w)
            self.tas_innov = tas - pred
            self.integral = innovation_integral(self.integral, self.tas_innov, dt, s.innov_threshold)
            self.innovation_failed = self.integral > s.innov_integ_threshold
        self._t_check = t


class Px4Check:
    """The :class:`~.base.Check` of the ``px4`` method: one validator, run on the module's 10 Hz schedule."""

    name = "PX4 airspeed_selector"

    def __init__(self, s: Px4Settings) -> None:
        self.s = s
        self.rate_hz = s.rate_hz
        self.validator: Px4Validator | None = None
        self._t_airspeed = math.nan

    def start(self, t: float) -> None:
        self.validator = Px4Validator(self.s, t)
        self._t_airspeed = t

    def tick(self, t: float, inputs: Inputs) -> Verdict | None:
        val = self.validator
        assert val is not None
        a = inputs.airspeed
        if a is None:
            return None
        if not inputs.airspeed_new:
            if t - self._t_airspeed <= self.s.missing_timeout_s:
                return None
            val.t_failed = t  # the missing-data check: invalid while no airspeed comes
            if not val.valid:
                return None
            val.valid, val.cause = False, "missing"
            return self._verdict(val, inputs, t)
        self._t_airspeed = t
        att = inputs.attitude
        imu = inputs.imu
        ias = a.indicated if math.isfinite(a.indicated) else a.tas
        val.update(t, a.tas, ias, inputs.velocity_at(t, self.s.gnss_timeout_s),
                   None if att is None else (att.roll, att.pitch, att.yaw), math.nan if imu is None else imu.az)
        return self._verdict(val, inputs, t)

    def _verdict(self, val: Px4Validator, inputs: Inputs, t: float) -> Verdict:
        w = val.wind
        v = inputs.velocity_at(t, self.s.gnss_timeout_s)
        pred = airspeed_prediction(v, w.w)[0] if (v is not None and w.initialised) else math.nan
        a = inputs.airspeed
        innov = a.tas - pred if a is not None else math.nan
        detail: dict[str, Any] = {
            "autopilot": "px4", "airspeed_valid": val.valid, "innovation_integral": val.integral,
            "innovation_failed": val.innovation_failed, "stuck_failed": val.stuck_failed,
            "load_factor_failed": val.load_failed, "load_factor_ratio": val.load_ratio,
            "wind_ne": [w.w[0], w.w[1]] if w.initialised else None,
            "tas_innov_var": w.tas_innov_var if math.isfinite(w.tas_innov_var) else None,
        }
        return Verdict(failing=val.failing, invalid=not val.valid, kind=val.cause or "innovation", predicted=pred,
                       innovation=innov, sigma=math.sqrt(w.tas_innov_var) if w.tas_innov_var > 0 else math.nan,
                       p_fault=0.0 if val.valid else 1.0, mdf=self.s.innov_threshold, detail=detail)


def px4_estimator(sysid: int, settings: EstimatorSettings, alerts: AlertSettings | None) -> BaselineEstimator:
    """The ``px4`` method's per-vehicle estimator."""
    return BaselineEstimator(sysid, settings, alerts, Px4Check(settings.px4))
