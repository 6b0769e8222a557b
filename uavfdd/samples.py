"""Typed telemetry samples: the contract between the ingester and the estimator.

Everything here is in SI units (m/s, m/s², rad, rad/s, Pa, K) on the *vehicle* clock:
``t`` is seconds since the vehicle booted (``time_boot_ms`` / ``time_usec``), never host time.
The ingester converts MAVLink at the boundary; the estimator imports only this module.
``sysid`` keeps several vehicles on one link apart.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from operator import attrgetter


@dataclass(frozen=True, slots=True)
class Imu:
    """Specific force (body x fwd, y right, z down; level at rest reads az ≈ −g) and body rates."""

    t: float
    sysid: int
    ax: float
    ay: float
    az: float
    p: float
    q: float
    r: float
    source: str = ""


@dataclass(frozen=True, slots=True)
class Attitude:
    """Euler angles roll φ, pitch θ, yaw ψ (rad), ψ in (−π, π]."""

    t: float
    sysid: int
    roll: float
    pitch: float
    yaw: float
    source: str = ""


@dataclass(frozen=True, slots=True)
class Airspeed:
    """True airspeed (m/s), converted at the boundary from the indicated/equivalent value.

    ``indicated`` is what the source reported (EAS for ArduPilot, IAS/CAS for PX4);
    ``conversion`` says how TAS was obtained: ``"pressure"`` (static pressure and temperature),
    ``"isa"`` (ISA at the reported altitude), ``"none"`` (source already TAS, or no information).
    """

    t: float
    sysid: int
    tas: float
    indicated: float = float("nan")
    conversion: str = "none"
    source: str = ""


@dataclass(frozen=True, slots=True)
class AngleOfAttack:
    t: float
    sysid: int
    alpha: float
    source: str = ""


@dataclass(frozen=True, slots=True)
class Sideslip:
    t: float
    sysid: int
    beta: float
    source: str = ""


@dataclass(frozen=True, slots=True)
class GroundVelocity:
    """GNSS / EKF ground velocity in NED (m/s) and altitude (m AMSL)."""

    t: float
    sysid: int
    vn: float
    ve: float
    vd: float
    alt: float = float("nan")
    source: str = ""


@dataclass(frozen=True, slots=True)
class Position:
    """WGS-84 position: latitude and longitude in degrees (the one non-SI unit here: geodetic
    coordinates are given in degrees everywhere, Foxglove's ``LocationFix`` included), altitude in m AMSL."""

    t: float
    sysid: int
    lat: float
    lon: float
    alt: float = float("nan")
    source: str = ""


@dataclass(frozen=True, slots=True)
class Heartbeat:
    t: float
    sysid: int
    vehicle_type: int
    autopilot: int
    armed: bool
    source: str = "HEARTBEAT"


@dataclass(frozen=True, slots=True)
class Text:
    """STATUSTEXT or other records kept for the log."""

    t: float
    sysid: int
    severity: int
    text: str
    source: str = "STATUSTEXT"


@dataclass(frozen=True, slots=True)
class Reboot:
    """Vehicle boot time went backwards: the estimator must reset."""

    t: float
    sysid: int
    previous_t: float
    source: str = ""


@dataclass(frozen=True, slots=True)
class RawMessage:
    """A decoded MAVLink message kept for the record (MCAP ``/mavlink/<NAME>``).

    ``t`` is the vehicle time assigned to it, ``host_time`` the tlog ``_timestamp`` or arrival time.
    The record is either ``fields`` (a dict) or, as the ingester makes it, ``data``: the JSON bytes
    the MCAP stores (the fields plus ``_sysid``, ``_compid``, ``_host_time``), encoded once where
    the message is decoded, so a fast replay's child process pays for it and the sinks write the
    bytes as they are. :meth:`values` gives the fields either way.
    """

    t: float
    sysid: int
    name: str
    fields: dict = field(default_factory=dict)
    host_time: float = float("nan")
    compid: int = 0
    """MAVLink source component (0 where there is none: DataFlash records)."""
    data: bytes = b""

    def values(self) -> dict:
        """The message's fields (decoded from :attr:`data` when the record was made as bytes)."""
        if self.fields or not self.data:
            return dict(self.fields)
        import json

        d = json.loads(self.data)
        for k in ("_sysid", "_compid", "_host_time"):
            d.pop(k, None)
        return d


Sample = Imu | Attitude | Airspeed | AngleOfAttack | Sideslip | GroundVelocity | Position | Heartbeat | Text | Reboot


def _reducer(cls: type) -> Callable[[object], tuple[type, tuple[object, ...]]]:
    """``cls.__reduce__``: pickle as ``(cls, field values)``, so unpickling calls ``__init__`` once instead
    of setting each slot through the frozen ``__setattr__`` guard (3x faster; the fast replay ships
    samples between processes). The values are read by one ``operator.attrgetter`` of all the slots
    (a C call; a list of ``getattr`` took 40 % longer to pickle a replay's batches, the same bytes)."""
    values = attrgetter(*cls.__slots__)  # type: ignore[attr-defined]  # every class here has two slots or more

    def reduce(self: object) -> tuple[type, tuple[object, ...]]:
        return type(self), values(self)

    return reduce


for _cls in (Imu, Attitude, Airspeed, AngleOfAttack, Sideslip, GroundVelocity, Position, Heartbeat, Text, Reboot,
             RawMessage):
    _cls.__reduce__ = _reducer(_cls)  # type: ignore[method-assign,assignment]
del _cls
