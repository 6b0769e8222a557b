"""Simulated MAVLink vehicle: flies a truth flight and emits ArduPilot-like telemetry.

Sensors are modelled as channels sampled on a common grid (the least common multiple of the message
rates); each message type takes the samples at its own rate, so noise is independent from one message
sample to the next, and messages coming from the same sensor (VFR_HUD, SCALED_PRESSURE and AIRSPEED
all carry the airspeed sensor; AOA_SSA carries both vanes) carry the same reading:

* IMU: ``u + w`` (eq. 20); SCALED_IMU carries int16 mG and mrad/s (quantised like ArduPilot),
  HIGHRES_IMU float SI. ATTITUDE carries ``φ, θ, ψ + ν`` and the IMU's gyro rates.
* airspeed sensor: ``TAS_m = V + ν_V + f_V`` (faults in TAS, m/s), reported as EAS
  ``TAS_m √(ρ/ρ₀)`` (ISA density at the current altitude) when the profile says so;
  ``press_diff = ½ ρ₀ EAS_m |EAS_m|`` (hPa) is consistent with the *faulty* EAS.
* vanes: ``α_m = α + ν_α + f_α``, ``β_m = β + ν_β + f_β``, AOA_SSA in degrees.

``time_boot_ms = 1000 (boot_offset_s + t)``; ``t`` is the flight time of the truth file. The
``.tlog`` has every frame preceded by its 8-byte big-endian host timestamp in µs (as MAVProxy
writes it); for a file-only run the host clock is ``unix_start + t``.
"""

from __future__ import annotations

import itertools
import json
import math
import select
import socket
import struct
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import atmosphere
from ..channels import CHANNELS, DEG_TO_RAD, RAD_TO_DEG
from ..estimator.model import wrap_angle
from .airframe import check_airframe
from .failures import PRESSURE_KINDS, pitot_static
from .faults import Fault, apply_channel
from .sensors import get_sensor_model, quantise
from .truth import Profile, Truth, TruthStream, generate_truth, get_profile
from .turbulence import resolve_turbulence

EARTH_RADIUS = 6378137.0
"""WGS-84 equatorial radius, for the flat-earth lat/lon of GLOBAL_POSITION_INT (m)."""
MG = 9.80665e-3
"""1 mG in m/s² (SCALED_IMU)."""

MESSAGE_ORDER = (
    "HEARTBEAT",
    "SYSTEM_TIME",
    "SCALED_IMU",
    "HIGHRES_IMU",
    "ATTITUDE",
    "GLOBAL_POSITION_INT",
    "SCALED_PRESSURE",
    "AIRSPEED",
    "VFR_HUD",
    "AOA_SSA",
)
"""Messages the vehicle can emit, in the order used for equal timestamps."""


def _mavlink_module() -> Any:
    from pymavlink.dialects.v20 import ardupilotmega

    return ardupilotmega


