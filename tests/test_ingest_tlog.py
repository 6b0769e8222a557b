"""tlog round trip: known messages written with pymavlink's encoder come back as SI samples."""

from __future__ import annotations

import json
import math

import pytest
from helpers_mavlink import Encoder, tlog_bytes, write_tlog

from uavfdd import atmosphere as atm
from uavfdd.ingest import Ingester, IngestError, IngestSettings, open_source, quaternion_to_euler
from uavfdd.samples import (
    Airspeed,
    AngleOfAttack,
    Attitude,
    GroundVelocity,
    Heartbeat,
    Imu,
    RawMessage,
    Sideslip,
    Text,
)

G = 9.80665


def _by_type(items, cls):
    return [x for x in items if isinstance(x, cls)]


def _standard_log(enc: Encoder) -> list[tuple[float, bytes]]:
    h = 1.7e9
    recs = [
        (h + 0.00, enc.heartbeat(armed=True)),
        (h + 0.01, enc.msg("attitude", 10_000, 0.1, -0.2, 3.0, 0.01, 0.02, 0.03)),
        (h + 0.02, enc.msg("raw_imu", 10_010_000, 100, -50, -1000, 10, -20, 30, 0, 0, 0, 0, 0)),
        (h + 0.03, enc.msg("scaled_pressure", 10_020, 540.199, 0.0, -2350, 0)),  # 5000 m ISA, -23.5 °C
        (h + 0.04, enc.msg("airspeed", 0, 30.0, 1500, 5.5, 2)),
        (h + 0.05, enc.msg("aoa_ssa", 10_040_000, 4.0, -2.0)),
        (h + 0.06, enc.msg("global_position_int", 10_050, 0, 0, 5_000_000, 100_000, 1234, -567, 89, 0)),
        (h + 0.07, enc.msg("statustext", 4, b"PreArm: hello", 0, 0)),
        (h + 0.08, enc.msg("vfr_hud", 33.0, 30.0, 90, 50, 5000.0, 0.0)),
    ]
    return recs


def test_tlog_round_trip_values_and_units(tmp_path):
    enc = Encoder(sysid=7)
    path = write_tlog(tmp_path / "a.tlog", _standard_log(enc))
    settings = IngestSettings(keep_raw=True)
    ing = Ingester(settings)
    with open_source(str(path), settings) as src:
        items = list(ing.samples(src))

    hb = _by_type(items, Heartbeat)
    assert len(hb) == 1 and hb[0].armed and hb[0].sysid == 7 and hb[0].vehicle_type == 1

    (att,) = _by_type(items, Attitude)
    assert att.t == pytest.approx(10.0)
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((0.1, -0.2, 3.0), abs=1e-7)  # float32

    (imu,) = _by_type(items, Imu)
    assert imu.t == pytest.approx(10.01)
    assert (imu.ax, imu.ay, imu.az) == pytest.approx((0.1 * G, -0.05 * G, -G), rel=1e-12)
    assert (imu.p, imu.q, imu.r) == pytest.approx((0.010, -0.020, 0.030), rel=1e-12)
    assert imu.source == "RAW_IMU"

    (asp,) = _by_type(items, Airspeed)
    # AIRSPEED carries no time: it takes the latest vehicle time (SCALED_PRESSURE at 10.020 s)
    assert asp.t == pytest.approx(10.02)
    assert asp.indicated == pytest.approx(30.0)
    rho = 54019.9 / (atm.R_AIR * 249.65)
    assert asp.conversion == "pressure"
    assert asp.tas == pytest.approx(30.0 * math.sqrt(atm.RHO0 / rho), rel=1e-5)
    assert asp.source == "AIRSPEED"

    (aoa,) = _by_type(items, AngleOfAttack)
    (ssa,) = _by_type(items, Sideslip)
    assert aoa.alpha == pytest.approx(math.radians(4.0), rel=1e-6)
    assert ssa.beta == pytest.approx(math.radians(-2.0), rel=1e-6)
    assert aoa.t == pytest.approx(10.04)

    (gv,) = _by_type(items, GroundVelocity)
    assert (gv.vn, gv.ve, gv.vd, gv.alt) == pytest.approx((12.34, -5.67, 0.89, 5000.0))

    (txt,) = _by_type(items, Text)
    assert txt.text == "PreArm: hello" and txt.severity == 4

    raws = _by_type(items, RawMessage)
    assert [r.name for r in raws] == [
        "HEARTBEAT", "ATTITUDE", "RAW_IMU", "SCALED_PRESSURE", "AIRSPEED", "AOA_SSA",
        "GLOBAL_POSITION_INT", "STATUSTEXT", "VFR_HUD",
    ]
    assert raws[1].host_time == pytest.approx(1.7e9 + 0.01, abs=2e-6)
    assert raws[1].values()["time_boot_ms"] == 10_000 and "mavpackettype" not in raws[1].values()
    assert json.loads(raws[1].data)["_sysid"] == 7  # the record as the MCAP stores it, encoded at ingest

    st = ing.stats.as_dict(sysid=7)
    assert st["sources"] == {
        "attitude": "ATTITUDE", "imu": "RAW_IMU", "airspeed": "AIRSPEED", "aoa": "AOA_SSA",
        "sideslip": "AOA_SSA", "ground_velocity": "GLOBAL_POSITION_INT",
    }
    assert st["airspeed_conversion"] == "pressure"
    assert st["counters"]["frames"] == 9
    # VFR_HUD airspeed is not used while the raw AIRSPEED source exists (ArduPilot fills VFR_HUD with an estimate)
    assert st["counters"]["not_selected"] == 1
    assert st["airspeed_flags"] == {"AIRSPEED": 2}


