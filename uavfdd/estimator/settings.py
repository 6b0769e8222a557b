"""Estimator settings (``[estimator]`` in the config file): the coordinator's, and one table per part.

Each part of a method (:mod:`uavfdd.estimator.methods`) with settings has its own frozen
dataclass, nested in :class:`EstimatorSettings` under the part's name, so a config file says
``[estimator.stuck] window_s = 1.5`` and the environment ``UAVFDD_ESTIMATOR_STUCK_WINDOW_S=1.5``.
The settings apply where the method has the part; ``without`` leaves parts of the method out.
Why the defaults are what they are is in the README's calibration tables.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from .. import checks
from ..channels import DEG_TO_RAD
from .baselines.settings import ArduPilotSettings, Px4Settings
from .methods import DEFAULT_METHOD, PARTS, get_method
from .params import Q_REF, R_REF, DmaeParams

NOISE_PROFILES: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    # the paper's reference Q and R (Section IV; Q is used as in eq. 41: G Q Gᵀ Δt)
    "paper": (Q_REF, R_REF),
    # MEMS-grade small UAV at 50 Hz: accelerometer ~0.08 m/s², gyro ~0.005 rad/s per sample
    # (Q = σ²·Δt so that G Q Gᵀ Δt is the per-step variance), vane/pitot/AHRS noise as measured values
    "uav": ((2e-4, 2e-4, 2e-4, 1e-6, 1e-6, 1e-6),
            (0.35**2, (0.25 * DEG_TO_RAD) ** 2, (0.25 * DEG_TO_RAD) ** 2, (0.2 * DEG_TO_RAD) ** 2,
             (0.2 * DEG_TO_RAD) ** 2, (1.0 * DEG_TO_RAD) ** 2)),
}
"""Noise profiles: ``(Q, R)`` diagonals by name."""


@dataclass(frozen=True)
class AirspeedHypothesisSettings:
    """``[estimator.airspeed_hypothesis]``: the airspeed-only DMAE of vehicles with vanes."""

    floor: float = 2.0
    """m/s: its bias estimate must reach this (and z σ) to make the airspeed a candidate."""
    rearm_s: float = 1.0
    """s: winning this long without such a bias is a gust it took for a step: it returns to no-fault."""
    max_dt_s: float = 0.2
    """s: its longest time update without an airspeed sample (it predicts on its own past this)."""
    attitude_s: float = 0.03
    """s: the latest attitude is fused with an airspeed sample this close in time (else airspeed alone)."""
    p_floor: float = 3e-4
    """Its ``p_af`` clip (the main model's is ``1 − p_max`` = 1e-3): the onset must gain ``ln((1 − p)/p)`` nats."""
    window: int = 100
    """Its adaptation window (decisions, eq. 33)."""
    rk2_max_dt: float = 0.25
    """s: its time updates (one per airspeed sample) up to this long integrate with Heun's method."""
    pin_angles: bool = True
    """It takes the main model's no-fault α, β at each airspeed sample (it observes neither)."""
    onset_window_s: float = 1.0
    """s: the readings before its win whose residual against the model anchors an onset being
    confirmed (:mod:`uavfdd.estimator.onset`)."""
    gust_z: float = 2.576
    """A new airspeed bias must exceed this many of the vehicle's own 1 s change scale of the reading
    against the model (the sag check's, :meth:`~uavfdd.estimator.sag.SagCheck.change_scale`): 2.576
    puts the bar at or above the 99th percentile of the healthy changes the turbulence makes unseen
    by the IMU (0: no such bar)."""

    def __post_init__(self) -> None:
        checks.finite(self, "estimator.airspeed_hypothesis")
        checks.positive(self, "estimator.airspeed_hypothesis", "rearm_s", "max_dt_s", "window", "rk2_max_dt",
                        "onset_window_s")
        if not 0.0 < self.p_floor < 0.5:
            raise ValueError(f"[estimator.airspeed_hypothesis].p_floor must be in (0, 0.5), got {self.p_floor}")
        if self.floor < 0 or self.attitude_s < 0 or self.gust_z < 0:
            raise ValueError("[estimator.airspeed_hypothesis].floor, .attitude_s and .gust_z must be >= 0")


@dataclass(frozen=True)
class StuckSettings:
    """``[estimator.stuck]``: the frozen-reading detector."""

    window_s: float = 1.0
    """s: a reading frozen this long, over at least 5 samples, is stuck."""
    tol: float = 0.1
    """Frozen: the reading's roughness is below this fraction (in RMS) of what its white noise
    gives, or its range below this fraction of the change the model predicts."""
    k_res: float = 3.0
    """... and what they say is more than this many resolution steps."""
    k_sigma: float = 5.0
    """The model's predicted change must exceed this many σ of its own prediction over the window."""
    settle_z: float = 5.0
    """A vane's reading found frozen that moves again (no longer stuck) is fused once a change between
    two readings is within this many σ of its own noise (its return through the sensor's lag has
    settled) ..."""
    settle_max_s: float = 1.0
    """s: ... or once it has moved for this long."""
    return_s: float = 2.0
    """s: once a frozen airspeed reading moves again under its ``stuck`` alert, the model that calls the
    airspeed lets go of the bias it holds for this long at most, while the alert stands (its return
    through the sensor's lag, then the alert's confirmation to clear)."""

    def __post_init__(self) -> None:
        checks.finite(self, "estimator.stuck")
        checks.positive(self, "estimator.stuck", "window_s", "tol", "k_res", "k_sigma", "settle_z", "settle_max_s",
                        "return_s")


@dataclass(frozen=True)
class StillSettings:
    """``[estimator.still]``: the still-reading test, a stuck reading with its noise on
    (:mod:`uavfdd.estimator.still`)."""

    window_s: float = 10.0
    """s of readings each judgement looks at."""
    span_s: float = 1.0
    """s: the increments compared, the reading's and the model's, span this long."""
    every_s: float = 1.0
    """s of vehicle time between judgements of a channel."""
    gate: float = 4.0
    """A window is judged where the model's movement, as a variance, is this many times the noise's
    (``2q² + res²``) or more."""
    tol: float = 0.1
    """Still: the reading's movement beyond its noise is at most this share of the model's (variances)."""
    noise_k: float = 1.0
    """... and its movement beyond its noise is at most this many times the noise's (variances)."""
    release: float = 0.3
    """A channel is judged only where its healthy windows' ``S`` reaches this (their ``q_low`` quantile):
    its reading follows its model here."""
    confirm_s: float = 5.0
    """s: the window judged this much earlier must have been still too."""
    release_s: float = 2.0
    """s: a still reading's last readings over which it is judged moving again."""
    follow: float = 0.5
    """... moving again: its increments' regression slope on the model's is at least this."""
    step_z: float = 5.0
    """A still reading moves again when the mean of its last ``span_s`` of readings is this many σ of the
    held noise's mean from the mean of the ``span_s`` before."""
    q_low: float = 0.5
    """The quantile of the healthy windows' share that must reach ``release`` (the median: the few windows
    of a fault's onset that teach, before it is found, do not move it)."""
    min_windows: int = 10
    """Healthy windows measured before a channel is judged."""
    keep_windows: int = 120
    """Healthy windows kept per channel (the latest)."""

    def __post_init__(self) -> None:
        checks.finite(self, "estimator.still")
        checks.positive(self, "estimator.still", "window_s", "span_s", "every_s", "gate", "tol", "noise_k", "release",
                        "step_z", "confirm_s", "release_s", "follow", "min_windows", "keep_windows")
        if not self.tol < self.release:
            raise ValueError(f"[estimator.still].tol ({self.tol}) must be below .release ({self.release})")
        if not 0.0 <= self.q_low < 1.0:
            raise ValueError(f"[estimator.still].q_low must be in [0, 1), got {self.q_low}")
        if self.span_s * 3 > self.window_s:
            raise ValueError("[estimator.still].window_s must hold at least 3 spans (span_s)")
        if self.confirm_s >= self.window_s:
            raise ValueError("[estimator.still].confirm_s must be shorter than window_s")
        if self.keep_windows < self.min_windows:
            raise ValueError("[estimator.still].keep_windows must hold min_windows")


@dataclass(frozen=True)
class SensorsSettings:
    """``[estimator.sensors]``: each air-data sensor learned from the vehicle's own data
    (:mod:`uavfdd.estimator.sensors`), and how the learned values are used."""

    keep: int = 3000
    """Readings kept per channel (5 min at 10 Hz)."""
    every_s: float = 10.0
    """s of vehicle time between refits."""
    min_n: int = 100
    """New values before the first fit (10 s at 10 Hz): until then the stuck test does not judge."""
    n_full: int = 1200
    """New values at which the learned noise is used in full (2 min at 10 Hz); before, ``R`` goes
    geometrically from the starting value to it."""
    min_noise_airspeed: float = 0.05
    """m/s: the least noise σ used for the airspeed in ``R`` (below it the model's own errors rule)."""
    min_noise_deg: float = 0.02
    """deg: the least noise σ used for the vanes in ``R``."""
    lag_info: float = 0.3
    """The learned lag is used (the model's predicted lag error added to the reading before it is
    fused, and a candidacy must outlast it) once the lagged model explains this share of the
    reading's movement."""

    def __post_init__(self) -> None:
        checks.finite(self, "estimator.sensors")
        checks.positive(self, "estimator.sensors", "keep", "every_s", "min_n", "n_full", "min_noise_airspeed",
                  "min_noise_deg")
        if not 0 <= self.lag_info <= 1:
            raise ValueError(f"[estimator.sensors].lag_info must be in [0, 1], got {self.lag_info}")


@dataclass(frozen=True)
class WindCheckSettings:
    """``[estimator.wind_check]``: the GNSS wind-triangle drift check of the airspeed.

    A drift alert needs ``|b̂| ≥ max(k σ_b, floor)``, with ``k`` following the turbulence the check
    sees (its slow residual RMS ``ρ``): ``k = clip(k_min + k_per_rms (ρ − rms0), k_min, k_max)``.
    """

    k_min: float = 3.5
    """The level in σ in light turbulence (and the least)."""
    k_per_rms: float = 1.25
    """Its growth per m/s of slow residual RMS."""
    rms0: float = 0.5
    """m/s: the slow residual RMS up to which the level is ``k_min``."""
    k_max: float = 6.5
    """The highest level (also while the turbulence is unknown)."""
    floor: float = 2.0
    """m/s: the smallest bias a drift alert is raised for."""
    end_z: float = 2.0
    """A new airspeed bias ``f`` is the end of a fault the triangle already holds (and no new fault)
    when its bias ``b̂`` is at least ``end_z σ_b`` from its home (:attr:`~.drift.DriftCheck.home`) ..."""
    end_k: float = 2.0
    """... of the opposite sign, and ``f`` brings it within ``end_k √(σ_f² + σ_b²)`` of home, or nearer
    home than half of it (:meth:`~.drift.DriftCheck.ends_offset`)."""

    def __post_init__(self) -> None:
        checks.finite(self, "estimator.wind_check")
        checks.positive(self, "estimator.wind_check", "k_min", "end_z", "end_k")
        if self.k_max < self.k_min or self.k_per_rms < 0 or self.floor < 0:
            raise ValueError("[estimator.wind_check]: need k_max >= k_min, k_per_rms >= 0, floor >= 0")

    def level(self, rms: float) -> float:
        """The drift alert's level in σ at slow residual RMS ``rms`` (m/s; NaN → the highest)."""
        if not math.isfinite(rms):
            return self.k_max
        return min(max(self.k_min + self.k_per_rms * (rms - self.rms0), self.k_min), self.k_max)


@dataclass(frozen=True)
class AltimeterSettings:
    """``[estimator.altimeter]``: the altimeter check of the airspeed (:mod:`uavfdd.estimator.altimeter`)."""

    lam: float = 20.0
    """The log-likelihood ratio a blockage needs (nats; eq. A3 of :mod:`~uavfdd.estimator.altimeter`:
    12.5 is a 5σ test of one look, the rest pays for the 30 onsets and the two ports searched)."""
    floor: float = 2.0
    """m/s: the smallest error the blocked port must predict at some time since its onset."""

    def __post_init__(self) -> None:
        checks.finite(self, "estimator.altimeter")
        checks.positive(self, "estimator.altimeter", "lam", "floor")


@dataclass(frozen=True)
class SagSettings:
    """``[estimator.sag]``: the sag check of the airspeed (:mod:`uavfdd.estimator.sag`)."""

    windows_s: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0)
    """s: the windows over which a drop of the reading against the model is tested."""
    k: float = 6.0
    """A drop must exceed this many of its window's measured robust σ ..."""
    floor: float = 2.5
    """m/s: ... and this (> 0: a sensor that never moves has no spread to judge by)."""
    smooth: int = 3
    """Readings averaged before the drops are taken."""
    history_s: float = 300.0
    """s: the readings whose drops give the scales."""
    min_history_s: float = 45.0
    """s: no judging before this much history (the scales are not yet measured)."""
    early_history_s: float = 10.0
    """s: from this much history until ``min_history_s`` the shortest window's scale is measured
    provisionally, for the gust bar only (:meth:`~uavfdd.estimator.sag.SagCheck.change_scale`); before
    it the bar is infinite: no new airspeed bias is raised before the monitor has seen how the air moves
    the reading on this vehicle."""
    refit_s: float = 10.0
    """s of vehicle time between refits of the scales."""
    hold_s: float = 10.0
    """s: the longest a sag is held from the level before it (the open-loop model drifts)."""
    return_memory_s: float = 300.0
    """s: after a sag is let go of, a new airspeed bias that undoes it is still the sensor's return
    this long (a blockage outlasts the hold; its end is then a step back up)."""
    step_rise_s: float = 0.5
    """s: a drop whose 10–90 % rise takes no longer than this (plus 2.2 × the sensor's lag) is named a
    step (``bias``), else a ``blockage``."""

    def __post_init__(self) -> None:
        checks.finite(self, "estimator.sag")
        checks.positive(self, "estimator.sag", "k", "history_s", "refit_s", "smooth", "hold_s", "return_memory_s")
        if not self.windows_s or any(not (math.isfinite(w) and w > 0) for w in self.windows_s):
            raise ValueError(f"[estimator.sag].windows_s must be positive seconds, got {self.windows_s!r}")
        if not self.floor > 0 or not self.min_history_s > 0 or self.step_rise_s < 0:
            raise ValueError("[estimator.sag]: need floor > 0, min_history_s > 0, step_rise_s >= 0")
        if not 0 < self.early_history_s <= self.min_history_s:
            raise ValueError("[estimator.sag].early_history_s must be > 0 and at most min_history_s")
        if self.min_history_s > self.history_s:
            raise ValueError("[estimator.sag].min_history_s must not exceed history_s")


