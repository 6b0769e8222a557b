"""``uavfdd subscribe [KEY]``: print alerts (and optionally estimates/status) published by monitors."""

from __future__ import annotations

import argparse
import sys


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "subscribe",
        help="print alerts / estimates / status published on Zenoh",
        description=(
            "Subscribe to what uavfdd monitors publish. By default shows alerts (uavfdd/*/alert) and "
            "connects to tcp/127.0.0.1:7447, where a monitor started with defaults listens. "
            "Angles are shown in degrees; --json prints the payloads (SI units) one per line."
        ),
    )
    p.add_argument("key", nargs="?", metavar="KEY", help="key expression (default uavfdd/*/alert)")
    p.add_argument("--estimates", action="store_true", help="also show estimates (uavfdd/*/estimate)")
    p.add_argument("--status", action="store_true", help="also show status (uavfdd/*/status)")
    p.add_argument(
        "--estimate-every", type=int, metavar="K", help="show every K-th estimate per vehicle (default 10, 1 with --json)"
    )
    p.add_argument("--json", action="store_true", help="print raw JSON payloads, one per line")
    p.add_argument("--trust", action="append", metavar="PUBLIC_KEY",
                   help="show only payloads signed by this key (a .pub file from 'uavfdd keys new', or its base64; "
                        "repeatable); rejected ones are named on stderr and counted")
    p.add_argument("--count", type=int, metavar="N", help="exit after N messages (exit 1 if --timeout comes first)")
    p.add_argument("--timeout", type=float, metavar="S", help="exit after S seconds")
    p.add_argument("--zenoh-connect", action="append", metavar="ENDPOINT", help="e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--zenoh-listen", action="append", metavar="ENDPOINT", help="listen endpoint (repeatable)")
    p.add_argument("--zenoh-mode", choices=("peer", "client", "router"))
    p.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 configuration file")
    p.add_argument("--config", metavar="FILE", help="uavfdd TOML settings ([zenoh] table)")
    p.set_defaults(run=run, hard_exit=True)  # see uavfdd.cli.console_main
    return p


def run(args: argparse.Namespace) -> int:
    from ..config import ConfigError, load, read_file
    from ..sinks.subscriber import SubscribeOptions, make_verifier, run_subscriber, subscription_keys
    from ..sinks.zenoh_sink import ZenohSettings, ZenohSinkError

    try:
        settings = load(
            ZenohSettings,
            "zenoh",
            read_file(args.config),
            {
                "connect": args.zenoh_connect,
                "listen": args.zenoh_listen,
                "mode": args.zenoh_mode,
                "config_file": args.zenoh_config,
            },
        )
        options = SubscribeOptions(
            keys=subscription_keys(args.key, estimates=args.estimates, status=args.status),
            json_lines=args.json,
            count=args.count,
            timeout_s=args.timeout,
            estimate_every=args.estimate_every,
            trust=tuple(args.trust or ()),
        )
        verifier = make_verifier(options)
        printed = run_subscriber(settings, options, verifier=verifier)
    except (ConfigError, ValueError, ZenohSinkError) as exc:
        print(f"uavfdd subscribe: {exc}", file=sys.stderr)
        return 2
    if verifier is not None:
        by_key = ", ".join(f"{k} ×{n}" for k, n in sorted(verifier.by_key.items()))
        print(f"uavfdd subscribe: {verifier.summary()}" + (f"; signed by {by_key}" if by_key else ""), file=sys.stderr)
    if args.count is not None and printed < args.count:
        return 1
    return 0
