"""``uavfdd monitor CONNECTION``: watch a live MAVLink link, publish on Zenoh, record MCAP.

Also holds the options shared with ``uavfdd replay`` and ``uavfdd demo`` (:func:`add_pipeline_arguments`,
:func:`settings_from_args`).
"""

from __future__ import annotations

import argparse
import os
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..estimator.methods import METHODS

if TYPE_CHECKING:
    from ..settings import MonitorSettings

MCAP_HELP = "MCAP file to write (default logs/uavfdd-<UTC time>.mcap; 'none' records nothing)"


def add_pipeline_arguments(p: argparse.ArgumentParser, *, live: bool) -> None:
    """Options every pipeline command takes (README, "Commands": the flags common to monitor, replay and
    demo); ``live`` adds the ones only a live link has."""
    p.add_argument("--config", metavar="FILE",
                   help="TOML settings: [ingest] [estimator] [alerts] [zenoh] [mcap] [foxglove] [monitor]")
    p.add_argument("--mcap", metavar="PATH", help=MCAP_HELP)
    p.add_argument("--foxglove", metavar="[HOST:]PORT",
                   help="live Foxglove view: a Foxglove WebSocket server on HOST:PORT (HOST 127.0.0.1 unless given)")
    z = p.add_argument_group("zenoh")
    z.add_argument("--no-zenoh", action="store_true", help="do not publish on Zenoh")
    z.add_argument("--zenoh-listen", action="append", metavar="ENDPOINT",
                   help="listen endpoint, e.g. tcp/127.0.0.1:7447 (repeatable; default tcp/127.0.0.1:7447)")
    z.add_argument("--zenoh-connect", action="append", metavar="ENDPOINT", help="connect endpoint (repeatable)")
    z.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 configuration file")
    z.add_argument("--zenoh-mode", choices=("peer", "client", "router"))
    z.add_argument("--zenoh-signing-key", metavar="FILE",
                   help="sign every payload published with this Ed25519 key (from 'uavfdd keys new NAME')")
    add_signing_arguments(p)
    e = p.add_argument_group("estimator")
    e.add_argument("--method", choices=METHODS,
                   help="dmae-uav (default: DMAE-CA with an airspeed prior in m/s and stuck-sensor detection), "
                        "dmae-ca (the paper with covariance adaptation) or dmae (the paper's baseline)")
    e.add_argument("--profile", choices=("uav", "paper"), help="noise profile: uav (MEMS, default) or paper")
    e.add_argument("--vehicle", metavar="VEHICLE.toml",
                   help="start from this vehicle's sensors (written by uavfdd calibrate; overrides [vehicle] of --config)")
    m = p.add_argument_group("pipeline")
    m.add_argument("--queue", type=int, metavar="N", help="bounded queue size (default 4096)")
    m.add_argument("--no-console", action="store_true", help="no alert lines / status line on stderr")
    m.add_argument("--quiet", action="store_true", help="print nothing but errors")
    m.add_argument("--sysid", type=int, metavar="N", help="only this MAVLink system id")
    if live:
        m.add_argument("--statustext", action="store_true",
                       help="send raised/cleared alerts as STATUSTEXT back on the same link")
        m.add_argument("--no-request-rates", action="store_true",
                       help="do not ask the autopilot for message rates")
        m.add_argument("--link-gap", type=float, metavar="S",
                       help="seconds without telemetry before status says 'link lost' (default 3)")
        m.add_argument("--wait-timeout", type=float, metavar="S",
                       help="fail (exit 2) if no vehicle heartbeat arrives within S seconds "
                            "(default: wait until stopped)")


def add_signing_arguments(p: argparse.ArgumentParser, *, allow_unsigned: bool = True) -> None:
    """MAVLink 2 signing options (README, "Security"), shared with ``uavfdd simulate``."""
    s = p.add_argument_group("MAVLink signing")
    k = s.add_mutually_exclusive_group()
    k.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key: a file (mode 600) holding 64 hex digits or a passphrase, hashed "
                        "as MAVProxy's 'signing setup' does; incoming frames must be signed with it, outgoing are")
    k.add_argument("--signing-passphrase", metavar="TEXT",
                   help="the passphrase itself (visible to other users in the process list: prefer --signing-key "
                        "or UAVFDD_INGEST_SIGNING_PASSPHRASE)")
    if allow_unsigned:
        s.add_argument("--allow-unsigned", action="store_true",
                       help="with a signing key, also use unsigned frames (counted); badly signed ones never")