@dataclass(frozen=True)
class HealSettings:
    """``[estimator.heal]``: near misses remembered, so the end of a missed fault is no new fault."""

    k: float = 4.5
    """A no-fault innovation of at least ``k`` σ after the warm-up is a near miss."""
    memory_s: float = 300.0
    """s: how long a near miss is remembered."""

    def __post_init__(self) -> None:
        checks.finite(self, "estimator.heal")
        checks.positive(self, "estimator.heal", "k", "memory_s")


@dataclass(frozen=True)
class LateJoinSettings:
    """``[estimator.late_join]``: channels joining a running fault late."""

    window_s: float = 1.0
    """s: a channel that is a candidate within this long of the fault's onset joins it freely."""

    def __post_init__(self) -> None:
        checks.finite(self, "estimator.late_join")
        if self.window_s < 0:
            raise ValueError(f"[estimator.late_join].window_s must be >= 0, got {self.window_s}")


@dataclass(frozen=True)
class VaneOnsetSettings:
    """``[estimator.vane_onset]``: a new vane bias must stay in the reading (:mod:`.onset`)."""

    window_s: float = 1.0
    """s: the residuals before a win whose median anchors the onset."""
    rearm_s: float = 1.0
    """s: a bias the reading has let go of this long returns the main model to no-fault."""

    def __post_init__(self) -> None:
        checks.finite(self, "estimator.vane_onset")
        checks.positive(self, "estimator.vane_onset", "window_s", "rearm_s")


