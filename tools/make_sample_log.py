"""Regenerate ``logs/sample.tlog`` and ``logs/sample.truth.json`` deterministically.

uav profile, light turbulence, 120 s, airspeed bias +5 m/s over 40–60 s and a stuck AoA vane over
80–100 s, seed 1 — two faults the default method catches, so ``uavfdd replay logs/sample.tlog`` and
``uavfdd review logs/sample.tlog`` show something out of the box. Run from the repository root:
``python tools/make_sample_log.py``.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from uavfdd.sim.faults import parse_fault
from uavfdd.sim.vehicle import SimSettings, simulate

SAMPLE = SimSettings(
    profile="uav",
    turbulence="light",
    duration=120.0,
    seed=1,
    faults=(parse_fault("airspeed:bias:40:60:5"), parse_fault("aoa:stuck:80:100")),
)


def main(out_dir: str = "logs") -> int:
    out = Path(out_dir) / "sample.tlog"
    settings = dataclasses.replace(SAMPLE, out=str(out))
    result = simulate(settings)
    print(f"{result.tlog}: {result.messages} messages, {out.stat().st_size / 1e6:.2f} MB; {result.truth_file}")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