def _flag(value: bool, when: Any) -> Any:
    return when if value else None


def overrides_from_args(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """CLI values per settings section (``None`` = not given)."""
    g = lambda name: getattr(args, name, None)  # noqa: E731
    mcap = g("mcap")
    return {
        "ingest": {"request_rates": _flag(bool(g("no_request_rates")), False), "sysid": g("sysid"),
                   "signing_key": g("signing_key"), "signing_passphrase": g("signing_passphrase"),
                   "allow_unsigned": _flag(bool(g("allow_unsigned")), True)},
        "estimator": {"method": g("method"), "profile": g("profile")},
        "zenoh": {
            "enabled": _flag(bool(g("no_zenoh")), False),
            "listen": g("zenoh_listen"),
            "connect": g("zenoh_connect"),
            "config_file": g("zenoh_config"),
            "mode": g("zenoh_mode"),
            "signing_key": g("zenoh_signing_key"),
        },
        "mcap": {"path": mcap},
        "foxglove": {"listen": g("foxglove")},
        "monitor": {
            "queue_size": g("queue"),
            "statustext": _flag(bool(g("statustext")), True),
            "console": _flag(bool(g("no_console")), False),
            "quiet": _flag(bool(g("quiet")), True),
            "link_gap_s": g("link_gap"),
            "wait_timeout_s": g("wait_timeout"),
            "fast": _flag(bool(g("fast")), True),
            "speed": g("speed"),
        },
    }


def settings_from_args(args: argparse.Namespace) -> MonitorSettings:
    """Resolve :class:`~uavfdd.settings.MonitorSettings` once (CLI > env > file > defaults); with no MCAP
    path given anywhere, record to :func:`default_mcap_path`."""
    import dataclasses

    from ..settings import load_settings

    settings = load_settings(getattr(args, "config", None), overrides_from_args(args))
    if getattr(args, "vehicle", None):
        from ..settings import read_vehicle

        settings = dataclasses.replace(settings, vehicle=read_vehicle(args.vehicle))
    if not settings.mcap.path:
        settings = dataclasses.replace(settings, mcap=dataclasses.replace(settings.mcap, path=default_mcap_path()))
    return settings


def default_mcap_path(directory: str | os.PathLike[str] = "logs", prefix: str = "uavfdd") -> str:
    """``logs/uavfdd-<UTC timestamp>.mcap`` (the directory is created when the file is opened)."""
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    return str(Path(directory) / f"{prefix}-{stamp}.mcap")


def report_error(cmd: str, exc: BaseException) -> int:
    print(f"uavfdd {cmd}: {exc}", file=sys.stderr)
    return 2


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "monitor",
        help="monitor a live MAVLink link: alerts on Zenoh, everything in MCAP",
        description=(
            "Watch a live MAVLink link for air-data sensor faults. CONNECTION as pymavlink/MAVProxy write it: "
            "udpin:0.0.0.0:14550, udpout:HOST:PORT, tcp:127.0.0.1:5760 (SITL), tcpin:HOST:PORT, /dev/ttyUSB0:57600, "
            "or a .tlog/.bin path. Ends cleanly on Ctrl-C / SIGTERM (exit 0, MCAP finished)."
        ),
    )
    p.add_argument("connection", metavar="CONNECTION")
    add_pipeline_arguments(p, live=True)
    p.set_defaults(run=run, hard_exit=True)  # see uavfdd.cli.console_main
    return p


def run(args: argparse.Namespace) -> int:
    from ..monitor.runner import run_monitor

    return run_pipeline_command("monitor", run_monitor, args.connection, args)


def run_pipeline_command(name: str, runner: Any, target: str, args: argparse.Namespace) -> int:
    """Settings from the flags, ``runner(target, settings)``, the summary; clear errors, exit codes."""
    from ..config import ConfigError
    from ..ingest import IngestError
    from ..monitor.summary import print_summary
    from ..sinks.zenoh_sink import ZenohSinkError

    try:
        settings = settings_from_args(args)
        summary = runner(target, settings)
    except (ConfigError, IngestError, ZenohSinkError, ValueError, OSError) as exc:
        return report_error(name, exc)
    if not settings.monitor.quiet:
        print_summary(summary)
    for _, text in summary.failures:
        print(f"uavfdd {name}: {text}", file=sys.stderr)
    return summary.exit_code
