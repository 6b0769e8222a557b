"""MAVLink / DataFlash records → typed SI samples on the vehicle clock, with counted bad input.

Time: a sample's ``t`` is the message's ``time_boot_ms`` / ``time_usec`` (DataFlash ``TimeUS``) in
seconds. ``time_usec`` values ≥ 1e15 µs are Unix epoch times (GPS_RAW_INT on ArduPilot) and are not
vehicle time. A message without a vehicle time takes the latest vehicle time seen from its sysid
(data messages arriving before any vehicle time are dropped as ``no_time``). Boot time going back by
more than ``reboot_tolerance_s`` is a reboot (a :class:`~uavfdd.samples.Reboot` is emitted and the
timing state reset); a smaller step back is ``out_of_order`` and an exact repeat of
(message, instance, time) is a ``duplicate``: both are dropped, so no channel ever goes back in time
and every yielded sample comes from exactly one new message.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .. import atmosphere as atm
from ..channels import DEG_TO_RAD
from ..payloads import encode_record, json_safe
from ..samples import (
    Airspeed,
    AngleOfAttack,
    Attitude,
    GroundVelocity,
    Heartbeat,
    Imu,
    Position,
    RawMessage,
    Reboot,
    Sample,
    Sideslip,
    Text,
)
from .frames import BadData, Event, Frame, LinkEvent
from .link_stats import LinkStats
from .settings import AUTO_PRIORITY, IngestSettings

G0 = atm.G0
MG = G0 * 1e-3  # milli-g → m/s²
EPOCH_USEC = 1e15  # time_usec at or above this is Unix time, not boot time
_NON_VEHICLE_NAMES = (
    "ANTENNA_TRACKER",  # 5, a ground installation
    "GCS",  # 6
    "ONBOARD_CONTROLLER",  # 18
    "GIMBAL",  # 26
    "ADSB",  # 27
    "CAMERA",  # 30
    "CHARGING_STATION",  # 31
    "FLARM",  # 32
    "SERVO",  # 33
    "ODID",  # 34, Open Drone ID
    "BATTERY",  # 36
    "PARACHUTE",  # 37
    "LOG",  # 38
    "OSD",  # 39
    "IMU",  # 40
    "GPS",  # 41
    "WINCH",  # 42
    "ILLUMINATOR",  # 44
    "GRIPPER",  # 48
)
NON_VEHICLE_TYPES = frozenset(
    v for v in (getattr(mavlink, f"MAV_TYPE_{n}", None) for n in _NON_VEHICLE_NAMES) if v is not None
)
"""HEARTBEAT types (MAV_TYPE) of a component or installation that is not the vehicle itself (counted as
``gcs_heartbeat``); every other type, MAV_TYPE_GENERIC (0) and MAV_TYPE_GENERIC_MULTIROTOR (43)
included, is a vehicle. Names absent from the installed pymavlink are left out."""
COUNTER_KEYS = (
    "frames",
    "samples",
    "raw",
    "bad_crc",
    "corrupt",
    "junk",
    "junk_bytes",
    "truncated",
    "unknown_id",
    "nan",
    "absurd",
    "duplicate",
    "out_of_order",
    "reboot",
    "no_time",
    "not_selected",
    "filtered_sysid",
    "other_component",
    "gcs_heartbeat",
    "source_switch",
    "lost_frames",
    "link_lost",
    "link_regained",
    "invalid",
)


_UNTIMED_DATA = frozenset({"AIRSPEED", "VFR_HUD"})


def wrap_pi(a: float) -> float:
    """Wrap an angle to (−π, π]."""
    w = math.pi - math.fmod(math.pi - a, 2.0 * math.pi)
    if w <= -math.pi:
        w += 2.0 * math.pi
    elif w > math.pi:
        w -= 2.0 * math.pi
    return w


def quaternion_to_euler(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) from a unit quaternion (normalised first)."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0 or not math.isfinite(n):
        return (math.nan, math.nan, math.nan)
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, wrap_pi(yaw)


def message_time(msg: Any) -> float | None:
    """Vehicle (boot) time of a MAVLink message in seconds, or None if it carries none (or 0)."""
    tb = getattr(msg, "time_boot_ms", None)
    if tb is not None:
        return tb * 1e-3 if tb > 0 else None
    tu = getattr(msg, "time_usec", None)
    # 0 means "unknown" (ArduPilot's GPS_RAW_INT before GPS time); ≥ 1e15 µs is Unix epoch time
    if tu is not None and 0 < tu < EPOCH_USEC:
        return tu * 1e-6
    return None


@dataclass
class _Vehicle:
    latest_t: float | None = None
    msg_last: dict[str, float] = field(default_factory=dict)
    untimed_last: dict[str, tuple[float, bytes]] = field(default_factory=dict)
    chan_last: dict[str, float] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)
    autopilot_compid: int | None = None
    vehicle_type: int | None = None
    autopilot: int | None = None
    armed: bool = False
    pressure: tuple[float, float, float] | None = None  # (t, p Pa, T K)
    altitude: tuple[float, float] | None = None  # (t, alt m AMSL)
    sp_has_diff: bool = False
    conversion: str = ""
    airspeed_flags: dict[str, int] = field(default_factory=dict)

    def reset_timing(self) -> None:
        self.latest_t = None
        self.msg_last.clear()
        self.untimed_last.clear()
        self.chan_last.clear()
        self.pressure = None
        self.altitude = None


class IngestStats:
    """Counters for everything seen, dropped or chosen; ``as_dict()`` feeds status payloads."""

    def __init__(self) -> None:
        self.counters: dict[str, int] = dict.fromkeys(COUNTER_KEYS, 0)
        self.per_message: dict[str, int] = defaultdict(int)
        self.dropped: dict[str, int] = defaultdict(int)  # "<reason>:<message>"
        self.link_up: bool | None = None
        self.link: dict[str, Any] = {}
        self.link_stats = LinkStats()
        """Frames received and lost per sender (MAVLink sequence numbers), every system id on the link."""
        self._vehicles: dict[int, _Vehicle] = {}

    def count(self, key: str, n: int = 1) -> None:
        self.counters[key] = self.counters.get(key, 0) + n

    @property
    def vehicles(self) -> dict[int, dict[str, Any]]:
        """Autopilots seen by heartbeat: ``{sysid: {type, autopilot, compid, armed}}``."""
        return {
            s: {"type": v.vehicle_type, "autopilot": v.autopilot, "compid": v.autopilot_compid, "armed": v.armed}
            for s, v in sorted(self._vehicles.items())
            if v.vehicle_type is not None
        }

    def sources(self, sysid: int | None = None) -> dict[str, str]:
        """Chosen source per channel for ``sysid`` (default: the first vehicle with any)."""
        v = self._pick(sysid)
        return dict(v.sources) if v else {}

    def _pick(self, sysid: int | None) -> _Vehicle | None:
        if sysid is not None:
            return self._vehicles.get(sysid)
        for _, v in sorted(self._vehicles.items()):
            if v.sources:
                return v
        return None

    def as_dict(self, sysid: int | None = None) -> dict[str, Any]:
        """JSON-ready summary. With ``sysid``: that vehicle's sources; else sources per ``sys<id>``."""
        out: dict[str, Any] = {
            "counters": dict(self.counters),
            "per_message": dict(sorted(self.per_message.items())),
            "dropped": dict(sorted(self.dropped.items())),
            "vehicles": {str(k): v for k, v in self.vehicles.items()},
            "link_up": self.link_up,
            "link": dict(self.link),
            "link_stats": self.link_stats.as_dict(sysid),
        }
        if sysid is not None:
            v = self._vehicles.get(sysid)
            out["sources"] = dict(v.sources) if v else {}
            out["airspeed_conversion"] = v.conversion if v else ""
            out["airspeed_flags"] = dict(v.airspeed_flags) if v else {}
        else:
            out["sources"] = {f"sys{k}": dict(v.sources) for k, v in sorted(self._vehicles.items()) if v.sources}
            out["airspeed_conversion"] = {
                f"sys{k}": v.conversion for k, v in sorted(self._vehicles.items()) if v.conversion
            }
        return out


