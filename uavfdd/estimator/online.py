"""Online estimator for one vehicle: typed samples in, estimate / alert / status payloads out.

Fusion of multi-rate telemetry (SPEC §8, issue 3 "Time and rates"):
- every piece of vehicle time is integrated exactly once: an IMU sample at ``t`` propagates the
  filters from the filter time to ``t`` with that sample's input; a measurement ahead of the filter
  time first propagates to its own time with the latest input held;
- each measurement is used once, when it arrives (a held value is never reused);
- attitude updates run as they come; the hypothesis update and reinitialisation happen once per
  **air-data epoch**: an air-data sample opens a decision at its time, and the decision is taken
  when time moves past it, so channels stamped with the same time are fused into one epoch. For
  ``dmae-uav`` every airspeed and every AoA/sideslip sample opens one (``vane_epochs``: each vane
  sample meets a fault filter with its fresh prior); for the paper's methods the vanes fold into
  the next airspeed epoch, and decide on their own only without airspeed for ``epoch_timeout_s``.
- gating: the estimator runs only while airborne (measured airspeed above a floor, and armed where a
  heartbeat says so); it resets on reboot, on an IMU gap, or on a numerical failure — each counted.

The class never imports pymavlink, zenoh or mcap: it sees :mod:`uavfdd.samples` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..payloads import FAULT_KEYS, STATE_KEYS, finite, vehicle_name
from ..samples import Airspeed, AngleOfAttack, Attitude, GroundVelocity, Heartbeat, Imu, Reboot, Sideslip
from . import kernel as K
from .alerts import AlertSettings, AlertTracker, significant
from .core import Dmae
from .params import Q_REF, R_REF, DmaeParams
from .wind import WindTriangle, air_direction_ned

DEG = math.pi / 180.0

NOISE_PROFILES: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    # SPEC §6 reference values (Q used as in eq. 41: G Q Gᵀ Δt)
    "paper": (Q_REF, R_REF),
    # MEMS-grade small UAV at 50 Hz: accelerometer ~0.08 m/s², gyro ~0.005 rad/s per sample
    # (Q = σ²·Δt so that G Q Gᵀ Δt is the per-step variance), vane/pitot/AHRS noise as measured values
    "uav": ((2e-4, 2e-4, 2e-4, 1e-6, 1e-6, 1e-6),
            (0.35**2, (0.25 * DEG) ** 2, (0.25 * DEG) ** 2, (0.2 * DEG) ** 2, (0.2 * DEG) ** 2, (1.0 * DEG) ** 2)),
}


@dataclass(frozen=True)
class EstimatorSettings:
    """Estimator settings (``[estimator]`` in the config file)."""

    method: str = "dmae-uav"
    """``dmae-uav`` (default: measured better than ``dmae-ca`` on UAV telemetry and nowhere worse, see
    the README), ``dmae-ca`` (the paper with covariance adaptation) or ``dmae`` (the paper's baseline)."""
    profile: str = "uav"
    """Noise profile: ``uav`` (MEMS, 10–50 Hz telemetry) or ``paper`` (SPEC §6 reference)."""
    Q: tuple[float, ...] | None = None
    """Override of the input-noise diagonal (6)."""
    R: tuple[float, ...] | None = None
    """Override of the measurement-noise diagonal (6)."""
    window: int = 40
    warmup_s: float = 5.0
    """After each (re)start, hold decisions this long (filters converge from P₀, the adaptation
    window fills); alerts cannot be raised during it."""
    airspeed_floor: float = 8.0
    """m/s: below this the vehicle is considered on the ground and the estimator idles."""
    require_armed: bool = True
    max_imu_gap_s: float = 1.0
    late_tolerance_s: float = 0.1
    epoch_timeout_s: float = 0.5
    startup_s: float = 0.5
    """Telemetry seen before the first start, so every air-data channel present is in the fault vector."""
    status_period_s: float = 1.0
    estimate_every: int = 1
    """Emit every k-th estimate (decisions still run every epoch)."""
    stuck_detection: bool | None = None
    """Stuck-sensor detection; ``None`` → on for ``dmae-uav`` only (the paper's methods stay as published)."""
    stuck_window_s: float = 1.0
    """A reading frozen (range ≤ ``stuck_tol`` × its noise σ) this long, over ≥ 5 samples, is stuck."""
    stuck_tol: float = 0.1
    wind_check: bool | None = None
    """GNSS wind-triangle check of the airspeed (slow drifts); ``None`` → on for ``dmae-uav`` only."""
    airspeed_hypothesis: bool | None = None
    """On vehicles with vanes, a second DMAE whose fault model biases the airspeed alone, fed the IMU,
    attitude and airspeed (not the vanes): an airspeed step no longer pays the vane fault priors at
    its onset epoch. ``None`` → on for ``dmae-uav`` only. Calibrated with
    ``tools/calibrate.py`` (20 seeds × ±3 m/s and 4 fault-free hours per
    turbulence level): ±3 m/s steps isolated within 1 s 39/40, 37/40, 20/40 (light, moderate,
    severe; 15, 10, 4 without it), and no false alarm of its own."""
    airspeed_hypothesis_floor: float = 2.0
    """m/s: the airspeed hypothesis's bias estimate must reach this (and 3σ) to make the airspeed a candidate."""
    airspeed_hypothesis_rearm_s: float = 1.0
    """Winning this long without such a bias is a gust it took for a step: it returns to no-fault."""
    airspeed_hypothesis_max_dt_s: float = 0.2
    """s: its longest time update without an airspeed sample (it predicts on its own past this)."""
    airspeed_hypothesis_attitude_s: float = 0.03
    """s: the latest attitude is fused with an airspeed sample this close in time (else airspeed alone)."""
    airspeed_hypothesis_p_floor: float = 3e-4
    """Its ``p_af`` clip (the main model's is 1e-3): the onset must gain ``ln((1 − p)/p)`` = 8.1 nats
    instead of 6.9; with 1e-3 it added false alarms in severe turbulence."""
    airspeed_hypothesis_window: int = 100
    """Its adaptation window (decisions; the main model's is ``window``): the innovation variance of
    one gust-driven channel needs more samples than 40 to be trusted at a 4–5σ threshold."""
    vane_epochs: bool | None = None
    """Every AoA/sideslip sample opens its own decision epoch (an airspeed sample with the same time
    stamp joins it), instead of folding into the next airspeed epoch. Folded, with vanes at 20 Hz
    and airspeed at 10 Hz, the fault filter restarted at a decision spent its fresh vane priors on
    the vane sample between two airspeed samples, so a vane step whose first sample shared the
    airspeed's time stamp met a fault filter that could no longer absorb it: ±4° AoA steps in light
    turbulence were caught 4/40 on that stamp and 39/40 between (``tools/calibrate.py --sensor
    aoa --size 4``); with vane epochs 39/40 on both. ``None`` → on for ``dmae-uav`` only."""
    heal: bool | None = None
    """A fault whose onset a model missed is seen, when the sensor heals, as a new fault of the
    opposite sign, and held (the model's state had absorbed the bias). Each model remembers the
    latest no-fault innovation of at least ``heal_k`` σ per channel (a near miss); a new fault
    estimate that undoes it (opposite sign, within 3σ of its size) within ``heal_memory_s`` is the
    end of that fault: the model returns to no-fault from the measurement-consistent state instead
    of raising. ``None`` → on for ``dmae-uav`` only."""
    heal_k: float = 4.5
    heal_memory_s: float = 300.0
    late_join: bool | None = None
    """While the main model holds a fault, its fault filter runs on for as long as the fault lasts,
    and its estimates of the healthy channels wander with the coloured gusts while their σ shrinks
    as if the noise were white: over minutes ``|f̂|/σ`` crosses the isolation bar by chance (±4 m/s
    airspeed faults of 180 s in light turbulence: AoA/sideslip alerts of 0.7–1.1° in 4 of 16
    flights). A channel that was not a candidate within ``late_join_s`` of the fault's onset
    joins later only with a bias of at least its minimum detectable fault: one the monitor could
    have caught at an onset. ``None`` → on for ``dmae-uav`` only."""
    late_join_s: float = 1.0
    main_vanes_only: bool | None = None
    """On vehicles with vanes the airspeed is the airspeed hypothesis's to call, so the main model's
    fault hypothesis serves the vanes only: when it wins with an airspeed bias and no vane bias,
    it returns to no-fault with the bias absorbed into its state (as when it misses an airspeed
    onset), instead of running its fault filter for as long as the airspeed fault lasts — during
    which a vane fault finds no fresh prior to be seen by. ``None`` → on for ``dmae-uav`` only."""
    wind_k: float = 3.5
    """The wind-triangle airspeed bias must exceed ``k`` of its σ to raise a drift alert, with ``k``
    following the turbulence the check sees (the slow residual RMS ``ρ``, ``WindTriangle.turbulence``):
    ``k = clip(wind_k + wind_k_per_rms (ρ − wind_rms0), wind_k, wind_k_max)``, 3.5 in light
    turbulence, ~4.6 in moderate, ~6.4 in severe. The apparent-wind noise departs further from
    the filter's model as turbulence grows: over 90 fault-free 20-minute flights per level (three
    seed sets) the largest ``|b̂|/σ_b`` of a flight reached 3.1 / 4.5 / 5.9 (light / moderate /
    severe), so one level is either too high for light turbulence (5: ramps flagged after a median
    4.0 m/s, 2.7–3.2 with this schedule) or too low for severe (5: false drift alerts on 3 of the
    90 severe flights, none with it). ``tools/calibrate.py``."""
    wind_k_per_rms: float = 1.25
    wind_rms0: float = 0.5
    wind_k_max: float = 6.5
    wind_floor: float = 2.0
    """... and ``wind_floor`` m/s to raise a drift alert."""

    def wind_level(self, rms: float) -> float:
        """The drift alert's level in σ at slow residual RMS ``rms`` (m/s; NaN → the highest)."""
        if not math.isfinite(rms):
            return self.wind_k_max
        return min(max(self.wind_k + self.wind_k_per_rms * (rms - self.wind_rms0), self.wind_k), self.wind_k_max)

    def _uav_default(self, flag: bool | None) -> bool:
        """A ``dmae-uav`` addition's switch: ``None`` → on for ``dmae-uav`` only."""
        return self.method == "dmae-uav" if flag is None else bool(flag)

    def wind_on(self) -> bool:
        return self._uav_default(self.wind_check)

    def airspeed_hypothesis_on(self) -> bool:
        return self._uav_default(self.airspeed_hypothesis)

    def vane_epochs_on(self) -> bool:
        return self._uav_default(self.vane_epochs)

    def heal_on(self) -> bool:
        return self._uav_default(self.heal)

    def main_vanes_only_on(self) -> bool:
        return self._uav_default(self.main_vanes_only)

    def late_join_on(self) -> bool:
        return self._uav_default(self.late_join)

    def stuck_on(self) -> bool:
        return self._uav_default(self.stuck_detection)

    def noise(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        if self.profile not in NOISE_PROFILES:
            raise ValueError(f"unknown noise profile {self.profile!r}; choose one of {sorted(NOISE_PROFILES)}")
        Q, R = NOISE_PROFILES[self.profile]
        return (tuple(self.Q) if self.Q else Q), (tuple(self.R) if self.R else R)

    def dmae_params(self, fault_channels: tuple[int, ...], epoch_rate_hz: float = 10.0) -> DmaeParams:
        Q, R = self.noise()
        return DmaeParams(method=self.method, Q=Q, R=R, fault_channels=fault_channels, window=self.window,
                          warmup=max(self.window, int(round(self.warmup_s * epoch_rate_hz))))


Output = tuple[str, dict[str, Any]]


@dataclass
class Counters:
    samples: int = 0
    imu: int = 0
    measurements: int = 0
    skipped_nonfinite: int = 0
    skipped_late: int = 0
    skipped_backwards: int = 0
    resets: int = 0
    reboots: int = 0
    imu_gaps: int = 0
    numerical_failures: int = 0
    epochs: int = 0
    alerts: int = 0
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict[str, int]:
        d = {k: v for k, v in self.__dict__.items() if k != "extra"}
        d.update(self.extra)
        return d


def _finite_map(keys: tuple[str, ...], values: list[float]) -> dict[str, float | None]:
    """``{key: value}`` with non-finite values as ``None`` (JSON has no NaN); plain floats in."""
    return {k: (v if math.isfinite(v) else None) for k, v in zip(keys, values, strict=True)}


def _rate_hz(times: list[float]) -> float | None:
    """Sample rate (Hz) from the median interval of recent sample times (None if unknown)."""
    if len(times) < 3:
        return None
    d = float(np.median(np.diff(times)))
    return 1.0 / d if d > 1e-3 else None


def _near_miss(d: Dmae, c: int, t: float, k: float,
               prev: tuple[float, float, float] | None) -> tuple[float, float, float] | None:
    """``(t, γ, S)`` of channel ``c``'s last no-fault innovation if it was at least ``k`` σ while the
    no-fault hypothesis held after the warm-up (an onset the model may have missed), else ``prev``."""
    g, S = float(d.S[K.GNF + c]), float(d.S[K.SNF + c])
    if d.I[K.I_IMAX] == 0 and d.I[K.I_NDECIDE] >= d.Pm[K.P_WARMUP] and S > 0.0 and g * g >= k * k * S:
        return (t, g, S)
    return prev


def _undoes(near: tuple[float, float, float] | None, f: float, sf: float, t: float, memory_s: float) -> bool:
    """A new fault estimate ``f ± sf`` undoes the near miss: opposite sign, within 3σ of its size."""
    if near is None or t - near[0] > memory_s:
        return False
    g, S = near[1], near[2]
    return g * f < 0.0 and abs(g + f) <= 3.0 * math.sqrt(S + sf * sf)


def _kept_near(near: tuple[float, float, float] | None, new: tuple[float, float, float] | None,
               won: bool) -> tuple[float, float, float] | None:
    """The near miss to remember after a decision: the epoch's own, if the decision missed it (a
    caught onset is none), else the one before."""
    return new if new is not None and not won else near


def _onto_measurement(d: Dmae, f: dict[int, tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    """The fault filter's kinematic state moved onto the measurements, ``x_c + f_c`` for each channel
    ``c`` in ``f`` (with ``σ_c²`` added to its variance): where a healed sensor says the vehicle is."""
    x = d.S[K.XAF:K.XAF + 6].copy()
    P = d.Pa[:6, :6].copy()
    for c, (fc, sc) in f.items():
        x[c] += fc
        P[c, c] += sc * sc
    return x, P


def _onset_mdf(S: list[float], p: DmaeParams, channels: tuple[int, ...], floors: list[float]) -> list[float]:
    """The onset threshold of :meth:`VehicleEstimator.mdf` for one model (fault on ``channels``);
    plain floats (three per decision: NumPy's per-call cost is larger than the arithmetic)."""
    P0 = p.p0f()
    need = 2.0 * math.log(p.p_max / (1.0 - p.p_max))  # from the clip p_af = 1 − p_max to p_af = ½
    for c in channels:
        if S[c] > 0.0:
            need += math.log1p(P0[c] / S[c])
    out = [math.nan, math.nan, math.nan]
    for c in channels:
        if S[c] > 0.0:
            out[c] = max(math.sqrt(need / (1.0 / S[c] - 1.0 / (S[c] + P0[c]))), floors[c])
    return out


class VehicleEstimator:
    """Everything the monitor does for one vehicle (one MAVLink system id)."""

    def __init__(self, sysid: int = 1, settings: EstimatorSettings | None = None,
                 alert_settings: AlertSettings | None = None, vehicle: str | None = None):
        self.sysid = sysid
        self.vehicle = vehicle or vehicle_name(sysid)
        self.settings = settings or EstimatorSettings()
        self.settings.noise()  # validate the profile early
        self.alerts = AlertTracker(alert_settings or AlertSettings(), self.vehicle, self.settings.method)
        self.counters = Counters()
        self.dmae: Dmae | None = None
        self.dmae_v: Dmae | None = None  # airspeed-only fault hypothesis (vane vehicles, dmae-uav)
        self._vu: list[tuple[float, np.ndarray, np.ndarray]] = []  # (Δt, u₀, u₁) of the steps since its last
        self._vdt = 0.0
        self._v_since = math.nan
        self._v_won = False
        self._v_new = False  # an airspeed sample since its last decision
        self._v_extra: tuple[str, float, float] | None = None  # its verdict, held between its decisions
        self._air_held = math.nan  # the airspeed bias the main model holds where it calls the airspeed
        self.wind: WindTriangle | None = None
        self.fault_channels: tuple[int, ...] = ()
        self.state = "waiting"
        self.message = "waiting for telemetry"
        self.armed: bool | None = None
        self.t_filter = math.nan
        self.t_last = -math.inf  # latest vehicle time seen
        self.t_first = math.nan
        self.u_last: np.ndarray | None = None
        self.t_imu = math.nan
        self.latest: dict[int, tuple[float, float]] = {}  # channel -> (t, value) for init / gating
        self.seen_channels: set[int] = set()
        self.pending_t = math.nan  # time of an open air-data epoch
        self.pending_any = False
        self.t_last_decision = -math.inf
        self.t_last_status = -math.inf
        self.n_decisions = 0
        self.last_estimate: dict[str, Any] | None = None
        self._air_times: list[float] = []
        self._vane_times: list[float] = []
        self._vane_epochs = self.settings.vane_epochs_on()
        self._stuck_on = self.settings.stuck_on()
        self._heal_on = self.settings.heal_on()
        self._late_on = self.settings.late_join_on()
        self._vanes_only = self.settings.main_vanes_only_on()
        self._episode_t0 = math.nan  # onset of the main model's current fault (late_join)
        self._episode_chans: set[int] = set()  # its channels that were candidates within late_join_s
        # near misses (t, γ, S) per channel, and the one of the epoch being decided (kept if it is missed)
        self._near: list[tuple[float, float, float] | None] = [None, None, None]
        self._near_new: list[tuple[float, float, float] | None] = [None, None, None]
        self._near_v: tuple[float, float, float] | None = None  # the airspeed hypothesis's
        self._near_v_new: tuple[float, float, float] | None = None
        self._hist: dict[int, list[tuple[float, float]]] = {0: [], 1: [], 2: []}
        self.stuck = [False, False, False]
        self._S_last = np.full(3, np.nan)
        self._stuck_tol = [self.settings.stuck_tol * math.sqrt(r) for r in self.settings.noise()[1][:3]]
        self._floor_list = self.alerts.settings.floors().tolist()
        self._y = np.zeros(6)
        self._mask = np.zeros(6, dtype=np.bool_)
        self._yv = np.zeros(6)
        self._mv = np.zeros(6, dtype=np.bool_)

    # ---- public -------------------------------------------------------------------------------
    def feed(self, sample: Any) -> list[Output]:
        """Process one sample; return the payloads it produced, in order."""
        out: list[Output] = []
        self.counters.samples += 1
        t = float(getattr(sample, "t", math.nan))
        if isinstance(sample, Reboot):
            self.counters.reboots += 1
            self._stop(out, t, "vehicle rebooted: estimator reset")
            self.t_last = t
            self.t_imu = math.nan
            self.t_first = math.nan
            self.latest.clear()
            return out
        if isinstance(sample, Heartbeat):
            if self.armed is not sample.armed:
                self.armed = bool(sample.armed)
                self._gate(out, t)
            return out
        if not math.isfinite(t):
            self.counters.skipped_nonfinite += 1
            return out
        if isinstance(sample, Imu):
            self._on_imu(sample, out)
        elif isinstance(sample, Attitude):
            self._on_measurement(t, (3, 4, 5), (sample.roll, sample.pitch, sample.yaw), out)
        elif isinstance(sample, Airspeed):
            self._on_measurement(t, (0,), (sample.tas,), out)
        elif isinstance(sample, AngleOfAttack):
            self._on_measurement(t, (1,), (sample.alpha,), out)
        elif isinstance(sample, Sideslip):
            self._on_measurement(t, (2,), (sample.beta,), out)
        elif isinstance(sample, GroundVelocity):
            self._on_ground_velocity(sample)
        else:
            return out
        if t > self.t_last:
            self.t_last = t
        if self.t_last - self.t_last_status >= self.settings.status_period_s:
            out.append(("status", self.status()))
        return out

    def flush(self) -> list[Output]:
        """End of data: take the pending decision and report status."""
        out: list[Output] = []
        if self.dmae is not None and self.pending_any:
            self._decide(out)
        out.append(("status", self.status()))
        return out

    def status(self, **extra: Any) -> dict[str, Any]:
        t = self.t_last if math.isfinite(self.t_last) else 0.0
        self.t_last_status = t
        return {
            "vehicle": self.vehicle,
            "t_boot": float(t),
            "state": self.state,
            "message": self.message,
            "method": self.settings.method,
            "armed": self.armed,
            "channels": [("airspeed", "aoa", "sideslip")[c] for c in self.fault_channels],
            "counters": {**self.counters.as_dict(), **(self.dmae.counters if self.dmae else {})},
            "active_alerts": self.alerts.active,
            **extra,
        }

    # ---- internals ----------------------------------------------------------------------------
    def _airborne(self) -> bool:
        v = self.latest.get(0)
        if v is None or not v[1] > self.settings.airspeed_floor:
            return False
        return not (self.settings.require_armed and self.armed is False)

    def _gate(self, out: list[Output], t: float) -> None:
        if self.dmae is not None and not self._airborne():
            self._stop(out, t, "on the ground (airspeed below floor or disarmed): estimator idle", state="grounded")

    def _stop(self, out: list[Output], t: float, message: str, state: str = "waiting") -> None:
        if self.dmae is not None:
            if self.pending_any:
                self._decide(out)
            self.counters.resets += 1
        for a in self.alerts.reset(t):
            out.append(("alert", a))
        self.dmae = None
        self.dmae_v = None
        self.pending_any = False
        self.pending_t = math.nan
        changed = state != self.state or message != self.message
        self.state = state
        self.message = message
        if changed:
            out.append(("status", self.status()))

    def _try_start(self, out: list[Output], t: float) -> None:
        if math.isnan(self.t_first):
            self.t_first = t
        if self.u_last is None or 0 not in self.latest or 3 not in self.latest:
            return
        if t - self.t_first < self.settings.startup_s:
            return
        if not self._airborne():
            if self.state != "grounded":
                self.state = "grounded"
                self.message = "on the ground (airspeed below floor or disarmed): estimator idle"
                out.append(("status", self.status()))
            return
        recent = {c for c, (tc, _) in self.latest.items() if t - tc <= 1.0}
        if 0 not in recent or 3 not in recent:
            return
        self.fault_channels = tuple(c for c in (0, 1, 2) if c in self.seen_channels)
        self.dmae = Dmae(self.settings.dmae_params(self.fault_channels, self._epoch_rate()))
        self.dmae_v = None
        self._v_since = math.nan
        self._v_won = False
        self._v_new = False
        self._v_extra = None
        self._air_held = math.nan
        self._episode_t0 = math.nan
        self._episode_chans = set()
        self._near = [None, None, None]
        self._near_new = [None, None, None]
        self._near_v = self._near_v_new = None
        if self.settings.airspeed_hypothesis_on() and 0 in self.fault_channels and len(self.fault_channels) > 1:
            pv = self.settings.dmae_params((0,), self._airspeed_rate())
            self.dmae_v = Dmae(replace(pv, p_max=1.0 - self.settings.airspeed_hypothesis_p_floor,
                                       window=self.settings.airspeed_hypothesis_window,
                                       warmup=max(pv.warmup, self.settings.airspeed_hypothesis_window),
                                       extra={"rk2_max_dt": 0.25}))
        self.wind = WindTriangle(q_wind=0.01**2, q_bias=0.2**2) if self.settings.wind_on() else None
        x0 = np.array([self.latest[c][1] if c in self.latest else 0.0 for c in range(6)])
        self.dmae.reset(x0, t)
        if self.dmae_v is not None:
            self.dmae_v.reset(x0, t)
        self._vu.clear()
        self._vdt = 0.0
        self.t_filter = t
        self.pending_any = False
        self.state = "active"
        self.message = "estimating (" + ", ".join(("airspeed", "aoa", "sideslip")[c] for c in self.fault_channels) + ")"
        out.append(("status", self.status()))

    def _propagate_to(self, t: float, u: np.ndarray, out: list[Output], u_start: np.ndarray | None = None) -> None:
        assert self.dmae is not None
        dt = t - self.t_filter
        if dt <= 1e-9:
            return
        if self.pending_any and t > self.pending_t + 1e-9:
            self._decide(out)
            if self.dmae is None:
                return
        ok = self.dmae.predict(u, dt, u_start)
        if ok and self.dmae_v is not None:  # the airspeed hypothesis integrates once per airspeed sample
            self._vu.append((dt, u if u_start is None else u_start, u))  # Δt, input at start, at end
            self._vdt += dt
            ok = self._vdt <= self.settings.airspeed_hypothesis_max_dt_s or self._predict_airspeed()
        if not ok:
            self.counters.numerical_failures += 1
            self._stop(out, t, "numerical failure (covariance not positive definite): restarting")
            return
        self.t_filter = t

    def _on_imu(self, s: Imu, out: list[Output]) -> None:
        isf = math.isfinite
        if not (isf(s.ax) and isf(s.ay) and isf(s.az) and isf(s.p) and isf(s.q) and isf(s.r)):
            self.counters.skipped_nonfinite += 1
            return
        u = np.array((s.ax, s.ay, s.az, s.p, s.q, s.r), dtype=float)
        self.counters.imu += 1
        t = s.t
        if math.isfinite(self.t_imu):
            if t <= self.t_imu:
                self.counters.skipped_backwards += 1
                return
            if t - self.t_imu > self.settings.max_imu_gap_s and self.dmae is not None:
                self.counters.imu_gaps += 1
                self.t_imu = t
                self.u_last = u
                self._stop(out, t, f"IMU gap > {self.settings.max_imu_gap_s:g} s: estimator restarted")
                return
        t_prev, u_prev = self.t_imu, self.u_last
        self.t_imu = t
        self.u_last = u
        if self.dmae is None:
            self._try_start(out, t)
            return
        # the input goes linearly between consecutive IMU samples; if a measurement already moved the
        # filter into this interval, start from the input interpolated at the filter time
        u_start = u_prev if math.isfinite(t_prev) else None
        if u_start is not None and self.t_filter > t_prev:
            w = min((self.t_filter - t_prev) / (t - t_prev), 1.0)
            u_start = u_prev + (u - u_prev) * w
        self._propagate_to(t, u, out, u_start)

    def _on_measurement(self, t: float, rows: tuple[int, ...], values: tuple[float, ...], out: list[Output]) -> None:
        vals = values
        for v in vals:
            if not math.isfinite(v):
                self.counters.skipped_nonfinite += 1
                return
        self.counters.measurements += 1
        for r, v in zip(rows, vals, strict=True):
            self.latest[r] = (t, v)
        self.seen_channels.update(rows)
        if rows[0] == 0:
            self._air_times.append(t)
            del self._air_times[:-10]
            self._gate(out, t)
        elif rows[0] < 3 and self._vane_epochs and (not self._vane_times or t != self._vane_times[-1]):
            self._vane_times.append(t)
            del self._vane_times[:-10]
        if self.dmae is None:
            self._try_start(out, t)
            return
        if rows[0] < 3 and rows[0] not in self.fault_channels:
            # a new air-data channel appeared: restart with the larger fault vector
            self._stop(out, t, "new air-data channel: estimator restarted")
            self._try_start(out, t)
            return
        if t < self.t_filter - self.settings.late_tolerance_s:
            self.counters.skipped_late += 1
            return
        if rows[0] < 3 and self._stuck_on:
            self._track_stuck(rows[0], t, vals[0])
        if t > self.t_filter and self.u_last is not None:
            self._propagate_to(t, self.u_last, out)
            if self.dmae is None:
                return
        y, m = self._y, self._mask
        m.fill(False)
        fused = False
        for r, v in zip(rows, vals, strict=True):
            y[r] = v
            if r >= 3 or not self.stuck[r]:  # a frozen reading is not fused
                m[r] = True
                fused = True
        if not fused:
            self.counters.extra["stuck_samples"] = self.counters.extra.get("stuck_samples", 0) + 1
        elif not self.dmae.update(y, m) or (self.dmae_v is not None and rows[0] == 0 and not self._step_airspeed(t)):
            self.counters.numerical_failures += 1
            self._stop(out, t, "numerical failure (innovation covariance): restarting")
            return
        elif rows[0] < 3:
            c = rows[0]
            self._S_last[c] = self.dmae.S[K.SNF + c]
            if self._heal_on:
                self._near_new[c] = _near_miss(self.dmae, c, t, self.settings.heal_k, self._near_new[c])
        if rows[0] == 0 or (rows[0] < 3 and (self._vane_epochs or not self._airspeed_recent(t))):
            # airspeed opens the epoch; AoA/sideslip open their own (vane_epochs) or fold into the
            # next airspeed epoch, unless the airspeed has been silent for epoch_timeout_s
            self.pending_any = True
            self.pending_t = max(t, self.t_filter)

    def _on_ground_velocity(self, s: GroundVelocity) -> None:
        """Feed the wind-triangle check with GNSS velocity, the latest airspeed reading and attitude,
        and the estimator's own α, β (``uavfdd.estimator.wind``)."""
        if self.wind is None or self.dmae is None:
            return
        air, att = self.latest.get(0), self.latest.get(5)
        if air is None or att is None or s.t - air[0] > 0.3 or s.t - att[0] > 0.3:
            return
        vd = s.vd if math.isfinite(s.vd) else 0.0
        if not (math.isfinite(s.vn) and math.isfinite(s.ve)):
            return
        x = self.dmae.S
        d = air_direction_ned(self.latest[3][1], self.latest[4][1], att[1], x[K.XNF + 1], x[K.XNF + 2])
        self.wind.update(s.t, np.array((s.vn, s.ve, vd)), air[1], d)

    def _track_stuck(self, c: int, t: float, v: float) -> None:
        """Frozen-reading detector: over the last ``stuck_window_s`` (≥ 5 samples) the reading's
        range stays below ``stuck_tol`` × the channel's noise σ — impossible for a live sensor."""
        h = self._hist[c]
        h.append((t, v))
        w = self.settings.stuck_window_s
        while len(h) > 2 and t - h[1][0] >= w:
            h.pop(0)
        frozen = False
        if len(h) >= 5 and t - h[0][0] >= 0.9 * w:
            tol = self._stuck_tol[c]
            lo = hi = v
            for _, x in reversed(h):  # a live sensor leaves the band within a sample or two
                lo = x if x < lo else lo
                hi = x if x > hi else hi
                if hi - lo > tol:
                    break
            frozen = hi - lo <= tol
        if frozen and not self.stuck[c]:
            self.counters.extra["stuck_detected"] = self.counters.extra.get("stuck_detected", 0) + 1
        self.stuck[c] = frozen

    def mdf(self) -> list[float]:
        """Minimum detectable fault per channel right now (m/s, rad; NaN where unknown).

        The smallest step on channel ``c`` that makes the fault hypothesis win at its onset epoch
        from the clipped prior. With ``S_j`` the no-fault innovation variance of channel ``j``
        (turbulence included through ``Q_d``) and ``S′_j = S_j + P₀_f,j``, the freshly reinitialised
        fault filter pays ``½ ln(S′_j/S_j)`` on every channel it updates in the epoch, so
        ``½ b² (1/S_c − 1/S′_c) = ln(p_max/(1 − p_max)) + Σ_j ½ ln(S′_j/S_j)`` (from the clipped
        ``p_nf = p_max`` to even odds); then at least the isolation floor. Where the airspeed
        hypothesis runs, the airspeed's is the smaller of the two models' (it pays only the airspeed
        prior, with its own innovation variance, clip and floor). A step below it is seen only by
        chance.
        """
        assert self.dmae is not None
        out = _onset_mdf(self._S_last.tolist(), self.dmae.params, self.fault_channels, self._floor_list)
        if self.dmae_v is not None:
            Sv = [float(self.dmae_v.S[K.SNF]), 0.0, 0.0]
            v = _onset_mdf(Sv, self.dmae_v.params, (0,), [self.settings.airspeed_hypothesis_floor, 0.0, 0.0])[0]
            if math.isfinite(v) and not out[0] <= v:  # NaN (not yet updated) never replaces a value
                out[0] = v
        return out

    def _predict_airspeed(self) -> bool:
        """Time update of the airspeed hypothesis over the IMU steps since its last one, the input
        linear from the first step's start to the last step's end (also when no airspeed comes for
        ``airspeed_hypothesis_max_dt_s``: a stuck or silent pitot)."""
        assert self.dmae_v is not None
        if not self._vu:
            return True
        dt, u0, u1 = self._vdt, self._vu[0][1], self._vu[-1][2]
        self._vu.clear()
        self._vdt = 0.0
        return self.dmae_v.predict(u1, dt, u0)

    def _step_airspeed(self, t: float) -> bool:
        """Airspeed hypothesis at an airspeed sample: one time update over the interval since its last
        step (one air-data epoch, 0.1 s at 10 Hz), the input linear from the IMU sample at its start
        to the one at its end, then the airspeed with the latest attitude. A fifth of the cost of
        following every IMU sample; what it leaves out (the IMU noise and the manoeuvre inside one
        epoch) moves V by millimetres per second against 0.35 m/s of airspeed noise."""
        assert self.dmae_v is not None
        if not self._predict_airspeed():
            return False
        y, m = self._yv, self._mv
        m[:] = False
        y[0] = self.latest[0][1]
        m[0] = True
        att = self.latest.get(3)
        if att is not None and abs(t - att[0]) <= self.settings.airspeed_hypothesis_attitude_s:
            for r in (3, 4, 5):
                y[r] = self.latest[r][1]
                m[r] = True
        self._v_new = True
        if not self.dmae_v.update(y, m):
            return False
        if self._heal_on:
            self._near_v_new = _near_miss(self.dmae_v, 0, t, self.settings.heal_k, self._near_v_new)
        return True

    def _heal(self, t: float, f: list[float], fs: list[float]) -> bool:
        """The main model's new fault is the end of one it missed (``heal``): every channel it would
        make a candidate undoes that channel's near miss, and none of its channels is alerting.
        Then it returns to no-fault from the fault filter's state moved onto the measurements."""
        dm = self.dmae
        assert dm is not None
        chans = [c for c in self.fault_channels if c > 0 or self.dmae_v is None]
        z = self.alerts.settings.z
        sig = [c for c in chans if significant(f[c], fs[c], z, self._floor_list[c])]
        if not sig or not all(self.alerts.idle(c) for c in chans) or not all(
                _undoes(self._near[c], f[c], fs[c], t, self.settings.heal_memory_s) for c in sig):
            return False
        dm.rearm(*_onto_measurement(dm, {c: (f[c], fs[c]) for c in sig}))
        for c in sig:
            self._near[c] = None
        ex = self.counters.extra
        ex["heals"] = ex.get("heals", 0) + 1
        return True

    def _decide_airspeed(self, t: float) -> None:
        """Decision of the airspeed fault hypothesis (``dmae_v``), once per airspeed sample; its verdict
        holds until the next. Its fault model winning with a bias of at least ``max(z σ,
        airspeed_hypothesis_floor)`` makes the airspeed a candidate, unless that bias undoes its
        near miss (``heal``). Winning without such a bias for ``airspeed_hypothesis_rearm_s`` is a
        gust it took for a step: without the vanes its fault filter cannot tell the two apart later
        (V and the bias separate only through the IMU) and would hold on, so it returns to the
        no-fault hypothesis from the main filter's no-fault state. When it lets go of a bias it
        held, the wind triangle's bias variance is widened by its square."""
        assert self.dmae_v is not None and self.dmae is not None
        dv = self.dmae_v
        K.decide_step(dv.S, dv.Pn, dv.Pa, dv.I, dv.Pm)
        fv, sv = float(dv.S[K.FOUT]), float(dv.S[K.FSOUT])
        won = bool(dv.S[K.LOGP + 1] > dv.S[K.LOGP])  # log p_af > log p_nf
        ex = self.counters.extra
        if won and not self._v_won:
            ex["airspeed_onsets"] = ex.get("airspeed_onsets", 0) + 1
        self._v_won = won
        held, self._v_extra = self._v_extra, None
        if not won:
            self._v_since = math.nan
            if held is not None and self.wind is not None:  # it saw the step end: so must the wind check
                self.wind.release_bias(held[1] ** 2)
        elif not significant(fv, sv, self.alerts.settings.z, self.settings.airspeed_hypothesis_floor):
            if math.isnan(self._v_since):
                self._v_since = t
            elif t - self._v_since >= self.settings.airspeed_hypothesis_rearm_s:
                self._rearm_airspeed(self.dmae.S[K.XNF:K.XNF + 6], self.dmae.Pn, self.dmae.t)
                ex["airspeed_rearms"] = ex.get("airspeed_rearms", 0) + 1
        elif (self._heal_on and self.alerts.idle(0)
              and _undoes(self._near_v, fv, sv, t, self.settings.heal_memory_s)):
            self._rearm_airspeed(*_onto_measurement(dv, {0: (fv, sv)}), None)  # the end of a step it missed
            self._near_v = None
            ex["heals"] = ex.get("heals", 0) + 1
            if self.wind is not None:
                self.wind.release_bias(fv * fv)
        else:
            self._v_since = math.nan
            self._v_extra = ("bias", fv, sv)
        self._near_v, self._near_v_new = _kept_near(self._near_v, self._near_v_new, won), None

    def _airspeed_alone(self, f: list[float], fs: list[float]) -> bool:
        """The main model's fault is an airspeed bias alone: significant on the airspeed, on no vane,
        and no vane alerting (``main_vanes_only``)."""
        z = self.alerts.settings.z
        fl = self._floor_list
        return significant(f[0], fs[0], z, fl[0]) and all(
            not significant(f[c], fs[c], z, fl[c]) and self.alerts.idle(c) for c in self.fault_channels if c > 0)

    def _late_joiners(self, t: float, fault: bool, f: list[float], fs: list[float], mdf: list[float]) -> list[float]:
        """``f`` with the channels that may not join the main model's fault yet set to NaN
        (``late_join``): not candidates within ``late_join_s`` of its onset, not alerting, and
        below their minimum detectable fault."""
        if not fault:
            self._episode_t0 = math.nan
            return f
        if math.isnan(self._episode_t0):
            self._episode_t0 = t
            self._episode_chans = set()
        z = self.alerts.settings.z
        early = t - self._episode_t0 <= self.settings.late_join_s
        out = f
        for c in self.fault_channels:
            if c in self._episode_chans or not significant(f[c], fs[c], z, self._floor_list[c]):
                continue
            if early or not self.alerts.idle(c) or abs(f[c]) >= mdf[c]:
                self._episode_chans.add(c)
            else:
                if out is f:
                    out = list(f)
                out[c] = math.nan
        return out

    def _release_wind(self, fault: bool, healed: bool, f: float, fs: float) -> None:
        """Where the main model calls the airspeed (no airspeed hypothesis: airspeed-only vehicles),
        it letting go of an airspeed bias it held (the fault over), or healing the end of one it
        missed, widens the wind triangle's bias variance by the bias squared, as the airspeed
        hypothesis does: otherwise a wind check that converged on a long fault's bias keeps the
        alert up as a "drift" after the pitot has healed."""
        assert self.wind is not None
        sig = significant(f, fs, self.alerts.settings.z, self._floor_list[0])
        if healed and sig:
            self.wind.release_bias(f * f)
        held = fault and sig
        if not held and math.isfinite(self._air_held):
            self.wind.release_bias(self._air_held ** 2)
        self._air_held = f if held else math.nan

    def _rearm_airspeed(self, x: np.ndarray, P: np.ndarray, t: float | None) -> None:
        """The airspeed hypothesis back to no-fault from ``(x, P)`` (at time ``t``: the main filter's)."""
        assert self.dmae_v is not None
        self.dmae_v.rearm(x, P, t)
        if t is not None:
            self._vu.clear()  # both now at the main filter's time
            self._vdt = 0.0
        self._v_since = math.nan
        self._v_won = False

    def _airspeed_rate(self) -> float:
        """Air-data epoch rate (Hz) from the recent airspeed sample times (10 Hz if unknown)."""
        r = _rate_hz(self._air_times)
        return 10.0 if r is None else r

    def _epoch_rate(self) -> float:
        """Decision rate (Hz): the airspeed's, or the vanes' where they open epochs and are faster."""
        a = self._airspeed_rate()
        v = _rate_hz(self._vane_times)
        return a if v is None else max(a, v)

    def _airspeed_recent(self, t: float) -> bool:
        a = self.latest.get(0)
        return a is not None and t - a[0] <= self.settings.epoch_timeout_s

    def _decide(self, out: list[Output]) -> None:
        assert self.dmae is not None
        dm = self.dmae
        K.decide_step(dm.S, dm.Pn, dm.Pa, dm.I, dm.Pm)  # what Dmae.decide does, read as plain floats
        S = dm.S
        p_nf, p_af = math.exp(S[K.LOGP]), math.exp(S[K.LOGP + 1])
        x = S[K.XOUT:K.XOUT + 6].tolist()
        f = S[K.FOUT:K.FOUT + 3].tolist()
        fs = S[K.FSOUT:K.FSOUT + 3].tolist()
        self.pending_any = False
        t = self.pending_t if math.isfinite(self.pending_t) else self.t_filter
        self.t_last_decision = t
        self.counters.epochs += 1
        fault = won = p_af > p_nf
        healed = fault and self._heal_on and self._heal(t, f, fs)
        absorbed = (fault and not healed and self.dmae_v is not None and self._vanes_only
                    and self._airspeed_alone(f, fs))
        if absorbed:
            dm.rearm(*_onto_measurement(dm, {0: (f[0], fs[0])}))
            ex = self.counters.extra
            ex["airspeed_absorbed"] = ex.get("airspeed_absorbed", 0) + 1
        if healed or absorbed:  # the model is back at no-fault
            p_nf, p_af = math.exp(S[K.LOGP]), math.exp(S[K.LOGP + 1])
            x = S[K.XNF:K.XNF + 6].tolist()
            fault = False
        if self.wind is not None and self.dmae_v is None:
            self._release_wind(fault, healed, f[0], fs[0])
        self._near = [_kept_near(n, new, won) for n, new in zip(self._near, self._near_new, strict=True)]
        self._near_new = [None, None, None]
        extra: dict[int, tuple[str, float, float]] = {}
        for c in range(3):
            if self.stuck[c] and c in self.latest:
                extra[c] = ("stuck", self.latest[c][1] - x[c], math.sqrt(self._S_last[c]))
        f_alert = f
        fw = [p_af * v for v in f]
        p_alert: float | list[float] = p_af
        if self.dmae_v is not None:
            if self._v_new:  # the airspeed hypothesis decides once per airspeed sample
                self._v_new = False
                self._decide_airspeed(t)
            if self._v_extra is not None:
                extra.setdefault(0, self._v_extra)
            # the airspeed is the airspeed hypothesis's to call: the all-channel model, which misses
            # most airspeed steps it pays the vane priors for, would see the end of one it missed
            # as a new fault of the opposite sign (its no-fault state had absorbed the bias)
            f_alert = [math.nan, f[1], f[2]]
            # and what is published for the airspeed is the airspeed hypothesis's: its airspeed,
            # bias, σ, weighted bias and probability (the main model may have absorbed the bias)
            dv = self.dmae_v.S
            x[0], f[0], fs[0] = float(dv[K.XOUT]), float(dv[K.FOUT]), float(dv[K.FSOUT])
            p_v = math.exp(dv[K.LOGP + 1])
            fw[0] = p_v * f[0]
            p_alert = [p_v, p_af, p_af]
        mdf = self.mdf()
        if self._late_on:
            f_alert = self._late_joiners(t, fault, f_alert, fs, mdf)
        wb = self.wind.bias if self.wind is not None else None
        wk = self.settings.wind_level(self.wind.turbulence) if self.wind is not None else math.nan
        if wb is not None and self.wind.ready and 0 not in extra and significant(
                wb[0], wb[1], wk, self.settings.wind_floor):
            extra[0] = ("drift", *wb)
        alerts = self.alerts.update(t, fault, f_alert, fs, p_alert, extra)
        self.n_decisions += 1
        est = {
            "vehicle": self.vehicle,
            "t_boot": float(t),
            "active": True,
            "p_nf": p_nf,
            "p_af": p_af,
            "fault": fault,
            "x": _finite_map(STATE_KEYS, x),
            "f": _finite_map(FAULT_KEYS, f),
            "f_sigma": _finite_map(FAULT_KEYS, fs),
            "f_weighted": _finite_map(FAULT_KEYS, fw),
            "qd0": S[K.QD0:K.QD0 + 3].tolist(),
            "method": self.settings.method,
            "mdf": _finite_map(FAULT_KEYS, mdf),
            "stuck": [s for s, st in zip(("airspeed", "aoa", "sideslip"), self.stuck, strict=True) if st],
        }
        if wb is not None:
            est["wind"] = {"ready": self.wind.ready, "airspeed_bias": finite(wb[0]), "sigma": finite(wb[1]),
                           "residual_rms": finite(self.wind.residual_rms),
                           "turbulence": finite(self.wind.turbulence),
                           "alert_k": wk, "wind_ned": [finite(v) for v in self.wind.x[:3]]}
        self.last_estimate = est
        if self.n_decisions % max(1, self.settings.estimate_every) == 0:
            out.append(("estimate", est))
        for a in alerts:
            self.counters.alerts += 1
            out.append(("alert", a))
