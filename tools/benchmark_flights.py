"""Write a folder of simulated flights with truth files for ``uavfdd benchmark`` (README, "Side by side
with the autopilots").

Airspeed faults on the small-UAV profile (vanes on, manoeuvres on), in light and moderate
turbulence: bias steps of ±3, +5, +8 and +12 m/s (40 s each), a stuck pitot and a −0.1 m/s per s
ramp (60 s each), from 60 s of a 150 s flight, and fault-free minutes per level. Sizes around the
autopilots' thresholds (PX4 integrates above 5 m/s; ArduPilot's gate is 5σ of a ≈1.5 m/s
innovation) show the smallest fault each method detects. Deterministic in ``--seed``.

    python tools/benchmark_flights.py bench-flights && uavfdd benchmark bench-flights --out bench
"""

from __future__ import annotations

import argparse
from pathlib import Path

from uavfdd.sim.faults import Fault
from uavfdd.sim.vehicle import SimSettings, simulate

T_ON, STEP_S, SLOW_S, FLIGHT_S = 60.0, 40.0, 60.0, 150.0
STEPS = (3.0, -3.0, 5.0, 8.0, 12.0)


def flights(fault_free_min: float) -> list[tuple[str, str, float, tuple[Fault, ...]]]:
    """``(name, turbulence, duration s, faults)`` of the set."""
    out = []
    for level in ("light", "moderate"):
        for b in STEPS:
            out.append((f"{level}_bias_{b:+g}", level, FLIGHT_S, (Fault("airspeed", "bias", T_ON, T_ON + STEP_S, b),)))
        out.append((f"{level}_stuck", level, FLIGHT_S, (Fault("airspeed", "stuck", T_ON, T_ON + SLOW_S, 0.0),)))
        out.append((f"{level}_ramp", level, FLIGHT_S, (Fault("airspeed", "ramp", T_ON, T_ON + SLOW_S, -0.1),)))
        if fault_free_min > 0:
            out.append((f"{level}_fault_free", level, fault_free_min * 60.0, ()))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", help="folder to write NAME.tlog + NAME.truth.json into")
    p.add_argument("--seed", type=int, default=19)
    p.add_argument("--fault-free-minutes", type=float, default=20.0, help="per turbulence level (default 20)")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for i, (name, level, duration, faults) in enumerate(flights(args.fault_free_minutes)):
        simulate(SimSettings(profile="uav", turbulence=level, duration=duration, seed=args.seed * 1000 + i,
                             faults=faults, manoeuvres=True, out=str(out / f"{name}.tlog")))
        print(f"{name}: {duration:g} s, {len(faults)} fault(s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
