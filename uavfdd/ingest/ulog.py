"""PX4 ULog (``.ulg``) → the same typed samples as MAVLink, read with pyulog (the PX4 project's parser).

:class:`ULogSource` reads the topics below with ``pyulog.ULog`` and yields their rows in time order as
``Frame(kind="ulog")`` events of :class:`ULogRow`; :meth:`~uavfdd.ingest.Ingester.feed_ulog` takes
each on the vehicle clock (``timestamp``, µs since boot) through the same checks as a MAVLink message
(time, source selection, ranges) and the handlers here convert it at the boundary:

===========================  ====================================================================
topic                        becomes
===========================  ====================================================================
``sensor_combined``          :class:`~uavfdd.samples.Imu`: ``accelerometer_m_s2`` (FRD, level at rest
                             ``z ≈ −g``), ``gyro_rad``
``vehicle_attitude``         :class:`~uavfdd.samples.Attitude` from the quaternion ``q`` (body FRD → NED)
``airspeed``                 :class:`~uavfdd.samples.Airspeed` from ``indicated_airspeed_m_s`` (taken as EAS,
                             converted to TAS like MAVLink's)
``differential_pressure``    :class:`~uavfdd.samples.Airspeed` from ``differential_pressure_pa`` (EAS
                             ``√(ratio · q)``) when no ``airspeed`` topic was logged
``vehicle_air_data``         static pressure and temperature for EAS → TAS
``sensor_gps``,              :class:`~uavfdd.samples.GroundVelocity` (``vel_n/e/d_m_s``) and
``vehicle_gps_position``     :class:`~uavfdd.samples.Position`, with a 3-D fix only
``vehicle_status``           :class:`~uavfdd.samples.Heartbeat`: armed when ``arming_state`` is ARMED (2)
===========================  ====================================================================

PX4 logs no angle-of-attack or sideslip vane topic: a ULog flight is an airspeed-only vehicle. The
file's damage pyulog reports (``file_corruption``) is counted as ``corrupt``; raw rows are not kept
for the MCAP (a ULog holds hundreds of topics; Flight Review and PlotJuggler show them).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import atmosphere as atm
from .frames import BadData, Event, Frame
from .links import IngestError, Source

if TYPE_CHECKING:
    from .ingester import Ingester, _Record

PX4_AUTOPILOT = 12  # MAV_AUTOPILOT_PX4
ARMING_STATE_ARMED = 2
_MAV_TYPE = {1: 2, 2: 1, 3: 19, 4: 10, 5: 12}
"""PX4 ``vehicle_status.vehicle_type`` (rotary wing, fixed wing, VTOL, rover, boat) → MAV_TYPE."""

FIELDS: dict[str, tuple[str, ...]] = {
    "sensor_combined": ("accelerometer_m_s2[0]", "accelerometer_m_s2[1]", "accelerometer_m_s2[2]",
                        "gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]"),
    "vehicle_attitude": ("q[0]", "q[1]", "q[2]", "q[3]"),
    "airspeed": ("indicated_airspeed_m_s",),
    "differential_pressure": ("differential_pressure_pa|differential_pressure_filtered_pa|differential_pressure_raw_pa",),
    "vehicle_air_data": ("baro_pressure_pa", "baro_temp_celcius"),
    "sensor_gps": ("latitude_deg|lat", "longitude_deg|lon", "altitude_msl_m|alt", "vel_n_m_s", "vel_e_m_s",
                   "vel_d_m_s", "fix_type"),
    "vehicle_gps_position": ("latitude_deg|lat", "longitude_deg|lon", "altitude_msl_m|alt", "vel_n_m_s",
                             "vel_e_m_s", "vel_d_m_s", "fix_type"),
    "vehicle_status": ("arming_state", "vehicle_type"),
}
"""The fields read per topic, in the order a row's ``values`` hold them; ``a|b`` takes the first of
those the log has (PX4 renamed fields across releases: ``lat`` in 1e-7 degrees became ``latitude_deg``)."""

_SCALE = {"lat": 1e-7, "lon": 1e-7, "alt": 1e-3}
"""Older integer fields → the unit of the field that replaced them (degrees, m)."""


@dataclass(frozen=True, slots=True)
class ULogRow:
    """One logged message of a topic: ``name``, ``instance`` (pyulog's ``multi_id``), ``timestamp``
    (µs since boot) and the values of :data:`FIELDS` ``[name]`` in their SI / degree units."""

    name: str
    instance: int
    timestamp: int
    values: tuple[float, ...]

    def get_type(self) -> str:
        return self.name


def _columns(data: dict[str, np.ndarray], wanted: tuple[str, ...]) -> list[np.ndarray] | None:
    out = []
    for alternatives in wanted:
        for name in alternatives.split("|"):
            if name in data:
                out.append(np.asarray(data[name], dtype=float) * _SCALE.get(name, 1.0))
                break
        else:
            return None
    return out


class ULogSource(Source):
    """A PX4 ULog file read with pyulog; ``events()`` yields its rows in time order (see the module
    docstring). Raises :class:`~uavfdd.ingest.IngestError` if pyulog cannot read it at all."""

    def __init__(self, path: str | Path) -> None:
        from pyulog import ULog

        self.connection = str(path)
        super().__init__()
        try:
            ulog = ULog(str(path), message_name_filter_list=list(FIELDS), disable_str_exceptions=True)
        except Exception as exc:  # pyulog raises its own and struct errors on a file that is not ULog
            raise IngestError(f"cannot read ULog {path}: {type(exc).__name__}: {exc}") from exc
        self.corrupt = bool(getattr(ulog, "file_corruption", False))
        self.info["sys_name"] = ulog.msg_info_dict.get("sys_name", "")
        self.info["ver_sw"] = ulog.msg_info_dict.get("ver_sw", "")
        self._topics: list[tuple[str, int, np.ndarray, np.ndarray]] = []  # (name, instance, t µs, values N×k)
        for d in ulog.data_list:
            cols = _columns(d.data, FIELDS.get(d.name, ()))
            if cols is None or "timestamp" not in d.data:
                continue
            self._topics.append((d.name, int(d.multi_id), np.asarray(d.data["timestamp"], dtype=np.int64),
                                 np.column_stack(cols)))
        self.n_rows = sum(len(t) for _, _, t, _ in self._topics)
        self.offset = 0

    def events(self) -> Iterator[Event]:
        if self.corrupt:
            yield BadData("corrupt", 0, "pyulog: file corruption (data skipped)")
        if not self._topics:
            return
        times = np.concatenate([t for _, _, t, _ in self._topics])
        which = np.concatenate([np.full(len(t), k) for k, (_, _, t, _) in enumerate(self._topics)])
        index = np.concatenate([np.arange(len(t)) for _, _, t, _ in self._topics])
        order = np.argsort(times, kind="stable")
        for n, i in enumerate(order):
            if n % 4096 == 0 and self._stop.is_set():
                return
            name, inst, t, vals = self._topics[which[i]]
            j = index[i]
            self.offset = n + 1
            yield Frame(ULogRow(name, inst, int(t[j]), tuple(vals[j].tolist())), math.nan, "ulog")

    @property
    def data_len(self) -> int:
        """Rows in all (with :attr:`offset`, the fraction read for a progress bar)."""
        return self.n_rows


# ---------------------------------------------------------------------------- the handlers
def _imu(ing: Ingester, r: _Record) -> None:
    ing._imu(r, r.msg.values)


def _attitude(ing: Ingester, r: _Record) -> None:
    from .ingester import quaternion_to_euler

    ing._att(r, *quaternion_to_euler(*r.msg.values))


def _airspeed(ing: Ingester, r: _Record) -> None:
    ing._airspeed(r, r.msg.values[0])


def _differential_pressure(ing: Ingester, r: _Record) -> None:
    dp = r.msg.values[0]
    eas = float(atm.eas_from_dynamic_pressure(dp, ing.settings.pitot_ratio)) if math.isfinite(dp) else dp
    ing._airspeed(r, eas)


def _air_data(ing: Ingester, r: _Record) -> None:
    p, temp_c = r.msg.values
    ing._set_pressure(r, p, temp_c + 273.15)


def _gps(ing: Ingester, r: _Record) -> None:
    lat, lon, alt, vn, ve, vd, fix = r.msg.values
    if not fix >= 3:
        ing.stats.dropped[f"no_fix:{r.msg.name}"] += 1
        return
    ing._set_altitude(r, alt)
    ing._gv(r, vn, ve, vd, alt, (vn, ve, vd))
    ing._pos(r, lat, lon, alt)


def _status(ing: Ingester, r: _Record) -> None:
    arming, vtype = r.msg.values
    ing._armed(r, _MAV_TYPE.get(int(vtype), 0), PX4_AUTOPILOT, int(arming) == ARMING_STATE_ARMED)


HANDLERS: dict[str, Callable[[Ingester, _Record], None]] = {
    "sensor_combined": _imu,
    "vehicle_attitude": _attitude,
    "airspeed": _airspeed,
    "differential_pressure": _differential_pressure,
    "vehicle_air_data": _air_data,
    "sensor_gps": _gps,
    "vehicle_gps_position": _gps,
    "vehicle_status": _status,
}
