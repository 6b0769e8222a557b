"""Vehicle time: reboots, duplicates, out-of-order, mixed rates, several vehicles, bad values."""

from __future__ import annotations

import math

import numpy as np
from helpers_mavlink import Encoder

from uavfdd.ingest import BytesSource, Ingester, IngestSettings
from uavfdd.samples import Airspeed, AngleOfAttack, Attitude, Heartbeat, Imu, RawMessage, Reboot, Sideslip


def run(frames: list[bytes], settings: IngestSettings | None = None) -> tuple[list, Ingester]:
    ing = Ingester(settings)
    return list(ing.samples(BytesSource(b"".join(frames)))), ing


def att(enc: Encoder, ms: int, roll: float = 0.0) -> bytes:
    return enc.msg("attitude", ms, roll, 0, 0, 0, 0, 0)


def test_reboot_emits_reboot_and_resets():
    enc = Encoder()
    frames = [att(enc, ms) for ms in (100_000, 100_020, 100_040)]
    frames += [att(enc, 100_030)]  # 10 ms back: out of order, dropped
    frames += [att(enc, 100_040)]  # exact duplicate, dropped
    frames += [att(enc, ms) for ms in (500, 520)]  # boot time restarts: reboot
    items, ing = run(frames)
    reb = [x for x in items if isinstance(x, Reboot)]
    assert len(reb) == 1 and reb[0].t == 0.5 and reb[0].previous_t == 100.04
    atts = [x for x in items if isinstance(x, Attitude)]
    assert [a.t for a in atts] == [100.0, 100.02, 100.04, 0.5, 0.52]
    # the reboot comes right before the first sample of the new boot
    i = items.index(reb[0])
    assert isinstance(items[i + 1], Attitude) and items[i + 1].t == 0.5
    c = ing.stats.counters
    assert (c["reboot"], c["out_of_order"], c["duplicate"]) == (1, 1, 1)


def test_sysid_separation_and_filter():
    a, b = Encoder(sysid=1), Encoder(sysid=2)
    gcs = Encoder(sysid=255, compid=190)
    frames = [gcs.msg("heartbeat", 6, 8, 0, 0, 4), a.heartbeat(), b.heartbeat(armed=True)]
    for k in range(5):
        frames += [att(a, 1000 + 20 * k, 0.1), att(b, 900_000 + 20 * k, 0.2)]
    items, ing = run(frames)
    atts = [x for x in items if isinstance(x, Attitude)]
    assert sorted({(x.sysid, round(x.roll, 3)) for x in atts}) == [(1, 0.1), (2, 0.2)]
    assert len(atts) == 10
    assert not [x for x in items if isinstance(x, Reboot)]  # the two clocks never mix
    hbs = [x for x in items if isinstance(x, Heartbeat)]
    assert [(h.sysid, h.armed) for h in hbs] == [(1, False), (2, True)]
    assert set(ing.stats.vehicles) == {1, 2}
    assert ing.stats.counters["gcs_heartbeat"] == 1
    items, ing = run(frames, IngestSettings(sysid=2))
    assert {x.sysid for x in items} == {2}
    assert ing.stats.counters["filtered_sysid"] == 7  # GCS + vehicle 1 heartbeats, 5 attitudes


def test_other_components_ignored_for_data():
    ap, gimbal = Encoder(sysid=1, compid=1), Encoder(sysid=1, compid=154)
    frames = [ap.heartbeat(), gimbal.msg("heartbeat", 26, 8, 0, 0, 4), att(ap, 1000, 0.1), att(gimbal, 1010, 0.9)]
    items, ing = run(frames)
    assert [round(x.roll, 3) for x in items if isinstance(x, Attitude)] == [0.1]
    assert ing.stats.counters["other_component"] == 1
    assert ing.stats.vehicles[1]["compid"] == 1


def test_raw_records_keep_the_source_component():
    """The record of every message says which component sent it (the gimbal's too, though its data is ignored)."""
    ap, gimbal = Encoder(sysid=1, compid=1), Encoder(sysid=1, compid=154)
    frames = [ap.heartbeat(), att(ap, 1000, 0.1), att(gimbal, 1010, 0.9)]
    items, _ = run(frames, IngestSettings(keep_raw=True))
    raw = [(x.name, x.compid) for x in items if isinstance(x, RawMessage)]
    assert raw == [("HEARTBEAT", 1), ("ATTITUDE", 1), ("ATTITUDE", 154)]


