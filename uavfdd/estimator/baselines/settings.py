"""The baselines' settings: ``[estimator.px4]`` and ``[estimator.ardupilot]``, at the autopilots' defaults.

Every default is the autopilot's own parameter default (its name in the field's docstring) or a
constant of its code; the few values the baselines have to choose themselves, because the
autopilot takes them from a part of itself this package does not rebuild (its navigation filter's
velocity uncertainty), are marked *stand-in*. The README's "Side by side with the autopilots" says
where each baseline approximates its autopilot.
"""

from __future__ import annotations

from dataclasses import dataclass

from ... import checks


@dataclass(frozen=True)
class Px4Settings:
    """``[estimator.px4]``: PX4 ``airspeed_selector`` (its ``AirspeedValidator`` and ``WindEstimator``)."""

    rate_hz: float = 10.0
    """Hz: the module's schedule (``SCHEDULE_INTERVAL`` 100 ms); the checks run when new airspeed data came."""
    innov_threshold: float = 5.0
    """m/s (``ASPD_FS_INNOV``): the TAS innovation above which the exceedance is integrated."""
    innov_integ_threshold: float = 10.0
    """m (``ASPD_FS_INTEG``): the integral of the exceedance at which the innovation check fails."""
    dt_min_s: float = 0.01
    """s: the integration step is clamped to [dt_min_s, dt_max_s] (5–100 Hz)."""
    dt_max_s: float = 0.2
    t_stop_s: float = 1.0
    """s (``ASPD_FS_T_STOP``): a failing innovation or load-factor check must persist this long."""
    t_start_s: float = -1.0
    """s (``ASPD_FS_T_START``): all checks passing this long make the sensor valid again; < 0 never (the default)."""
    stuck_timeout_s: float = 2.0
    """s (``DATA_STUCK_TIMEOUT``): an indicated airspeed exactly constant this long fails at once."""
    stuck_epsilon: float = 1.1920929e-07
    """m/s (``FLT_EPSILON``): a change of at most this is no change."""
    missing_timeout_s: float = 1.0
    """s: no airspeed sample for this long declares the sensor invalid (the missing-data check)."""
    innovation_check: bool = True
    """``ASPD_DO_CHECKS`` bit 2 (on by default)."""
    stuck_check: bool = True
    """``ASPD_DO_CHECKS`` bit 1 (on by default)."""
    load_factor_check: bool = False
    """``ASPD_DO_CHECKS`` bit 3 (off by default): the reading below what the load factor needs."""
    stall_speed: float = 7.0
    """m/s (``FW_AIRSPD_STALL``): for the load-factor check."""
    reset_blackout_s: float = 5.0
    """s: the innovation check rests this long after the wind estimator (re)initialises."""
    gnss_timeout_s: float = 1.0
    """s: GNSS is invalid (innovation check skipped, wind estimator not fed) without a ground velocity this recent."""
    tas_noise: float = 1.4
    """m/s (``ASPD_TAS_NOISE``): the wind estimator's TAS measurement noise."""
    beta_noise: float = 0.3
    """rad (``ASPD_BETA_NOISE``): its synthetic-sideslip (β = 0) measurement noise."""
    tas_gate: float = 3.0
    """σ (``ASPD_TAS_GATE``): airspeed innovations beyond this are not fused."""
    beta_gate: float = 1.0
    """σ (``ASPD_BETA_GATE``): sideslip innovations beyond this are not fused."""
    wind_nsd: float = 0.1
    """m/s²/√Hz (``ASPD_WIND_NSD``): the wind's process noise (added once per second)."""
    fuse_interval_s: float = 0.1
    """s: the wind estimator fuses airspeed and sideslip at most this often."""
    velocity_sigma: float = 0.3
    """m/s, *stand-in* for the navigation filter's ``evh``: the ground velocity's 1σ at (re)initialisation."""
    init_heading_error_deg: float = 10.0
    """deg: heading uncertainty of the wind initialisation (``INITIAL_HEADING_ERROR_DEG``)."""
    init_beta_error_deg: float = 15.0
    """deg: sideslip uncertainty of the wind initialisation (``INITIAL_BETA_ERROR_DEG``)."""

    def __post_init__(self) -> None:
        t = "estimator.px4"
        checks.finite(self, t)
        checks.positive(self, t, "rate_hz", "innov_integ_threshold", "dt_min_s", "dt_max_s", "stuck_timeout_s",
                       "missing_timeout_s", "stall_speed", "gnss_timeout_s", "tas_noise", "beta_noise", "tas_gate",
                       "beta_gate", "fuse_interval_s", "velocity_sigma")
        checks.non_negative(self, t, "innov_threshold", "t_stop_s", "stuck_epsilon", "reset_blackout_s", "wind_nsd",
                          "init_heading_error_deg", "init_beta_error_deg")
        if self.dt_max_s < self.dt_min_s:
            raise ValueError(f"[{t}]: need dt_max_s >= dt_min_s")


