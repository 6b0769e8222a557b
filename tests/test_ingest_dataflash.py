"""DataFlash .bin logs (written here in the binary format pymavlink's DFReader reads) → samples."""

from __future__ import annotations

import math

import pytest
from helpers_mavlink import DataFlashWriter

from uavfdd import atmosphere as atm
from uavfdd.ingest import Ingester, IngestError, IngestSettings, open_source
from uavfdd.samples import Airspeed, AngleOfAttack, Attitude, Imu, RawMessage, Reboot, Sideslip


def _log(tmp_path, n=50, reboot_at=None, garbage=False):
    w = DataFlashWriter().standard_formats()
    p, temp = atm.isa(1000.0)[:2]
    for k in range(n):
        t_us = 20_000_000 + 20_000 * k
        if reboot_at is not None and k >= reboot_at:
            t_us = 1_000_000 + 20_000 * (k - reboot_at)
        w.record("IMU", TimeUS=t_us, I=0, GyrX=0.01 * k, GyrY=-0.02, GyrZ=0.03, AccX=0.5, AccY=-0.25, AccZ=-9.8)
        w.record("ATT", TimeUS=t_us + 1, DesRoll=0, Roll=10.5, DesPitch=0, Pitch=-3.25, DesYaw=0, Yaw=270.0)
        if k % 5 == 0:
            w.record("BARO", TimeUS=t_us + 2, I=0, Alt=1000.0, Press=p, Temp=temp - 273.15)
            w.record("ARSP", TimeUS=t_us + 3, I=0, Airspeed=25.0, DiffPress=382.8, Temp=20.0)
            w.record("AOA", TimeUS=t_us + 4, AOA=4.5, SSA=-1.25)
        if garbage and k == n // 2:
            w.data += b"\x00\xff" * 37 + b"\xa3\x95"  # corruption between records
    return w.save(tmp_path / "log.bin")


def test_dataflash_round_trip(tmp_path):
    path = _log(tmp_path)
    ing = Ingester(IngestSettings(keep_raw=True))
    with open_source(str(path), ing.settings) as src:
        items = list(ing.samples(src))
    imu = [x for x in items if isinstance(x, Imu)]
    assert len(imu) == 50 and imu[0].t == pytest.approx(20.0)
    assert (imu[3].ax, imu[3].ay, imu[3].az, imu[3].p, imu[3].q, imu[3].r) == pytest.approx(
        (0.5, -0.25, -9.8, 0.03, -0.02, 0.03), rel=1e-6)
    att = [x for x in items if isinstance(x, Attitude)]
    assert len(att) == 50
    # ATT is logged in centidegrees; DFReader scales to degrees; 270° wraps to −90°
    assert (att[0].roll, att[0].pitch, att[0].yaw) == pytest.approx(
        (math.radians(10.5), math.radians(-3.25), math.radians(-90.0)), abs=1e-9)
    asp = [x for x in items if isinstance(x, Airspeed)]
    assert len(asp) == 10 and asp[0].source == "ARSP" and asp[0].conversion == "pressure"
    # BARO gives ISA 1000 m: rho = 1.1116 kg/m³ (table)
    assert asp[0].tas == pytest.approx(25.0 * math.sqrt(1.2250 / 1.1116), rel=2e-4)
    aoa = [x for x in items if isinstance(x, AngleOfAttack)]
    ssa = [x for x in items if isinstance(x, Sideslip)]
    assert len(aoa) == len(ssa) == 10
    assert aoa[0].alpha == pytest.approx(math.radians(4.5), rel=1e-6)
    assert ssa[0].beta == pytest.approx(math.radians(-1.25), rel=1e-6)
    assert {x.sysid for x in imu} == {1}
    raws = [x for x in items if isinstance(x, RawMessage)]
    assert {r.name for r in raws} >= {"IMU", "ATT", "ARSP", "AOA", "BARO"}
    assert ing.stats.sources(1) == {"imu": "IMU", "attitude": "ATT", "airspeed": "ARSP", "aoa": "AOA", "sideslip": "AOA"}


def test_dataflash_reboot_and_corruption(tmp_path):
    path = _log(tmp_path, n=40, reboot_at=30, garbage=True)
    ing = Ingester()
    items = list(ing.samples(open_source(str(path))))
    assert len([x for x in items if isinstance(x, Reboot)]) == 1
    imu_t = [x.t for x in items if isinstance(x, Imu)]
    assert len(imu_t) == 40
    assert ing.stats.counters["reboot"] == 1


def test_dataflash_truncated_and_missing(tmp_path):
    path = _log(tmp_path, n=20)
    data = path.read_bytes()
    path.write_bytes(data[:-7])
    items = list(Ingester().samples(open_source(str(path))))
    assert len([x for x in items if isinstance(x, Imu)]) >= 19
    with pytest.raises(IngestError, match="no such DataFlash log"):
        open_source(str(tmp_path / "nope.bin"))


def test_dataflash_garbage_is_counted_not_printed(tmp_path, capfd):
    """DFReader prints a line per bad byte while indexing; those become one counted junk record."""
    path = _log(tmp_path, n=40)
    data = path.read_bytes()
    junk = bytes(range(7, 207))  # 200 bytes with no 0xA3 0x95 record header in them
    bad = tmp_path / "junk.bin"
    bad.write_bytes(data[:600] + junk + data[600:])
    ing = Ingester()
    items = list(ing.samples(open_source(str(bad))))
    out, err = capfd.readouterr()
    assert "bad header" not in out + err
    assert ing.stats.counters["junk"] >= 1 and ing.stats.counters["junk_bytes"] >= 200
    # the records after the junk are still read (one IMU record may be cut by the insertion)
    assert len([x for x in items if isinstance(x, Imu)]) >= 39