def test_mixed_rates_each_sample_from_exactly_one_message():
    """Attitude 50 Hz, IMU 25 Hz, AoA 20 Hz, airspeed 10 Hz: no held value is ever yielded twice."""
    enc = Encoder()
    rng = np.random.default_rng(3)
    frames: list[bytes] = []
    expected = {"att": [], "imu": [], "aoa": [], "asp": []}
    for ms in range(1000, 11000, 20):  # 10 s
        r = float(rng.normal(0, 0.1))
        frames.append(att(enc, ms, r))
        expected["att"].append((ms / 1000, r))
        if ms % 40 == 0:
            frames.append(enc.msg("scaled_imu", ms + 1, 0, 0, -1000, int(ms % 7), 0, 0, 0, 0, 0, 0))
            expected["imu"].append(ms + 1)
        if ms % 50 == 0:
            a = float(rng.uniform(-5, 5))
            frames.append(enc.msg("aoa_ssa", (ms + 2) * 1000, a, 0.5))
            expected["aoa"].append(a)
        if ms % 100 == 0:
            v = float(rng.uniform(15, 30))
            frames.append(enc.msg("airspeed", 0, v, 0, 0, 2))
            expected["asp"].append(v)
    items, ing = run(frames)
    atts = [x for x in items if isinstance(x, Attitude)]
    assert len(atts) == len(expected["att"])
    np.testing.assert_allclose([a.roll for a in atts], [r for _, r in expected["att"]], atol=1e-7)
    imus = [x for x in items if isinstance(x, Imu)]
    assert [round(i.t * 1000) for i in imus] == expected["imu"]
    aoas = [x for x in items if isinstance(x, AngleOfAttack)]
    np.testing.assert_allclose([math.degrees(a.alpha) for a in aoas], expected["aoa"], atol=1e-5)
    ssas = [x for x in items if isinstance(x, Sideslip)]
    assert len(ssas) == len(expected["aoa"])
    asps = [x for x in items if isinstance(x, Airspeed)]
    np.testing.assert_allclose([a.indicated for a in asps], expected["asp"], atol=1e-5)
    for kind in (Attitude, Imu, AngleOfAttack, Airspeed):
        ts = [x.t for x in items if isinstance(x, kind)]
        assert all(b >= a for a, b in zip(ts, ts[1:], strict=False)), kind
    c = ing.stats.counters
    assert c["frames"] == len(frames)
    assert c["samples"] == len(atts) + len(imus) + len(aoas) + len(ssas) + len(asps)


def test_nan_inf_and_absurd_values_counted_and_dropped():
    enc = Encoder()
    frames = [
        att(enc, 1000),
        enc.msg("airspeed", 0, 900.0, 0, 0, 2),  # absurd
        enc.msg("airspeed", 0, float("nan"), 0, 0, 2),  # NaN
        enc.msg("aoa_ssa", 1_010_000, 80.0, 0.0),  # AoA absurd, sideslip fine
        enc.msg("attitude", 1020, float("inf"), 0, 0, 0, 0, 0),
        enc.msg("scaled_imu", 1030, 0, 0, -30000, 0, 0, 0, 0, 0, 0, 0),  # 30 g
        enc.msg("airspeed", 0, 22.0, 0, 0, 2),
    ]
    items, ing = run(frames)
    assert [type(x).__name__ for x in items] == ["Attitude", "Sideslip", "Airspeed"]
    c = ing.stats.counters
    assert (c["nan"], c["absurd"]) == (2, 3)
    assert ing.stats.dropped["absurd:AIRSPEED"] == 1 and ing.stats.dropped["absurd:AOA_SSA"] == 1


def test_untimed_before_any_time_and_untimed_duplicates():
    enc = Encoder()
    asp = enc.frame("airspeed", 0, 20.0, 0, 0, 2)
    frames = [asp, att(enc, 2000), asp, asp, att(enc, 2020), asp]
    items, ing = run(frames)
    asps = [x for x in items if isinstance(x, Airspeed)]
    assert [a.t for a in asps] == [2.0, 2.02]
    c = ing.stats.counters
    assert (c["no_time"], c["duplicate"]) == (1, 1)


def test_epoch_time_usec_is_not_boot_time():
    enc = Encoder()
    frames = [att(enc, 5000), enc.msg("gps_raw_int", 1_700_000_000_000_000, 3, 0, 0, 100_000, 0, 0, 1000, 9000, 10, 0, 0, 0, 0, 0, 0)]
    items, ing = run(frames)
    (gv,) = [x for x in items if type(x).__name__ == "GroundVelocity"]
    assert gv.t == 5.0 and abs(gv.vn) < 1e-9 and abs(gv.ve - 10.0) < 1e-9 and math.isnan(gv.vd)
    assert ing.stats.counters["reboot"] == 0


def test_zero_time_means_unknown_not_reboot():
    enc = Encoder()
    frames = [att(enc, 50_000), enc.msg("gps_raw_int", 0, 3, 0, 0, 0, 0, 0, 500, 0, 8, 0, 0, 0, 0, 0, 0), att(enc, 50_020)]
    items, ing = run(frames)
    assert ing.stats.counters["reboot"] == 0
    assert [x.t for x in items if type(x).__name__ == "GroundVelocity"] == [50.0]


def test_settings_from_config_loader():
    from uavfdd.config import ConfigError, load

    s = load(IngestSettings, "ingest", {"ingest": {"airspeed": "AIRSPEED", "rates_hz": ["ATTITUDE:40"]}},
             overrides={"sysid": 3}, environ={"UAVFDD_INGEST_KEEP_RAW": "true", "UAVFDD_INGEST_AOA_NAME": "VANE_A"})
    assert (s.airspeed, s.rates(), s.sysid, s.keep_raw, s.aoa_name) == ("AIRSPEED", {"ATTITUDE": 40.0}, 3, True, "VANE_A")
    import pytest

    with pytest.raises(ConfigError):
        load(IngestSettings, "ingest", {"ingest": {"airpseed": "x"}})