@dataclass(slots=True)
class _Record:
    """One message (or DataFlash record) on its way to samples: what every handler needs."""

    msg: Any
    """The decoded pymavlink message or DataFlash record."""
    key: str
    """Source key: the message name, with ``[instance]`` for instances other than 0 (``AIRSPEED[1]``)."""
    sysid: int
    t: float | None
    """Vehicle time (s since boot) of the record; None while the vehicle has sent none."""
    vehicle: _Vehicle
    out: list[Sample | RawMessage]
    """Where the samples go."""


def _raw_record(d: dict[str, Any], t: float | None, sysid: int, name: str, compid: int,
                host_time: float) -> RawMessage:
    """A record for the MCAP: ``d`` (a message's ``to_dict()``) encoded as the JSON bytes it is stored
    as, here where it is decoded (:attr:`~uavfdd.samples.RawMessage.data`)."""
    d.pop("mavpackettype", None)
    d["_sysid"] = sysid
    d["_compid"] = compid
    d["_host_time"] = host_time
    return RawMessage(t=math.nan if t is None else t, sysid=sysid, name=name, host_time=host_time, compid=compid,
                      data=encode_record(d))


def _key(name: str, instance: int | None) -> str:
    return name if not instance else f"{name}[{instance}]"


def _rank(channel: str, key: str) -> tuple[int, int]:
    name, _, inst = key.partition("[")
    prio = AUTO_PRIORITY[channel]
    return (prio.index(name) if name in prio else len(prio), int(inst.rstrip("]")) if inst else 0)


