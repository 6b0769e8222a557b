"""Degraded copies of real flights, as real links and ground stations deliver them (README, "Lost samples").

    python tools/degrade_flights.py ../shared/flights/*.tlog --out /tmp/degraded
    python tools/real_sensors_table.py /tmp/degraded --json after.json

Each ``NAME.tlog`` (with ``NAME.truth.json`` beside it, copied alongside) becomes ``NAME__VARIANT.tlog``
per variant, the frames kept byte for byte with their tlog times:

- ``loss10``, ``loss30``: every frame lost with probability 0.1 / 0.3 (a lossy radio);
- ``imu_loss10``: only the IMU frames (``RAW_IMU``, ``SCALED_IMU*``, ``HIGHRES_IMU``) lost with 0.1;
- ``burst3s``: every frame lost for 3 s of every 60 s of log time (a link that drops and comes back);
- ``late35``, ``late60``: the log starts 35 % / 60 % of the way in (a monitor started in flight);
- ``air_half``, ``imu_half``: every other air-data / IMU frame (a ground station's lower stream rates);
- ``gps_third``: one ``GLOBAL_POSITION_INT`` of every three;
- ``air_gap20``: no air-data frame for 20 s in the middle of the log.

The losses are seeded (``--seed``), so every version reads the same copies. Score them with
``tools/real_sensors_table.py``: a flight without faults should raise nothing, and a flight with
faults should raise nothing on its healthy sensors.
"""

from __future__ import annotations

import argparse
import random
import shutil
import struct
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

AIR = frozenset({"VFR_HUD", "SCALED_PRESSURE", "AOA_SSA", "AIRSPEED"})
IMU = frozenset({"RAW_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "HIGHRES_IMU"})

Frame = tuple[float, str, bytes]
"""(tlog time in s, message type, the frame's bytes)."""


def read_frames(path: Path) -> list[Frame]:
    """Every frame pymavlink decodes from a tlog, with its tlog time (bad frames are left out)."""
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(path))
    out: list[Frame] = []
    try:
        while (msg := m.recv_match()) is not None:
            if msg.get_type() != "BAD_DATA":
                out.append((float(msg._timestamp), msg.get_type(), bytes(msg.get_msgbuf())))
    finally:
        m.close()
    return out


def write_frames(path: Path, frames: list[Frame]) -> None:
    """A tlog: each frame after its time as a big-endian 64-bit count of µs."""
    with open(path, "wb") as fh:
        for t, _, buf in frames:
            fh.write(struct.pack(">Q", int(round(t * 1e6))) + buf)


def _every(frames: list[Frame], kinds: frozenset[str], k: int) -> list[Frame]:
    """One frame of every ``k`` of the types ``kinds`` (counted per type), every other frame kept."""
    seen: dict[str, int] = {}
    out = []
    for f in frames:
        if f[1] in kinds:
            seen[f[1]] = seen.get(f[1], 0) + 1
            if (seen[f[1]] - 1) % k:
                continue
        out.append(f)
    return out


def variants(frames: list[Frame], seed: int) -> Iterator[tuple[str, list[Frame]]]:
    """Each variant's name and its frames (see the module's docstring)."""
    if not frames:
        return
    t0, t1, n = frames[0][0], frames[-1][0], len(frames)

    def lost(p: float, kinds: frozenset[str] | None = None) -> list[Frame]:
        r = random.Random(seed)
        return [f for f in frames if (kinds is not None and f[1] not in kinds) or r.random() >= p]

    mid = t0 + 0.5 * (t1 - t0)
    made: list[tuple[str, Callable[[], list[Frame]]]] = [
        ("loss10", lambda: lost(0.1)),
        ("loss30", lambda: lost(0.3)),
        ("imu_loss10", lambda: lost(0.1, IMU)),
        ("burst3s", lambda: [f for f in frames if (f[0] - t0) % 60.0 >= 3.0]),
        ("late35", lambda: frames[int(0.35 * n):]),
        ("late60", lambda: frames[int(0.60 * n):]),
        ("air_half", lambda: _every(frames, AIR, 2)),
        ("imu_half", lambda: _every(frames, IMU, 2)),
        ("gps_third", lambda: _every(frames, frozenset({"GLOBAL_POSITION_INT"}), 3)),
        ("air_gap20", lambda: [f for f in frames if not (f[1] in AIR and mid <= f[0] < mid + 20.0)]),
    ]
    for name, make in made:
        yield name, make()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("tlogs", nargs="+", type=Path, help="NAME.tlog files (a NAME.truth.json beside each is copied)")
    p.add_argument("--out", type=Path, required=True, help="folder for the degraded copies")
    p.add_argument("--seed", type=int, default=1, help="seed of the random losses (default 1)")
    a = p.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    for tlog in a.tlogs:
        truth = tlog.with_suffix(".truth.json")
        frames = read_frames(tlog)
        for name, kept in variants(frames, a.seed):
            out = a.out / f"{tlog.stem}__{name}.tlog"
            write_frames(out, kept)
            if truth.is_file():
                shutil.copy(truth, out.with_suffix(".truth.json"))
            print(f"{out}: {len(kept)} of {len(frames)} frames", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
