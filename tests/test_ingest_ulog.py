"""PX4 ULog: files written by a test helper from the format's documentation, read through pyulog into
the same typed samples as MAVLink (closed-form conversions), and a whole flight reviewed and replayed
from a ULog as from the tlog it was converted from."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
from helpers_ulog import (
    AIRSPEED,
    DIFFERENTIAL_PRESSURE,
    SENSOR_COMBINED,
    SENSOR_GPS,
    VEHICLE_AIR_DATA,
    VEHICLE_ATTITUDE,
    VEHICLE_GPS_POSITION,
    VEHICLE_STATUS,
    ULogWriter,
)
from pymavlink import mavutil

from uavfdd import atmosphere as atm
from uavfdd.ingest import Ingester, IngestError, IngestSettings, open_source
from uavfdd.samples import Airspeed, Attitude, GroundVelocity, Heartbeat, Imu, Position

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "logs" / "sample.tlog"
F32 = 1e-6  # ULog fields are float32: relative precision of the values written


def _quat(roll: float, pitch: float, yaw: float) -> list[float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy]


def _ingest(path: Path, **settings):
    s = IngestSettings(**settings)
    ing = Ingester(s)
    with open_source(str(path), s) as src:
        items = list(ing.samples(src))
    return ing, items


def test_each_topic_becomes_the_typed_sample_on_the_vehicle_clock(tmp_path: Path) -> None:
    w = ULogWriter(start_us=500_000)
    w.add(VEHICLE_STATUS, [{"timestamp": 1_000_000, "arming_state": 1, "vehicle_type": 2},
                           {"timestamp": 2_000_000, "arming_state": 2, "vehicle_type": 2}])
    w.add(SENSOR_COMBINED, [{"timestamp": 1_000_000 + 20_000 * i, "gyro_rad": [0.01 * i, -0.02, 0.03],
                             "gyro_integral_dt": 20_000, "accelerometer_timestamp_relative": 0,
                             "accelerometer_m_s2": [0.5, -0.25, -9.75]} for i in range(60)])
    w.add(VEHICLE_ATTITUDE, [{"timestamp": 1_010_000, "timestamp_sample": 1_009_000, "q": _quat(0.1, -0.05, 2.5)}])
    w.add(VEHICLE_AIR_DATA, [{"timestamp": 1_015_000, "timestamp_sample": 1_015_000, "baro_alt_meter": 1500.0,
                              "baro_temp_celcius": 5.0, "baro_pressure_pa": 84_000.0, "rho": 1.05}])
    w.add(AIRSPEED, [{"timestamp": 1_020_000, "timestamp_sample": 1_020_000, "indicated_airspeed_m_s": 20.0,
                      "true_airspeed_m_s": 99.0, "air_temperature_celsius": 5.0, "confidence": 1.0}])
    w.add(SENSOR_GPS, [{"timestamp": 1_030_000, "latitude_deg": 47.3977419, "longitude_deg": 8.5455938,
                        "altitude_msl_m": 488.5, "vel_n_m_s": 15.0, "vel_e_m_s": -3.0, "vel_d_m_s": 0.5,
                        "fix_type": 3, "vel_ned_valid": True},
                       {"timestamp": 1_040_000, "latitude_deg": 0.0, "longitude_deg": 0.0, "altitude_msl_m": 0.0,
                        "vel_n_m_s": 0.0, "vel_e_m_s": 0.0, "vel_d_m_s": 0.0, "fix_type": 1, "vel_ned_valid": False}])
    ing, items = _ingest(w.write(tmp_path / "topics.ulg"))
    times = [s.t for s in items]
    assert times == sorted(times)  # one time line across the topics
    imu = [s for s in items if isinstance(s, Imu)]
    assert len(imu) == 60 and imu[0].t == 1.0 and imu[-1].t == pytest.approx(1.0 + 59 * 0.02, abs=1e-12)
    assert (imu[5].ax, imu[5].ay, imu[5].az) == pytest.approx((0.5, -0.25, -9.75), rel=F32)
    assert (imu[5].p, imu[5].q, imu[5].r) == pytest.approx((0.05, -0.02, 0.03), rel=F32)
    assert imu[0].source == "sensor_combined"
    (att,) = [s for s in items if isinstance(s, Attitude)]
    assert att.t == 1.01 and (att.roll, att.pitch, att.yaw) == pytest.approx((0.1, -0.05, 2.5), abs=1e-6)
    (asp,) = [s for s in items if isinstance(s, Airspeed)]
    # indicated airspeed taken as EAS and converted with the logged static pressure and temperature
    assert asp.indicated == pytest.approx(20.0, rel=F32) and asp.conversion == "pressure"
    assert asp.tas == pytest.approx(float(atm.eas_to_tas(20.0, 84_000.0, 278.15)), rel=1e-6)
    (gv,) = [s for s in items if isinstance(s, GroundVelocity)]
    assert (gv.vn, gv.ve, gv.vd, gv.alt) == pytest.approx((15.0, -3.0, 0.5, 488.5), rel=F32)
    (pos,) = [s for s in items if isinstance(s, Position)]
    assert (pos.lat, pos.lon) == (47.3977419, 8.5455938) and pos.t == 1.03  # doubles: exact
    assert ing.stats.dropped["no_fix:sensor_gps"] == 1
    hb = [s for s in items if isinstance(s, Heartbeat)]
    assert [(h.t, h.armed, h.autopilot, h.vehicle_type) for h in hb] == [(1.0, False, 12, 1), (2.0, True, 12, 1)]
    src = ing.stats.sources(1)
    assert src == {"imu": "sensor_combined", "attitude": "vehicle_attitude", "airspeed": "airspeed",
                   "ground_velocity": "sensor_gps", "position": "sensor_gps"}


def test_older_px4_fields_and_differential_pressure(tmp_path: Path) -> None:
    """``vehicle_gps_position`` with integer lat/lon (1e-7 deg) and alt (mm); airspeed from the
    differential pressure when no ``airspeed`` topic was logged (EAS = √(ratio · q))."""
    w = ULogWriter()
    w.add(VEHICLE_GPS_POSITION, [{"timestamp": 3_000_000, "lat": 473977419, "lon": 85455938, "alt": 488_500,
                                  "vel_n_m_s": 10.0, "vel_e_m_s": 1.0, "vel_d_m_s": 0.0, "fix_type": 3,
                                  "vel_ned_valid": True}])
    w.add(DIFFERENTIAL_PRESSURE, [{"timestamp": 3_100_000, "timestamp_sample": 3_100_000, "device_id": 1,
                                   "differential_pressure_pa": 245.0, "temperature": 20.0}])
    ing, items = _ingest(w.write(tmp_path / "old.ulg"))
    (pos,) = [s for s in items if isinstance(s, Position)]
    assert pos.lat == pytest.approx(47.3977419, abs=1e-12) and pos.alt == pytest.approx(488.5, abs=1e-9)
    (asp,) = [s for s in items if isinstance(s, Airspeed)]
    ratio = IngestSettings().pitot_ratio
    assert asp.indicated == pytest.approx(math.sqrt(ratio * 245.0), rel=F32)
    assert asp.conversion == "isa"  # no static pressure logged: ISA at the GNSS altitude
    assert ing.stats.sources(1)["airspeed"] == "differential_pressure"


def test_not_a_ulog_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"this is not a ULog file at all, just text" * 10)
    with pytest.raises(IngestError, match="ULog"):
        open_source(str(bad), IngestSettings())


# --------------------------------------------------------------------------- a whole flight as ULog
def tlog_to_ulog(tlog: Path, out: Path) -> Path:
    """The sample flight's telemetry as PX4 would log it: SCALED_IMU → sensor_combined, ATTITUDE →
    vehicle_attitude, AIRSPEED → airspeed, SCALED_PRESSURE → vehicle_air_data, GLOBAL_POSITION_INT →
    vehicle_gps_position, HEARTBEAT → vehicle_status (the vanes have no PX4 topic)."""
    rows: dict[str, list] = {k: [] for k in ("imu", "att", "asp", "air", "gps", "st")}
    m = mavutil.mavlink_connection(str(tlog))
    last_ms = 0
    g = 9.80665e-3
    while (msg := m.recv_match()) is not None:
        name = msg.get_type()
        tb = getattr(msg, "time_boot_ms", None)
        if tb:
            last_ms = tb
        t = last_ms * 1000
        if name == "SCALED_IMU":
            rows["imu"].append({"timestamp": t, "gyro_rad": [msg.xgyro * 1e-3, msg.ygyro * 1e-3, msg.zgyro * 1e-3],
                                "gyro_integral_dt": 20_000, "accelerometer_timestamp_relative": 0,
                                "accelerometer_m_s2": [msg.xacc * g, msg.yacc * g, msg.zacc * g]})
        elif name == "ATTITUDE":
            rows["att"].append({"timestamp": t, "timestamp_sample": t, "q": _quat(msg.roll, msg.pitch, msg.yaw)})
        elif name == "AIRSPEED" and t:
            rows["asp"].append({"timestamp": t, "timestamp_sample": t, "indicated_airspeed_m_s": msg.airspeed,
                                "true_airspeed_m_s": 0.0, "air_temperature_celsius": 15.0, "confidence": 1.0})
        elif name == "SCALED_PRESSURE":
            rows["air"].append({"timestamp": t, "timestamp_sample": t, "baro_alt_meter": 0.0,
                                "baro_temp_celcius": msg.temperature * 0.01, "baro_pressure_pa": msg.press_abs * 100.0,
                                "rho": 1.2})
        elif name == "GLOBAL_POSITION_INT":
            rows["gps"].append({"timestamp": t, "lat": msg.lat, "lon": msg.lon, "alt": msg.alt,
                                "vel_n_m_s": msg.vx * 0.01, "vel_e_m_s": msg.vy * 0.01, "vel_d_m_s": msg.vz * 0.01,
                                "fix_type": 3, "vel_ned_valid": True})
        elif name == "HEARTBEAT" and t and msg.get_srcComponent() == 1:
            rows["st"].append({"timestamp": t + 1, "arming_state": 2 if msg.base_mode & 128 else 1, "vehicle_type": 2})
    m.close()
    w = ULogWriter()
    for topic, key in ((SENSOR_COMBINED, "imu"), (VEHICLE_ATTITUDE, "att"), (AIRSPEED, "asp"),
                       (VEHICLE_AIR_DATA, "air"), (VEHICLE_GPS_POSITION, "gps"), (VEHICLE_STATUS, "st")):
        w.add(topic, rows[key])
    return w.write(out)


@pytest.fixture(scope="module")
def sample_ulg(tmp_path_factory) -> Path:
    return tlog_to_ulog(SAMPLE, tmp_path_factory.mktemp("ulog") / "sample.ulg")


def test_review_and_replay_of_a_ulog_flight_find_the_airspeed_fault(sample_ulg: Path, tmp_path: Path) -> None:
    """The sample flight (a +5 m/s airspeed bias at 70–90 s of boot time) converted to ULog: the review
    and ``replay --fast`` estimate it from the ULog with the same estimator as from MAVLink, as an
    airspeed-only vehicle (PX4 logs no vane), and raise the airspeed alert inside the fault."""
    from uavfdd.review.run import ReviewSettings, review_flight

    rv = review_flight(sample_ulg, ReviewSettings(out_dir=str(tmp_path / "review"), write_png=False,
                                                  write_mcap=False))
    assert rv.ok, rv.error
    assert rv.kind == "ulg"
    (v,) = rv.vehicles
    assert v.n_estimates > 500
    raised = [a for a in v.alerts if a["state"] == "raised"]
    assert raised and raised[0]["sensor"] == "airspeed" and 70.0 <= raised[0]["t_boot"] <= 72.0
    assert {a["sensor"] for a in raised} == {"airspeed"}
    assert rv.ingest["per_message"]["sensor_combined"] == 6001  # every IMU row of the tlog
    r = subprocess.run([sys.executable, "-m", "uavfdd", "replay", str(sample_ulg), "--fast", "--mcap", "none",
                        "--no-zenoh"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "AIRSPEED" in r.stderr.upper() and "end of log" in r.stdout
