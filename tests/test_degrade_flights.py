"""tools/degrade_flights.py: the degraded copies of a flight keep the frames they say they keep."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest
from helpers_mavlink import Encoder, write_tlog

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("degrade_flights", ROOT / "tools" / "degrade_flights.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _flight(path: Path, seconds: float = 130.0) -> Path:
    enc = Encoder()
    rec = []
    for k in range(int(seconds * 50)):
        t = 100.0 + k / 50.0
        ms = int(k * 20)
        rec.append((t, enc.msg("raw_imu", ms * 1000, 0, 0, -1000, 0, 0, 0, 0, 0, 0)))
        if k % 5 == 0:
            rec.append((t, enc.msg("vfr_hud", 20.0, 20.0, 0, 50, 100.0, 0.0)))
        if k % 10 == 0:
            rec.append((t, enc.msg("global_position_int", ms, 0, 0, 100000, 100000, 2000, 0, 0, 0)))
    return write_tlog(path, rec)


def test_variants_keep_what_they_say(tool, tmp_path):
    frames = tool.read_frames(_flight(tmp_path / "f.tlog"))
    n = len(frames)
    kinds = {k: sum(1 for f in frames if f[1] == k) for k in ("RAW_IMU", "VFR_HUD", "GLOBAL_POSITION_INT")}
    got = dict(tool.variants(frames, seed=3))
    assert set(got) == {"loss10", "loss30", "imu_loss10", "burst3s", "late35", "late60", "air_half", "imu_half",
                        "gps_third", "air_gap20"}
    for name, p in (("loss10", 0.1), ("loss30", 0.3)):  # binomial: within 4σ
        assert abs(len(got[name]) - (1 - p) * n) < 4 * math.sqrt(n * p * (1 - p))
    assert [f for f in frames if f[1] != "RAW_IMU"] == [f for f in got["imu_loss10"] if f[1] != "RAW_IMU"]
    assert 0.85 * kinds["RAW_IMU"] < sum(1 for f in got["imu_loss10"] if f[1] == "RAW_IMU") < 0.95 * kinds["RAW_IMU"]
    t0 = frames[0][0]
    assert all((f[0] - t0) % 60.0 >= 3.0 for f in got["burst3s"])
    assert len(got["burst3s"]) == sum(1 for f in frames if (f[0] - t0) % 60.0 >= 3.0) < n
    assert got["late35"] == frames[int(0.35 * n):] and got["late60"] == frames[int(0.6 * n):]
    assert sum(1 for f in got["air_half"] if f[1] == "VFR_HUD") == math.ceil(kinds["VFR_HUD"] / 2)
    assert sum(1 for f in got["imu_half"] if f[1] == "RAW_IMU") == math.ceil(kinds["RAW_IMU"] / 2)
    assert sum(1 for f in got["gps_third"] if f[1] == "GLOBAL_POSITION_INT") == math.ceil(kinds["GLOBAL_POSITION_INT"] / 3)
    mid = t0 + 0.5 * (frames[-1][0] - t0)
    assert not [f for f in got["air_gap20"] if f[1] == "VFR_HUD" and mid <= f[0] < mid + 20.0]
    assert len(got["air_gap20"]) == n - 200  # 20 s of 10 Hz VFR_HUD


def test_written_copy_reads_back_frame_for_frame(tool, tmp_path):
    frames = tool.read_frames(_flight(tmp_path / "f.tlog", 20.0))
    kept = dict(tool.variants(frames, seed=1))["loss30"]
    tool.write_frames(tmp_path / "g.tlog", kept)
    back = tool.read_frames(tmp_path / "g.tlog")
    assert [(round(t, 6), k, b) for t, k, b in back] == [(round(t, 6), k, b) for t, k, b in kept]


def test_cli_copies_the_truth(tool, tmp_path):
    f = _flight(tmp_path / "f.tlog", 10.0)
    f.with_suffix(".truth.json").write_text('{"boot_offset_s": 0, "faults": []}')
    assert tool.main([str(f), "--out", str(tmp_path / "out")]) == 0
    outs = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert "f__loss10.tlog" in outs and "f__loss10.truth.json" in outs and len(outs) == 20
