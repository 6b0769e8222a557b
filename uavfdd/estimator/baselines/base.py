"""The coordinator every autopilot baseline shares: gating, the autopilot's fixed-rate schedule,
alerts and payloads around one :class:`Check`.

A baseline is not a DMAE: it has no filters to propagate with the IMU, only an autopilot's airspeed
check, which runs on the autopilot's own schedule (a 10 Hz task in both PX4 and ArduPilot) with the
latest inputs it has. :class:`BaselineEstimator` keeps those inputs (:class:`Inputs`), runs the
check at every tick of that schedule on the vehicle clock (a tick at ``t`` sees the samples stamped
before ``t``), and turns its :class:`Verdict` into the same payloads the DMAE coordinator
publishes: an ``uavfdd.Estimate`` per verdict (what the check has; ``null`` where it has nothing),
and an ``uavfdd.Alert`` raised when the autopilot declares the airspeed sensor bad and cleared
when it takes it back — at once, since the autopilot's own rule already has its persistence.
Gating is the shared airborne rule (:mod:`uavfdd.estimator.gating`); a reboot or landing resets
the check.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Protocol

from ...channels import FAULT_KEYS, SENSORS, STATE_KEYS
from ...payloads import finite, vehicle_name
from ...samples import Airspeed, Attitude, GroundVelocity, Heartbeat, Imu, Reboot
from ..alerts import AlertSettings, AlertTracker
from ..counters import Counters
from ..findings import Finding
from ..gating import GROUNDED, airborne
from ..settings import EstimatorSettings

Output = tuple[str, dict[str, Any]]

MAX_TICK_GAP_S = 1.0
"""s of vehicle time without any sample after which the schedule restarts instead of catching up."""


@dataclass
class Inputs:
    """The latest sample of each kind a check reads (``None`` until one came)."""

    airspeed: Airspeed | None = None
    airspeed_new: bool = False
    """An airspeed sample came since the last tick."""
    velocity: GroundVelocity | None = None
    attitude: Attitude | None = None
    imu: Imu | None = None

    def velocity_at(self, t: float, timeout_s: float) -> tuple[float, float, float] | None:
        """The ground velocity (NED, m/s) if one is at most ``timeout_s`` old at ``t`` (GNSS valid), else None."""
        g = self.velocity
        if g is None or t - g.t > timeout_s:
            return None
        return g.vn, g.ve, (g.vd if math.isfinite(g.vd) else 0.0)


@dataclass(frozen=True)
class Verdict:
    """What a check says at one tick of its schedule."""

    failing: bool
    """A check fails at this tick (the raw decision; the estimate's ``fault``)."""
    invalid: bool
    """The autopilot holds the airspeed sensor bad (an alert is up while this is true)."""
    kind: str
    """What made it bad: ``innovation``, ``stuck``, ``load_factor``, ``missing``, ``health`` (the alert's kind)."""
    predicted: float = math.nan
    """m/s: the airspeed the check expects from ground velocity and wind (NaN: none)."""
    innovation: float = math.nan
    """m/s: the reading minus ``predicted``."""
    sigma: float = math.nan
    """m/s: the innovation's 1σ in the check's filter."""
    p_fault: float = math.nan
    """A fault probability where the check has one (else the decision, 0 or 1)."""
    mdf: float = math.nan
    """m/s: the smallest steady airspeed bias this check can ever call bad right now."""
    detail: dict[str, Any] = field(default_factory=dict)
    """The autopilot's own state for people (the estimate's ``baseline``; plain JSON values)."""


class Check(Protocol):
    """One autopilot's airspeed check: made fresh at every start, ticked on its schedule."""

    rate_hz: float
    """Hz: its schedule."""
    name: str
    """How the status names it."""

    def start(self, t: float) -> None:
        """The vehicle is airborne from ``t`` (s): start from the autopilot's initial state."""

    def tick(self, t: float, inputs: Inputs) -> Verdict | None:
        """One tick at ``t`` (s) with the latest inputs; ``None`` when the check did not run."""


class BaselineEstimator:
    """One vehicle's autopilot-style airspeed monitor (the :class:`~uavfdd.estimator.methods.PerVehicle`
    interface), around ``check``."""

    def __init__(self, sysid: int, settings: EstimatorSettings, alert_settings: AlertSettings | None,
                 check: Check, vehicle: str | None = None) -> None:
        self.sysid = sysid
        self.vehicle = vehicle or vehicle_name(sysid)
        self.settings = settings
        immediate = dataclasses.replace(alert_settings or AlertSettings(), confirm_s=0.0, clear_s=0.0)
        self.alerts = AlertTracker(immediate, self.vehicle, settings.method)
        self.check = check
        self.counters = Counters()
        self.inputs = Inputs()
        self.armed: bool | None = None
        self.active = False
        self.state = "waiting"
        self.message = "waiting for telemetry"
        self.t_last = -math.inf
        self.t_last_status = -math.inf
        self._tick = 0
        """Index of the next tick: it falls at ``_tick / rate_hz`` s."""

    # ---- public -------------------------------------------------------------------------------
    def feed(self, sample: Any) -> list[Output]:
        """Process one sample; return the payloads it produced, in order."""
        out: list[Output] = []
        self.counters.samples += 1
        t = float(getattr(sample, "t", math.nan))
        if isinstance(sample, Reboot):
            self.counters.reboots += 1
            self._stop(out, t, "vehicle rebooted: estimator reset")
            self.inputs = Inputs()
            self.t_last = t
            return out
        if isinstance(sample, Heartbeat):
            if self.armed is not sample.armed:
                self.armed = bool(sample.armed)
                self._gate(out, t)
            return out
        if not isinstance(sample, (Airspeed, GroundVelocity, Attitude, Imu)):
            return out
        if not math.isfinite(t):
            self.counters.skipped_nonfinite += 1
            return out
        self._run_ticks(t, out)
        if self._take(sample):
            self._gate(out, t)
        if t > self.t_last:
            self.t_last = t
        if self.t_last - self.t_last_status >= self.settings.status_period_s:
            out.append(("status", self.status()))
        return out

    def flush(self) -> list[Output]:
        """End of data: report status."""
        return [("status", self.status())]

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
            "channels": [SENSORS[0]] if self.active else [],
            "counters": self.counters.as_dict(),
            "active_alerts": self.alerts.active,
            **extra,
        }

    # ---- inputs and gating --------------------------------------------------------------------
    def _take(self, s: Airspeed | GroundVelocity | Attitude | Imu) -> bool:
        """Keep ``s`` as the latest of its kind; False if it is not finite or older than the one kept."""
        inp = self.inputs
        if isinstance(s, Imu):
            self.counters.imu += 1
            values: tuple[float, ...] = (s.az,)
            name = "imu"
        elif isinstance(s, Airspeed):
            values, name = (s.tas,), "airspeed"
        elif isinstance(s, GroundVelocity):
            values, name = (s.vn, s.ve), "velocity"
        else:
            values, name = (s.roll, s.pitch, s.yaw), "attitude"
        if not all(math.isfinite(v) for v in values):
            self.counters.skipped_nonfinite += 1
            return False
        prev = getattr(inp, name)
        if prev is not None and s.t <= prev.t:
            self.counters.skipped_backwards += 1
            return False
        setattr(inp, name, s)
        if name == "airspeed":
            inp.airspeed_new = True
        if name != "imu":
            self.counters.measurements += 1
        return True

    def _gate(self, out: list[Output], t: float) -> None:
        a = self.inputs.airspeed
        up = airborne(None if a is None else a.tas, self.armed, self.settings)
        if self.active and not up:
            self._stop(out, t, GROUNDED, state="grounded")
        elif not self.active and up:
            self._start(out, t)
        elif not self.active and self.state != "grounded" and a is not None:
            self.state, self.message = "grounded", GROUNDED
            out.append(("status", self.status()))

    def _start(self, out: list[Output], t: float) -> None:
        self.check.start(t)
        self.active = True
        self._tick = math.floor(t * self.check.rate_hz) + 1
        self.state = "active"
        self.message = f"checking the airspeed as {self.check.name} does"
        out.append(("status", self.status()))

    def _stop(self, out: list[Output], t: float, message: str, state: str = "waiting") -> None:
        if self.active:
            self.counters.resets += 1
        for a in self.alerts.reset(t):
            out.append(("alert", a))
        self.active = False
        changed = state != self.state or message != self.message
        self.state, self.message = state, message
        if changed:
            out.append(("status", self.status()))

    # ---- the schedule -------------------------------------------------------------------------
    def _run_ticks(self, t: float, out: list[Output]) -> None:
        """Every tick of the check's schedule before ``t`` (s), with the inputs as they stand."""
        if not self.active:
            return
        rate = self.check.rate_hz
        if t - self._tick / rate > MAX_TICK_GAP_S:  # no sample for a while: restart the schedule, no catch-up
            self.counters.extra.add("schedule_gaps")
            self._tick = math.floor(t * rate) + 1
            return
        while self._tick / rate < t:
            tk = self._tick / rate
            self._tick += 1
            v = self.check.tick(tk, self.inputs)
            self.inputs.airspeed_new = False
            if v is not None:
                self._verdict(tk, v, out)

    def _verdict(self, t: float, v: Verdict, out: list[Output]) -> None:
        self.counters.epochs += 1
        findings = {0: Finding(0, v.kind, v.innovation, v.sigma, v.detail)} if v.invalid else {}
        events = self.alerts.update(t, findings, [v.p_fault, math.nan, math.nan])
        if self.counters.epochs % self.settings.estimate_every == 0:
            out.append(("estimate", self._estimate(t, v)))
        for a in events:
            self.counters.alerts += 1
            out.append(("alert", a))

    def _estimate(self, t: float, v: Verdict) -> dict[str, Any]:
        """The ``uavfdd.Estimate`` of a verdict: the airspeed channel's values, ``null`` for the rest."""
        none_f = dict.fromkeys(FAULT_KEYS)
        return {
            "vehicle": self.vehicle,
            "t_boot": float(t),
            "active": True,
            "p_nf": None,
            "p_af": None,
            "fault": bool(v.failing),
            "x": {**dict.fromkeys(STATE_KEYS), "V": finite(v.predicted)},
            "f": {**none_f, "V": finite(v.innovation)},
            "f_sigma": {**none_f, "V": finite(v.sigma)},
            "f_weighted": none_f,
            "qd0": [None, None, None],
            "method": self.settings.method,
            "mdf": {**none_f, "V": finite(v.mdf)},
            "stuck": [SENSORS[0]] if v.invalid and v.kind == "stuck" else [],
            "baseline": v.detail,
        }