def test_vfr_hud_only_uses_isa_at_altitude(tmp_path):
    enc = Encoder()
    recs = [
        (1.0, enc.heartbeat()),
        (1.1, enc.msg("attitude", 5_000, 0, 0, 0, 0, 0, 0)),
        (1.2, enc.msg("vfr_hud", 40.0, 40.0, 0, 50, 5000.0 * 6356766 / (6356766 - 5000.0), 0.0)),
    ]
    ing = Ingester()
    (asp,) = _by_type(ing.process_all(open_source(str(write_tlog(tmp_path / "b.tlog", recs))).events()), Airspeed)
    assert asp.conversion == "isa" and asp.source == "VFR_HUD"
    # geopotential 5000 m: sqrt(rho0/rho) = sqrt(1.2250/0.73612) = 1.29003 (ISA table)
    assert asp.tas == pytest.approx(40.0 * 1.29003, rel=1e-4)


def test_scaled_pressure_diff_preferred_over_vfr_hud(tmp_path):
    enc = Encoder()
    q_hpa = 0.5 * atm.RHO0 * 20.0**2 / 100.0
    recs = [
        (1.0, enc.msg("attitude", 1_000, 0, 0, 0, 0, 0, 0)),
        (1.1, enc.msg("vfr_hud", 25.0, 20.0, 0, 50, 0.0, 0.0)),  # first seen, lower priority
        (1.2, enc.msg("scaled_pressure", 1_100, 1013.25, q_hpa, 1500, 0)),
        (1.3, enc.msg("vfr_hud", 26.0, 20.0, 0, 50, 0.0, 0.0)),  # now ignored
    ]
    ing = Ingester()
    asp = _by_type(ing.process_all(open_source(str(write_tlog(tmp_path / "c.tlog", recs))).events()), Airspeed)
    assert [a.source for a in asp] == ["VFR_HUD", "SCALED_PRESSURE"]
    assert asp[1].indicated == pytest.approx(20.0, rel=1e-6)
    # 15 °C at 1013.25 hPa is ISA sea level: TAS = EAS
    assert asp[1].tas == pytest.approx(20.0, rel=1e-6)
    assert ing.stats.counters["source_switch"] == 1
    assert ing.stats.sources()["airspeed"] == "SCALED_PRESSURE"


def test_named_value_float_vane_preferred_and_quaternion_attitude(tmp_path):
    enc = Encoder()
    roll, pitch, yaw = 0.3, -0.4, -2.5
    cr, sr, cp, sp, cy, sy = (math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2),
                              math.cos(yaw / 2), math.sin(yaw / 2))
    q = (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)
    recs = [
        (1.0, enc.msg("attitude_quaternion", 2_000, *q, 0, 0, 0, [0, 0, 0, 0])),
        (1.1, enc.msg("aoa_ssa", 2_010_000, 3.0, 1.0)),
        (1.2, enc.msg("named_value_float", 2_020, b"AOA", 5.0)),
        (1.3, enc.msg("named_value_float", 2_030, b"SSA", -1.5)),
        (1.4, enc.msg("aoa_ssa", 2_040_000, 3.0, 1.0)),
    ]
    ing = Ingester()
    items = list(ing.process_all(open_source(str(write_tlog(tmp_path / "d.tlog", recs))).events()))
    (att,) = _by_type(items, Attitude)
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((roll, pitch, yaw), abs=1e-6)
    assert quaternion_to_euler(1, 0, 0, 0) == (0.0, 0.0, 0.0)
    aoa = _by_type(items, AngleOfAttack)
    assert [(a.source, round(math.degrees(a.alpha), 4)) for a in aoa] == [("AOA_SSA", 3.0), ("NAMED_VALUE_FLOAT", 5.0)]
    ssa = _by_type(items, Sideslip)
    assert [(s.source, round(math.degrees(s.beta), 4)) for s in ssa] == [("AOA_SSA", 1.0), ("NAMED_VALUE_FLOAT", -1.5)]


def test_explicit_channel_mapping_and_bad_settings(tmp_path):
    enc = Encoder()
    recs = [
        (1.0, enc.msg("raw_imu", 1_000_000, 0, 0, -1000, 0, 0, 0, 0, 0, 0, 0, 0)),
        (1.1, enc.msg("scaled_imu2", 1_010, 0, 0, -990, 0, 0, 0, 0, 0, 0, 0)),
    ]
    s = IngestSettings(imu="SCALED_IMU2")
    imu = _by_type(Ingester(s).process_all(open_source(str(write_tlog(tmp_path / "e.tlog", recs))).events()), Imu)
    assert [i.source for i in imu] == ["SCALED_IMU2"] and imu[0].az == pytest.approx(-0.99 * G)
    with pytest.raises(ValueError, match="unknown source"):
        IngestSettings(airspeed="GPS_RAW_INT")
    with pytest.raises(ValueError, match="MESSAGE:HZ"):
        IngestSettings(rates_hz=("ATTITUDE",))
    with pytest.raises(IngestError, match="cannot read tlog"):
        open_source(str(tmp_path / "missing.tlog"))
    with pytest.raises(IngestError, match="unrecognised connection"):
        open_source("carrier-pigeon://x")


def test_truncated_tlog_keeps_every_complete_record(tmp_path):
    enc = Encoder()
    recs = [(1.0 + k, enc.msg("attitude", 1000 * (k + 1), 0, 0, 0, 0, 0, 0)) for k in range(20)]
    data = tlog_bytes(recs)
    p = tmp_path / "t.tlog"
    p.write_bytes(data[:-10])
    ing = Ingester()
    att = _by_type(ing.process_all(open_source(str(p)).events()), Attitude)
    assert len(att) == 19
    assert ing.stats.counters["truncated"] == 1
