"""Per-sensor alerts on top of the raw DMAE decision (SPEC §7 ``uavfdd.Alert``).

The raw detector ``p_af > p_nf`` says *that* something is wrong; isolation says *which* sensor:
sensor ``i`` is a candidate while the fault hypothesis wins **and** its fault estimate is both
statistically and practically significant, ``|f̂_i| ≥ max(z·σ_i, floor_i)``. A candidate must hold
for ``confirm_s`` of vehicle time before one ``raised`` event, and be absent for ``clear_s`` before
one ``cleared`` event, so a sensor never flickers.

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
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..payloads import SENSORS


@dataclass(frozen=True)
class AlertSettings:
    z: float = 3.0
    floor_airspeed: float = 1.0
    """m/s"""
    floor_aoa_deg: float = 0.5
    floor_sideslip_deg: float = 0.5
    confirm_s: float = 0.2
    clear_s: float = 1.0

    def floors(self) -> np.ndarray:
        return np.array([self.floor_airspeed, math.radians(self.floor_aoa_deg), math.radians(self.floor_sideslip_deg)])


def significant(f: float, sigma: float, z: float, floor: float) -> bool:
    """``|f| ≥ max(z σ, floor)``: statistically and practically significant (NaN ``f`` or ``σ`` never is)."""
    return math.isfinite(f) and abs(f) >= max(z * sigma, floor)  # max(nan, floor) is nan: False


def isolate(fault: bool, f: np.ndarray, f_sigma: np.ndarray, z: float, floors: np.ndarray) -> np.ndarray:
    """Per-sensor candidates: ``fault ∧ |f̂_i| ≥ max(z σ_i, floor_i)`` (NaN channels are never candidates).

    Three scalars per epoch: a plain loop (NumPy's per-call overhead and ``errstate`` cost more than
    the comparison)."""
    out = np.zeros(len(floors), dtype=bool)
    if not fault:
        return out
    for i in range(len(floors)):
        out[i] = significant(float(f[i]), float(f_sigma[i]), z, float(floors[i]))
    return out


def describe(sensor: str, state: str, bias: float, sigma: float) -> str:
    """Human text, e.g. ``airspeed fault: reads +4.8 ± 0.3 m/s high``."""
    if sensor == "airspeed":
        b, s, unit = bias, sigma, "m/s"
    else:
        b, s, unit = math.degrees(bias), math.degrees(sigma), "deg"
    if state == "raised":
        word = "high" if b >= 0 else "low"
        return f"{sensor} fault: reads {b:+.2f} ± {s:.2f} {unit} {word}"
    return f"{sensor} fault cleared (mean bias {b:+.2f} ± {s:.2f} {unit})"


def _message(sensor: str, state: str, kind: str, bias: float, sigma: float) -> str:
    if kind == "stuck":
        if state == "raised":
            return f"{sensor} stuck: reading frozen, {_fmt(sensor, bias)} off the estimate"
        return f"{sensor} stuck cleared: reading moving again (mean offset {_fmt(sensor, bias)})"
    if kind == "drift":
        if state == "raised":
            return f"{sensor} drift against the GNSS wind triangle: reads {_fmt(sensor, bias)} ± {sigma:.2f}"
        return f"{sensor} drift cleared (mean {_fmt(sensor, bias)})"
    return describe(sensor, state, bias, sigma)


def _fmt(sensor: str, v: float) -> str:
    return f"{v:+.2f} m/s" if sensor == "airspeed" else f"{math.degrees(v):+.2f} deg"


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
        self._floors = self.settings.floors()
        self._tracks = [_Track() for _ in SENSORS]
        self._kinds = ["bias", "bias", "bias"]

    @property
    def active(self) -> list[str]:
        return [s for s, tr in zip(SENSORS, self._tracks, strict=True) if tr.active]

    def idle(self, i: int) -> bool:
        """Sensor ``i`` has neither an active alert nor a candidacy running."""
        tr = self._tracks[i]
        return not tr.active and math.isnan(tr.since)

    def reset(self, t: float) -> list[dict]:
        """Estimator restarted: clear every active alert (reported, not silently dropped)."""
        out = []
        for i, tr in enumerate(self._tracks):
            if tr.active:
                out.append(self._event(i, "cleared", t, tr, p_fault=math.nan, note=" (estimator reset)"))
            self._tracks[i] = _Track()
        return out

    def update(self, t: float, fault: bool, f: np.ndarray, f_sigma: np.ndarray, p_af: float | Sequence[float],
               extra: dict[int, tuple[str, float, float]] | None = None) -> list[dict]:
        """One epoch: model candidates (``isolate``) and, where given, other detectors' findings.

        ``p_af`` is the fault probability an event reports: one for every sensor, or one per sensor
        (where another model calls a sensor, its own).

        ``extra`` maps a channel to ``(kind, bias, sigma)`` from a detector beside the DMAE decision:
        ``"stuck"`` (a frozen reading; bias = reading − the estimator's IMU-propagated value) or
        ``"drift"`` (the GNSS wind-triangle check of the airspeed). Such a channel is a candidate
        with that bias; the alert says which detector raised it.
        """
        cand = isolate(fault, f, f_sigma, self.settings.z, self._floors)
        self._kinds = ["bias", "bias", "bias"]
        if extra:
            f = np.array(f, dtype=float)
            f_sigma = np.array(f_sigma, dtype=float)
            for c, (kind, b, sig) in extra.items():
                if not cand[c]:
                    cand[c] = True
                    f[c] = b
                    f_sigma[c] = sig if math.isfinite(sig) else 0.0
                    self._kinds[c] = kind
        p = p_af if isinstance(p_af, (list, tuple)) else (p_af, p_af, p_af)
        out: list[dict] = []
        for i, tr in enumerate(self._tracks):
            c = bool(cand[i])
            if not tr.active:
                if c:
                    if math.isnan(tr.since):
                        tr.since = t
                    tr.sum_f += float(f[i])
                    tr.sum_s2 += float(f_sigma[i]) ** 2
                    tr.n += 1
                    if t - tr.since >= self.settings.confirm_s - 1e-9:
                        tr.active = True
                        tr.since = math.nan
                        out.append(self._event(i, "raised", t, tr, p[i], bias=float(f[i]), sigma=float(f_sigma[i])))
                else:
                    self._tracks[i] = _Track()
            else:
                if c:
                    tr.since = math.nan
                    tr.sum_f += float(f[i])
                    tr.sum_s2 += float(f_sigma[i]) ** 2
                    tr.n += 1
                else:
                    if math.isnan(tr.since):
                        tr.since = t
                    if t - tr.since >= self.settings.clear_s - 1e-9:
                        out.append(self._event(i, "cleared", t, tr, p[i]))
                        self._tracks[i] = _Track()
        return out

    def _event(self, i: int, state: str, t: float, tr: _Track, p_fault: float, bias: float | None = None,
               sigma: float | None = None, note: str = "") -> dict:
        sensor = SENSORS[i]
        if state == "raised":
            tr.kind = self._kinds[i]
        kind = tr.kind
        if bias is None:
            bias = tr.sum_f / tr.n if tr.n else math.nan
            sigma = math.sqrt(tr.sum_s2 / tr.n) if tr.n else math.nan
        bias = bias if math.isfinite(bias) else 0.0
        sigma = sigma if (sigma is not None and math.isfinite(sigma)) else 0.0
        return {
            "vehicle": self.vehicle,
            "t_boot": float(t),
            "sensor": sensor,
            "state": state,
            "bias": float(bias),
            "bias_sigma": float(sigma),
            "p_fault": float(p_fault) if math.isfinite(p_fault) else 0.0,
            "method": self.method,
            "message": _message(sensor, state, kind, bias, sigma) + note,
            "kind": kind,
        }
