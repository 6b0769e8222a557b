"""``uavfdd keys new|show|certs|mavlink``: the key files of README, "Security"."""

from __future__ import annotations

import argparse
import sys


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "keys",
        help="make signing keys and TLS certificates",
        description=(
            "new NAME: an Ed25519 key pair for signed payloads (DIR/NAME.key, mode 600, for 'monitor "
            "--zenoh-signing-key'; DIR/NAME.pub for 'subscribe --trust'). show FILE: a key's id. certs DIR: a "
            "CA and one certificate per --name for Zenoh TLS / mutual TLS. mavlink FILE: a random MAVLink 2 "
            "signing key (mode 600) for --signing-key."
        ),
    )
    sub = p.add_subparsers(dest="keys_command", metavar="ACTION", required=True)
    n = sub.add_parser("new", help="make an Ed25519 key pair")
    n.add_argument("name", metavar="NAME")
    n.add_argument("--dir", default="keys", help="where to write NAME.key and NAME.pub (default ./keys)")
    s = sub.add_parser("show", help="print a key's id (public or secret key file)")
    s.add_argument("file", metavar="FILE")
    c = sub.add_parser("certs", help="make a CA and certificates for Zenoh TLS and mutual TLS")
    c.add_argument("dir", metavar="DIR")
    c.add_argument("--name", action="append", metavar="NAME",
                   help="certificate (common name) to make, repeatable (default: monitor, subscriber, router)")
    c.add_argument("--host", action="append", metavar="HOST",
                   help="host name or IP the certificates are valid for, repeatable (default localhost, 127.0.0.1)")
    c.add_argument("--days", type=int, default=365, help="validity in days (default 365)")
    m = sub.add_parser("mavlink", help="make a random MAVLink 2 signing key file")
    m.add_argument("file", metavar="FILE")
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    from ..trust.keys import KeyFileError

    try:
        return _ACTIONS[args.keys_command](args)
    except (KeyFileError, ValueError, OSError) as exc:
        print(f"uavfdd keys: {exc}", file=sys.stderr)
        return 2


def _new(args: argparse.Namespace) -> int:
    from ..trust.keys import new_key_pair

    secret, public, key = new_key_pair(args.dir, args.name)
    print(f"key id {key.kid_hex}\nsecret {secret} (mode 600: give it to the monitor, --zenoh-signing-key)\n"
          f"public {public} (give it to subscribers, --trust)")
    return 0


def _show(args: argparse.Namespace) -> int:
    from ..trust.keys import load_public_key, load_secret_key

    try:
        key = load_public_key(args.file)
    except ValueError:
        key = load_secret_key(args.file).public
    print(f"key id {key.kid_hex}\npublic {key.line()}")
    return 0


def _certs(args: argparse.Namespace) -> int:
    from ..trust.certs import DEFAULT_HOSTS, make_certificates

    names = args.name or ["monitor", "subscriber", "router"]
    paths = make_certificates(args.dir, names, hosts=args.host or DEFAULT_HOSTS, days=args.days)
    for role, path in paths.items():
        print(f"{role:>16}  {path}")
    print("keep ca.key off the machines that only run a monitor or a subscriber")
    return 0


def _mavlink(args: argparse.Namespace) -> int:
    import secrets
    from pathlib import Path

    from ..trust.keys import write_private

    path = Path(args.file)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_private(path, (secrets.token_bytes(32).hex() + "\n").encode("ascii"))
    print(f"wrote {path} (mode 600): pass it to 'monitor --signing-key' and 'simulate --signing-key', and set the "
          "same key on the vehicle")
    return 0


_ACTIONS = {"new": _new, "show": _show, "certs": _certs, "mavlink": _mavlink}