@dataclass(frozen=True)
class EstimatorSettings:
    """``[estimator]``: the method, its noise, and how telemetry is turned into decisions."""

    method: str = DEFAULT_METHOD
    """``dmae-uav``, ``dmae-ca``, ``dmae``, or the autopilot baselines ``px4`` and ``ardupilot``
    (:data:`uavfdd.estimator.methods.METHODS`)."""
    without: tuple[str, ...] = ()
    """Parts of the method to leave out (e.g. ``("heal",)``; :data:`~uavfdd.estimator.methods.PARTS`)."""
    profile: str = "uav"
    """Noise profile: ``uav`` (MEMS, 10–50 Hz telemetry) or ``paper`` (the paper's reference)."""
    Q: tuple[float, ...] | None = None
    """Override of the input-noise diagonal (6; per s, as in eq. 41)."""
    R: tuple[float, ...] | None = None
    """Override of the measurement-noise diagonal (6; m²/s², rad²)."""
    window: int = 40
    """Adaptation window of the main model (decisions, eq. 33)."""
    warmup_s: float = 5.0
    """s: after each (re)start decisions are held this long (the filters converge from ``P₀`` and
    the adaptation window fills); no alert can be raised meanwhile."""
    airspeed_floor: float = 8.0
    """m/s: below this the vehicle is considered on the ground and the estimator idles."""
    require_armed: bool = True
    """Idle while a heartbeat says the vehicle is disarmed."""
    max_imu_gap_s: float = 1.0
    """s: an IMU gap longer than this restarts the estimator."""
    late_tolerance_s: float = 0.1
    """s: a measurement this far behind the filter time is still used (older ones are counted, skipped)."""
    epoch_timeout_s: float = 0.5
    """s: without airspeed for this long, AoA/sideslip samples decide on their own."""
    startup_s: float = 0.5
    """s: telemetry seen before the first start, so every air-data channel present is in the fault vector."""
    status_period_s: float = 1.0
    """s of vehicle time between status payloads."""
    estimate_every: int = 1
    """Emit every k-th estimate (decisions still run every epoch)."""
    airspeed_hypothesis: AirspeedHypothesisSettings = field(default_factory=AirspeedHypothesisSettings)
    stuck: StuckSettings = field(default_factory=StuckSettings)
    still: StillSettings = field(default_factory=StillSettings)
    sensors: SensorsSettings = field(default_factory=SensorsSettings)
    wind_check: WindCheckSettings = field(default_factory=WindCheckSettings)
    sag: SagSettings = field(default_factory=SagSettings)
    altimeter: AltimeterSettings = field(default_factory=AltimeterSettings)
    heal: HealSettings = field(default_factory=HealSettings)
    late_join: LateJoinSettings = field(default_factory=LateJoinSettings)
    vane_onset: VaneOnsetSettings = field(default_factory=VaneOnsetSettings)
    px4: Px4Settings = field(default_factory=Px4Settings)
    """The ``px4`` baseline's parameters (PX4's defaults)."""
    ardupilot: ArduPilotSettings = field(default_factory=ArduPilotSettings)
    """The ``ardupilot`` baseline's parameters (ArduPilot's defaults)."""

    def __post_init__(self) -> None:
        m = get_method(self.method)
        bad = [p for p in self.without if p not in m.parts]
        if bad:
            raise ValueError(f"[estimator].without: method {self.method} has no part(s) {bad}; "
                             f"its parts: {list(m.parts) or 'none'}")
        self.noise()
        checks.finite(self, "estimator")
        checks.positive(self, "estimator", "window", "airspeed_floor", "max_imu_gap_s", "epoch_timeout_s",
                  "status_period_s", "estimate_every")
        for name in ("warmup_s", "late_tolerance_s", "startup_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"[estimator].{name} must be >= 0, got {getattr(self, name)}")

    @property
    def parts(self) -> frozenset[str]:
        """The parts that run: the method's, less ``without``."""
        return frozenset(get_method(self.method).parts) - frozenset(self.without)

    def has(self, part: str) -> bool:
        """Does part ``part`` run (a name of :data:`~uavfdd.estimator.methods.PARTS`)?"""
        if part not in PARTS:
            raise KeyError(f"unknown part {part!r}; known: {list(PARTS)}")
        return part in self.parts

    def noise(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """``(Q, R)`` diagonals: the profile's, or the overrides."""
        if self.profile not in NOISE_PROFILES:
            raise ValueError(f"unknown noise profile {self.profile!r}; choose one of {sorted(NOISE_PROFILES)}")
        Q, R = NOISE_PROFILES[self.profile]
        return (tuple(self.Q) if self.Q else Q), (tuple(self.R) if self.R else R)

    def dmae_params(self, fault_channels: tuple[int, ...], epoch_rate_hz: float = 10.0) -> DmaeParams:
        """The main model's DMAE for a vehicle with these air-data channels, deciding at this rate."""
        Q, R = self.noise()
        return get_method(self.method).dmae_params(
            Q=Q, R=R, fault_channels=fault_channels, window=self.window,
            warmup=max(self.window, int(round(self.warmup_s * epoch_rate_hz))))

    def airspeed_params(self, epoch_rate_hz: float) -> DmaeParams:
        """The airspeed hypothesis's DMAE (fault on the airspeed alone), deciding at the airspeed's rate."""
        a = self.airspeed_hypothesis
        p = self.dmae_params((0,), epoch_rate_hz)
        return replace(p, p_max=1.0 - a.p_floor, window=a.window, warmup=max(p.warmup, a.window),
                       rk2_max_dt=a.rk2_max_dt)
