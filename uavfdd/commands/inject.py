"""``uavfdd inject LOG --fault SPEC --out OUT``: a recorded flight with faults injected into its air data
(README, "Faults on real flights")."""

from __future__ import annotations

import argparse
import json
import sys


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "inject",
        help="inject air-data faults into a recorded .tlog (real sensors, real turbulence, a known fault)",
        description=(
            "Rewrite the air data of a recorded flight with faults, as --fault does in `uavfdd simulate`: "
            "sensor:kind:t_on:t_off:magnitude[:param], times in the vehicle's boot seconds, angles in degrees; "
            "the pitot-static kinds (blocked, trapped, static, icing, water) act on the pressures the "
            "sensor measures. Every other byte of the log is kept. Writes OUT and OUT's .truth.json, "
            "which `uavfdd review --truth` and the tools score against."
        ),
    )
    p.add_argument("log", help="recorded MAVLink .tlog")
    p.add_argument("--fault", action="append", required=True, metavar="SPEC",
                   help="e.g. airspeed:ramp:2600:2700:-0.1 or airspeed:blocked:150:200:2:0.65 (repeatable)")
    p.add_argument("--out", required=True, metavar="OUT.tlog", help="the faulty log to write")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise kinds (default 0)")
    p.add_argument("--sysid", type=int, default=None, help="only this vehicle (default: every vehicle)")
    p.add_argument("--pitot-ratio", type=float, default=None,
                   help="EAS = sqrt(ratio * press_diff) for SCALED_PRESSURE (default the ingest's, 2/1.225)")
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    from ..sim.faults import FaultSpecError, parse_fault
    from ..sim.inject import InjectError, inject_tlog, truth_document
    from ..sim.vehicle import truth_file_path

    try:
        faults = [parse_fault(s) for s in args.fault]
    except FaultSpecError as exc:
        print(f"uavfdd inject: {exc}", file=sys.stderr)
        return 2
    from ..ingest import IngestSettings

    st = IngestSettings()  # the ingest's own reading of NAMED_VALUE_FLOAT vanes
    kw = {"names": (st.aoa_name, st.sideslip_name), "named_value_degrees": st.named_value_degrees}
    kw["pitot_ratio"] = st.pitot_ratio if args.pitot_ratio is None else args.pitot_ratio
    if args.pitot_ratio is not None and not args.pitot_ratio > 0:
        print("uavfdd inject: --pitot-ratio must be > 0", file=sys.stderr)
        return 2
    try:
        rep = inject_tlog(args.log, args.out, faults, seed=args.seed, sysid=args.sysid, **kw)
    except InjectError as exc:
        print(f"uavfdd inject: {exc}", file=sys.stderr)
        return 1
    truth = truth_file_path(args.out)
    truth.write_text(json.dumps(truth_document(args.log, faults, args.seed), indent=1) + "\n")
    changed = ", ".join(f"{n} {k}" for k, n in sorted(rep.rewritten.items())) or "nothing"
    print(f"{args.out}: {rep.frames} frames, rewritten {changed}; boot clock {rep.span_s[0]:.1f}–{rep.span_s[1]:.1f} s; "
          f"truth in {truth}")
    if rep.undecodable:
        print(f"uavfdd inject: {rep.undecodable} undecodable records in {args.log} were not copied", file=sys.stderr)
    if rep.unsigned:
        print(f"uavfdd inject: {rep.unsigned} signed frames were rewritten without their signature", file=sys.stderr)
    if not rep.rewritten:
        print("uavfdd inject: no message was changed (is the fault inside the flight?)", file=sys.stderr)
        return 1
    return 0