@dataclass(frozen=True)
class ArduPilotSettings:
    """``[estimator.ardupilot]``: ArduPilot ``AP_Airspeed`` health check on an EKF3-like wind/airspeed filter."""

    rate_hz: float = 10.0
    """Hz: ``AP_Airspeed::update``'s scheduler rate; the filter steps at it too."""
    check_interval_s: float = 0.2
    """s: the health check runs on the first tick *more* than this after the last: every 300 ms on
    a regular 10 Hz task (set 0.19 for the 200 ms that scheduling jitter gives)."""
    wind_gate: float = 5.0
    """σ (``ARSPD_WIND_GATE``): a test ratio above this fails a check (×``disabled_gate_scale`` while disabled)."""
    disabled_gate_scale: float = 0.7
    """While the sensor is disabled a smaller ratio is needed to pass."""
    wind_max: float = 0.0
    """m/s (``ARSPD_WIND_MAX``): an airspeed–ground-speed difference above this fails too; 0 off (the default)."""
    fail_coeff: float = 0.90
    """Health probability ×this on a failed check."""
    pass_coeff: float = 0.98
    """… and ``pass_coeff · p + (1 − pass_coeff)`` on a passed one."""
    disable_below: float = 0.1
    """Disable the sensor when the health probability falls below this."""
    enable_above: float = 0.95
    """Re-enable it when the probability rises above this (``ARSPD_OPTIONS`` bit 1, on by default)."""
    reenable: bool = True
    """``ARSPD_OPTIONS`` bit 1: re-enable a recovered sensor."""
    health_data_age_s: float = 1.0
    """s: an innovation older than this gives a test ratio of 0 (a pass)."""
    gnss_timeout_s: float = 1.0
    """s: without a ground velocity this recent GNSS has no fix: no check (and a disabled sensor comes back)."""
    eas_noise: float = 1.4
    """m/s (``EK3_EAS_M_NSE``): the filter's airspeed noise (times EAS→TAS, at least 0.5)."""
    tas_gate: float = 4.0
    """σ (``EK3_EAS_I_GATE`` = 400 %): airspeed innovations beyond this are not fused."""
    wind_p_nse: float = 0.1
    """m/s² (``EK3_WIND_P_NSE``, Plane): the wind process noise per filter step."""
    wind_pscale: float = 1.0
    """(``EK3_WIND_PSCALE``): its growth per m/s of (10 s-filtered) climb rate."""
    ekf_dt_s: float = 0.012
    """s (``EKF_TARGET_DT``): the navigation filter's step, which sets how much process noise a second adds."""
    beta_var: float = 0.03
    """rad² (``R_BETA``): synthetic sideslip (β = 0) noise, fused into the wind alone."""
    beta_clip: float = 0.5
    """rad: the sideslip innovation is clipped to ±this."""
    wind_var_min: float = 0.25
    """m²/s² (``WIND_VEL_VARIANCE_MIN``): bounds of the initial wind variance."""
    wind_var_max: float = 400.0
    """m²/s² (``WIND_VEL_VARIANCE_MAX``)."""
    velocity_sigma: float = 0.3
    """m/s, *stand-in* for the navigation filter's velocity uncertainty in the airspeed innovation variance."""

    def __post_init__(self) -> None:
        t = "estimator.ardupilot"
        checks.finite(self, t)
        checks.positive(self, t, "rate_hz", "check_interval_s", "wind_gate", "disabled_gate_scale", "health_data_age_s",
                       "gnss_timeout_s", "eas_noise", "tas_gate", "ekf_dt_s", "beta_var", "beta_clip", "wind_var_min")
        checks.non_negative(self, t, "wind_max", "wind_p_nse", "wind_pscale", "velocity_sigma")
        if not (0 < self.fail_coeff < 1 and 0 < self.pass_coeff < 1):
            raise ValueError(f"[{t}]: fail_coeff and pass_coeff must be in (0, 1)")
        if not 0 <= self.disable_below < self.enable_above <= 1:
            raise ValueError(f"[{t}]: need 0 <= disable_below < enable_above <= 1")
        if self.wind_var_max < self.wind_var_min:
            raise ValueError(f"[{t}]: need wind_var_max >= wind_var_min")
