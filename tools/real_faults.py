"""Faults injected into the real flights, replayed with default settings and scored (README, "Faults on
real flights").

Each case is a real flight of ``FOLDER`` (``citation_ref.tlog``, ``sitl_nofault.tlog``) with one fault
written into its air data by ``uavfdd inject`` (:func:`uavfdd.sim.inject.inject_tlog`), times in the
vehicle's boot seconds. Each faulty log goes through the real ingest and the default method, as
``uavfdd replay OUT.tlog --fast`` does, and is scored against its truth: detected or not, the delay,
the alerts raised, and the false alarms (a healthy sensor reported faulty, a fault's end raised, an
alert held past the end by more than the grace). The injected logs go to a temporary folder.

Before against after: write the faulty logs once, score them with each version and merge::

    python tools/real_faults.py /work/shared/flights --keep /tmp/real-faults --json after.json
    PYTHONPATH=/path/to/before python tools/real_faults.py --injected /tmp/real-faults --json before.json
    python tools/real_faults.py --injected /tmp/real-faults --json after.json --before before.json

``--without-vanes`` replays each case without its AoA and sideslip frames, as an airspeed-only
vehicle (README, "Vehicles without vanes"); ``--only sitl_nofault`` keeps one flight's cases.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

CASES = (
    ("sitl_nofault", "airspeed:ramp:120:200:-0.1"),
    ("sitl_nofault", "airspeed:icing:150:200:0.0045"),
    ("sitl_nofault", "airspeed:blocked:150:200:2:0.65"),
    ("sitl_nofault", "airspeed:blocked:150:200:2:0.81"),
    ("sitl_nofault", "airspeed:blocked:105:125:2:0.65"),
    ("sitl_nofault", "airspeed:ramp:100:160:-0.1"),
    ("citation_ref", "airspeed:ramp:2600:2700:-0.1"),
    ("citation_ref", "airspeed:blocked:2800:2860:2:0.65"),
    ("citation_ref", "airspeed:bias:2400:2430:3"),
    ("citation_ref", "aoa:bias:2450:2480:1.5"),
)
"""(flight, fault spec): ramps, icing and SITL-like blockages in the SITL loiter (two of them early in it,
when sitl_stuck10's pitot stuck); the same and steps on the Citation II."""


def case_name(k: int, flight: str) -> str:
    return f"case{k}_{flight}"


def inject_case(folder: Path, k: int, flight: str, spec: str, out_dir: Path) -> Path:
    """Write case ``k``'s faulty log and its truth into ``out_dir``."""
    from uavfdd.sim.faults import parse_fault
    from uavfdd.sim.inject import inject_tlog, truth_document
    from uavfdd.sim.vehicle import truth_file_path

    faults = [parse_fault(spec)]
    out = out_dir / f"{case_name(k, flight)}.tlog"
    inject_tlog(folder / f"{flight}.tlog", out, faults)
    truth_file_path(out).write_text(json.dumps(truth_document(folder / f"{flight}.tlog", faults, 0), indent=1))
    return out


VANE_MESSAGES = ("AOA_SSA",)
VANE_NAMES = ("AOA", "SSA")
"""What ``--without-vanes`` drops: the vane messages, and NAMED_VALUE_FLOAT of these names."""


def without_vanes(log: Path, out: Path) -> int:
    """Copy tlog ``log`` to ``out`` without its vane frames (an airspeed-only vehicle), through the
    tlog reader and writer of ``uavfdd inject``: every other frame keeps its bytes and its host
    timestamp; records that do not decode are dropped. Returns the number of vane frames dropped."""
    from uavfdd.sim.inject import InjectReport, _read, _write

    frames, _ = _read(log)
    kept = [fr for fr in frames if not (fr.msg.get_type() in VANE_MESSAGES or (
        fr.msg.get_type() == "NAMED_VALUE_FLOAT" and fr.msg.name.strip("\x00") in VANE_NAMES))]
    _write(out, kept, {}, InjectReport())
    return len(frames) - len(kept)


def case_row(log: Path, flight: str, spec: str) -> dict[str, Any]:
    """One faulty log replayed with the default method and scored against the truth beside it."""
    from uavfdd.benchmark import read_samples
    from uavfdd.estimator.methods import DEFAULT_METHOD
    from uavfdd.evaluate import run_estimator
    from uavfdd.scoring import faults_on_boot_clock, score
    from uavfdd.sim.vehicle import truth_file_path

    truth = faults_on_boot_clock(json.loads(truth_file_path(log).read_text()))
    run = run_estimator(read_samples(log)[0], DEFAULT_METHOD)
    res = score(truth, run.alerts, run.t, run.fault)
    d = res["detected"][0]
    raised = [(round(a["t_boot"], 2), a["sensor"], a.get("kind"), round(float(a.get("bias") or 0.0), 3))
              for a in run.alerts if a.get("state") == "raised"]
    return {"flight": flight, "fault": spec, "detected": bool(d["detected"]), "delay_s": d.get("delay_s"),
            "held": bool(d.get("held")), "end_alerts": res["end_alerts"],
            "false_alarms": res["false_alarms"] + int(bool(d.get("held"))), "raised": raised}  # ends among them


def _cell(r: dict[str, Any] | None) -> str:
    if r is None:
        return "–"
    det = f"after {r['delay_s']:.1f} s" if r["detected"] else "missed"
    return f"{det}; {r['false_alarms']} false alarm(s)" + (" (end raised)" if r["end_alerts"] else "") + (
        " (held)" if r["held"] else "")


def table(after: list[dict[str, Any]], before: list[dict[str, Any]] | None) -> str:
    prev = {(r["flight"], r["fault"]): r for r in before or []}
    lines = ["| flight | injected | before | after |", "|---|---|---|---|"]
    for r in after:
        lines.append(f"| {r['flight']} | `{r['fault']}` | {_cell(prev.get((r['flight'], r['fault'])))} | {_cell(r)} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("folder", type=Path, nargs="?", help="folder with citation_ref.tlog and sitl_nofault.tlog")
    p.add_argument("--keep", type=Path, metavar="DIR", help="write the faulty logs here (default: a temporary folder)")
    p.add_argument("--injected", type=Path, metavar="DIR",
                   help="replay the faulty logs --keep wrote (a version without `uavfdd inject` can score them)")
    p.add_argument("--json", type=Path, help="write the rows here")
    p.add_argument("--before", type=Path, help="rows of the version before (its --json) for the table")
    p.add_argument("--without-vanes", action="store_true",
                   help="replay each faulty log without its AoA/sideslip frames (an airspeed-only vehicle)")
    p.add_argument("--only", metavar="FLIGHT", action="append", help="only the cases of this flight (repeatable)")
    a = p.parse_args(argv)
    if (a.folder is None) == (a.injected is None):
        p.error("give the folder of real flights or --injected DIR")
    unknown = sorted(set(a.only or ()) - {flight for flight, _ in CASES})
    if unknown:
        p.error(f"--only: no cases for {unknown}; the flights are {sorted({f for f, _ in CASES})}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        out_dir = a.injected or a.keep or Path(tmp)
        out_dir.mkdir(parents=True, exist_ok=True)
        for k, (flight, spec) in enumerate(CASES):
            if a.only and flight not in a.only:
                continue
            if a.injected is not None:
                log = a.injected / f"{case_name(k, flight)}.tlog"
            elif (a.folder / f"{flight}.tlog").is_file():
                log = inject_case(a.folder, k, flight, spec, out_dir)
            else:
                print(f"skipped {flight}: not in {a.folder}", file=sys.stderr)
                continue
            if a.without_vanes:
                from uavfdd.sim.vehicle import truth_file_path

                bare = Path(tmp) / f"{log.stem}.novanes.tlog"
                without_vanes(log, bare)
                truth_file_path(bare).write_bytes(truth_file_path(log).read_bytes())
                log = bare
            rows.append(case_row(log, flight, spec))
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    if a.json is not None:
        a.json.write_text(json.dumps(rows, indent=1))
    before = json.loads(a.before.read_text()) if a.before is not None else None
    print(table(rows, before))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
