"""Ingest throughput benchmark: ``python -m uavfdd.ingest.bench [--frames N] [--json]``.

Builds a synthetic ArduPilot-like stream in memory (ATTITUDE, RAW_IMU, AIRSPEED, AOA_SSA, …), then
times framing + conversion to samples, clean and with 10 % of frames corrupted.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .ingester import Ingester
from .links import BytesSource
from .settings import IngestSettings


class _Null:
    def write(self, b: bytes) -> None:
        pass


def synthetic_stream(n_frames: int, corrupt_fraction: float = 0.0, seed: int = 0) -> bytes:
    """``n_frames`` MAVLink 2 frames at ArduPilot-like relative rates; a fraction bit-flipped."""
    rng = np.random.default_rng(seed)
    mav = mavlink.MAVLink(_Null(), srcSystem=1, srcComponent=1)
    out = bytearray()
    k = 0
    ms = 1000
    while k < n_frames:
        ms += 20
        batch = [
            mav.attitude_encode(ms, 0.1, 0.05, 1.0, 0.01, 0.02, 0.03),
            mav.raw_imu_encode(ms * 1000, 10, -20, -1000, 1, 2, 3, 0, 0, 0, 0, 0),
        ]
        if ms % 100 == 0:
            batch += [mav.airspeed_encode(0, 25.0, 1500, 3.9, 2), mav.vfr_hud_encode(25, 24, 90, 50, 100, 0),
                      mav.scaled_pressure_encode(ms, 1000.0, 3.8, 1500, 0)]
        if ms % 60 == 0:
            batch.append(mav.aoa_ssa_encode(ms * 1000, 3.0, 0.5))
        for m in batch:
            f = bytearray(m.pack(mav))
            mav.seq = (mav.seq + 1) % 256
            if corrupt_fraction and rng.random() < corrupt_fraction:
                f[int(rng.integers(0, len(f)))] ^= 1 << int(rng.integers(0, 8))
            out += f
            k += 1
    return bytes(out)


def benchmark(n_frames: int = 50_000, seed: int = 0) -> dict[str, float]:
    """Frames per second through FrameParser + Ingester, clean and with 10 % corrupted frames."""
    res: dict[str, float] = {"frames": float(n_frames)}
    for label, frac in (("clean", 0.0), ("corrupt10", 0.1)):
        data = synthetic_stream(n_frames, frac, seed)
        ing = Ingester(IngestSettings())
        t0 = time.perf_counter()
        n_samples = sum(1 for _ in ing.samples(BytesSource(data, chunk=4096)))
        dt = time.perf_counter() - t0
        res[f"{label}_frames_per_s"] = n_frames / dt
        res[f"{label}_samples"] = float(n_samples)
        res[f"{label}_us_per_frame"] = dt / n_frames * 1e6
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=50_000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    res = benchmark(args.frames)
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:28s} {v:12.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
