"""Per-sensor alerts (the ``uavfdd.Alert`` payload, README "Live monitor") from the detectors' findings.

The raw detector ``p_af > p_nf`` says *that* something is wrong; isolation says *which* sensor
(:func:`~uavfdd.estimator.findings.isolate`): sensor ``i`` is a candidate while the fault
hypothesis wins **and** its fault estimate is both statistically and practically significant,
``|f̂_i| ≥ max(z·σ_i, floor_i)``; the other detectors add findings of their own. A channel with a
finding must keep one for ``confirm_s`` of vehicle time before one ``raised`` event, and have none
for ``clear_s`` before one ``cleared`` event, so a sensor never flickers.

Defaults and why:
- ``z = 3``: a fault-free channel's estimate exceeds 3σ in 0.27 % of epochs; with confirmation that
  alone never raises.
- floors 1.0 m/s (airspeed), 0.5° (AoA, sideslip): below these a bias is not operationally relevant,
  and they stop a well-converged fault filter (tiny σ) from isolating noise.
- ``confirm_s = 0.2``: 20 epochs at 100 Hz, 2 at 10 Hz — short against the faults the paper studies,
  long against single-epoch turbulence spikes.
- ``clear_s = 1.0``: a fault that flickers off for less than a second is the same fault.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..channels import DEG_TO_RAD, SENSORS, format_value
from .findings import Finding


@dataclass(frozen=True)
class AlertSettings:
    """``[alerts]``: isolation and the confirmation of alerts."""

    z: float = 3.0
    """A fault estimate must reach ``z`` of its σ to make its channel a candidate."""
    floor_airspeed: float = 1.0
    """m/s: ... and this, on the airspeed."""
    floor_aoa_deg: float = 0.5
    """deg: ... and this, on the angle of attack."""
    floor_sideslip_deg: float = 0.5
    """deg: ... and this, on the sideslip."""
    confirm_s: float = 0.2
    """s of vehicle time a candidate must hold before one ``raised`` event."""
    clear_s: float = 1.0
    """s without candidacy before one ``cleared`` event."""

    def __post_init__(self) -> None:
        for name in ("z", "floor_airspeed", "floor_aoa_deg", "floor_sideslip_deg", "confirm_s", "clear_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"[alerts].{name} must be a finite number >= 0, got {v!r}")
        if self.z == 0:
            raise ValueError("[alerts].z must be > 0 (0 would isolate every channel on any fault)")

    def floors(self) -> tuple[float, float, float]:
        """The isolation floors per channel in SI (m/s, rad, rad)."""
        return (self.floor_airspeed, self.floor_aoa_deg * DEG_TO_RAD, self.floor_sideslip_deg * DEG_TO_RAD)


def describe(sensor: str, state: str, bias: float, sigma: float) -> str:
    """Human text, e.g. ``airspeed fault: reads +4.80 ± 0.30 m/s high``."""
    size = f"{format_value(sensor, bias, unit=False)} ± {format_value(sensor, sigma, signed=False)}"
    if state == "raised":
        return f"{sensor} fault: reads {size} {'high' if bias >= 0 else 'low'}"
    return f"{sensor} fault cleared (mean bias {size})"


def _message(sensor: str, state: str, kind: str, bias: float, sigma: float,
             evidence: Mapping[str, float] | None = None) -> str:
    if kind == "stuck":
        if state == "raised":
            ev = evidence or {}
            why = ""
            if "predicted_change" in ev:
                why = (f" (over {ev['window_s']:.1f} s the model predicted {format_value(sensor, ev['predicted_change'])}"
                       f" and the reading changed {format_value(sensor, ev['observed_change'])}; it moved"
                       f" {format_value(sensor, ev['observed_rms'], signed=False, digits=3)} RMS per reading against"
                       f" {format_value(sensor, ev['expected_rms'], signed=False, digits=3)} expected)")
            elif "model_rms" in ev:  # the still test (uavfdd/estimator/still.py)
                why = (f" (over {ev['window_s']:.1f} s the model moved"
                       f" {format_value(sensor, ev['model_rms'], signed=False, digits=3)} RMS per {ev['span_s']:g} s"
                       f" and the reading {format_value(sensor, ev['reading_rms'], signed=False, digits=3)} beyond its"
                       f" noise of {format_value(sensor, ev['noise'], signed=False, digits=3)})")
                return f"{sensor} stuck: reading held with its noise on, {format_value(sensor, bias)} off the estimate{why}"
            return f"{sensor} stuck: reading frozen, {format_value(sensor, bias)} off the estimate{why}"
        return f"{sensor} stuck cleared: reading moving again (mean offset {format_value(sensor, bias)})"
    if kind == "drift":
        if state == "raised":
            return f"{sensor} drift against the GNSS wind triangle: reads {format_value(sensor, bias)} ± {sigma:.2f}"
        return f"{sensor} drift cleared (mean {format_value(sensor, bias)})"
    if kind == "blockage":
        ev = evidence or {}
        if state == "raised" and "port" in ev:  # the altimeter check (uavfdd/estimator/altimeter.py)
            port = "static port" if ev["port"] == "static" else "pitot line (ram port and drain)"
            return (f"{sensor} blockage: the reading follows the height like an altimeter, a blocked {port};"
                    f" reads {format_value(sensor, bias)} after {ev['climbed_m']:+.1f} m climbed in"
                    f" {ev['since_s']:.0f} s")
        if state == "raised":
            over = f" over {ev['over_s']:.1f} s" if "over_s" in ev else ""
            return (f"{sensor} blockage: the reading fell {format_value(sensor, bias)}{over} while the motion"
                    f" says it held (a blocked pitot)")
        return f"{sensor} blockage cleared: reading back (mean offset {format_value(sensor, bias)})"
    return describe(sensor, state, bias, sigma)


@dataclass
class _Track:
    active: bool = False
    since: float = math.nan  # first time of the current candidate / non-candidate run
    sum_f: float = 0.0
    sum_s2: float = 0.0
    n: int = 0
    kind: str = "bias"


@dataclass
class AlertTracker:
    """Confirmation/clearing state machine per sensor; ``update`` returns new events (dicts)."""

    settings: AlertSettings = field(default_factory=AlertSettings)
    vehicle: str = "sys1"
    method: str = "dmae-uav"

    def __post_init__(self) -> None:
        self._tracks = [_Track() for _ in SENSORS]

    @property
    def active(self) -> list[str]:
        return [s for s, tr in zip(SENSORS, self._tracks, strict=True) if tr.active]

    def idle(self, i: int) -> bool:
        """Sensor ``i`` has neither an active alert nor a candidacy running."""
        tr = self._tracks[i]
        return not tr.active and math.isnan(tr.since)

    def raised(self, i: int) -> bool:
        """Sensor ``i`` has an active alert."""
        return self._tracks[i].active

    def kind(self, i: int) -> str | None:
        """The kind of sensor ``i``'s active alert (None without one)."""
        tr = self._tracks[i]
        return tr.kind if tr.active else None

    def mean_bias(self, i: int) -> float:
        """The mean bias of sensor ``i``'s active alert (NaN without one)."""
        tr = self._tracks[i]
        return tr.sum_f / tr.n if tr.active and tr.n else math.nan

    def reset(self, t: float, keep: Sequence[int] = (), note: str = " (estimator reset)") -> list[dict]:
        """Estimator restarted: clear every active alert (reported, not silently dropped) but those of
        the sensors ``keep``, which stay raised (a candidacy is dropped)."""
        out = []
        for i, tr in enumerate(self._tracks):
            if tr.active and i in keep:
                tr.since = math.nan
                continue
            if tr.active:
                out.append(self._event(i, "cleared", t, tr, p_fault=math.nan, note=note))
            self._tracks[i] = _Track()
        return out

    def update(self, t: float, findings: Mapping[int, Finding], p_fault: Sequence[float],
               confirm_extra: Sequence[float] = (0.0, 0.0, 0.0)) -> list[dict]:
        """One decision: the findings, at most one per channel (a channel without one is no
        candidate), and per channel the fault probability of the model that calls it (what an
        event reports). ``confirm_extra``: s a channel's candidacy must hold beyond ``confirm_s``
        (a lagged sensor spreads every change over its lag). Returns the events this decision
        raised or cleared."""
        out: list[dict] = []
        for i, tr in enumerate(self._tracks):
            fd = findings.get(i)
            if not tr.active:
                if fd is not None:
                    sigma = fd.sigma if math.isfinite(fd.sigma) else 0.0
                    if math.isnan(tr.since):
                        tr.since = t
                    tr.sum_f += fd.bias
                    tr.sum_s2 += sigma**2
                    tr.n += 1
                    if t - tr.since >= self.settings.confirm_s + confirm_extra[i] - 1e-9:
                        tr.active = True
                        tr.since = math.nan
                        tr.kind = fd.kind
                        out.append(self._event(i, "raised", t, tr, p_fault[i], bias=fd.bias, sigma=sigma,
                                               evidence=fd.evidence))
                else:
                    self._tracks[i] = _Track()
            else:
                if fd is not None and fd.kind == "stuck" and tr.kind != "stuck":
                    # a bias alert whose reading then froze: the alert is raised again as what it is
                    tr.kind = "stuck"
                    out.append(self._event(i, "raised", t, tr, p_fault[i], bias=fd.bias,
                                           sigma=fd.sigma if math.isfinite(fd.sigma) else 0.0,
                                           note=" (the bias alert became a stuck one)", evidence=fd.evidence))
                if fd is not None:
                    sigma = fd.sigma if math.isfinite(fd.sigma) else 0.0
                    tr.since = math.nan
                    tr.sum_f += fd.bias
                    tr.sum_s2 += sigma**2
                    tr.n += 1
                else:
                    if math.isnan(tr.since):
                        tr.since = t
                    if t - tr.since >= self.settings.clear_s - 1e-9:
                        out.append(self._event(i, "cleared", t, tr, p_fault[i]))
                        self._tracks[i] = _Track()
        return out

    def _event(self, i: int, state: str, t: float, tr: _Track, p_fault: float, bias: float | None = None,
               sigma: float | None = None, note: str = "", evidence: Mapping[str, Any] | None = None) -> dict:
        sensor = SENSORS[i]
        kind = tr.kind
        if bias is None:
            bias = tr.sum_f / tr.n if tr.n else math.nan
            sigma = math.sqrt(tr.sum_s2 / tr.n) if tr.n else math.nan
        bias = bias if math.isfinite(bias) else 0.0
        sigma = sigma if (sigma is not None and math.isfinite(sigma)) else 0.0
        event = {
            "vehicle": self.vehicle,
            "t_boot": float(t),
            "sensor": sensor,
            "state": state,
            "bias": float(bias),
            "bias_sigma": float(sigma),
            "p_fault": float(p_fault) if math.isfinite(p_fault) else 0.0,
            "method": self.method,
            "message": _message(sensor, state, kind, bias, sigma, evidence) + note,
            "kind": kind,
        }
        if evidence:
            event["evidence"] = dict(evidence)
        return event
