"""Online estimator for one vehicle: typed samples in, estimate / alert / status payloads out.

:class:`VehicleEstimator` is a coordinator. It gates the estimator on being airborne, integrates
multi-rate telemetry into the models, opens and closes decision epochs, asks the method's parts
for their findings at each decision, and hands those to the :class:`~.alerts.AlertTracker`
(README, "Architecture"). The parts (:mod:`uavfdd.estimator.methods`) each own their state:

- :class:`~.main.MainModel`, the all-channel DMAE with its heal memory and airspeed-absorb rule;
- :class:`~.airspeed.AirspeedHypothesis`, the airspeed-only DMAE of vehicles with vanes;
- :class:`~.stuck.StuckDetector`, :class:`~.drift.DriftCheck`, :class:`~.late_join.LateJoin`.

Multi-rate fusion (README, "The method"):
- every piece of vehicle time is integrated exactly once: an IMU sample at ``t`` propagates the
  filters from the filter time to ``t`` with that sample's input; a measurement ahead of the filter
  time first propagates to its own time with the latest input held;
- each measurement is used once, when it arrives (a held value is never reused);
- attitude updates run as they come; the hypothesis update and reinitialisation happen once per
  **air-data epoch**: an air-data sample opens a decision at its time, and the decision is taken
  when time moves past it, so channels stamped with the same time are fused into one epoch. With
  ``vane_epochs`` every airspeed and every AoA/sideslip sample opens one; otherwise the vanes fold
  into the next airspeed epoch, and decide on their own only without airspeed for
  ``epoch_timeout_s``;
- gating: the estimator runs only while airborne (measured airspeed above a floor, and armed where a
  heartbeat says so); it resets on reboot, on an IMU gap, or on a numerical failure — each counted.

The module never imports pymavlink, zenoh or mcap: it sees :mod:`uavfdd.samples` only.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..channels import FAULT_KEYS, SENSORS, STATE_KEYS
from ..payloads import finite, vehicle_name
from ..samples import Airspeed, AngleOfAttack, Attitude, GroundVelocity, Heartbeat, Imu, Reboot, Sideslip
from .airspeed import AirspeedHypothesis
from .alerts import AlertSettings, AlertTracker
from .altimeter import AltimeterCheck
from .counters import Counters
from .drift import DriftCheck
from .epochs import EpochClock
from .findings import Finding, isolate
from .gating import GROUNDED, airborne
from .heal import HealMemory
from .input_gap import InputGaps
from .late_join import LateJoin
from .main import MainModel
from .onset import OnsetAnchor, VaneAnchor
from .periodic import phase_of
from .sag import SagCheck
from .sensors import UNKNOWN, SensorBank
from .settings import EstimatorSettings
from .still import StillTest
from .stuck import StuckDetector
from .vehicle_file import VehicleSettings
from .wind import path_alpha

Bridge = tuple[float, np.ndarray, float, np.ndarray]
"""``(t0, u0, t1, u1)``: the IMU samples (s, input) either side of a gap in which samples were held."""
MEASURED = (Attitude, Airspeed, AngleOfAttack, Sideslip, GroundVelocity)
"""The samples :meth:`VehicleEstimator.feed` fuses (or hands to the wind triangle) between IMU samples."""
AIRSPEED_KEPT = ("airspeed below the floor with its alert raised: estimator idle, the airspeed alert stands "
                 "until the reading is back")
"""The status message of an estimator idled by the very reading it alerts on."""
RETURNABLE = ("drift", "stuck")
"""Airspeed alert kinds a return seen against the wind triangle ends (:meth:`VehicleEstimator._drift_returns`)."""
KEPT_RESTART = 1.5
"""With an airspeed alert kept, the estimator restarts once the reading is above this × ``airspeed_floor``."""
KEPT_MAX_S = 120.0
"""s: the longest an airspeed alert is kept with the estimator idle (then it is cleared, with a note)."""
PATH_VD_S = 2.0
"""s: how old a GNSS vertical velocity may be to set the flight path of :meth:`VehicleEstimator._pin_absent_angles`."""
PATH_TAU_S = 3.0
"""s: the time constant with which angles no vane observes are drawn to the flight path's (:meth:`VehicleEstimator._pin_absent_angles`)."""
BETA_FREE_MAX = math.radians(20.0)
"""rad: the largest sideslip a fixed wing flies; beyond it a β no vane observes has run off (:meth:`VehicleEstimator._pin_absent_angles`)."""

Output = tuple[str, dict[str, Any]]
"""A payload the estimator produced: ``("estimate" | "alert" | "status", payload)``."""

HOUSEKEEPING_WAIT_S = 1.0
"""s of vehicle time that a refit or a status may wait for a call between epochs."""


@dataclass
class Parts:
    """The method's parts of a running estimator, made at each start for the channels seen so far."""

    main: MainModel
    airspeed: AirspeedHypothesis | None
    """The airspeed hypothesis (vehicles with vanes)."""
    drift: DriftCheck | None
    late: LateJoin | None


def _finite_map(keys: tuple[str, ...], values: list[float]) -> dict[str, float | None]:
    """``{key: value}`` with non-finite values as ``None`` (JSON has no NaN); plain floats in."""
    return {k: (v if math.isfinite(v) else None) for k, v in zip(keys, values, strict=True)}