@dataclass(frozen=True)
class SimSettings:
    """Everything a simulated flight needs.

    ``turbulence``: level name, Table I case (``"1"``…``"4"``) or ``None``; ``faults``: SI faults;
    ``out``: ``.tlog`` path (the truth file goes beside it as ``NAME.truth.json``), ``None`` for
    none; ``connection``: ``udpout:HOST:PORT``, ``tcpin:HOST:PORT`` (listen like SITL, waits up to
    ``tcp_wait_s`` for the first client) or ``tcp:HOST:PORT`` (connect), ``None`` for no link;
    ``speed``: flight seconds per wall second when streaming; ``fast``: no pacing at all.
    ``rates``: overrides of the profile's message rates (Hz; 0 disables a message).
    ``loss``: fraction of the telemetry frames (0 ≤ loss < 1) dropped at random (seeded by ``seed``),
    like a lossy radio: a dropped frame still takes its sequence number and is neither sent nor written
    to the ``.tlog``, which holds what a ground station on the link would have recorded.
    ``sensors``: the air-data sensor model (:mod:`.sensors`: ``mems``, ``adc``, ``adc-novane``).
    ``airframe``: ``kinematic`` (the path is flown exactly, gusts move only the air data) or ``linear``
    (they move the aircraft, and the IMU feels them: :mod:`.airframe`).
    """

    profile: str = "uav"
    turbulence: str | None = None
    duration: float = 60.0
    seed: int = 0
    faults: tuple[Fault, ...] = ()
    out: str | None = None
    connection: str | None = None
    speed: float = 1.0
    fast: bool = False
    manoeuvres: bool = True
    boot_offset_s: float = 30.0
    sysid: int = 1
    compid: int = 1
    unix_start: float = 1_750_000_000.0
    home_lat: float = -35.363261
    home_lon: float = 149.165230
    home_alt: float = 0.0
    tcp_wait_s: float = 60.0
    rates: tuple[tuple[str, float], ...] = ()
    loss: float = 0.0
    signing_key: str = ""
    """MAVLink 2 signing key file (64 hex digits or a passphrase, as for the monitor): every frame is
    signed, and incoming commands must be signed with the same key (as ArduPilot does with a key)."""
    signing_passphrase: str = ""
    sensors: str = "mems"
    airframe: str = "kinematic"

    def __post_init__(self) -> None:
        get_profile(self.profile)
        get_sensor_model(self.sensors)
        check_airframe(self.airframe)
        resolve_turbulence(self.turbulence)
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be positive, got {self.duration}")
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"speed must be positive, got {self.speed}")
        if not (1 <= self.sysid <= 255 and 0 <= self.compid <= 255):
            raise ValueError(f"bad MAVLink ids sysid={self.sysid} compid={self.compid}")
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"loss must be a fraction in [0, 1), got {self.loss}")
        for name in ("boot_offset_s", "unix_start", "home_lat", "home_lon", "home_alt"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")
        if not (math.isfinite(self.tcp_wait_s) and self.tcp_wait_s > 0):
            raise ValueError(f"tcp_wait_s must be > 0, got {self.tcp_wait_s}")
        for name, r in self.rates:
            if name not in MESSAGE_ORDER:
                raise ValueError(f"unknown message {name!r} in rates; known: {MESSAGE_ORDER}")
            if not (r >= 0 and math.isfinite(r)):
                raise ValueError(f"rate of {name} must be >= 0 Hz, got {r}")

    def message_rates(self) -> dict[str, float]:
        rates = dict(get_profile(self.profile).rates)
        rates.update({k: v for k, v in get_sensor_model(self.sensors).rates() if rates.get(k, 0) > 0})
        rates.update(dict(self.rates))
        return {k: float(v) for k, v in rates.items() if v > 0}


@dataclass(frozen=True)
class SimResult:
    """What a run produced: paths (or ``None``), message counts by type, link statistics."""

    tlog: str | None
    truth_file: str | None
    messages: int
    counts: dict[str, int]
    duration: float
    bytes_sent: int = 0
    commands: dict[str, int] = field(default_factory=dict)
    wall_time_s: float = 0.0
    interrupted: bool = False
    dropped: int = 0
    """Telemetry frames dropped by ``loss`` (not counted in ``messages``)."""
    signing: dict[str, Any] = field(default_factory=dict)
    """The link's MAVLink signing statistics (:meth:`uavfdd.ingest.signing.LinkSigning.as_dict`)."""


@dataclass(frozen=True, eq=False)
class Flight:
    """A truth flight plus the sensor channels the messages are cut from (common grid ``truth.t``)."""

    settings: SimSettings
    profile: Profile
    truth: Truth
    imu: np.ndarray  # (n, 6) measured input, float SI
    attitude: np.ndarray  # (n, 3) φ, θ, ψ measured
    tas: np.ndarray  # (n,) airspeed sensor TAS, faulty
    airspeed: np.ndarray  # (n,) what the sensor reports: EAS or TAS, faulty
    aoa: np.ndarray  # (n,) faulty
    ssa: np.ndarray  # (n,) faulty
    rates: dict[str, float]
    static_pressure: np.ndarray | None = None  # (n,) Pa reported (a blocked static port holds it); None: the truth's


def grid_rate(base_rate: float, rates: Sequence[float]) -> int:
    """Least common multiple of the base rate and all message rates (all must be whole Hz)."""
    values = [base_rate, *rates]
    ints = []
    for r in values:
        if abs(r - round(r)) > 1e-9 or round(r) <= 0:
            raise ValueError(f"message rates must be whole numbers of Hz, got {r}")
        ints.append(int(round(r)))
    return math.lcm(*ints)


def build_flight(settings: SimSettings, segment: _Segment | None = None) -> Flight:
    """Truth on the common grid and the noisy, faulty sensor channels (deterministic in ``seed``);
    ``segment``: only that segment of a long flight (:func:`flight_segments`)."""
    prof = get_profile(settings.profile)
    rates = settings.message_rates()
    rate = grid_rate(prof.base_rate_hz, list(rates.values()))
    truth = generate_truth(
        prof, settings.duration, settings.turbulence, seed=settings.seed, manoeuvres=settings.manoeuvres, rate_hz=rate,
        airframe=settings.airframe,
    ) if segment is None else segment.truth
    rng = np.random.default_rng([settings.seed, 1]) if segment is None else segment.rng
    n = len(truth)
    qn = np.asarray(prof.input_noise_std)
    rn = np.asarray(prof.meas_noise_std)
    imu = truth.u + rng.standard_normal((n, 6)) * qn
    if prof.imu_quant is not None and prof.imu_message != "SCALED_IMU":
        imu[:, :3] = np.round(imu[:, :3] / prof.imu_quant[0]) * prof.imu_quant[0]
        imu[:, 3:] = np.round(imu[:, 3:] / prof.imu_quant[1]) * prof.imu_quant[1]
    att = truth.x[:, 3:] + rng.standard_normal((n, 3)) * rn[3:]
    att[:, 2] = wrap_angle(att[:, 2])
    model = get_sensor_model(settings.sensors)
    frng = np.random.default_rng([settings.seed, 2]) if segment is None else segment.frng
    faults = list(settings.faults)

    def faulty(values: np.ndarray, sensor: str) -> np.ndarray:
        if segment is None:
            return apply_channel(truth.t, values, sensor, faults, frng)
        return segment.apply(truth.t, values, sensor, faults)  # stuck values carry over between segments

    eas = np.sqrt(truth.density / atmosphere.RHO0) if prof.airspeed_eas else np.ones(n)
    static = None
    prng = np.random.default_rng([settings.seed, 3])
    pressure = any(f.kind in PRESSURE_KINDS for f in faults)  # pitot-static failures act on the pressures
    if model.name == "mems":
        air = truth.x[:, :3] + rng.standard_normal((n, 3)) * rn[:3]
        if pressure:
            air[:, 0], static = pitot_static(truth, air[:, 0] - truth.x[:, 0], faults, prng)
        tas, aoa, ssa = (faulty(air[:, ch.index], ch.sensor) for ch in CHANNELS)
    else:  # the sensed value (faults in) through the sensor: lag, noise, resolution (per segment)
        clean = truth.x[:, :3].copy()
        if pressure:
            clean[:, 0], static = pitot_static(truth, np.zeros(n), faults, prng)
        sensed = np.column_stack([faulty(clean[:, ch.index], ch.sensor) for ch in CHANNELS])
        out = model.sense(truth.t, sensed, rng, rn[:3])
        tas = quantise(out[:, 0] * eas, model.resolution[0]) / eas
        aoa, ssa = quantise(out[:, 1], model.resolution[1]), quantise(out[:, 2], model.resolution[2])
    reported = tas * eas
    return Flight(settings, prof, truth, imu, att, tas, reported, aoa, ssa, rates, static)


SEGMENT_S = 600.0
"""s: flights longer than this are built and sent in segments of this length, so memory stays flat in the
duration; shorter ones are built whole (:func:`build_flight`)."""


@dataclass(eq=False)
class _Segment:
    """One segment of a long flight and what carries over between segments: the noise and fault random
    streams, and the value each stuck fault froze at."""

    truth: Truth
    rng: np.random.Generator
    frng: np.random.Generator
    frozen: dict[int, float] = field(default_factory=dict)  # index of the fault → its frozen reading

    def apply(self, t: np.ndarray, values: np.ndarray, sensor: str, faults: list[Fault]) -> np.ndarray:
        """:func:`~uavfdd.sim.faults.apply_channel` on a segment: a stuck fault keeps the reading it froze
        at in an earlier segment."""
        out = np.array(values, dtype=float, copy=True)
        for i, f in enumerate(faults):
            if f.sensor != sensor:
                continue
            if f.kind != "stuck":
                out = apply_channel(t, out, sensor, [f], self.frng)
                continue
            m = f.active(t)
            if m.any():
                out[m] = self.frozen.setdefault(i, float(out[np.argmax(m)]))
        return out


def flight_segments(settings: SimSettings) -> Iterator[Flight]:
    """The flight as :func:`build_flight` makes it, whole if it lasts at most :data:`SEGMENT_S`, else in
    consecutive segments (message schedules line up: a segment holds a whole number of seconds)."""
    if settings.duration <= SEGMENT_S:
        yield build_flight(settings)
        return
    prof = get_profile(settings.profile)
    rate = grid_rate(prof.base_rate_hz, list(settings.message_rates().values()))
    truths = TruthStream(prof, settings.duration, settings.turbulence, seed=settings.seed,
                         manoeuvres=settings.manoeuvres, rate_hz=rate, segment_s=SEGMENT_S, airframe=settings.airframe)
    carry: _Segment | None = None
    for truth in truths:
        if carry is None:
            carry = _Segment(truth, np.random.default_rng([settings.seed, 1]), np.random.default_rng([settings.seed, 2]))
        carry.truth = truth
        yield build_flight(settings, carry)


def _schedule(flight: Flight) -> list[tuple[int, int, str]]:
    """``(sample index, order, message name)`` for every message, sorted by time then order."""
    grid = flight.truth.rate_hz
    n = len(flight.truth)
    out = []
    for name, r in flight.rates.items():
        if name not in MESSAGE_ORDER:
            continue
        step = int(round(grid / r))
        order = MESSAGE_ORDER.index(name)
        out += [(int(k), order, name) for k in range(0, n, step)]
    out.sort()
    return out


class _Encoder:
    """Builds the MAVLink messages for one flight (one ``MAVLink`` instance: one sequence counter)."""

    def __init__(self, flight: Flight) -> None:
        self.f = flight
        self.m = _mavlink_module()
        s = flight.settings
        self.mav = self.m.MAVLink(None, srcSystem=s.sysid, srcComponent=s.compid)
        lat0 = s.home_lat * DEG_TO_RAD
        self.dlat = 1.0 / EARTH_RADIUS
        self.dlon = 1.0 / (EARTH_RADIUS * math.cos(lat0))
        self.signing: Any = None
        """A :class:`~uavfdd.ingest.signing.LinkSigning` that signs every packed frame, if set."""

    def boot_ms(self, k: int) -> int:
        return int(round((self.f.settings.boot_offset_s + self.f.truth.t[k]) * 1000.0))

    def boot_us(self, k: int) -> int:
        return int(round((self.f.settings.boot_offset_s + self.f.truth.t[k]) * 1e6))

    def encode(self, name: str, k: int) -> Any:
        f, tr, m, s = self.f, self.f.truth, self.mav, self.f.settings
        if name == "HEARTBEAT":  # an armed ArduPlane in AUTO
            d = self.m
            base_mode = (d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | d.MAV_MODE_FLAG_AUTO_ENABLED | d.MAV_MODE_FLAG_GUIDED_ENABLED
                         | d.MAV_MODE_FLAG_STABILIZE_ENABLED | d.MAV_MODE_FLAG_SAFETY_ARMED)
            return m.heartbeat_encode(d.MAV_TYPE_FIXED_WING, d.MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode, d.PLANE_MODE_AUTO,
                                      d.MAV_STATE_ACTIVE)
        if name == "SYSTEM_TIME":
            return m.system_time_encode(int(round((s.unix_start + tr.t[k]) * 1e6)), self.boot_ms(k))
        if name == "SCALED_IMU":
            a = np.clip(np.round(f.imu[k, :3] / MG), -32767, 32767).astype(int)
            g = np.clip(np.round(f.imu[k, 3:] * 1000.0), -32767, 32767).astype(int)
            temp = int(round((tr.temperature[k] - 273.15) * 100.0))
            return m.scaled_imu_encode(self.boot_ms(k), *map(int, a), *map(int, g), 0, 0, 0, temp)
        if name == "HIGHRES_IMU":
            u = f.imu[k]
            return m.highres_imu_encode(
                self.boot_us(k),
                *map(float, u[:3]),
                *map(float, u[3:]),
                0.0,
                0.0,
                0.0,
                float(self._static(k) / 100.0),
                float(self._q(k) / 100.0),
                float(tr.alt[k]),
                float(tr.temperature[k] - 273.15),
                0x1E3F,  # fields_updated: acc, gyro, abs/diff pressure, pressure alt, temperature
                0,
            )
        if name == "ATTITUDE":
            a, g = f.attitude[k], f.imu[k, 3:]
            return m.attitude_encode(self.boot_ms(k), *map(float, a), *map(float, g))
        if name == "GLOBAL_POSITION_INT":
            pos, vel = tr.pos_ned[k], tr.vel_ned[k]
            lat = s.home_lat + pos[0] * self.dlat * RAD_TO_DEG
            lon = s.home_lon + pos[1] * self.dlon * RAD_TO_DEG
            v = np.clip(np.round(vel * 100.0), -32767, 32767).astype(int)
            hdg = int(round(tr.x[k, 5] * RAD_TO_DEG * 100.0)) % 36000
            return m.global_position_int_encode(
                self.boot_ms(k),
                int(round(lat * 1e7)),
                int(round(lon * 1e7)),
                int(round(tr.alt[k] * 1000.0)),
                int(round((tr.alt[k] - s.home_alt) * 1000.0)),
                *map(int, v),
                hdg,
            )
        if name == "SCALED_PRESSURE":
            temp = int(round((tr.temperature[k] - 273.15) * 100.0))
            return m.scaled_pressure_encode(self.boot_ms(k), float(self._static(k) / 100.0), float(self._q(k) / 100.0), temp, temp)
        if name == "AIRSPEED":
            temp = int(round((tr.temperature[k] - 273.15) * 100.0))
            return m.airspeed_encode(0, float(f.airspeed[k]), temp, float(self._q(k) / 100.0), self.m.AIRSPEED_SENSOR_USING)
        if name == "VFR_HUD":
            vel = tr.vel_ned[k]
            hdg = int(round(tr.x[k, 5] * RAD_TO_DEG)) % 360
            return m.vfr_hud_encode(
                float(f.airspeed[k]), float(math.hypot(vel[0], vel[1])), hdg, 50, float(tr.alt[k]), float(-vel[2])
            )
        if name == "AOA_SSA":
            return m.aoa_ssa_encode(self.boot_us(k), float(f.aoa[k] * RAD_TO_DEG), float(f.ssa[k] * RAD_TO_DEG))
        raise ValueError(f"cannot encode {name}")

    def _static(self, k: int) -> float:
        """Static pressure reported (Pa): the truth's, or what a blocked static port holds."""
        sp = self.f.static_pressure
        return float(self.f.truth.pressure[k] if sp is None else sp[k])

    def _q(self, k: int) -> float:
        """Differential pressure (Pa) consistent with the reported (faulty) EAS: ``½ ρ₀ EAS |EAS|``."""
        eas = self.f.tas[k] * math.sqrt(self.f.truth.density[k] / atmosphere.RHO0)
        return 0.5 * atmosphere.RHO0 * eas * abs(eas)

    def pack(self, msg: Any) -> bytes:
        """The frame's bytes (signed if the link signs), with the next sequence number: every frame the
        vehicle makes takes one, sent or not, as on a real autopilot (so a ground station counts the
        ones it lost)."""
        if self.signing is not None:
            self.signing.stamp(self.mav)
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf


def iter_messages(flight: Flight | SimSettings) -> Iterator[tuple[float, Any]]:
    """``(t_flight, message)`` in time order, each message packed (``get_msgbuf()`` gives its bytes).
    From settings, a long flight is built segment by segment as it is iterated (:func:`flight_segments`)."""
    segments = iter([flight]) if isinstance(flight, Flight) else flight_segments(flight)
    enc: _Encoder | None = None
    for seg in segments:
        if enc is None:
            enc = _Encoder(seg)
        enc.f = seg
        for k, _, name in _schedule(seg):
            msg = enc.encode(name, k)
            enc.pack(msg)
            yield float(seg.truth.t[k]), msg


def truth_file_path(tlog: str | Path) -> Path:
    """``NAME.tlog`` → ``NAME.truth.json``."""
    p = Path(tlog)
    stem = p.name[: -len(".tlog")] if p.name.endswith(".tlog") else p.name
    return p.with_name(stem + ".truth.json")


def truth_document(settings: SimSettings) -> dict[str, Any]:
    """Contents of ``NAME.truth.json``: times in s since the start of the flight, magnitudes SI."""
    turb = resolve_turbulence(settings.turbulence)
    prof = get_profile(settings.profile)
    return {
        "boot_offset_s": settings.boot_offset_s,
        "profile": prof.name,
        "turbulence": settings.turbulence,
        "turbulence_params": None if turb is None else {"L": turb[0], "sigma": turb[1]},
        "seed": settings.seed,
        "duration_s": settings.duration,
        "manoeuvres": settings.manoeuvres,
        "airframe": settings.airframe,
        "sysid": settings.sysid,
        "vehicle": f"sys{settings.sysid}",
        "airspeed_eas": prof.airspeed_eas,
        "sensors": settings.sensors,
        "rates": settings.message_rates(),
        "unix_start": settings.unix_start,
        "home": {"lat": settings.home_lat, "lon": settings.home_lon, "alt": settings.home_alt},
        "faults": [f.to_json() for f in settings.faults],
    }


# ---------------------------------------------------------------------------------------------
# links


class _Link:
    """A MAVLink byte link: ``send`` frames, ``poll`` returns decoded incoming messages and their replier."""

    def __init__(self, url: str, wait_s: float, accept: Callable[[Any], str | None] = lambda m: None) -> None:
        self.accept = accept
        """Incoming messages for which this returns a reason are dropped (MAVLink signing)."""
        kind, _, rest = url.partition(":")
        host, _, port_s = rest.rpartition(":")
        if kind not in ("udpout", "udp", "tcpin", "tcp") or not host or not port_s.isdigit():
            raise ValueError(f"connection {url!r} must be udpout:HOST:PORT, tcpin:HOST:PORT or tcp:HOST:PORT")
        self.kind, self.addr = kind, (host, int(port_s))
        self.parsers: dict[Any, Any] = {}
        self.clients: list[socket.socket] = []
        self.server: socket.socket | None = None
        self.sock: socket.socket | None = None
        if kind in ("udpout", "udp"):
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.setblocking(False)
        elif kind == "tcpin":
            self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.server.bind(self.addr)
            self.server.listen(4)
            self.server.settimeout(wait_s)
            try:
                conn, _ = self.server.accept()
            except TimeoutError:
                self.server.close()
                raise TimeoutError(f"no client connected to {url} within {wait_s} s") from None
            self._add_client(conn)
            self.server.setblocking(False)
        else:
            conn = socket.create_connection(self.addr, timeout=wait_s)
            self._add_client(conn)

    def _add_client(self, conn: socket.socket) -> None:
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setblocking(False)
        self.clients.append(conn)

    def _parser(self, key: Any) -> Any:
        if key not in self.parsers:
            p = _mavlink_module().MAVLink(None)
            p.robust_parsing = True
            self.parsers[key] = p
        return self.parsers[key]

    def send(self, data: bytes) -> int:
        if self.sock is not None:
            try:
                return self.sock.sendto(data, self.addr)
            except (BlockingIOError, ConnectionRefusedError):
                return 0  # nobody listening yet, or buffer full: UDP drops it, like a radio
        sent = 0
        for c in list(self.clients):
            try:
                c.sendall(data)
                sent += len(data)
            except BlockingIOError:
                c.setblocking(True)
                try:
                    c.sendall(data)
                    sent += len(data)
                except OSError:
                    self._drop(c)
                finally:
                    c.setblocking(False)
            except OSError:
                self._drop(c)
        return sent

    def _drop(self, c: socket.socket) -> None:
        if c in self.clients:
            self.clients.remove(c)
        c.close()

    def poll(self) -> list[tuple[Any, Callable[[bytes], None]]]:
        """Incoming messages with a function that replies to their sender."""
        out: list[tuple[Any, Callable[[bytes], None]]] = []
        if self.server is not None:
            try:
                conn, _ = self.server.accept()
                self._add_client(conn)
            except (BlockingIOError, TimeoutError):
                pass
        if self.sock is not None:
            while True:
                try:
                    data, src = self.sock.recvfrom(65536)
                except (BlockingIOError, ConnectionRefusedError, OSError):
                    break
                for msg in self._parse(src, data):
                    out.append((msg, lambda b, s=src: self._reply_udp(b, s)))
            return out
        readable = select.select(self.clients, [], [], 0)[0] if self.clients else []
        for c in readable:
            try:
                data = c.recv(65536)
            except OSError:
                self._drop(c)
                continue
            if not data:
                self._drop(c)
                continue
            for msg in self._parse(c, data):
                out.append((msg, lambda b: self.send(b)))
        return out

    def _reply_udp(self, data: bytes, src: Any) -> None:
        assert self.sock is not None
        try:
            self.sock.sendto(data, src)
        except OSError:
            pass

    def _parse(self, key: Any, data: bytes) -> list[Any]:
        try:
            msgs = self._parser(key).parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a malformed frame must never stop the vehicle
            return []
        return [m for m in msgs if m.get_type() != "BAD_DATA" and self.accept(m) is None]

    def close(self) -> None:
        for c in list(self.clients):
            self._drop(c)
        for s in (self.sock, self.server):
            if s is not None:
                s.close()


class _CommandHandler:
    """Answers MAV_CMD_SET_MESSAGE_INTERVAL / MAV_CMD_REQUEST_MESSAGE; tolerates everything else.

    A requested interval can only slow a message down (the simulator's native rate is its maximum,
    as ArduPilot rejects rates above its loop limit): slower requests decimate the stream and are
    ACCEPTED, faster ones DENIED, ``−1`` disables, ``0`` restores the default.
    """

    def __init__(self, enc: _Encoder, rates: dict[str, float]) -> None:
        self.enc, self.rates = enc, rates
        self.m = enc.m
        self.decimate: dict[str, int] = {}
        self.counter: dict[str, int] = {}
        self.last: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.name_of_id = {cls.id: cls.msgname for cls in self.m.mavlink_map.values()}

    def want(self, name: str) -> bool:
        k = self.decimate.get(name, 1)
        c = self.counter.get(name, 0)
        self.counter[name] = c + 1
        return k > 0 and c % k == 0

    def handle(self, msg: Any, reply: Callable[[bytes], None], send: Callable[[Any], None]) -> None:
        kind = msg.get_type()
        self.counts[kind] = self.counts.get(kind, 0) + 1
        s = self.enc.f.settings
        if kind == "REQUEST_DATA_STREAM":
            return  # tolerated: the rates are fixed by the profile
        if kind != "COMMAND_LONG" or msg.target_system not in (0, s.sysid):
            return
        cmd = msg.command
        if cmd == self.m.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(int(msg.param1), float(msg.param2))
        elif cmd == self.m.MAV_CMD_REQUEST_MESSAGE:
            name = self.name_of_id.get(int(msg.param1))
            if name in self.last:
                send(self.last[name])
                result = self.m.MAV_RESULT_ACCEPTED
            else:
                result = self.m.MAV_RESULT_DENIED
        else:
            result = self.m.MAV_RESULT_UNSUPPORTED
        ack = self.enc.mav.command_ack_encode(
            cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        reply(self.enc.pack(ack))
        self.counts["COMMAND_ACK"] = self.counts.get("COMMAND_ACK", 0) + 1

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        name = self.name_of_id.get(msg_id)
        if name is None or name not in self.rates:
            return self.m.MAV_RESULT_DENIED
        if interval_us == 0:
            self.decimate.pop(name, None)
            return self.m.MAV_RESULT_ACCEPTED
        if interval_us < 0:
            self.decimate[name] = 0
            return self.m.MAV_RESULT_ACCEPTED
        wanted = 1e6 / interval_us
        native = self.rates[name]
        if wanted > native * 1.001:
            return self.m.MAV_RESULT_DENIED
        self.decimate[name] = max(1, int(round(native / wanted)))
        return self.m.MAV_RESULT_ACCEPTED


def _segment_schedules(enc: _Encoder, first: Flight, rest: Iterator[Flight]) -> Iterator[tuple[int, str]]:
    """``(sample index, message name)`` of each segment in turn; ``enc`` is switched to each segment."""
    for seg in itertools.chain([first], rest):
        enc.f = seg
        for k, _, name in _schedule(seg):
            yield k, name


class _Loss:
    """Drops each frame with probability ``p`` (its own random stream, seeded by the flight's seed)."""

    def __init__(self, p: float, seed: int) -> None:
        self.p = p
        self._rng = np.random.default_rng([seed, 3]) if p > 0 else None

    def drop(self) -> bool:
        return self._rng is not None and bool(self._rng.random() < self.p)


def simulate(settings: SimSettings) -> SimResult:
    """Fly ``settings``: write the ``.tlog`` and truth file and/or stream over the link.

    File-only runs are as fast as the encoder. With a link, frames are paced to ``speed`` × real time
    (or not at all with ``fast``) and incoming commands are answered between frames. A
    ``KeyboardInterrupt`` ends the run cleanly (files closed, ``interrupted=True``).
    """
    segments = flight_segments(settings)  # a long flight is built a segment at a time as it is sent
    flight = next(segments)
    enc = _Encoder(flight)
    signing = sim_signing(settings)
    if signing.key is not None:
        signing.setup_sender(enc.mav)
        enc.signing = signing
    handler = _CommandHandler(enc, flight.rates)
    tlog_path = truth_path = None
    fh = None
    if settings.out is not None:
        tlog_path = Path(settings.out)
        tlog_path.parent.mkdir(parents=True, exist_ok=True)
        truth_path = truth_file_path(tlog_path)
        truth_path.write_text(json.dumps(truth_document(settings), indent=2) + "\n")
        fh = tlog_path.open("wb")
    link = _Link(settings.connection, settings.tcp_wait_s, signing.accept) if settings.connection else None
    counts: dict[str, int] = {}
    sent = 0
    n_msgs = 0
    dropped = 0
    lossy = _Loss(settings.loss, settings.seed)
    interrupted = False
    wall0 = time.monotonic()
    host_now: Callable[[float], float] = (
        (lambda t: settings.unix_start + t) if link is None else (lambda t: time.time())
    )

    def emit(t: float, msg: Any) -> None:
        nonlocal sent, n_msgs
        buf = msg.get_msgbuf()
        if fh is not None:
            fh.write(struct.pack(">Q", int(round(host_now(t) * 1e6))) + buf)
        if link is not None:
            sent += link.send(buf)
        name = msg.get_type()
        counts[name] = counts.get(name, 0) + 1
        n_msgs += 1

    def service() -> None:
        if link is None:
            return
        for msg, reply in link.poll():

            def reply_and_log(b: bytes, reply: Callable[[bytes], None] = reply) -> None:
                reply(b)
                if fh is not None:
                    fh.write(struct.pack(">Q", int(round(time.time() * 1e6))) + b)

            handler.handle(msg, reply_and_log, lambda m: emit(t_now, m))

    t_now = 0.0
    try:
        for k, name in _segment_schedules(enc, flight, segments):
            t_now = float(enc.f.truth.t[k])
            if link is not None and not settings.fast:
                target = wall0 + t_now / settings.speed
                while True:
                    service()
                    delay = target - time.monotonic()
                    if delay <= 0:
                        break
                    time.sleep(min(delay, 0.005))
            elif link is not None and n_msgs % 32 == 0:
                service()
            msg = enc.encode(name, k)
            enc.pack(msg)
            handler.last[name] = msg
            if link is not None and not handler.want(name):
                continue
            if lossy.drop():
                dropped += 1
                continue
            emit(t_now, msg)
        service()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if fh is not None:
            fh.close()
        if link is not None:
            link.close()
    return SimResult(
        tlog=None if tlog_path is None else str(tlog_path),
        truth_file=None if truth_path is None else str(truth_path),
        messages=n_msgs,
        counts=counts,
        duration=settings.duration,
        bytes_sent=sent,
        commands=dict(handler.counts),
        wall_time_s=time.monotonic() - wall0,
        interrupted=interrupted,
        dropped=dropped,
        signing=signing.as_dict(),
    )


def sim_signing(settings: SimSettings) -> Any:
    """The vehicle's MAVLink signing (:class:`~uavfdd.ingest.signing.LinkSigning`): off without a key."""
    from ..ingest.signing import LinkSigning, load_signing_key, passphrase_key

    key = None
    if settings.signing_key:
        key = load_signing_key(settings.signing_key)
    elif settings.signing_passphrase:
        key = passphrase_key(settings.signing_passphrase)
    return LinkSigning(key, allow_unsigned=False, live=True)
