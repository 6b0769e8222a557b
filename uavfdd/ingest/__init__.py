"""Telemetry ingest: MAVLink links and logs → typed SI samples (:mod:`uavfdd.samples`).

Usage::

    from uavfdd.ingest import IngestSettings, Ingester, open_source

    settings = IngestSettings(keep_raw=True)
    with open_source("tcp:127.0.0.1:5760", settings) as source:   # or udpin:…, a .tlog, a .bin …
        ingester = Ingester(settings)
        for item in ingester.samples(source):                      # Sample | RawMessage
            ...
        ingester.stats.as_dict()                                   # counters, sources, conversion

``source.close()`` from another thread ends the iteration; ``source.send_statustext(severity, text)``
talks back on the same link.

Message → channel (SI at the boundary): IMU from HIGHRES_IMU, RAW_IMU (ArduPilot fills it scaled,
like SCALED_IMU), SCALED_IMU/2/3 or DataFlash IMU; attitude from ATTITUDE, ATTITUDE_QUATERNION or
DataFlash ATT; airspeed (EAS, converted to TAS with static pressure and temperature, else ISA at the
reported altitude) from AIRSPEED, SCALED_PRESSURE.press_diff, DataFlash ARSP, or VFR_HUD last;
angle of attack / sideslip from NAMED_VALUE_FLOAT (configurable names), AOA_SSA or DataFlash AOA;
ground velocity and the WGS-84 position from GLOBAL_POSITION_INT, GPS_RAW_INT or DataFlash GPS.

What AOA_SSA is, and what it is not
-----------------------------------
ArduPilot's AOA_SSA message is not read from a vane. ArduPilot computes it in its AHRS from the EKF
velocity minus the EKF's wind estimate, rotated into body axes. A fault monitor fed AOA_SSA is
therefore watching ArduPilot's own estimate, not a sensor: it barely reacts to an airspeed fault
(the estimate does not use the pitot reading that way), and it cannot reveal a vane fault, because
no vane is involved. To monitor a real vane, send its reading as NAMED_VALUE_FLOAT (names set by
``aoa_name`` / ``sideslip_name``); auto-detection prefers NAMED_VALUE_FLOAT over AOA_SSA.
Likewise ArduPilot's VFR_HUD.airspeed turns into a synthetic estimate once its health check
disables the sensor, so AIRSPEED and SCALED_PRESSURE.press_diff are preferred.
"""

from .frames import BadData, Frame, FrameParser, LinkEvent
from .ingester import Ingester, IngestStats, message_time, quaternion_to_euler
from .links import (
    BytesSource,
    DataFlashSource,
    IngestError,
    IngestTimeout,
    LiveSource,
    Source,
    TlogSource,
    open_link,
    open_source,
)
from .settings import AUTO_PRIORITY, CHANNEL_NAMES, IngestSettings

__all__ = [
    "AUTO_PRIORITY",
    "CHANNEL_NAMES",
    "BadData",
    "BytesSource",
    "DataFlashSource",
    "Frame",
    "FrameParser",
    "IngestError",
    "IngestSettings",
    "IngestStats",
    "IngestTimeout",
    "Ingester",
    "LinkEvent",
    "LiveSource",
    "Source",
    "TlogSource",
    "message_time",
    "open_link",
    "open_source",
    "quaternion_to_euler",
]
