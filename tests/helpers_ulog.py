"""Writing PX4 ULog files for the tests, from the format's documentation (docs.px4.io, "ULog File
Format"): a 16-byte header (magic, version, start time in µs), a flag-bits message, then message
formats ('F'), info ('I'), subscriptions ('A') and data ('D') records, each ``u16 size, u8 type``
followed by its payload, fields packed little-endian without padding."""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

MAGIC = b"ULog\x01\x12\x35"
_PACK = {"uint64_t": "Q", "int64_t": "q", "uint32_t": "I", "int32_t": "i", "uint16_t": "H", "int16_t": "h",
         "uint8_t": "B", "int8_t": "b", "float": "f", "double": "d", "bool": "?", "char": "c"}

# PX4's topics as the ingest reads them (a subset of each message's real fields, in PX4's names)
SENSOR_COMBINED = ("sensor_combined", [("uint64_t", "timestamp"), ("float[3]", "gyro_rad"),
                                       ("uint32_t", "gyro_integral_dt"), ("int32_t", "accelerometer_timestamp_relative"),
                                       ("float[3]", "accelerometer_m_s2")])
VEHICLE_ATTITUDE = ("vehicle_attitude", [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("float[4]", "q")])
AIRSPEED = ("airspeed", [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
                         ("float", "indicated_airspeed_m_s"), ("float", "true_airspeed_m_s"),
                         ("float", "air_temperature_celsius"), ("float", "confidence")])
DIFFERENTIAL_PRESSURE = ("differential_pressure", [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
                                                   ("uint32_t", "device_id"), ("float", "differential_pressure_pa"),
                                                   ("float", "temperature")])
VEHICLE_AIR_DATA = ("vehicle_air_data", [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
                                         ("float", "baro_alt_meter"), ("float", "baro_temp_celcius"),
                                         ("float", "baro_pressure_pa"), ("float", "rho")])
VEHICLE_GPS_POSITION = ("vehicle_gps_position", [("uint64_t", "timestamp"), ("int32_t", "lat"), ("int32_t", "lon"),
                                                 ("int32_t", "alt"), ("float", "vel_n_m_s"), ("float", "vel_e_m_s"),
                                                 ("float", "vel_d_m_s"), ("uint8_t", "fix_type"),
                                                 ("bool", "vel_ned_valid")])
SENSOR_GPS = ("sensor_gps", [("uint64_t", "timestamp"), ("double", "latitude_deg"), ("double", "longitude_deg"),
                             ("double", "altitude_msl_m"), ("float", "vel_n_m_s"), ("float", "vel_e_m_s"),
                             ("float", "vel_d_m_s"), ("uint8_t", "fix_type"), ("bool", "vel_ned_valid")])
VEHICLE_STATUS = ("vehicle_status", [("uint64_t", "timestamp"), ("uint8_t", "arming_state"),
                                     ("uint8_t", "vehicle_type")])


def _struct(fields: Sequence[tuple[str, str]]) -> struct.Struct:
    fmt = "<"
    for typ, _ in fields:
        base, _, n = typ.partition("[")
        count = int(n.rstrip("]")) if n else 1
        fmt += f"{count}{_PACK[base]}" if count > 1 else _PACK[base]
    return struct.Struct(fmt)


def _flatten(fields: Sequence[tuple[str, str]], row: dict[str, Any]) -> list[Any]:
    out: list[Any] = []
    for typ, name in fields:
        v = row[name]
        out.extend(v if "[" in typ else [v])
    return out


@dataclass
class ULogWriter:
    """Collect topics and rows, then :meth:`write` one ULog file (rows sorted by timestamp)."""

    start_us: int = 0
    sys_name: str = "PX4"
    _formats: dict[str, Sequence[tuple[str, str]]] = field(default_factory=dict)
    _subs: list[tuple[str, int]] = field(default_factory=list)
    _rows: list[tuple[int, int, dict[str, Any]]] = field(default_factory=list)  # (t, msg id, row)

    def add(self, topic: tuple[str, Sequence[tuple[str, str]]], rows: Sequence[dict[str, Any]], multi_id: int = 0) -> None:
        name, fields = topic
        self._formats[name] = fields
        self._subs.append((name, multi_id))
        msg_id = len(self._subs) - 1
        self._rows += [(int(r["timestamp"]), msg_id, r) for r in rows]

    def write(self, path: str | Path, truncate_tail: int = 0) -> Path:
        out = bytearray(MAGIC + b"\x01" + struct.pack("<Q", self.start_us))
        out += self._record(b"B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
        key = f"char[{len(self.sys_name)}] sys_name".encode()
        out += self._record(b"I", bytes([len(key)]) + key + self.sys_name.encode())
        for name, fields in self._formats.items():
            out += self._record(b"F", (name + ":" + "".join(f"{t} {n};" for t, n in fields)).encode())
        for msg_id, (name, multi_id) in enumerate(self._subs):
            out += self._record(b"A", struct.pack("<BH", multi_id, msg_id) + name.encode())
        for _, msg_id, row in sorted(self._rows, key=lambda r: r[0]):
            fields = self._formats[self._subs[msg_id][0]]
            out += self._record(b"D", struct.pack("<H", msg_id) + _struct(fields).pack(*_flatten(fields, row)))
        data = bytes(out[: len(out) - truncate_tail] if truncate_tail else out)
        p = Path(path)
        p.write_bytes(data)
        return p

    @staticmethod
    def _record(kind: bytes, payload: bytes) -> bytes:
        return struct.pack("<HB", len(payload), kind[0]) + payload
