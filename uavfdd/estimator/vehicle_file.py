"""A vehicle's air-data sensors as ``uavfdd calibrate`` wrote them: the ``[vehicle]`` table.

``VEHICLE.toml`` (or the ``[vehicle]`` table of ``--config``) starts the monitor from these values
instead of the profile's (:class:`~uavfdd.estimator.sensors.SensorBank`); it keeps learning from
there. Values are in display units (m/s, deg, s, Hz), each channel's table says its unit::

    [vehicle]
    channels = ["airspeed", "aoa"]   # the air-data sensors the vehicle has
    absent = ["sideslip"]            # sent but never moving (e.g. AOA_SSA's sideslip 0)
    [vehicle.airspeed]
    unit = "m/s"
    noise = 0.05                     # white noise σ against the model
    own_noise = 0.04                 # the white noise its own second differences allow
    walk = 0.3                       # σ per reading of the turbulence the IMU does not see
    resolution = 0.01
    update_hz = 10.0
    lag_s = 0.3
    lag_info = 0.9
    readings = 12000                 # new readings it was learned from
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from ..channels import CHANNELS, SENSORS
from .sensors import Learned


@dataclass(frozen=True)
class SensorSpec:
    """``[vehicle.<sensor>]``: one air-data sensor (display units: m/s or deg, s, Hz)."""

    unit: str = ""
    """``m/s`` (airspeed) or ``deg`` (aoa, sideslip): must match the channel."""
    noise: float = 0.0
    walk: float = 0.0
    resolution: float = 0.0
    rate_hz: float = 0.0
    update_hz: float = 0.0
    lag_s: float = 0.0
    lag_info: float = 0.0
    offset_s: float = 0.0
    """The pure delay that best aligns the reading with the model (reported, not used)."""
    readings: int = 0
    """New readings it was learned from (0: nothing known of this sensor)."""
    own_noise: float = 0.0
    """The white noise σ the reading's own second differences allow (``Learned.own_noise``; 0: not known)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name != "unit" and not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{f.name} must be a finite number >= 0, got {v!r}")
        if self.lag_info > 1:
            raise ValueError(f"lag_info must be in [0, 1], got {self.lag_info}")


def _names(value: tuple[str, ...], what: str) -> None:
    bad = [s for s in value if s not in SENSORS]
    if bad:
        raise ValueError(f"[vehicle].{what}: unknown sensor(s) {bad}; known: {list(SENSORS)}")


@dataclass(frozen=True)
class VehicleSettings:
    """``[vehicle]``: the sensors the vehicle has and what is known of each (empty: learn from scratch)."""

    channels: tuple[str, ...] = ()
    absent: tuple[str, ...] = ()
    source: tuple[str, ...] = ()
    """The logs it was learned from (for people)."""
    airspeed: SensorSpec = field(default_factory=SensorSpec)
    aoa: SensorSpec = field(default_factory=SensorSpec)
    sideslip: SensorSpec = field(default_factory=SensorSpec)

    def __post_init__(self) -> None:
        _names(self.channels, "channels")
        _names(self.absent, "absent")
        if self.channels and "airspeed" not in self.channels:
            raise ValueError("[vehicle].channels must hold airspeed (the monitor runs on it)")
        both = set(self.channels) & set(self.absent)
        if both:
            raise ValueError(f"[vehicle].channels and [vehicle].absent both list {sorted(both)}")
        for ch in CHANNELS:
            spec: SensorSpec = getattr(self, ch.sensor)
            if spec.unit and spec.unit != ch.unit:
                raise ValueError(f"[vehicle.{ch.sensor}].unit must be {ch.unit!r}, got {spec.unit!r}")
            if ch.sensor in self.channels and spec.readings <= 0:
                raise ValueError(f"[vehicle.{ch.sensor}].readings: [vehicle].channels lists {ch.sensor} "
                                 f"but its table holds nothing learned")

    @property
    def empty(self) -> bool:
        return not self.channels

    def start(self) -> tuple[Learned | None, Learned | None, Learned | None]:
        """Per channel the values to start from, SI (None where nothing is known)."""
        out: list[Learned | None] = []
        for ch in CHANNELS:
            s: SensorSpec = getattr(self, ch.sensor)
            if ch.sensor not in self.channels or s.readings <= 0:
                out.append(None)
                continue
            k = 1.0 / ch.scale
            out.append(Learned(s.readings, s.rate_hz or math.nan, s.update_hz or math.nan, s.noise * k,
                               s.walk * k, s.resolution * k if s.resolution > 0 else math.nan, s.lag_s,
                               s.lag_info, 1.0, s.own_noise * k if s.own_noise > 0 else math.nan))
        return out[0], out[1], out[2]

    def mismatch(self, present: tuple[str, ...]) -> str | None:
        """Why this file does not fit a vehicle whose telemetry has the air-data sensors ``present``
        (None if it fits, or holds nothing)."""
        if self.empty or set(present) == set(self.channels):
            return None
        return (f"[vehicle].channels lists {list(self.channels)} but the telemetry has {list(present)}: "
                f"the vehicle file is for another set of sensors and is not used")


def to_toml(settings: VehicleSettings) -> str:
    """``VEHICLE.toml`` text of ``settings`` (read back by :func:`uavfdd.config.load`)."""

    def val(v: object) -> str:
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, tuple):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, float):
            return repr(round(v, 6))
        return str(v)

    lines = ["# uavfdd calibrate: the vehicle's air-data sensors learned from its own flights", "[vehicle]"]
    lines += [f"{n} = {val(getattr(settings, n))}" for n in ("channels", "absent", "source")]
    for ch in CHANNELS:
        spec: SensorSpec = getattr(settings, ch.sensor)
        if spec.readings <= 0:
            continue
        lines += ["", f"[vehicle.{ch.sensor}]"] + [f"{f.name} = {val(getattr(spec, f.name))}" for f in fields(spec)]
    return "\n".join(lines) + "\n"
