"""``uavfdd simulate``: fly the simulated vehicle, write a .tlog + truth file and/or stream MAVLink."""

from __future__ import annotations

import argparse
import sys

from ..sim.faults import FaultSpecError, load_schedule, paper_schedule, parse_fault
from .monitor import add_signing_arguments


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "simulate",
        help="simulated MAVLink vehicle with turbulence and air-data faults",
        description=(
            "Fly a kinematically consistent truth flight and emit ArduPilot-like MAVLink 2. "
            "Faults: --fault sensor:kind:t_on:t_off:magnitude with sensor airspeed|aoa|sideslip, kind "
            "bias|ramp|stuck|noise, times in s from the start of the flight, magnitude in m/s for airspeed "
            "and DEGREES for aoa/sideslip (per second for ramps). Pitot-static failures of the airspeed, in "
            "the pressures the sensor measures: airspeed:blocked:T0:T1:TAU[:K] (ram port blocked, drain open: "
            "decays with time constant TAU s toward the fraction K of the dynamic pressure, default 0), "
            "airspeed:trapped:T0:T1[:PA] (ram port and drain blocked: reads like an altimeter), "
            "airspeed:static:T0:T1 (static port blocked), airspeed:icing:T0:T1:RATE (scale-factor loss "
            "growing at RATE per s), airspeed:water:T0:T1:PA[:NOISE_PA] (water in the line: offset plus "
            "noise). --faults FILE takes a JSON schedule in SI (rad), like the .truth.json written beside the log."
        ),
    )
    p.add_argument("--profile", choices=("uav", "paper"), default="uav")
    p.add_argument(
        "--turbulence", default="none", help="none|light|moderate|severe or a Table I case 1|2|3|4 (default none)"
    )
    p.add_argument("--fault", action="append", default=[], metavar="SPEC", help="e.g. airspeed:bias:40:60:4, aoa:bias:80:95:3")
    p.add_argument("--faults", metavar="FILE", help="JSON fault schedule (SI units)")
    p.add_argument("--paper-faults", choices=("consecutive", "simultaneous"), help="the paper's two reference fault scenarios (README: Reproduction of the paper)")
    p.add_argument("--duration", type=float, default=60.0, help="flight time, s (default 60)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", metavar="NAME.tlog", help="write the telemetry log and NAME.truth.json beside it")
    link = p.add_mutually_exclusive_group()
    link.add_argument("--udp", metavar="HOST:PORT", help="send to HOST:PORT (udpout)")
    link.add_argument("--tcp", metavar="HOST:PORT", help="listen on HOST:PORT like SITL (tcpin) and stream to clients")
    link.add_argument("--connect", metavar="URL", help="udpout:HOST:PORT, tcpin:HOST:PORT or tcp:HOST:PORT (connect)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=float, default=1.0, help="flight seconds per wall second when streaming (default 1)")
    pace.add_argument("--fast", action="store_true", help="stream without pacing")
    p.add_argument("--no-manoeuvres", action="store_true", help="straight and level")
    p.add_argument("--airframe", choices=("kinematic", "linear"), default="kinematic",
                   help="kinematic: gusts move only the air data (default); linear: they move the aircraft "
                        "(short-period/phugoid/lateral dynamics of a small fixed wing under an autopilot)")
    p.add_argument("--sensors", choices=("mems", "adc", "adc-novane"), default="mems",
                   help="air-data sensor model: mems (noisy, no lag), adc (air-data computer: 0.3 s lag, low noise, "
                        "0.01-unit steps, 10 Hz), adc-novane (adc without a sideslip vane: sideslip 0); default mems")
    p.add_argument("--boot-offset", type=float, default=30.0, help="vehicle boot time at the start of the flight, s")
    p.add_argument("--sysid", type=int, default=1)
    p.add_argument("--tcp-wait", type=float, default=60.0, help="seconds to wait for the first TCP client")
    p.add_argument("--loss", type=float, default=0.0, metavar="P",
                   help="drop this fraction of the telemetry frames at random, like a lossy radio (0 <= P < 1; "
                        "dropped frames keep their sequence numbers and are not written to the .tlog either)")
    add_signing_arguments(p, allow_unsigned=False)
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    from ..sim.vehicle import SimSettings, simulate

    try:
        faults = [parse_fault(s) for s in args.fault]
        if args.faults:
            faults += load_schedule(args.faults)
        if args.paper_faults:
            faults += paper_schedule(args.paper_faults)
    except FaultSpecError as exc:
        print(f"uavfdd simulate: {exc}", file=sys.stderr)
        return 2
    connection = None
    if args.udp:
        connection = f"udpout:{args.udp}"
    elif args.tcp:
        connection = f"tcpin:{args.tcp}"
    elif args.connect:
        connection = args.connect
    out = args.out if (args.out or connection) else "sim.tlog"
    turbulence = None if str(args.turbulence).lower() == "none" else args.turbulence
    try:
        settings = SimSettings(
            profile=args.profile,
            turbulence=turbulence,
            duration=args.duration,
            seed=args.seed,
            faults=tuple(faults),
            out=out,
            connection=connection,
            speed=args.speed,
            fast=args.fast,
            manoeuvres=not args.no_manoeuvres,
            airframe=args.airframe,
            sensors=args.sensors,
            boot_offset_s=args.boot_offset,
            sysid=args.sysid,
            tcp_wait_s=args.tcp_wait,
            loss=args.loss,
            signing_key=args.signing_key or "",
            signing_passphrase=args.signing_passphrase or "",
        )
        result = simulate(settings)
    except (ValueError, OSError, TimeoutError) as exc:
        print(f"uavfdd simulate: {exc}", file=sys.stderr)
        return 2
    where = [x for x in (result.tlog, result.truth_file, connection) if x]
    lost = f" ({result.dropped} dropped by --loss)" if result.dropped else ""
    print(f"simulated {result.duration:g} s: {result.messages} messages{lost} -> {', '.join(where)}")
    if result.commands:
        print("received: " + ", ".join(f"{k}×{v}" for k, v in sorted(result.commands.items())))
    sig = result.signing
    if sig.get("state", "off") != "off":
        print(f"MAVLink signing {sig['state']}: {sig['sent_signed']} frames signed; incoming {sig['signed']} signed, "
              f"{sig['rejected']} rejected (unsigned {sig['unsigned']}, bad signature {sig['bad_signature']}, "
              f"replayed {sig['replayed']})")
    return 130 if result.interrupted else 0
