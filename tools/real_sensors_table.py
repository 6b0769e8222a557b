"""False alarms per hour and faults detected, per real and simulated flight, with default settings
(README, "Real sensors").

Each flight (``NAME.tlog`` with ``NAME.truth.json`` beside it) goes through the real ingest and the
default method, as ``uavfdd replay FLIGHT.tlog --fast`` does, and is scored against its truth. A
false alarm is a healthy sensor reported faulty: an alert raised outside every fault's window (the
scoring's grace after each end included), a fault's end raised as a new fault, or an alert held past
a fault's end by more than the grace. The flights are read where they are (the shared folder, a
folder of simulated flights); nothing is copied.

Simulated flights come from ``--simulate DIR``: fault-free flights with the MEMS and the
air-data-computer sensor models, written by the simulator of the code that runs this (so the
air-data computer needs a version that has it); a version without it reads the same files.

Before against after: run it once with each version on ``PYTHONPATH`` and merge::

    python tools/real_sensors_table.py --simulate /tmp/sim-flights --minutes 20   # writes the flights
    PYTHONPATH=/path/to/before python tools/real_sensors_table.py /work/shared/flights /tmp/sim-flights --json before.json
    python tools/real_sensors_table.py /work/shared/flights /tmp/sim-flights --json after.json --before before.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

SIM = (("mems", "light"), ("mems", "moderate"), ("adc", "light"), ("adc", "moderate"), ("adc-novane", "moderate"))
"""The simulated fault-free flights: (sensor model, turbulence)."""


def write_simulated(out: Path, minutes: float, seed: int) -> None:
    """Fault-free flights of ``minutes`` per (sensor model, turbulence) into ``out`` (tlog + truth)."""
    from uavfdd.sim.vehicle import SimSettings, simulate

    out.mkdir(parents=True, exist_ok=True)
    for k, (sensors, level) in enumerate(SIM):
        path = out / f"sim_{sensors}_{level}_fault_free.tlog"
        simulate(SimSettings(turbulence=level, duration=minutes * 60.0, seed=seed + k, sensors=sensors, fast=True,
                             out=str(path)))
        print(f"wrote {path}", file=sys.stderr)


def flight_row(tlog: Path) -> dict[str, Any]:
    """One flight replayed with the default method and scored against its truth."""
    from uavfdd.benchmark import read_samples
    from uavfdd.estimator.methods import DEFAULT_METHOD
    from uavfdd.evaluate import run_estimator
    from uavfdd.scoring import GRACE_S, faults_on_boot_clock, score

    truth = json.loads(tlog.with_suffix(".truth.json").read_text())
    faults = faults_on_boot_clock(truth)
    run = run_estimator(read_samples(tlog)[0], DEFAULT_METHOD)
    res = score(faults, run.alerts, run.t, run.fault)
    t = run.t[run.t == run.t]
    hours = float(t[-1] - t[0]) / 3600.0 if t.size > 1 else math.nan
    held = sum(1 for d in res["detected"] if d.get("held"))
    raised = [a for a in run.alerts if a.get("state") == "raised"]
    return {"flight": tlog.stem, "hours": hours, "alerts": len(raised),
            "false_alarms": res["false_alarms"] + held,  # end alerts are among false_alarms
            "faults": len(faults), "detected": sum(1 for d in res["detected"] if d["detected"]),
            "delays_s": [d["delay_s"] for d in res["detected"]], "grace_s": GRACE_S, "errors": run.errors}


def _cell(r: dict[str, Any] | None) -> str:
    if r is None:
        return "– | –"
    per_h = r["false_alarms"] / r["hours"] if r["hours"] and r["hours"] > 0 else math.nan
    det = f"{r['detected']}/{r['faults']}" if r["faults"] else "–"
    return f"{r['false_alarms']} ({per_h:.1f}/h) | {det}"


def table(after: list[dict[str, Any]], before: list[dict[str, Any]] | None) -> str:
    """The markdown table: per flight its length, and before/after false alarms (per hour) and faults detected."""
    prev = {r["flight"]: r for r in before or []}
    lines = ["| flight | min estimating | false alarms before (per h) | faults detected before | false alarms after (per h)"
             " | faults detected after |", "|---|---|---|---|---|---|"]
    for r in after:
        lines.append(f"| {r['flight']} | {r['hours'] * 60:.0f} | {_cell(prev.get(r['flight']))} | {_cell(r)} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("folders", nargs="*", type=Path, help="folders of NAME.tlog + NAME.truth.json")
    p.add_argument("--simulate", type=Path, metavar="DIR", help="write the simulated fault-free flights here and stop")
    p.add_argument("--minutes", type=float, default=20.0, help="minutes per simulated flight (default 20)")
    p.add_argument("--seed", type=int, default=14)
    p.add_argument("--json", type=Path, help="write the rows here")
    p.add_argument("--before", type=Path, help="rows of the version before (its --json) for the table")
    a = p.parse_args(argv)
    if a.simulate is not None:
        write_simulated(a.simulate, a.minutes, a.seed)
        return 0
    rows = []
    for folder in a.folders:
        for tlog in sorted(folder.glob("*.tlog")):
            if not tlog.with_suffix(".truth.json").is_file():
                print(f"skipped {tlog}: no truth file beside it", file=sys.stderr)
                continue
            rows.append(flight_row(tlog))
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    if a.json is not None:
        a.json.write_text(json.dumps(rows, indent=1))
    before = json.loads(a.before.read_text()) if a.before is not None else None
    print(table(rows, before))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
