"""ArduPilot's airspeed health check as a baseline: ``AP_Airspeed``'s health probability on EKF3's airspeed test ratio.

Written from ArduPilot's documented algorithm and parameter defaults (``AP_Airspeed_Health.cpp``,
``AP_NavEKF3_AirDataFusion.cpp``; the values are in :class:`~.settings.ArduPilotSettings`):

- **the check**, on the 10 Hz airspeed task once more than 200 ms have passed since the last
  (:func:`check_every`: every 300 ms on a regular task, 200 ms where scheduling jitter stretches
  the ticks): the test ratio ``|ν| / √S`` of the
  navigation filter's last airspeed innovation (0 when it is older than 1 s) against
  ``ARSPD_WIND_GATE`` = 5 (×0.7 while the sensor is disabled). The health probability falls
  ×0.90 on each failed check and rises ``0.98 p + 0.02`` on each passed one
  (:func:`health_step`); the sensor is disabled below 0.1 and re-enabled above 0.95 (the default
  ``ARSPD_OPTIONS``). From ``p = 1`` a held failure disables it on the 22nd check
  (:func:`checks_to_disable`: 0.9²² = 0.098), 6.6 s at 300 ms. Without a GNSS fix no check runs, and a disabled
  sensor comes back as the fall-back;
- **the filter behind the test ratio** is EKF3's in ArduPilot: a 24-state navigation filter with
  the wind among its states. It is approximated here by :class:`Ekf3WindStandIn`, a filter on the
  wind alone that takes the vehicle's velocity from the ground-velocity telemetry (which ArduPilot
  sends from EKF3 itself) with a fixed uncertainty, and keeps EKF3's airspeed model
  (``V = |v − w|``, noise ``EK3_EAS_M_NSE`` = 1.4 m/s × EAS→TAS, a 4σ gate, fusion only while
  the sensor is enabled), its synthetic sideslip (β = 0, ``R_BETA`` = 0.03 rad², innovation
  clipped to ±0.5 rad, wind-only), its wind process noise (``EK3_WIND_P_NSE`` per 12 ms step,
  scaled up with the climb rate) and its wind initialisation (ground speed minus airspeed along
  the heading). What the stand-in leaves out, and what that does to the figures, is in the
  README ("Side by side with the autopilots").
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
    sideslip_prediction,
)
from .base import BaselineEstimator, Inputs, Verdict
from .settings import ArduPilotSettings

MIN_FUSION_AIRSPEED = 1.0
"""m/s: below this predicted airspeed EKF3 fuses no airspeed."""
MIN_SIDESLIP_AIRSPEED = 5.0
"""m/s: EKF3 fuses the synthetic sideslip only with more body-x air velocity than this."""
WIND_START_SPEED = 5.0
"""m/s: EKF3 starts estimating wind once the ground speed exceeds this."""


# ---- pure rules ------------------------------------------------------------------------------
def innovation_ratio(innovation: float, variance: float) -> float:
    """``|ν| / √S``; 0 (a pass) without a positive variance."""
    return abs(innovation) / math.sqrt(variance) if variance > 0 and math.isfinite(innovation) else 0.0


def health_step(p: float, failed: bool, fail_coeff: float = 0.90, pass_coeff: float = 0.98) -> float:
    """The health probability after one check: ``fail_coeff · p`` on a failure, ``pass_coeff · p + (1 −
    pass_coeff)`` on a pass."""
    return fail_coeff * p if failed else pass_coeff * p + (1.0 - pass_coeff)


def check_every(interval_s: float, rate_hz: float) -> int:
    """Ticks of a ``rate_hz`` task between checks that run once *more* than ``interval_s`` has passed:
    ``⌊interval_s · rate_hz⌋ + 1`` (3 for 200 ms on a regular 10 Hz task: a check every 300 ms)."""
    return math.floor(interval_s * rate_hz + 1e-9) + 1


def checks_to_disable(p0: float, below: float = 0.1, fail_coeff: float = 0.90) -> int:
    """Consecutive failed checks from ``p0`` until the probability is below ``below``: the smallest
    ``n`` with ``p0 · fail_coeffⁿ < below``."""
    if p0 < below:
        return 0
    return math.floor(math.log(below / p0) / math.log(fail_coeff)) + 1


def checks_to_enable(p0: float, above: float = 0.95, pass_coeff: float = 0.98) -> int:
    """Consecutive passed checks from ``p0`` until the probability is above ``above``: the smallest
    ``n`` with ``1 − (1 − p0) pass_coeffⁿ > above``."""
    if p0 > above:
        return 0
    return math.floor(math.log((1.0 - above) / (1.0 - p0)) / math.log(pass_coeff)) + 1


# ---- state -----------------------------------------------------------------------------------
class AirspeedHealth:
    """The health probability of one airspeed sensor and whether it is in use."""

    def __init__(self, s: ArduPilotSettings) -> None:
        self.s = s
        self.p = 1.0
        self.enabled = True
        self.disabled_by_check = False
        self.ratio = 0.0

    def check(self, ratio: float, implausible: bool = False) -> bool:
        """One check with this test ratio (and the airspeed–ground-speed plausibility); returns
        whether it failed, and disables or re-enables the sensor."""
        s = self.s
        self.ratio = ratio
        gate = s.wind_gate * (1.0 if self.enabled else s.disabled_gate_scale)
        failed = implausible or ratio > gate
        self.p = health_step(self.p, failed, s.fail_coeff, s.pass_coeff)
        if self.enabled and self.p < s.disable_below:
            self.enabled, self.disabled_by_check = False, True
        elif not self.enabled and s.reenable and self.disabled_by_check and self.p > s.enable_above:
            self.enabled, self.disabled_by_check = True, False
        return failed

    def gnss_lost(self) -> None:
        """No GNSS fix: a sensor this check disabled is re-enabled as the fall-back."""
        if not self.enabled and self.disabled_by_check:
            self.enabled, self.disabled_by_check = True, False


class Ekf3WindStandIn:
    """The wind and airspeed part of EKF3, on its own: wind ``w`` (NE, m/s), covariance ``P``, and
    the last airspeed innovation (EKF3's sign: predicted − measured) with its variance and time."""

    def __init__(self, s: ArduPilotSettings) -> None:
        self.s = s
        self.w = (0.0, 0.0)
        self.P: Cov2 = (0.0, 0.0, 0.0)
        self.initialised = False
        self.innovation = math.nan
        self.variance = math.nan
        self.t_innovation = -math.inf
        self.predicted = math.nan
        self.hgt_rate = 0.0
        self._t = math.nan

    def step(self, t: float, tas: float, eas2tas: float, new_tas: bool, v: tuple[float, float, float] | None,
             att: tuple[float, float, float] | None, fuse: bool) -> None:
        """One step at ``t`` (s): predict, fuse the airspeed if it is new (into the wind only if
        ``fuse``: the sensor is in use) and the synthetic sideslip."""
        if v is None:
            return
        if not self.initialised:
            self._initialise(t, tas, eas2tas, v, att)
            return
        self._predict(t, v)
        if new_tas and math.isfinite(tas):
            self._fuse_airspeed(t, tas, eas2tas, v, fuse)
        if att is not None:
            self._fuse_sideslip(v, att)

    def ratio(self, t: float) -> float:
        """The test ratio the health check reads at ``t``: 0 without an innovation younger than the age limit."""
        if t - self.t_innovation >= self.s.health_data_age_s:
            return 0.0
        return innovation_ratio(self.innovation, self.variance)

    def _tas_var(self, eas2tas: float) -> float:
        return max(self.s.eas_noise * eas2tas, 0.5) ** 2

    def _initialise(self, t: float, tas: float, eas2tas: float, v: tuple[float, float, float],
                    att: tuple[float, float, float] | None) -> None:
        gs = math.hypot(v[0], v[1])
        if gs <= WIND_START_SPEED or att is None or not math.isfinite(tas):
            return
        s, yaw = self.s, att[2]
        ws = gs - tas
        var = min(max(self._tas_var(eas2tas), s.wind_var_min), s.wind_var_max)
        self.w, self.P = (ws * math.cos(yaw), ws * math.sin(yaw)), (var, 0.0, var)
        self.initialised = True
        self._t = t

    def _predict(self, t: float, v: tuple[float, float, float]) -> None:
        s = self.s
        dt = t - self._t
        self._t = t
        if not dt > 0:
            return
        a = min(0.1 * dt, 1.0)  # the 10 s filter on the climb rate
        self.hgt_rate = self.hgt_rate * (1.0 - a) - v[2] * a
        sigma = s.wind_p_nse * (1.0 + min(s.wind_pscale, 1.0) * abs(self.hgt_rate))
        q = s.ekf_dt_s * sigma * sigma * dt  # (ekf_dt · σ)² per filter step, dt / ekf_dt steps
        self.P = (self.P[0] + q, self.P[1], self.P[2] + q)

    def _fuse_airspeed(self, t: float, tas: float, eas2tas: float, v: tuple[float, float, float], fuse: bool) -> None:
        s = self.s
        pred, h = airspeed_prediction(v, self.w)
        self.predicted = pred
        if pred <= MIN_FUSION_AIRSPEED:
            return
        S = innovation_variance(self.P, h, self._tas_var(eas2tas)) + s.velocity_sigma ** 2
        self.innovation, self.variance, self.t_innovation = pred - tas, S, t
        if fuse and self.innovation ** 2 < s.tas_gate ** 2 * S:
            self.w, self.P = kalman_update(self.w, self.P, h, tas - pred, S)

    def _fuse_sideslip(self, v: tuple[float, float, float], att: tuple[float, float, float]) -> None:
        s = self.s
        x_b, y_b = body_axes(*att)
        beta, rx, h = sideslip_prediction(v, self.w, x_b, y_b)
        if rx <= MIN_SIDESLIP_AIRSPEED:
            return
        S = innovation_variance(self.P, h, s.beta_var)
        innov = -min(max(beta, -s.beta_clip), s.beta_clip)
        self.w, self.P = kalman_update(self.w, self.P, h, innov, S)


class ArduPilotCheck:
    """The :class:`~.base.Check` of the ``ardupilot`` method: the stand-in filter at every 10 Hz tick,
    the health check every ``check_interval_s``."""

    name = "ArduPilot AP_Airspeed"

    def __init__(self, s: ArduPilotSettings) -> None:
        self.s = s
        self.rate_hz = s.rate_hz
        self.every = check_every(s.check_interval_s, s.rate_hz)
        """Ticks from one health check to the next."""
        self.start(math.nan)

    def start(self, t: float) -> None:
        self.ekf = Ekf3WindStandIn(self.s)
        self.health = AirspeedHealth(self.s)
        self._since = self.every - 1  # the first tick checks

    def tick(self, t: float, inputs: Inputs) -> Verdict | None:
        s = self.s
        a = inputs.airspeed
        if a is None:
            return None
        v = inputs.velocity_at(t, s.gnss_timeout_s)
        att = inputs.attitude
        eas = a.indicated if math.isfinite(a.indicated) and a.indicated > 0 else a.tas
        eas2tas = a.tas / eas if eas > 0 else 1.0
        self.ekf.step(t, a.tas, eas2tas, inputs.airspeed_new, v,
                      None if att is None else (att.roll, att.pitch, att.yaw), self.health.enabled)
        self._since += 1
        if self._since < self.every:
            return None
        self._since = 0
        if v is None:
            self.health.gnss_lost()
            return None
        if not a.tas > 0:
            return None
        implausible = s.wind_max > 0 and abs(eas - math.hypot(v[0], v[1])) > s.wind_max
        failed = self.health.check(self.ekf.ratio(t), implausible)
        return self._verdict(failed, a.tas)

    def _verdict(self, failed: bool, tas: float) -> Verdict:
        e, h = self.ekf, self.health
        sigma = math.sqrt(e.variance) if e.variance > 0 else math.nan
        detail: dict[str, Any] = {
            "autopilot": "ardupilot", "health_probability": h.p, "test_ratio": h.ratio, "sensor_enabled": h.enabled,
            "wind_ne": [e.w[0], e.w[1]] if e.initialised else None,
        }
        return Verdict(failing=failed, invalid=not h.enabled, kind="health", predicted=e.predicted,
                       innovation=tas - e.predicted, sigma=sigma, p_fault=1.0 - h.p,
                       mdf=self.s.wind_gate * sigma, detail=detail)


def ardupilot_estimator(sysid: int, settings: EstimatorSettings, alerts: AlertSettings | None) -> BaselineEstimator:
    """The ``ardupilot`` method's per-vehicle estimator."""
    return BaselineEstimator(sysid, settings, alerts, ArduPilotCheck(settings.ardupilot))