class Ingester:
    """Turns decoded records into samples; one instance per link (it keeps per-vehicle state).

    ``samples(source)`` iterates a source's events; ``process(event)``, ``feed(msg)`` and
    ``feed_dataflash(record)`` do the same for one record (used in-process and in tests).
    """

    def __init__(self, settings: IngestSettings | None = None) -> None:
        self.settings = settings or IngestSettings()
        self.stats = IngestStats()
        s = self.settings
        self._acc_lim = s.max_accel_g * G0
        self._ang_lim = s.max_angle_deg * DEG_TO_RAD
        self._mav_handlers = {
            "HEARTBEAT": self._heartbeat,
            "STATUSTEXT": self._statustext,
            "SCALED_IMU": self._scaled_imu,
            "SCALED_IMU2": self._scaled_imu,
            "SCALED_IMU3": self._scaled_imu,
            "RAW_IMU": self._scaled_imu,
            "HIGHRES_IMU": self._highres_imu,
            "ATTITUDE": self._attitude,
            "ATTITUDE_QUATERNION": self._attitude_q,
            "AIRSPEED": self._airspeed_msg,
            "SCALED_PRESSURE": self._scaled_pressure,
            "VFR_HUD": self._vfr_hud,
            "AOA_SSA": self._aoa_ssa,
            "NAMED_VALUE_FLOAT": self._named_value,
            "GLOBAL_POSITION_INT": self._global_position,
            "GPS_RAW_INT": self._gps_raw,
        }
        self._df_handlers = {
            "IMU": self._df_imu,
            "ATT": self._df_att,
            "ARSP": self._df_arsp,
            "AOA": self._df_aoa,
            "BARO": self._df_baro,
            "GPS": self._df_gps,
            "MSG": self._df_msg,
        }

    # ------------------------------------------------------------------ entry points
    def attach(self, source: Any) -> None:
        """``stats.link`` becomes the source's live ``info`` dict (transport, rate request, heartbeat)."""
        info = getattr(source, "info", None)
        if isinstance(info, dict):
            self.stats.link = info

    def samples(self, source: Any) -> Iterator[Sample | RawMessage]:
        """Every sample (and, with ``keep_raw``, every record) from ``source.events()`` (see :meth:`attach`)."""
        self.attach(source)
        for ev in source.events():
            yield from self.process(ev)

    def process(self, ev: Event) -> list[Sample | RawMessage]:
        if isinstance(ev, Frame):
            if ev.kind == "dataflash":
                return self.feed_dataflash(ev.msg)
            if ev.kind == "ulog":
                return self.feed_ulog(ev.msg)
            return self.feed(ev.msg, ev.host_time)
        if isinstance(ev, BadData):
            self.stats.count(ev.kind)
            if ev.kind == "junk":
                self.stats.count("junk_bytes", ev.size)
            return []
        if isinstance(ev, LinkEvent):
            if ev.kind == "lost":
                self.stats.count("link_lost")
                self.stats.link_up = False
            elif ev.kind in ("regained", "connected"):
                if ev.kind == "regained":
                    self.stats.count("link_regained")
                self.stats.link_up = True
            return []
        raise TypeError(f"not an ingest event: {ev!r}")

    def process_all(self, events: Iterable[Event]) -> Iterator[Sample | RawMessage]:
        for ev in events:
            yield from self.process(ev)

    # ------------------------------------------------------------------ MAVLink
    def _vehicle(self, sysid: int) -> _Vehicle:
        v = self.stats._vehicles.get(sysid)
        if v is None:
            v = self.stats._vehicles[sysid] = _Vehicle()
        return v

    def feed(self, msg: Any, host_time: float = float("nan")) -> list[Sample | RawMessage]:
        """One decoded pymavlink message → samples (never raises on bad content)."""
        st = self.stats
        try:
            name = msg.get_type()
            sysid = int(msg.get_srcSystem())
            compid = int(msg.get_srcComponent())
        except Exception:
            st.count("invalid")
            return []
        st.count("frames")
        st.per_message[name] += 1
        self._track_seq(sysid, compid, msg, host_time)
        if self.settings.sysid is not None and sysid != self.settings.sysid:
            st.count("filtered_sysid")
            return []
        v = self._vehicle(sysid)
        try:
            return self._feed(msg, name, sysid, compid, v, host_time)
        except Exception as exc:  # a malformed field must never end the stream
            st.count("invalid")
            st.dropped[f"invalid:{name}"] += 1
            st.link["last_error"] = f"{name}: {type(exc).__name__}: {exc}"
            return []

    def _track_seq(self, sysid: int, compid: int, msg: Any, host_time: float) -> None:
        """Count the frame, and the frames its sequence number says were lost, for its sender."""
        try:
            seq = int(msg.get_seq())
        except Exception:
            return
        gap = self.stats.link_stats.note(sysid, compid, seq, host_time)
        if gap:
            self.stats.count("lost_frames", gap)

    def _feed(
        self, msg: Any, name: str, sysid: int, compid: int, v: _Vehicle, host_time: float
    ) -> list[Sample | RawMessage]:
        st = self.stats
        out: list[Sample | RawMessage] = []
        if name == "HEARTBEAT":
            mtype, ap = int(msg.type), int(msg.autopilot)
            if mtype in NON_VEHICLE_TYPES or ap == mavlink.MAV_AUTOPILOT_INVALID:
                st.count("gcs_heartbeat")
                return self._raw(out, msg, name, sysid, compid, v.latest_t, host_time)
            if v.autopilot_compid is None:
                v.autopilot_compid = compid
        data_msg = name not in ("HEARTBEAT", "STATUSTEXT")
        if data_msg and v.autopilot_compid is not None and compid != v.autopilot_compid:
            st.count("other_component")
            st.dropped[f"other_component:{name}"] += 1
            return self._raw(out, msg, name, sysid, compid, v.latest_t, host_time)
        if name == "HEARTBEAT" and compid != v.autopilot_compid:
            st.count("other_component")
            return self._raw(out, msg, name, sysid, compid, v.latest_t, host_time)

        t_msg = message_time(msg)
        inst = getattr(msg, "id", None) if name in ("RAW_IMU", "HIGHRES_IMU", "AIRSPEED") else None
        key = _key(name, inst)
        if t_msg is not None:
            if not math.isfinite(t_msg):
                st.count("invalid")
                return out
            if not self._accept_time(v, key, name, sysid, t_msg, out):
                return out
            t = t_msg
        else:
            t = v.latest_t
            payload = getattr(msg, "_payload", None)
            # an untimed data message repeating its payload with no newer vehicle time in between is a duplicate
            if t is not None and payload is not None and name in _UNTIMED_DATA:
                prev_u = v.untimed_last.get(key)
                if prev_u is not None and prev_u[0] == t and prev_u[1] == bytes(payload):
                    st.count("duplicate")
                    st.dropped[f"duplicate:{name}"] += 1
                    return out
                v.untimed_last[key] = (t, bytes(payload))
        self._raw(out, msg, name, sysid, compid, t, host_time)
        handler = self._mav_handlers.get(name)
        if handler is not None:
            handler(_Record(msg, key, sysid, t, v, out))
        return out

    def _accept_time(self, v: _Vehicle, key: str, name: str, sysid: int, t: float, out: list) -> bool:
        """Vehicle-clock bookkeeping shared by MAVLink and DataFlash records: a step back of more
        than ``reboot_tolerance_s`` is a reboot (a ``Reboot`` sample, timing reset); a repeat or an
        older time of the same (message, instance) is a duplicate / out-of-order record, counted and
        dropped (returns False)."""
        st = self.stats
        if v.latest_t is not None and t < v.latest_t - self.settings.reboot_tolerance_s:
            prev = v.latest_t
            v.reset_timing()
            st.count("reboot")
            out.append(Reboot(t=t, sysid=sysid, previous_t=prev, source=name))
        last = v.msg_last.get(key)
        if last is not None and t <= last:
            reason = "duplicate" if t == last else "out_of_order"
            st.count(reason)
            st.dropped[f"{reason}:{name}"] += 1
            return False
        v.msg_last[key] = t
        v.latest_t = t if v.latest_t is None else max(v.latest_t, t)
        return True

    def _raw(
        self, out: list, msg: Any, name: str, sysid: int, compid: int, t: float | None, host_time: float
    ) -> list[Sample | RawMessage]:
        if self.settings.keep_raw:
            try:
                d = msg.to_dict()
            except Exception:
                d = {}
            out.append(_raw_record(d, t, sysid, name, compid, host_time))
            self.stats.count("raw")
        return out

    # ------------------------------------------------------------------ selection and checks
    def _selected(self, channel: str, key: str, v: _Vehicle) -> bool:
        want = getattr(self.settings, channel)
        if want != "auto":
            if want == key or (want.endswith("[0]") and want[:-3] == key):
                v.sources[channel] = want
                return True
            return False
        cur = v.sources.get(channel)
        if cur == key:
            return True
        if cur is None or _rank(channel, key) < _rank(channel, cur):
            if cur is not None:
                self.stats.count("source_switch")
            v.sources[channel] = key
            return True
        return False

    def _emit(
        self,
        r: _Record,
        channel: str,
        sample: Sample | None,
        values: tuple[float, ...],
        limit: float | tuple[float, ...],
        lower: float | None = None,
    ) -> None:
        """Select, time-check and range-check one channel sample of ``r`` (``None`` when ``r`` has no
        time), then append it to ``r.out``."""
        st = self.stats
        key, v, t = r.key, r.vehicle, r.t
        if t is None:
            self._reject("no_time", key)
            return
        if not self._selected(channel, key, v):
            st.count("not_selected")
            return
        # one pass (this runs for every sample): any non-finite value is "nan", else any out of range "absurd"
        lims = limit if isinstance(limit, tuple) else (limit,) * len(values)
        reason = None
        isfinite = math.isfinite
        for x, lim in zip(values, lims, strict=True):
            if not isfinite(x):
                reason = "nan"
                break
            if abs(x) > lim or (lower is not None and x < lower):
                reason = "absurd"
        if reason is not None:
            self._reject(reason, key)
            return
        last = v.chan_last.get(channel)
        if last is not None and t < last:
            self._reject("out_of_order", key)
            return
        v.chan_last[channel] = t
        st.count("samples")
        r.out.append(sample)  # type: ignore[arg-type]

    def _reject(self, reason: str, key: str) -> None:
        self.stats.count(reason)
        self.stats.dropped[f"{reason}:{key.partition('[')[0]}"] += 1

    # ------------------------------------------------------------------ handlers (MAVLink)
    def _heartbeat(self, r: _Record) -> None:
        msg = r.msg
        self._armed(r, int(msg.type), int(msg.autopilot), bool(int(msg.base_mode) & mavlink.MAV_MODE_FLAG_SAFETY_ARMED))

    def _armed(self, r: _Record, vehicle_type: int, autopilot: int, armed: bool) -> None:
        """The vehicle's type (MAV_TYPE), autopilot (MAV_AUTOPILOT) and armed state, as a heartbeat."""
        v = r.vehicle
        v.vehicle_type, v.autopilot, v.armed = vehicle_type, autopilot, armed
        self.stats.count("samples")
        r.out.append(Heartbeat(t=0.0 if r.t is None else r.t, sysid=r.sysid, vehicle_type=vehicle_type,
                               autopilot=autopilot, armed=armed, source=r.key))

    def _statustext(self, r: _Record) -> None:
        msg = r.msg
        text = msg.text if isinstance(msg.text, str) else json_safe(msg.text)
        self.stats.count("samples")
        r.out.append(Text(t=0.0 if r.t is None else r.t, sysid=r.sysid, severity=int(msg.severity), text=text))

    def _imu(self, r: _Record, vals: tuple[float, ...]) -> None:
        a, g = self._acc_lim, self.settings.max_gyro
        sample = None if r.t is None else Imu(r.t, r.sysid, *vals, source=r.key)
        self._emit(r, "imu", sample, vals, (a, a, a, g, g, g))

    def _scaled_imu(self, r: _Record) -> None:
        # SCALED_IMU*, and RAW_IMU as ArduPilot fills it: mg and mrad/s, body FRD, level at rest zacc ≈ −1000
        msg = r.msg
        vals = (msg.xacc * MG, msg.yacc * MG, msg.zacc * MG, msg.xgyro * 1e-3, msg.ygyro * 1e-3, msg.zgyro * 1e-3)
        self._imu(r, vals)

    def _highres_imu(self, r: _Record) -> None:
        msg = r.msg
        upd = int(getattr(msg, "fields_updated", 0) or 0)
        if upd and (upd & 0x3F) != 0x3F:
            self.stats.dropped["not_updated:HIGHRES_IMU"] += 1
            return
        vals = (float(msg.xacc), float(msg.yacc), float(msg.zacc), float(msg.xgyro), float(msg.ygyro), float(msg.zgyro))
        self._imu(r, vals)

    def _att(self, r: _Record, roll: float, pitch: float, yaw: float) -> None:
        yaw = wrap_pi(yaw) if math.isfinite(yaw) else yaw
        sample = None if r.t is None else Attitude(r.t, r.sysid, roll, pitch, yaw, source=r.key)
        self._emit(r, "attitude", sample, (roll, pitch, yaw), (math.pi, math.pi / 2 + 1e-6, math.pi))

    def _attitude(self, r: _Record) -> None:
        msg = r.msg
        self._att(r, float(msg.roll), float(msg.pitch), float(msg.yaw))

    def _attitude_q(self, r: _Record) -> None:
        msg = r.msg
        self._att(r, *quaternion_to_euler(float(msg.q1), float(msg.q2), float(msg.q3), float(msg.q4)))

    def _airspeed(self, r: _Record, eas: float) -> None:
        sample = None
        if r.t is not None and math.isfinite(eas):
            tas, conv = self._tas(r.vehicle, r.t, eas)
            sample = Airspeed(r.t, r.sysid, tas=tas, indicated=eas, conversion=conv, source=r.key)
            values: tuple[float, ...] = (eas, tas)
        else:
            values = (eas,)
            conv = ""
        n_before = len(r.out)
        lim = self.settings.max_airspeed
        self._emit(r, "airspeed", sample, values, (lim,) * len(values), lower=-1.0)
        if len(r.out) > n_before:
            r.vehicle.conversion = conv

    def _tas(self, v: _Vehicle, t: float, eas: float) -> tuple[float, str]:
        age = self.settings.atmosphere_max_age_s
        if v.pressure is not None and abs(t - v.pressure[0]) <= age:
            _, p, temp = v.pressure
            if self.settings.tas_temperature == "isa" or not 150.0 <= temp <= 350.0:
                temp = float(atm.isa_temperature(atm.pressure_altitude(p)))
            return float(atm.eas_to_tas(eas, p, temp)), "pressure"
        if v.altitude is not None and abs(t - v.altitude[0]) <= age:
            p, temp, _ = atm.isa(atm.geopotential_altitude(v.altitude[1]))
            return float(atm.eas_to_tas(eas, p, temp)), "isa"
        return eas, "none"

    def _set_pressure(self, r: _Record, p: float, temp: float) -> None:
        """Static pressure (Pa) and temperature (K) for EAS → TAS, if plausible."""
        if r.t is not None and math.isfinite(p) and math.isfinite(temp) and 1000.0 <= p <= 120000.0:
            r.vehicle.pressure = (r.t, p, temp)

    def _set_altitude(self, r: _Record, alt: float) -> None:
        """Altitude (m AMSL) for EAS → TAS through ISA when there is no static pressure, if plausible."""
        if r.t is not None and math.isfinite(alt) and -1000.0 <= alt <= 30000.0:
            r.vehicle.altitude = (r.t, alt)

    def _airspeed_msg(self, r: _Record) -> None:
        flags = int(getattr(r.msg, "flags", 0) or 0)
        r.vehicle.airspeed_flags[r.key] = flags
        self._airspeed(r, float(r.msg.airspeed))

    def _scaled_pressure(self, r: _Record) -> None:
        msg, v = r.msg, r.vehicle
        self._set_pressure(r, float(msg.press_abs) * 100.0, float(msg.temperature) * 0.01 + 273.15)
        diff = float(msg.press_diff)
        if diff != 0.0 and math.isfinite(diff):
            v.sp_has_diff = True
        if v.sp_has_diff or self.settings.airspeed == "SCALED_PRESSURE":
            eas = float(atm.eas_from_dynamic_pressure(diff * 100.0, self.settings.pitot_ratio)) if math.isfinite(diff) else diff
            self._airspeed(r, eas)

    def _vfr_hud(self, r: _Record) -> None:
        self._set_altitude(r, float(r.msg.alt))
        self._airspeed(r, float(r.msg.airspeed))

    def _angles(self, r: _Record, alpha: float | None, beta: float | None) -> None:
        lim = self._ang_lim
        if alpha is not None:
            s = None if r.t is None else AngleOfAttack(r.t, r.sysid, alpha, source=r.key)
            self._emit(r, "aoa", s, (alpha,), lim)
        if beta is not None:
            s = None if r.t is None else Sideslip(r.t, r.sysid, beta, source=r.key)
            self._emit(r, "sideslip", s, (beta,), lim)

    def _aoa_ssa(self, r: _Record) -> None:
        self._angles(r, float(r.msg.AOA) * DEG_TO_RAD, float(r.msg.SSA) * DEG_TO_RAD)

    def _named_value(self, r: _Record) -> None:
        msg = r.msg
        nm = msg.name if isinstance(msg.name, str) else json_safe(msg.name)
        scale = DEG_TO_RAD if self.settings.named_value_degrees else 1.0
        value = float(msg.value) * scale
        if nm == self.settings.aoa_name:
            self._angles(r, value, None)
        elif nm == self.settings.sideslip_name:
            self._angles(r, None, value)

    def _gv(self, r: _Record, vn: float, ve: float, vd: float, alt: float, check: tuple[float, ...]) -> None:
        s = None if r.t is None else GroundVelocity(r.t, r.sysid, vn, ve, vd, alt, source=r.key)
        self._emit(r, "ground_velocity", s, check, self.settings.max_ground_speed)

    def _pos(self, r: _Record, lat: float, lon: float, alt: float) -> None:
        """A WGS-84 fix (degrees, m AMSL); exactly (0, 0) is what autopilots send before they have one."""
        if lat == 0.0 and lon == 0.0:
            self.stats.dropped[f"no_fix:{r.key.partition('[')[0]}"] += 1
            return
        s = None if r.t is None else Position(r.t, r.sysid, lat, lon, alt, source=r.key)
        self._emit(r, "position", s, (lat, lon), (90.0, 180.0))

    def _global_position(self, r: _Record) -> None:
        msg = r.msg
        alt = msg.alt * 1e-3
        self._set_altitude(r, alt)
        vn, ve, vd = msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01
        self._gv(r, vn, ve, vd, alt, (vn, ve, vd))
        self._pos(r, msg.lat * 1e-7, msg.lon * 1e-7, alt)

    def _gps_raw(self, r: _Record) -> None:
        msg = r.msg
        if int(msg.fix_type) < 3 or msg.vel == 65535 or msg.cog == 65535:
            self.stats.dropped["no_fix:GPS_RAW_INT"] += 1
            return
        spd, cog = msg.vel * 0.01, msg.cog * 0.01 * DEG_TO_RAD
        vn, ve = spd * math.cos(cog), spd * math.sin(cog)
        self._gv(r, vn, ve, math.nan, msg.alt * 1e-3, (vn, ve))
        self._pos(r, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)

    # ------------------------------------------------------------------ DataFlash
    def feed_dataflash(self, rec: Any) -> list[Sample | RawMessage]:
        """One pymavlink DFReader record (``IMU``, ``ATT``, ``ARSP``, ``AOA``, ``BARO``, ``GPS``, ``MSG``)."""
        st = self.stats
        try:
            name = rec.get_type()
        except Exception:
            st.count("invalid")
            return []
        st.count("frames")
        st.per_message[name] += 1
        sysid = self.settings.sysid or self.settings.dataflash_sysid
        v = self._vehicle(sysid)
        out: list[Sample | RawMessage] = []
        try:
            tus = getattr(rec, "TimeUS", None)
            if tus is None:
                if self.settings.keep_raw and name not in ("FMT", "FMTU", "UNIT", "MULT"):
                    self._raw_df(out, rec, name, sysid, v.latest_t)
                if name == "MSG":
                    self._df_msg(_Record(rec, name, sysid, v.latest_t, v, out))
                return out
            t = float(tus) * 1e-6
            inst = getattr(rec, "I", None) if name in ("IMU", "ARSP", "BARO", "GPS") else None
            try:
                inst = int(inst) if inst is not None else None
            except (TypeError, ValueError):
                inst = None
            key = _key(name, inst)
            if not self._accept_time(v, key, name, sysid, t, out):
                return out
            if self.settings.keep_raw:
                self._raw_df(out, rec, name, sysid, t)
            handler = self._df_handlers.get(name)
            if handler is not None:
                handler(_Record(rec, key, sysid, t, v, out))
        except Exception as exc:
            st.count("invalid")
            st.dropped[f"invalid:{name}"] += 1
            st.link["last_error"] = f"{name}: {type(exc).__name__}: {exc}"
        return out

    # ------------------------------------------------------------------ PX4 ULog
    def feed_ulog(self, row: Any) -> list[Sample | RawMessage]:
        """One :class:`~uavfdd.ingest.ulog.ULogRow` (its topic's handler in :mod:`uavfdd.ingest.ulog`)."""
        from .ulog import HANDLERS

        st = self.stats
        st.count("frames")
        st.per_message[row.name] += 1
        sysid = self.settings.sysid or self.settings.dataflash_sysid
        v = self._vehicle(sysid)
        out: list[Sample | RawMessage] = []
        key = _key(row.name, row.instance)
        try:
            t = row.timestamp * 1e-6
            if t <= 0 or not self._accept_time(v, key, row.name, sysid, t, out):
                return out
            handler = HANDLERS.get(row.name)
            if handler is not None:
                handler(self, _Record(row, key, sysid, t, v, out))
        except Exception as exc:
            st.count("invalid")
            st.dropped[f"invalid:{row.name}"] += 1
            st.link["last_error"] = f"{row.name}: {type(exc).__name__}: {exc}"
        return out

    def _raw_df(self, out: list, rec: Any, name: str, sysid: int, t: float | None) -> None:
        try:
            d = rec.to_dict()
        except Exception:
            d = {}
        out.append(_raw_record(d, t, sysid, name, 0, math.nan))
        self.stats.count("raw")

    def _df_imu(self, r: _Record) -> None:
        self._imu(r, tuple(float(getattr(r.msg, f)) for f in ("AccX", "AccY", "AccZ", "GyrX", "GyrY", "GyrZ")))

    def _df_att(self, r: _Record) -> None:
        rec = r.msg
        self._att(r, float(rec.Roll) * DEG_TO_RAD, float(rec.Pitch) * DEG_TO_RAD, float(rec.Yaw) * DEG_TO_RAD)

    def _df_arsp(self, r: _Record) -> None:
        self._airspeed(r, float(r.msg.Airspeed))

    def _df_aoa(self, r: _Record) -> None:
        self._angles(r, float(r.msg.AOA) * DEG_TO_RAD, float(r.msg.SSA) * DEG_TO_RAD)

    def _df_baro(self, r: _Record) -> None:
        if r.key == "BARO":
            self._set_pressure(r, float(r.msg.Press), float(r.msg.Temp) + 273.15)

    def _df_gps(self, r: _Record) -> None:
        rec = r.msg
        if int(getattr(rec, "Status", 3)) < 3:
            self.stats.dropped["no_fix:GPS"] += 1
            return
        spd, crs = float(rec.Spd), float(rec.GCrs) * DEG_TO_RAD
        vn, ve, vd = spd * math.cos(crs), spd * math.sin(crs), float(rec.VZ)
        alt = float(rec.Alt)
        if r.key == "GPS":
            self._set_altitude(r, alt)
        self._gv(r, vn, ve, vd, alt, (vn, ve, vd))
        self._pos(r, float(rec.Lat), float(rec.Lng), alt)

    def _df_msg(self, r: _Record) -> None:
        self.stats.count("samples")
        r.out.append(Text(t=0.0 if r.t is None else r.t, sysid=r.sysid, severity=6,
                          text=str(getattr(r.msg, "Message", ""))))


__all__ = ["Ingester", "IngestStats", "quaternion_to_euler", "message_time", "wrap_pi"]
