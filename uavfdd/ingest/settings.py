"""Ingest settings (``[ingest]`` table, ``UAVFDD_INGEST_*`` env, CLI) — one frozen dataclass."""

from __future__ import annotations

import re
from dataclasses import dataclass

from .. import checks
from ..atmosphere import RHO0
from ..channels import SENSORS

CHANNEL_NAMES = ("imu", "attitude", *SENSORS, "ground_velocity", "position")
"""The ingest's channels: one source is chosen for each (the air-data ones are :data:`~uavfdd.channels.SENSORS`)."""

AUTO_PRIORITY: dict[str, tuple[str, ...]] = {
    # most preferred first; DataFlash record names (IMU, ATT, ARSP, AOA, GPS) only occur in .bin logs
    # PX4 ULog topics (sensor_combined, …) only occur in .ulg logs
    "imu": ("HIGHRES_IMU", "RAW_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "IMU", "sensor_combined"),
    "attitude": ("ATTITUDE", "ATTITUDE_QUATERNION", "ATT", "vehicle_attitude"),
    # raw sensor before VFR_HUD: ArduPilot substitutes a synthetic airspeed there
    "airspeed": ("AIRSPEED", "SCALED_PRESSURE", "ARSP", "VFR_HUD", "airspeed", "differential_pressure"),
    # a vane sent as NAMED_VALUE_FLOAT before ArduPilot's AHRS-derived AOA_SSA
    "aoa": ("NAMED_VALUE_FLOAT", "AOA_SSA", "AOA"),
    "sideslip": ("NAMED_VALUE_FLOAT", "AOA_SSA", "AOA"),
    "ground_velocity": ("GLOBAL_POSITION_INT", "GPS_RAW_INT", "GPS", "sensor_gps", "vehicle_gps_position"),
    "position": ("GLOBAL_POSITION_INT", "GPS_RAW_INT", "GPS", "sensor_gps", "vehicle_gps_position"),
}

DEFAULT_RATES = (
    "ATTITUDE:25",
    "RAW_IMU:25",
    "HIGHRES_IMU:25",
    "AIRSPEED:10",
    "SCALED_PRESSURE:10",
    "VFR_HUD:10",
    "AOA_SSA:10",
    "GLOBAL_POSITION_INT:10",
)

_SOURCE_RE = re.compile(r"^([A-Za-z0-9_]+)(?:\[(\d+)\])?$")


def parse_rates(items: tuple[str, ...]) -> dict[str, float]:
    """``("ATTITUDE:25", …)`` → ``{"ATTITUDE": 25.0}``; raises ValueError naming the bad item."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, hz = str(item).partition(":")
        try:
            rate = float(hz)
        except ValueError:
            rate = -1.0
        if not sep or not name.strip() or not 0 < rate < float("inf"):
            raise ValueError(f"[ingest].rates_hz: expected 'MESSAGE:HZ' with HZ > 0, got {item!r}")
        out[name.strip().upper()] = rate
    return out


@dataclass(frozen=True)
class IngestSettings:
    """How telemetry becomes samples.

    Channel fields are ``"auto"`` or a source key: a message name (``"AIRSPEED"``), optionally with
    an instance (``"AIRSPEED[1]"``, ``"RAW_IMU[0]"``). Auto picks the most preferred source seen
    (see ``AUTO_PRIORITY``); the choice is reported in ``stats.sources``.
    """

    imu: str = "auto"
    attitude: str = "auto"
    airspeed: str = "auto"
    aoa: str = "auto"
    sideslip: str = "auto"
    ground_velocity: str = "auto"
    position: str = "auto"
    aoa_name: str = "AOA"
    """NAMED_VALUE_FLOAT name carrying the angle of attack."""
    sideslip_name: str = "SSA"
    named_value_degrees: bool = True
    """NAMED_VALUE_FLOAT angles are in degrees (else radians)."""
    pitot_ratio: float = 2.0 / RHO0
    """EAS = √(ratio · q) for SCALED_PRESSURE.press_diff; ArduPilot's ARSPD_RATIO to mimic its calibration."""
    tas_temperature: str = "sensor"
    """Temperature for EAS→TAS: ``"sensor"`` (SCALED_PRESSURE / BARO temperature) or ``"isa"`` (ISA at pressure altitude)."""
    atmosphere_max_age_s: float = 5.0
    """Static pressure / altitude older than this (vehicle time) is not used for EAS→TAS."""
    request_rates: bool = True
    rates_hz: tuple[str, ...] = DEFAULT_RATES
    rate_ack_timeout_s: float = 2.0
    """Fall back to REQUEST_DATA_STREAM if no SET_MESSAGE_INTERVAL is accepted within this time."""
    heartbeat_timeout_s: float = 10.0
    send_heartbeat: bool = True
    """Send a 1 Hz GCS-type heartbeat on live links (needed for ``udpout:``)."""
    keep_raw: bool = False
    sysid: int | None = None
    """Only this MAVLink system id (None: every vehicle on the link)."""
    signing_key: str = ""
    """MAVLink 2 signing key file (64 hex digits or a passphrase, see :mod:`uavfdd.ingest.signing`);
    with a key, incoming frames must be signed with it and outgoing frames are signed."""
    signing_passphrase: str = ""
    """The signing passphrase itself (hashed as MAVProxy does), instead of ``signing_key``."""
    allow_unsigned: bool = False
    """With a signing key: also use unsigned frames (counted); badly signed ones never."""
    own_sysid: int = 254
    own_compid: int = 191
    baud: int = 57600
    """Serial baud when the connection string gives none."""
    reconnect_interval_s: float = 1.0
    reboot_tolerance_s: float = 1.0
    dataflash_sysid: int = 1
    max_airspeed: float = 340.0
    """m/s (TAS): above Mach 1 at sea level no MAVLink vehicle's air data is believable; the paper's
    jet profile flies at 256 m/s."""
    max_angle_deg: float = 45.0
    max_accel_g: float = 16.0
    max_gyro: float = 35.0
    max_ground_speed: float = 400.0

    def __post_init__(self) -> None:
        for ch in CHANNEL_NAMES:
            value = getattr(self, ch)
            if value == "auto":
                continue
            m = _SOURCE_RE.match(value)
            if m is None or m.group(1) not in AUTO_PRIORITY[ch]:
                raise ValueError(
                    f"[ingest].{ch}: unknown source {value!r}; use 'auto' or one of {list(AUTO_PRIORITY[ch])}"
                    " (optionally with an instance, e.g. 'AIRSPEED[1]')"
                )
        if self.tas_temperature not in ("sensor", "isa"):
            raise ValueError(f"[ingest].tas_temperature: expected 'sensor' or 'isa', got {self.tas_temperature!r}")
        checks.finite(self, "ingest")
        checks.positive(self, "ingest", "pitot_ratio", "heartbeat_timeout_s", "atmosphere_max_age_s",
                        "rate_ack_timeout_s", "baud", "reconnect_interval_s", "max_airspeed", "max_angle_deg",
                        "max_accel_g", "max_gyro", "max_ground_speed")
        checks.non_negative(self, "ingest", "reboot_tolerance_s")
        for name in ("sysid", "own_sysid", "dataflash_sysid"):
            checks.within(self, "ingest", name, 1, 255)
        checks.within(self, "ingest", "own_compid", 0, 255)
        parse_rates(self.rates_hz)
        if self.signing_key and self.signing_passphrase:
            raise ValueError("[ingest]: give signing_key or signing_passphrase, not both")

    def rates(self) -> dict[str, float]:
        return parse_rates(self.rates_hz)
