"""Regenerate ``logs/sample.tlog`` and ``logs/sample.truth.json`` deterministically.

uav profile, moderate turbulence, 120 s, airspeed bias +4 m/s over 40–60 s and AoA bias +3° over
80–95 s, seed 1. Run from the repository root: ``python tools/make_sample_log.py``.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from uavfdd.sim.faults import parse_fault
from uavfdd.sim.vehicle import SimSettings, simulate

SAMPLE = SimSettings(
    profile="uav",
    turbulence="moderate",
    duration=120.0,
    seed=1,
    faults=(parse_fault("airspeed:bias:40:60:4"), parse_fault("aoa:bias:80:95:3")),
)


def main(out_dir: str = "logs") -> int:
    out = Path(out_dir) / "sample.tlog"
    settings = dataclasses.replace(SAMPLE, out=str(out))
    result = simulate(settings)
    print(f"{result.tlog}: {result.messages} messages, {out.stat().st_size / 1e6:.2f} MB; {result.truth_file}")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