class VehicleEstimator:
    """Everything the monitor does for one vehicle (one MAVLink system id)."""

    def __init__(self, sysid: int = 1, settings: EstimatorSettings | None = None,
                 alert_settings: AlertSettings | None = None, vehicle: str | None = None,
                 vehicle_file: VehicleSettings | None = None):
        """``vehicle_file``: the sensors to start from (``VEHICLE.toml``, the ``[vehicle]`` table)."""
        self.sysid = sysid
        self.vehicle = vehicle or vehicle_name(sysid)
        self.settings = settings or EstimatorSettings()
        self.alerts = AlertTracker(alert_settings or AlertSettings(), self.vehicle, self.settings.method)
        self.counters = Counters()
        self.R0 = self.settings.noise()[1]
        s = self.settings
        self.learn = s.has("sensors")
        self.input_between = s.has("input_between")
        """The input between IMU samples goes into the main model's ``Q`` (part ``input_between``)."""
        self.phase = phase_of(sysid)
        """This vehicle's share of each period of its refits and looks (:mod:`.periodic`)."""
        self.stuck = StuckDetector(s.stuck, self.counters.extra,
                                   StillTest(s.still) if s.has("still_check") else None) if s.has("stuck") else None
        self.vehicle_file = vehicle_file or VehicleSettings()
        self.vehicle_note = ""
        """Why the vehicle file is not used (empty while it is, or there is none)."""
        self.sensors = SensorBank(s.sensors, self.vehicle_file.start(), self.phase) if (self.learn or self.stuck) else None
        """The sensors learned from this vehicle's data, and the model's running prediction."""
        self.onset = OnsetAnchor(s.airspeed_hypothesis.onset_window_s) if self.learn else None
        """The airspeed's residual against the model before an onset the airspeed hypothesis confirms."""
        self.vane_onsets = {1: VaneAnchor(s.vane_onset.window_s),
                            2: VaneAnchor(s.vane_onset.window_s)} if self.learn and s.has("vane_onset") else None
        """Per vane the residual against the model before an onset the main model confirms."""
        self.sag = SagCheck(s.sag, self.phase) if self.learn and s.has("sag_check") else None
        """The airspeed's drops against the model, and the spread of them measured on this flight."""
        self.altimeter = AltimeterCheck(s.altimeter, self.phase) if s.has("altimeter_check") and s.has("wind_check") else None
        """The airspeed against the height climbed: a blocked port (needs the wind triangle)."""
        self.first_value: dict[int, float] = {}
        self.moved: set[int] = set()
        """Air-data channels whose reading has moved from its first value: the others are absent."""
        self._t_noise = -math.inf
        self.parts: Parts | None = None
        """The running estimator's parts (None while it idles)."""
        self.fault_channels: tuple[int, ...] = ()
        self.epochs = EpochClock(self.settings.has("vane_epochs"))
        self.state = "waiting"
        self.message = "waiting for telemetry"
        self.armed: bool | None = None
        self.t_filter = math.nan
        self.t_last = -math.inf  # latest vehicle time seen
        self.t_first = math.nan
        self.t_started = math.nan
        """s: when the estimator last (re)started its models."""
        self._t_stuck_return = -math.inf  # s: when a stuck airspeed's reading last moved again under its alert
        self.t_imu = math.nan
        self.u_last: np.ndarray | None = None
        self.gaps = InputGaps()
        """The IMU's period and input changes, and the stretches of input lost between its samples."""
        self._held: list[Any] = []
        """Measured samples that came while IMU samples were missing, fused when the next one comes."""
        self.latest: dict[int, tuple[float, float]] = {}  # row -> (t, value): init, gating, the parts
        self.seen_channels: set[int] = set()
        self.v_down = (-math.inf, 0.0)
        """``(t, v_d)``: the latest GNSS vertical velocity (m/s, down), for :meth:`_pin_absent_angles`."""
        self.innovation_var = [math.nan, math.nan, math.nan]
        """The main model's last no-fault innovation variance per air-data channel (m²/s², rad²)."""
        self.t_last_status = -math.inf
        self._t_kept = math.nan
        """When the estimator went idle keeping the airspeed alert (NaN: it has not)."""

    # ---- public -------------------------------------------------------------------------------
    def feed(self, sample: Any) -> list[Output]:
        """Process one sample; return the payloads it produced, in order."""
        out: list[Output] = []
        self.counters.samples += 1
        t = float(getattr(sample, "t", math.nan))
        if isinstance(sample, Reboot):
            self._release_held(out)
            self.counters.reboots += 1
            self._stop(out, t, "vehicle rebooted: estimator reset")
            self.t_last = t
            self.t_imu = math.nan
            self.t_first = math.nan
            self.latest.clear()
            self.v_down = (-math.inf, 0.0)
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
        elif not isinstance(sample, MEASURED):
            return out
        elif self.parts is not None and (self._held or self.gaps.overdue(t)):
            if self.gaps.beyond_hold(t, 0.5 * self.settings.max_imu_gap_s):  # the IMU has stopped, not lost
                self._release_held(out)  # a sample: go on without it
                self._measure(sample, out)
            else:  # IMU samples are missing: wait for the next one, to fuse this with the input both sides
                self._held.append(sample)
                self.counters.extra.add("held_for_imu")
        else:  # (samples held when the estimator stopped go in first, as they are)
            self._release_held(out)
            self._measure(sample, out)
        if t > self.t_last:
            self.t_last = t
        self._housekeeping(out)
        return out

    def _measure(self, sample: Any, out: list[Output], bridge: Bridge | None = None) -> None:
        """Fuse one measured sample (attitude, air data, ground velocity) and decide if its epoch is
        complete; ``bridge``: the IMU samples either side of the gap it came in (see :meth:`_on_measurement`)."""
        t = sample.t
        if isinstance(sample, Attitude):
            self._on_measurement(t, (3, 4, 5), (sample.roll, sample.pitch, sample.yaw), out, bridge)
        elif isinstance(sample, Airspeed):
            self._on_measurement(t, (0,), (sample.tas,), out, bridge)
        elif isinstance(sample, AngleOfAttack):
            self._on_measurement(t, (1,), (sample.alpha,), out, bridge)
        elif isinstance(sample, Sideslip):
            self._on_measurement(t, (2,), (sample.beta,), out, bridge)
        else:
            self._on_ground_velocity(sample)
        epochs = self.epochs
        epochs.seen(type(sample).__name__, t)
        if self.parts is not None and epochs.complete():  # every input due at its time is in
            self._decide(out)

    def _release_held(self, out: list[Output], until: float = math.inf, bridge: Bridge | None = None) -> None:
        """Fuse the samples held for the IMU, in order, up to time ``until`` (s): with a ``bridge``, the
        input between the IMU samples either side is interpolated to each."""
        held = self._held
        while held and held[0].t <= until:
            self._measure(held.pop(0), out, bridge)  # off the list first: a sample that raises is not retried

    def _housekeeping(self, out: list[Output]) -> None:
        """The periodic work that decides nothing — a sensor refit (one channel per call, 0.8–1.1 ms
        each), the sag check's refit (0.2 ms), the altimeter check's look (0.6–0.7 ms) and the
        status — in a call between epochs (none open, none decided in it), so that it never delays an
        estimate: an open epoch's last input may be the very next sample (unless it has waited
        :data:`HOUSEKEEPING_WAIT_S` of vehicle time for such a call)."""
        t = self.t_last
        bank = self.sensors
        refit = bank is not None and bank.refits_due
        sag_due = self.sag.due if self.sag is not None else None  # since when the sag check's refit is due
        alt_due = self.altimeter.due if self.altimeter is not None else None  # and the altimeter check's look
        late = t - self.t_last_status - self.settings.status_period_s
        if not refit and sag_due is None and alt_due is None and late < 0:
            return
        decided = self.epochs.pending or any(kind == "estimate" for kind, _ in out)
        if refit:
            assert bank is not None
            due = min((ln.due for ln in bank.learners if ln.due is not None), default=t)
            if (not decided or t - due >= HOUSEKEEPING_WAIT_S) and bank.refit_one() is not None:
                self._use_noise(t)
                decided = True  # one refit per call
        if sag_due is not None and (not decided or t - sag_due >= HOUSEKEEPING_WAIT_S):
            assert self.sag is not None
            self.sag.refit()
        if alt_due is not None and (not decided or t - alt_due >= HOUSEKEEPING_WAIT_S):
            assert self.altimeter is not None
            drift = self.parts.drift if self.parts is not None else None
            if drift is not None:
                self.altimeter.look(drift.triangle.turbulence, drift.triangle.tau_s, drift.home_now)
            else:
                self.altimeter.due = None
        if late >= 0 and (not decided or late >= HOUSEKEEPING_WAIT_S):
            out.append(("status", self.status()))

    def flush(self) -> list[Output]:
        """End of data: take the pending decision and report status."""
        out: list[Output] = []
        self._release_held(out)
        if self.parts is not None and self.epochs.pending:
            self._decide(out)
        out.append(("status", self.status()))
        return out

    def status(self, **extra: Any) -> dict[str, Any]:
        """The ``uavfdd.Status`` payload now (``extra`` merged in)."""
        t = self.t_last if math.isfinite(self.t_last) else 0.0
        self.t_last_status = t
        return {
            "vehicle": self.vehicle,
            "t_boot": float(t),
            "state": self.state,
            "message": self.message,
            "method": self.settings.method,
            "armed": self.armed,
            "channels": [SENSORS[c] for c in self.fault_channels],
            "absent_channels": [SENSORS[c] for c in self.absent()],
            **({"vehicle_file": self.vehicle_note or "used"} if not self.vehicle_file.empty else {}),
            **({"sensors": self.sensors.payload(self.fault_channels)} if self.sensors and self.learn else {}),
            "counters": {**self.counters.as_dict(), **(self.parts.main.dmae.counters if self.parts else {})},
            "active_alerts": self.alerts.active,
            **extra,
        }

    def absent(self) -> list[int]:
        """Air-data channels that send readings but never moved from the first one (e.g. AOA_SSA's
        sideslip 0 on a vehicle without a sideslip vane): not sensors, left out of the fault vector."""
        return [c for c in (1, 2) if c in self.seen_channels and c not in self.moved]

    def mdf(self) -> list[float]:
        """Minimum detectable fault per channel right now (m/s, rad; NaN where unknown):
        the main model's (:func:`~.mdf.onset_mdf`); for the airspeed of a vehicle with vanes the
        smaller of the two models' (the airspeed hypothesis pays only the airspeed prior, with its
        own innovation variance, clip and floor). A step below it is seen only by chance."""
        assert self.parts is not None
        out = self.parts.main.mdf(self.innovation_var)
        if self.parts.airspeed is not None:
            v = self.parts.airspeed.mdf()
            if math.isfinite(v) and not out[0] <= v:  # NaN (not yet updated) never replaces a value
                out[0] = v
        return out

    # ---- gating and (re)starts ----------------------------------------------------------------
    def _airborne(self) -> bool:
        v = self.latest.get(0)
        return airborne(None if v is None else v[1], self.armed, self.settings)

    def _gate(self, out: list[Output], t: float) -> None:
        if self.parts is None:
            if self.armed is False:  # a kept airspeed alert ends with the flight
                out.extend(("alert", a) for a in self.alerts.reset(t, note=" (disarmed)"))
            return
        if not self._airborne():
            if self.alerts.mean_bias(0) < 0.0 and self.armed is not False:
                # the reading that says "landed" is the one alerted as reading low (a blocked pitot
                # bleeding toward zero): idle, but the airspeed alert stands until the reading is back
                self.counters.extra.add("airspeed_alert_kept")
                self._t_kept = t
                self._stop(out, t, AIRSPEED_KEPT, state="grounded", keep=(0,))
            else:
                self._stop(out, t, GROUNDED, state="grounded")

    def _stop(self, out: list[Output], t: float, message: str, state: str = "waiting",
              keep: tuple[int, ...] = ()) -> None:
        """Idle the estimator; every alert is cleared (reported) but those of the channels ``keep``."""
        if self.parts is not None:
            if self.epochs.pending:
                self._decide(out)
            self.counters.resets += 1
        for a in self.alerts.reset(t, keep):
            out.append(("alert", a))
        self.parts = None
        self.epochs.cancel()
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
        if self.alerts.raised(0) and not self.latest[0][1] > KEPT_RESTART * self.settings.airspeed_floor:
            if t - self._t_kept > KEPT_MAX_S:  # never back: a landing without a heartbeat, or a lost pitot
                out.extend(("alert", a) for a in self.alerts.reset(t, note=f" (kept {KEPT_MAX_S:g} s below the floor)"))
            return  # a kept airspeed alert: the reading must be back at flight speed, not flicker at the floor
        if not self._airborne():
            if self.state != "grounded":
                self.state = "grounded"
                self.message = GROUNDED
                out.append(("status", self.status()))
            return
        recent = {c for c, (tc, _) in self.latest.items() if t - tc <= 1.0}
        if 0 not in recent or 3 not in recent:
            return
        absent = self.absent()
        self.fault_channels = tuple(c for c in (0, 1, 2) if c in self.seen_channels and c not in absent)
        for a in self.alerts.reset(t, note=" (the reading is back above the airspeed floor)"):
            out.append(("alert", a))  # an airspeed alert kept while the estimator idled
        p = self.parts = self._build(self.fault_channels)
        x0 = np.array([self.latest[c][1] if c in self.latest and c not in absent else 0.0 for c in range(6)])
        p.main.dmae.reset(x0, t)
        if p.airspeed is not None:
            p.airspeed.reset(x0, t)
        if self.sensors is not None:
            note = self.vehicle_file.mismatch(tuple(SENSORS[c] for c in self.fault_channels))
            if note and not self.vehicle_note:
                self.vehicle_note = note
                self.sensors.start = [None, None, None]
                self.counters.extra.add("vehicle_file_mismatch")
            self.sensors.restart(p.main.dmae.air_x())
            self._t_noise = -math.inf
            self._use_noise(t)
        if self.stuck is not None:
            self.stuck.restart()
        self._t_stuck_return = -math.inf  # a return is judged against the models it began with
        if self.onset is not None:
            self.onset.restart()
        for anchor in (self.vane_onsets or {}).values():
            anchor.restart()
        if self.sag is not None:
            self.sag.restart()
        if self.altimeter is not None:
            self.altimeter.restart()
        self.t_filter = t
        self.t_started = t
        self.epochs.cancel()
        self.state = "active"
        self.message = "estimating (" + ", ".join(SENSORS[c] for c in self.fault_channels) + ")"
        if self.vehicle_note:
            self.message += "; " + self.vehicle_note
        out.append(("status", self.status()))

    def _build(self, chans: tuple[int, ...]) -> Parts:
        """The method's parts for a vehicle with these air-data channels."""
        s = self.settings
        z, floors, tally = self.alerts.settings.z, list(self.alerts.settings.floors()), self.counters.extra
        airspeed = None
        if s.has("airspeed_hypothesis") and 0 in chans and len(chans) > 1:
            airspeed = AirspeedHypothesis(s.airspeed_params(self.epochs.airspeed_rate()), s.airspeed_hypothesis, z,
                                          HealMemory(s.heal, 1) if s.has("heal") else None, tally)
        main = MainModel(s.dmae_params(chans, self.epochs.rate()), z, floors,
                         HealMemory(s.heal) if s.has("heal") else None, calls_airspeed=airspeed is None,
                         absorb_airspeed=airspeed is not None and s.has("main_vanes_only"), tally=tally)
        drift = DriftCheck(s.wind_check, z, floors[0], (1 in chans, 2 in chans)) if s.has("wind_check") else None
        if drift is not None and 0 in chans:  # the wind triangle tells which side of a step is healthy
            (airspeed if airspeed is not None else main).reference = drift.ends_offset
        return Parts(main, airspeed, drift, LateJoin(s.late_join, chans, z, floors) if s.has("late_join") else None)

    # ---- time and measurement updates ---------------------------------------------------------
    def _propagate_to(self, t: float, u: np.ndarray, out: list[Output], u_start: np.ndarray | None = None) -> None:
        p = self.parts
        assert p is not None
        dt = t - self.t_filter
        if dt <= 1e-9:
            return
        if self.epochs.due(t):
            self._decide(out)
            if self.parts is None:
                return
        self._pin_absent_angles(t)
        bank = self.sensors
        if bank is not None:
            bank.before_predict(p.main.dmae.air_x())
        ok = p.main.dmae.predict(u, dt, u_start)
        if ok and bank is not None:
            bank.after_predict(p.main.dmae.air_x())
        if ok and p.airspeed is not None:  # the airspeed hypothesis integrates once per airspeed sample
            ok = p.airspeed.follow(dt, u if u_start is None else u_start, u)
        if not ok:
            self.counters.numerical_failures += 1
            self._stop(out, t, "numerical failure (covariance not positive definite): restarting")
            return
        self.t_filter = t
        lost = self.gaps.variance(t, p.main.dmae.nf_x(0))
        if lost is not None:  # IMU samples lost on the way here: the main model did not see that input
            p.main.dmae.add_process_noise(lost)
            if p.airspeed is not None:  # and neither did the airspeed hypothesis, which follows it
                p.airspeed.dmae.add_process_noise(lost)
            self.counters.extra.add("imu_lost_charges")

    def _pin_absent_angles(self, t: float) -> None:
        """Angles no vane observes, before each time update of the main model. Without an AoA vane α
        is drawn to the flight path's (:func:`~.wind.path_alpha`; GNSS vertical velocity within
        ``PATH_VD_S``, else level flight) and, without a sideslip vane too, β to 0 (coordinated
        flight), each filter from its own value, with the time constant ``PATH_TAU_S``: the model's
        own integration of the IMU keeps the fast changes, the flight path the slow ones (pinned
        outright, a pushover on a real SITL flight, the pitch falling 8° in a second ahead of the
        GNSS climb rate, raised a healthy airspeed at +1.2 m/s). Integrated freely, α wandered
        10–30° on simulated airspeed-only flights, which put the airspeed's prediction and the
        stuck test off. With an AoA vane but none for sideslip, β is left to the model while it
        stays within ``BETA_FREE_MAX`` (a real Citation II's stayed within 7°), and set back to 0
        when it leaves: on simulated flights it passed −90° within seconds and took α with it."""
        chans = self.fault_channels
        if 1 in chans and 2 in chans:
            return
        assert self.parts is not None
        if 3 not in self.latest or 4 not in self.latest:
            return
        dm = self.parts.main.dmae
        V, _, beta = dm.air_x()
        if 1 in chans:
            if abs(beta) > BETA_FREE_MAX:
                dm.draw_angles(None, 0.0, 1.0)
                self.counters.extra.add("beta_pins")
            return
        phi, theta = self.latest[3][1], self.latest[4][1]
        tv, vd = self.v_down
        a_path = path_alpha(phi, theta, vd if 0.0 <= t - tv <= PATH_VD_S else 0.0, V)
        k = min(1.0, (t - self.t_filter) / PATH_TAU_S)
        dm.draw_angles(a_path, None if 2 in chans else 0.0, k)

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
            if t - self.t_imu > self.settings.max_imu_gap_s and self.parts is not None:
                self.counters.imu_gaps += 1
                self.t_imu = t
                self.u_last = u
                self.gaps.imu(t, u)
                self._release_held(out)
                self._stop(out, t, f"IMU gap > {self.settings.max_imu_gap_s:g} s: estimator restarted")
                return
        t_prev, u_prev = self.t_imu, self.u_last
        self.t_imu = t
        self.u_last = u
        if self.parts is None:
            self.gaps.imu(t, u)
            self._release_held(out)
            self._try_start(out, t)
            return
        if self._held:  # samples that came while IMU samples were missing: the input is known both sides now
            bridge = (t_prev, u_prev, t, u) if u_prev is not None and math.isfinite(t_prev) else None
            self._release_held(out, t, bridge)
            if self.parts is None:  # a restart on the way: the rest go in as they are
                self.gaps.imu(t, u)
                self._release_held(out)
                return
        # the input goes linearly between consecutive IMU samples; if a measurement already moved the
        # filter into this interval, start from the input interpolated at the filter time
        u_start = u_prev if math.isfinite(t_prev) else None
        if u_start is not None and self.t_filter > t_prev:
            w = min((self.t_filter - t_prev) / (t - t_prev), 1.0)
            u_start = u_prev + (u - u_prev) * w
        self._propagate_to(t, u, out, u_start)
        self.gaps.imu(t, u)
        if self.parts is not None and self.input_between:  # as the model's IMU noise
            self.parts.main.dmae.set_input_noise(self.gaps.between)

    def _on_measurement(self, t: float, rows: tuple[int, ...], values: tuple[float, ...], out: list[Output],
                        bridge: Bridge | None = None) -> None:
        """Fuse a measurement of ``rows`` at ``t``. The model moves to ``t`` with the latest IMU input held,
        or, given a ``bridge`` ``(t0, u0, t1, u1)`` (the IMU samples either side of a gap the measurement
        came in), with the input interpolated between them."""
        for v in values:
            if not math.isfinite(v):
                self.counters.skipped_nonfinite += 1
                return
        self.counters.measurements += 1
        c = rows[0]  # an air-data channel (< 3), or the first attitude row
        if c < 3 and c not in self.moved:
            first = self.first_value.setdefault(c, values[0])
            if values[0] != first or c == 0:
                self.moved.add(c)
            else:  # an absent channel so far: its reading is kept, never fused
                self.latest[c] = (t, values[0])
                self.seen_channels.add(c)
                self.counters.extra.add("absent_samples")
                return
        for r, v in zip(rows, values, strict=True):
            self.latest[r] = (t, v)
        self.seen_channels.update(rows)
        if c == 0:
            self.epochs.note_airspeed(t)
            self._gate(out, t)
        elif c < 3:
            self.epochs.note_vane(t)
        if self.parts is None:
            self._try_start(out, t)
            return
        if c < 3 and c not in self.fault_channels:
            # a new air-data channel appeared: restart with the larger fault vector
            self._stop(out, t, "new air-data channel: estimator restarted")
            self._try_start(out, t)
            return
        if t < self.t_filter - self.settings.late_tolerance_s:
            self.counters.skipped_late += 1
            return
        if t > self.t_filter and self.u_last is not None:
            if bridge is None:
                self._propagate_to(t, self.u_last, out)
            else:  # the input interpolated between the IMU samples either side of a gap
                t0, u0, t1, u1 = bridge
                w0 = min(max((self.t_filter - t0) / (t1 - t0), 0.0), 1.0)
                w1 = min(max((t - t0) / (t1 - t0), 0.0), 1.0)
                self._propagate_to(t, u0 + (u1 - u0) * w1, out, u0 + (u1 - u0) * w0)
        p = self.parts
        if p is None:
            return
        frozen = copy = False
        if c < 3 and self.sensors is not None:
            frozen, copy, value = self._sense(c, t, values[0])
            if frozen:  # a frozen reading is not fused (a copy of one included)
                self.counters.extra.add("stuck_samples")
                self._unseen(c)
            if c == 0 and self.stuck is not None and self.stuck.released[0]:
                self._stuck_airspeed_released(t)
            if copy:  # a copy of the last reading is no new measurement
                self.counters.extra.add("copies")
                return
            if value != values[0]:
                values = (value,)
        if not frozen:
            latest = self.latest if c != 0 or values[0] == self.latest[0][1] else {**self.latest, 0: (t, values[0])}
            if not p.main.update(rows, values) or (
                    p.airspeed is not None and c == 0 and not p.airspeed.step(t, latest, self._angles())):
                self.counters.numerical_failures += 1
                self._stop(out, t, "numerical failure (innovation covariance): restarting")
                return
            if c < 3:
                self.innovation_var[c] = p.main.dmae.nf_innovation(c)[1]
                p.main.fused(c, t)
        if c == 0 or (c < 3 and (self.epochs.vane_epochs or not self._airspeed_recent(t))):
            # airspeed opens the epoch; AoA/sideslip open their own (vane_epochs) or fold into the
            # next airspeed epoch, unless the airspeed has been silent for epoch_timeout_s
            self.epochs.open(t, self.t_filter)

    def _unseen(self, c: int) -> None:
        """A reading of channel ``c`` not fused (frozen, or a vane's return settling): the models grow
        uncertain in that channel by what the IMU does not see (:attr:`~.stuck.HeldBack.unseen`,
        counted ``unseen_charges``). Without it the model's variance grew by its process noise alone (an
        AoA at 2.2° σ after 50 s) while the true angle wandered with the gusts it does not see, and the
        returning reading of an air-data computer's vane stuck in severe turbulence (−3.5 → −11.5°)
        was 3.5σ off: the fault filter took 2.3° of it as a bias and held the stuck alert 10 s past the
        fault's end."""
        assert self.stuck is not None and self.parts is not None
        v = self.stuck.held_back.unseen[c]
        if v > 0.0:
            var = np.zeros(6)
            var[c] = v
            self.parts.main.dmae.add_process_noise(var)
            if c == 0 and self.parts.airspeed is not None:
                self.parts.airspeed.dmae.add_process_noise(var)
            self.counters.extra.add("unseen_charges")

    def _angles(self) -> tuple[float, float] | None:
        """The main model's no-fault α, β for the airspeed hypothesis (``airspeed_hypothesis.pin_angles``)."""
        p = self.parts
        if p is None or not self.settings.airspeed_hypothesis.pin_angles:
            return None
        dm = p.main.dmae
        return dm.nf_x(1), dm.nf_x(2)

    def _sense(self, c: int, t: float, y: float) -> tuple[bool, bool, float]:
        """A reading of air-data channel ``c`` through the sensor bank and the stuck test:
        ``(frozen, copy, value to fuse)``; the learned noise goes into ``R`` every refit."""
        bank = self.sensors
        assert bank is not None
        sensor = bank.sensor(c) if self.learn else UNKNOWN
        trusted = self._model_trusted(t) and all(self.alerts.idle(o) for o in self.fault_channels if o != c)
        frozen = self.stuck is not None and self.stuck.observe(c, t, y, bank.m[c], sensor, trusted,
                                                               self.alerts.idle(c), bank.is_copy(c, y))
        copy, value = bank.reading(c, t, y, use=not frozen and self.alerts.idle(c))
        if c == 0 and not copy and not frozen:
            r = y - bank.ell[0]  # the reading against the model lagged like the sensor
            if self.onset is not None:
                self.onset.note(t, r)
            if self.sag is not None:
                self.sag.note(t, r, self.alerts.idle(0), y)
        elif c in (1, 2) and not copy and not frozen and self.vane_onsets is not None:
            self.vane_onsets[c].note(t, y - bank.ell[c])
        if not self.learn:
            value = y
        if t - self._t_noise >= self.settings.sensors.every_s:
            self._use_noise(t)
        return frozen, copy, value

    def _model_trusted(self, t: float) -> bool:
        """May the model's running prediction judge a reading at ``t`` (s)? Not until every reading of the
        stuck test's window came after the warm-up (``warmup_s``) of the models' last start: started
        from ``P₀`` (an angle's σ 57°), the unscented prediction's mean moves on its own for the first
        tenths of a second (an AoA by −0.3° within 0.2 s of a restart after a 3 s link loss on a real
        Citation II, 6σ of what the stuck test allows), and a steady vane was raised as stuck."""
        s = self.settings
        return t - self.t_started >= s.warmup_s + s.stuck.window_s

    def _use_noise(self, t: float) -> None:
        """The sensors' learned noise into both models' ``R``."""
        p, bank = self.parts, self.sensors
        self._t_noise = t
        if p is None or bank is None or not self.learn:
            return
        for c in self.fault_channels:
            r = bank.noise_var(c, self.R0[c])
            p.main.dmae.set_measurement_noise(c, r)
            if c == 0 and p.airspeed is not None:
                p.airspeed.dmae.set_measurement_noise(0, r)

    def _airspeed_recent(self, t: float) -> bool:
        a = self.latest.get(0)
        return a is not None and t - a[0] <= self.settings.epoch_timeout_s

    def _on_ground_velocity(self, s: GroundVelocity) -> None:
        """Feed the drift check with GNSS velocity, the latest airspeed reading and attitude, and the
        main model's α, β (which it uses where their vanes are fused)."""
        if math.isfinite(s.vd):
            self.v_down = (s.t, s.vd)
        p = self.parts
        if p is None or p.drift is None:
            return
        air, att = self.latest.get(0), self.latest.get(5)
        if air is None or att is None or s.t - air[0] > 0.3 or s.t - att[0] > 0.3:
            return
        vd = s.vd if math.isfinite(s.vd) else 0.0
        if not (math.isfinite(s.vn) and math.isfinite(s.ve)):
            return
        p.drift.update(s.t, np.array((s.vn, s.ve, vd)), air[1], self.latest[3][1], self.latest[4][1], att[1],
                       p.main.dmae.nf_x(1), p.main.dmae.nf_x(2), not self.alerts.raised(0))
        if self.altimeter is not None:
            self.altimeter.note(s.t, air[1], p.drift.last[0], np.array((s.vn, s.ve, vd)), p.drift.last[1], s.vd,
                                p.drift.triangle.reseeds)

    # ---- decisions ----------------------------------------------------------------------------
    def _decide(self, out: list[Output]) -> None:
        """One decision: every part says what it sees, the alert tracker confirms, an estimate goes out."""
        p = self.parts
        assert p is not None
        t = self.epochs.close(self.t_filter)
        self.counters.epochs += 1
        idle = self.alerts.idle
        m = p.main.decide(t, idle)
        x, f, fs = m.x, list(m.verdict.f), list(m.verdict.f_sigma)
        if p.drift is not None and p.airspeed is None:  # the main model calls the airspeed
            p.drift.follow(m.fault, m.healed, f[0], fs[0])
        prob = [m.p_af, m.p_af, m.p_af]  # per channel: the fault probability of the model that calls it
        frozen: dict[int, Finding] = self.stuck.findings(self.latest, x, self.innovation_var) if self.stuck else {}
        others: dict[int, Finding] = {}
        f_alert = f
        if p.airspeed is not None:
            if self._stuck_airspeed_returns():
                p.airspeed.rearm(*p.main.nf_state())
                self.counters.extra.add("stuck_return_follows")
            a = p.airspeed.verdict(t, p.main.nf_state, idle)
            if a.release is not None and p.drift is not None:
                p.drift.release(a.release)
            if p.drift is not None:
                bias_alert = self.alerts.kind(0) == "bias"
                p.drift.watch(self.alerts.mean_bias(0) if bias_alert else math.nan)
                if bias_alert and a.finding is not None and p.drift.let_go(a.finding.bias, a.finding.sigma):
                    p.airspeed.rearm(*p.main.nf_state())  # the triangle let go of the bias: so does the model
                    self.counters.extra.add("triangle_let_go")
                    a = p.airspeed.verdict(t, p.main.nf_state, idle)
            if self.onset is not None:
                self.onset.follow(p.airspeed.winning)
            if a.finding is not None and self._returns(t, a.finding):
                p.airspeed.rearm(*p.airspeed.dmae.on_measurement({0: (a.finding.bias, a.finding.sigma)}), None)
            elif a.finding is not None and not self._onset_gust(t, a.finding,
                                                                lambda: p.airspeed.rearm(*p.main.nf_state())):
                others.setdefault(0, a.finding)
            # the airspeed is the airspeed hypothesis's to call, and what is published for it is its own
            f_alert = [math.nan, f[1], f[2]]
            x[0], f[0], fs[0], prob[0] = a.x, a.f, a.f_sigma, a.p_fault
        mdf = self.mdf()
        if p.late is not None:
            f_alert = p.late.admit(t, m.fault, f_alert, fs, mdf, idle)
        if self.sag is not None and 0 in self.fault_channels:
            sg = self.sag.finding(t, self.sensors.lag(0) if self.sensors is not None else 0.0, idle(0),
                                  p.drift.agrees if p.drift is not None else None)
            if sg is not None and idle(0) and self._ends_offset(t, sg):
                self.sag.forget_return()  # the drop undoes an offset held elsewhere: a missed fault's end
                self.counters.extra.add("sag_ends")
            elif sg is not None:
                others.setdefault(0, sg)
            elif self.sag.came_back is not None and p.drift is not None:
                p.drift.release(self.sag.came_back ** 2)  # the triangle took in the sag too: let it go
                self.counters.extra.add("sag_releases")
            elif p.drift is not None:
                self._sag_leaves(t, p.drift)
        if self.altimeter is not None and 0 in self.fault_channels:
            al = self.altimeter.finding(t)
            if al is not None:
                others.setdefault(0, al)
        if p.drift is not None:
            d = p.drift.finding()
            if d is not None:
                others.setdefault(0, d)
        findings = isolate(m.fault, f_alert, fs, p.main.z, p.main.floors)
        if p.airspeed is None and 0 in findings and (self._returns(t, findings[0]) or self._stuck_returns_main()):
            del findings[0]  # the main model calls the airspeed: back to no-fault with the return
            p.main.dmae.rearm(*p.main.dmae.on_measurement({0: (f[0], fs[0])}))
        if p.airspeed is None and 0 in self.fault_channels:
            self._main_onset(t, m.fault, findings)
        self._vanes_in_doubt(findings)
        self._vane_onsets(t, m.fault, findings)
        for c, fd in others.items():
            findings.setdefault(c, fd)
        findings.update(frozen)  # a frozen reading's bias says nothing: it is stuck, whatever a model found
        alerts = self.alerts.update(t, findings, prob, self._confirm_extra())
        fw = [pc * fc for pc, fc in zip(prob, f, strict=True)]
        if self.counters.epochs % self.settings.estimate_every == 0:
            out.append(("estimate", self._estimate(t, m.p_nf, m.p_af, m.fault, x, f, fs, fw, m.verdict.qd0, mdf)))
        for a in alerts:
            self.counters.alerts += 1
            out.append(("alert", a))

    def _stuck_airspeed_returns(self) -> bool:
        """Is the airspeed reading moving again under its ``stuck`` alert? Then the airspeed hypothesis
        follows the main model (it goes back to no-fault from the main model's no-fault state at each
        decision, counted ``stuck_return_follows``) until the alert clears. What it holds is no
        evidence about the reading that comes back: its bias is the stuck onset's (the reading's fall
        to the frozen value, which the alert tracker turned into the stuck alert), and its V waited at
        the onset's value while the reading was not fused. Held, the return met a hypothesis whose V
        and bias then moved together to the returning reading, and the onset's bias (−2.9 m/s) was
        held as an alert to the end of a real SITL flight whose pitot had come back healthy after an
        air-data gap. Returned to no-fault once, at the release, from the main model's V (its IMU's
        alone over the frozen spell, 8 m/s from the lagged reading coming back), it took that for a
        new bias as readily. The main model, whose V grew uncertain while the reading was not fused
        (:meth:`_unseen`), moves onto the returning reading as it comes.

        For ``[estimator.stuck] return_s`` after the release at most: a pitot that comes back still
        biased then shows no step to the models (they took the reading as it came back), and is left
        to the wind triangle; an alert that another check holds up past it keeps its models as before."""
        st = self.stuck
        return (st is not None and not st.stuck[0] and self._airspeed_stuck_alert()
                and self.t_filter - self._t_stuck_return <= self.settings.stuck.return_s)

    def _airspeed_stuck_alert(self) -> bool:
        """A ``stuck`` alert is up on the airspeed."""
        return self.alerts.raised(0) and self.alerts.kind(0) == "stuck"

    def _stuck_airspeed_released(self, t: float) -> None:
        """The airspeed reading moves again at ``t`` after it was frozen, under its ``stuck`` alert: the
        return begins (:meth:`_stuck_airspeed_returns`), and the wind triangle, which took in the frozen
        reading, lets go of the offset the alert stands for (its bias variance widened by the alert's
        mean offset squared, counted ``stuck_releases``), as it does when a model lets go of a bias it
        held. Without it the triangle's offset (−20 m/s at a real SITL pitot's return) kept a
        ``drift`` finding up for a second after the reading was back."""
        p = self.parts
        if p is None or not self._airspeed_stuck_alert():
            return
        self._t_stuck_return = t
        mb = self.alerts.mean_bias(0)
        if p.drift is not None and math.isfinite(mb):
            p.drift.release(mb * mb)
            self.counters.extra.add("stuck_releases")

    def _stuck_returns_main(self) -> bool:
        """Where the main model calls the airspeed (no airspeed hypothesis): the reading moves again under
        its ``stuck`` alert, so the bias the model finds is the stuck spell's
        (:meth:`_stuck_airspeed_returns`), and it returns to no-fault with the reading taken as the
        airspeed (counted ``stuck_return_absorbs``); not while a vane alert is up, whose bias is the
        model's too, nor while a vane candidacy runs. Before, its fault filter held the onset's bias
        through the return and the alert stood to the end of the flight."""
        if not self._stuck_airspeed_returns() or not all(self.alerts.idle(c) for c in self.fault_channels if c > 0):
            return False
        self.counters.extra.add("stuck_return_absorbs")
        return True

    def _main_onset(self, t: float, won: bool, findings: dict[int, Finding]) -> None:
        """Where the main model calls the airspeed (a vehicle without vanes), a new airspeed bias it
        finds must stay in the reading, as the airspeed hypothesis's must (:mod:`.onset`): without
        vanes its fault filter cannot tell the airspeed from its bias either, and a gust it took for
        an onset was held as a bias for minutes (+1.8 m/s for 304 s on a simulated fault-free flight
        in severe turbulence). A bias the reading let go of is not raised (``onset_gusts``); let go
        for ``rearm_s``, the model returns to no-fault (``onset_rearms``)."""
        if self.onset is None:
            return
        self.onset.follow(won)
        assert self.parts is not None
        dm = self.parts.main.dmae
        fd = findings.get(0)
        if fd is not None and self._onset_gust(t, fd, lambda: dm.rearm(*dm.nf_state())):
            del findings[0]

    def _onset_gust(self, t: float, fd: Finding, rearm: Callable[[], None]) -> bool:
        """Is the new airspeed bias ``fd`` one the reading has let go of (:meth:`.OnsetAnchor.stands`, counted
        ``onset_gusts``) or one no larger than a gust (:meth:`gust_bar`, ``gust_bars``): a gust, not raised?
        Let go for ``rearm_s``, ``rearm`` returns the model that found it to no-fault (``onset_rearms``)."""
        if fd.kind != "bias" or self.alerts.raised(0) or self.onset is None:  # without one every bias stands
            return False
        let_go = not self.onset.stands(fd.bias)
        if let_go:
            self.counters.extra.add("onset_gusts")
        elif abs(fd.bias) <= self.gust_bar():
            self.counters.extra.add("gust_bars")
        else:
            return False
        if self.onset.let_go_for(t) >= self.settings.airspeed_hypothesis.rearm_s:
            rearm()
            self.counters.extra.add("onset_rearms")
            if let_go:  # a barred bias still in the reading keeps its anchor: judged from before its onset
                self.onset.follow(False)
        return True

    def _vane_onsets(self, t: float, won: bool, findings: dict[int, Finding]) -> None:
        """A new vane bias the main model finds must stay in the reading (:mod:`.onset`), as a new airspeed
        bias must: its fault filter cannot tell the angle from its bias either (the kinematics see the
        angle only through ``α̇ ≈ q + a_z / V``), and once it has won, the no-fault filter, reinitialised
        from it at each decision, keeps what it took. On a real SITL airframe whose accelerations jump
        by tens of m/s² per sample, one reading of 7σ as the air turned rough, with a tenth of the IMU
        frames lost, won the AoA's fault filter +4.4°, and the alert stood 36 s, while the reading
        against the model's open-loop prediction went back within 0.05 s. A bias the reading has let
        go of is not raised (``vane_onset_gusts``); let go for ``rearm_s`` with no vane alert up, the
        main model returns to no-fault (``vane_onset_rearms``). ``won``: the main model's fault
        hypothesis holds at this decision."""
        if self.vane_onsets is None:
            return
        p = self.parts
        assert p is not None
        raised = self.alerts.raised
        back: dict[int, tuple[float, float]] = {}  # let go for rearm_s: the reading is right
        for c, anchor in self.vane_onsets.items():
            fd = findings.get(c)
            new_bias = fd is not None and fd.kind == "bias" and not raised(c)
            # anchored at the first decision of the win that finds this vane's bias (a win another
            # channel holds can be minutes old), forgotten when the win ends
            anchor.follow(won and (new_bias or not math.isnan(anchor.r0)))
            if not new_bias or anchor.stands(fd.bias):
                continue
            del findings[c]
            self.counters.extra.add("vane_onset_gusts")
            if anchor.let_go_for(t) >= self.settings.vane_onset.rearm_s:
                back[c] = (fd.bias, fd.sigma)
        standing = any(c in findings or raised(c) for c in (1, 2))  # another vane's fault goes on
        if back and not standing and not (p.airspeed is None and raised(0)):
            dm = p.main.dmae  # onto the readings the model took for biased, the others as they are
            dm.rearm(*dm.on_measurement(back))
            for c in back:
                self.vane_onsets[c].follow(False)
            self.counters.extra.add("vane_onset_rearms")

    def _vanes_in_doubt(self, findings: dict[int, Finding]) -> None:
        """While the GNSS wind triangle doubts the airspeed (it holds an offset from home while the
        aircraft circles, :meth:`~.drift.DriftCheck.doubts`) and no airspeed ``bias`` alert is up, the
        main model's new bias on a vane is not raised (counted ``vane_doubts``, in decisions): a pitot
        that is off, and not called so by the models, moves the kinematic model's angles of attack and
        sideslip too, and the main model then takes the pitot's fault for a vane's (on a real SITL
        loiter a partly blocked pitot raised a healthy AoA at +3.1°, an early ramp a healthy sideslip
        at −0.8°, and a drift alert on the airspeed did not stop it). Once the airspeed hypothesis
        calls a bias, the main model has let its bias go (it serves the vanes) and a vane fault is
        raised as before; during a drift, blockage or stuck airspeed alert in a loiter it waits. A vane
        alert already raised goes on; a stuck vane is its own evidence and is never held back.

        While the airspeed has a ``stuck`` alert up, a vane's new bias waits too, triangle or not: the
        reading is not fused, the model's V is the IMU's alone, and the angles move with it
        (``α̇ ≈ q + a_z / V``); when the reading comes back the model's V jumps by the fault's size,
        and the fault filter took part of the jump for a vane's bias (−6.5° on a healthy AoA, raised
        0.5 s after a real SITL pitot stuck for 20 s came back, in a log that starts in flight). Such
        a bias is no evidence: the main model goes back to no-fault (``vane_doubt_rearms``), else
        it held it and raised it the moment the stuck alert cleared; not while a vane alert is up,
        whose bias is the model's too."""
        p = self.parts
        assert p is not None
        doubt = None
        for c in (1, 2):
            fd = findings.get(c)
            if fd is None or fd.kind != "bias" or self.alerts.raised(c):
                continue
            if doubt is None:
                doubt = self._airspeed_in_doubt()
            if doubt:
                del findings[c]
                self.counters.extra.add("vane_doubts")
        if doubt and self._airspeed_stuck_alert() and not (
                self.alerts.raised(1) or self.alerts.raised(2)):  # a vane alert up keeps its model
            dm = p.main.dmae  # a bias the stuck pitot's return put there: no evidence to keep
            dm.rearm(*dm.nf_state())
            self.counters.extra.add("vane_doubt_rearms")

    def _airspeed_in_doubt(self) -> bool:
        """Is the airspeed the vanes' model runs on in doubt (:meth:`_vanes_in_doubt`)? A ``stuck`` alert
        is up on it, or the wind triangle doubts it while no model calls it a ``bias``."""
        p = self.parts
        assert p is not None
        if not self.alerts.raised(0):
            return p.drift is not None and p.drift.doubts()
        kind = self.alerts.kind(0)
        return kind == "stuck" or (kind != "bias" and p.drift is not None and p.drift.doubts())

    def _sag_leaves(self, t: float, drift: DriftCheck) -> None:
        """A drift or stuck airspeed alert stands on the wind triangle's offset, and the reading moves
        back against it, a sag's bar or more within seconds (:meth:`~.sag.SagCheck.moved`), toward
        home as the triangle says (:meth:`~.drift.DriftCheck.eases`): the fault has ended, the
        triangle's bias goes back home and the alert clears as it lets go (counted
        ``sag_alert_returns``); a bias the models find in that direction next is the return
        (:meth:`~.sag.SagCheck.left`). Without it the triangle's random walk took seconds to let go (a
        drift alert held 6 s past the end of a +3 m/s step on an air-data computer's lagged reading,
        whose return no model took for a step)."""
        if not self.alerts.raised(0) or self.alerts.kind(0) not in RETURNABLE:
            return
        assert self.sag is not None
        mb = self.alerts.mean_bias(0)
        mv = self.sag.moved(-math.copysign(1.0, mb)) if math.isfinite(mb) and mb != 0.0 else None
        if mv is not None and drift.eases(mv, self.sag.scale()):
            self.sag.left(t, mv, drift.returned())
            self.counters.extra.add("sag_alert_returns")

    def _ends_offset(self, t: float, fd: Finding) -> bool:
        """A new sag undoes an offset another part holds: the wind triangle's bias
        (:meth:`~.drift.DriftCheck.ends_offset`) or the near miss of the model that calls the airspeed."""
        p = self.parts
        assert p is not None
        if p.drift is not None and p.drift.ends_offset(fd.bias, fd.sigma):
            return True
        heal = p.airspeed.heal if p.airspeed is not None else p.main.heal
        return heal is not None and heal.undoes(0, fd.bias, fd.sigma, t)

    def _returns(self, t: float, fd: Finding) -> bool:
        """A new airspeed bias is the reading returning from what an alert of the sag, altimeter or
        drift check stands for (each asked in that order; the first that claims it counts it)."""
        return self._sag_returns(t, fd) or self._altimeter_returns(t, fd) or self._drift_returns(fd)

    def _sag_returns(self, t: float, fd: Finding) -> bool:
        """A new airspeed bias is the reading returning from the sag the sag check holds or let go
        of (:meth:`~.sag.SagCheck.ends_offset`): the return is no new fault (counted ``sag_returns``)."""
        if self.sag is None or fd.kind != "bias" or not self.sag.ends_offset(t, fd.bias, fd.sigma):
            return False
        held = self.sag.holding  # (one let go of has released the triangle already, and so has one left)
        self.sag.forget_return()
        if held and self.parts is not None and self.parts.drift is not None:
            self.parts.drift.release(fd.bias ** 2)  # the triangle took in the sag too: let it go
        self.counters.extra.add("sag_returns")
        return True

    def _altimeter_returns(self, t: float, fd: Finding) -> bool:
        """A new airspeed bias is the reading returning from the blocked port the altimeter check found and
        the airspeed's ``blockage`` alert stands for (:meth:`~.altimeter.AltimeterCheck.ends_offset`): no new
        fault (counted ``altimeter_returns``). The return from another part's alert is that part's (a
        drift alert's return puts the triangle's bias back home)."""
        if (self.altimeter is None or fd.kind != "bias" or self.alerts.kind(0) != "blockage"
                or not self.altimeter.ends_offset(t, fd.bias, fd.sigma)):
            return False
        self.altimeter.forget_return()
        if self.parts is not None and self.parts.drift is not None:
            self.parts.drift.returned()  # the triangle's bias took in the blockage: back home
        self.counters.extra.add("altimeter_returns")
        return True

    def _drift_returns(self, fd: Finding) -> bool:
        """A new airspeed bias undoes the airspeed alert raised (a drift or a stuck one, of the other
        sign; the sag check has its own return, a bias alert its model's, see below), as the wind
        triangle's offset from home says (:meth:`~.drift.DriftCheck.ends_offset`, or, the alert being
        raised already, the looser :meth:`~.drift.DriftCheck.eases`: through a lagged sensor the model
        finds the first part of the return only): the reading returns,
        the triangle's bias goes back home (:meth:`~.drift.DriftCheck.returned`) and the alert clears
        as it lets go (counted ``alert_returns``). Before, the model that calls the airspeed, which had
        not fused the reading while the alert stood, held the return as a new bias of the other sign
        and kept the alert up long past the fault's end (a drift alert, or a blockage that had become
        stuck).

        A ``bias`` alert's return is its model's, while the model holds the bias: the bias then goes
        away, and no bias of the other sign is found. One of the other sign means the model let go of
        it while the alert stood on the triangle (a +3 m/s step on a real SITL loiter: the airspeed
        hypothesis's bias leaked into its V over 18 s, it went back to no-fault on the biased reading,
        and its return was held as a −2.75 m/s bias to the end of the flight); then the strict test,
        :meth:`~.drift.DriftCheck.ends_offset`, is the return."""
        p = self.parts
        assert p is not None
        kind = self.alerts.kind(0)
        if p.drift is None or fd.kind != "bias" or not self.alerts.mean_bias(0) * fd.bias < 0.0:
            return False
        if kind in RETURNABLE:
            ends = p.drift.ends_offset(fd.bias, fd.sigma) or p.drift.eases(fd.bias, fd.sigma)
        else:
            ends = kind == "bias" and p.drift.ends_offset(fd.bias, fd.sigma)
        if not ends:
            return False
        p.drift.returned()
        self.counters.extra.add("alert_returns")
        return True

    def gust_bar(self) -> float:
        """m/s: a new airspeed bias no larger than this is a gust: ``gust_z`` × the sag check's 1 s change
        scale, measured on this vehicle (provisionally, their robust σ, while the history spans less than
        ``min_history_s``; infinite while it spans less than ``early_history_s``, as of the sag check's
        last refit: a monitor that has not yet seen the air move the reading bars every new airspeed bias,
        where a JSBSim Cessna 172 in severe turbulence had a −3.6 m/s gust raised and held 74 s, 36 s
        into the flight, against a bar of 10.5 m/s once measured; NaN, no bar, without a sag check, with
        ``gust_z`` = 0, or where the scale cannot be measured, readings slower than 1.5 windows). The models that call the airspeed
        cannot tell their airspeed from its bias, so a gust the IMU does not see, held for seconds, is a
        bias to them: on the linear airframe's fault-free airspeed-only flight in moderate turbulence,
        biases of 1.9–2.1 of that scale were raised and held for minutes."""
        gz = self.settings.airspeed_hypothesis.gust_z
        if self.sag is None or gz == 0.0:
            return math.nan
        sc = self.sag.change_scale()
        if math.isfinite(sc):
            return gz * sc
        return math.inf if self.sag.early else math.nan  # not yet seen, or never measurable (slow readings)

    def _confirm_extra(self) -> tuple[float, float, float]:
        """Per channel the lag used: a candidacy must outlast it (a spike the sensor spread over its
        lag is no step)."""
        bank = self.sensors
        if bank is None or not self.learn:
            return (0.0, 0.0, 0.0)
        return bank.lag(0), bank.lag(1), bank.lag(2)

    def _estimate(self, t: float, p_nf: float, p_af: float, fault: bool, x: list[float], f: list[float],
                  fs: list[float], fw: list[float], qd0: list[float], mdf: list[float]) -> dict[str, Any]:
        """The ``uavfdd.Estimate`` payload of a decision."""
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
            "qd0": qd0,
            "method": self.settings.method,
            "mdf": _finite_map(FAULT_KEYS, mdf),
            "stuck": [SENSORS[c] for c in self.stuck.names] if self.stuck else [],
        }
        if self.parts is not None and self.parts.drift is not None:
            est["wind"] = self.parts.drift.payload()
        if self.sag is not None:
            est["sag"] = self.sag.payload()
        if self.sensors is not None and self.learn:
            est["sensors"] = {SENSORS[c]: {"noise": finite(v.noise), "lag_s": finite(v.lag_s),
                                           "settled": finite(v.settled)}
                              for c in self.fault_channels for v in (self.sensors.sensor(c),)}
        return est
