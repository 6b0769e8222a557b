"""``uavfdd subscribe``: print what monitors publish on Zenoh, readable or as JSON lines.

Keys: ``uavfdd/*/alert`` by default; estimates (``uavfdd/*/estimate``) and status
(``uavfdd/*/status``) on request. Readable lines use :mod:`uavfdd.sinks.console` formatting (angles
in degrees); ``json_lines`` prints each payload exactly as received, one per line, for scripts.
Stops after ``count`` printed messages, after ``timeout_s`` seconds, on Ctrl-C or on SIGTERM.

With trusted public keys (``trust``, ``uavfdd subscribe --trust KEY``) every sample's signature is
checked (:class:`~uavfdd.trust.Verifier`): only verified samples are shown; each rejected one is named
on ``err`` (why, which key expression, which key id) — the first :data:`REJECTS_SHOWN`, after that
only counted — and the verifier's counts are there for the caller to report.
"""

from __future__ import annotations

import json
import queue
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import IO, Any

import zenoh

from ..trust import Verifier, load_public_key
from .console import format_alert, format_estimate, format_status
from .zenoh_sink import KEY_PREFIX, ZenohSettings, open_session

ALERT_KEY = f"{KEY_PREFIX}/*/alert"
ESTIMATE_KEY = f"{KEY_PREFIX}/*/estimate"
STATUS_KEY = f"{KEY_PREFIX}/*/status"
REJECTS_SHOWN = 50
"""Rejected samples named one by one before the rest are only counted."""


@dataclass(frozen=True)
class SubscribeOptions:
    """What to subscribe to and when to stop.

    ``estimate_every`` k shows every k-th estimate per vehicle (``None``: 10 in readable mode, 1 with
    ``json_lines``). ``count``/``timeout_s`` ``None`` mean no limit.
    """

    keys: tuple[str, ...] = (ALERT_KEY,)
    json_lines: bool = False
    count: int | None = None
    timeout_s: float | None = None
    estimate_every: int | None = None
    trust: tuple[str, ...] = ()
    """Public keys (``.pub`` files or base64) whose signatures are accepted; empty: nothing verified."""

    def __post_init__(self) -> None:
        if not self.keys:
            raise ValueError("subscribe: at least one key expression is needed")
        if self.count is not None and self.count < 1:
            raise ValueError(f"subscribe: count must be >= 1, got {self.count}")
        if self.timeout_s is not None and not self.timeout_s > 0:
            raise ValueError(f"subscribe: timeout must be > 0, got {self.timeout_s}")
        if self.estimate_every is not None and self.estimate_every < 1:
            raise ValueError(f"subscribe: estimate_every must be >= 1, got {self.estimate_every}")


def subscription_keys(key: str | None = None, *, estimates: bool = False, status: bool = False) -> tuple[str, ...]:
    """Key expressions for the ``subscribe`` flags: ``key`` (default alerts) plus the extras asked for."""
    keys = [key or ALERT_KEY]
    if estimates:
        keys.append(ESTIMATE_KEY)
    if status:
        keys.append(STATUS_KEY)
    return tuple(dict.fromkeys(keys))


def format_message(key: str, data: bytes) -> str:
    """Readable line for one received sample, chosen by the last key segment (alert/estimate/status)."""
    kind = key.rsplit("/", 1)[-1]
    try:
        payload: Any = json.loads(data)
    except (ValueError, UnicodeDecodeError):
        return f"{key}: <{len(data)} bytes, not JSON>"
    if not isinstance(payload, dict):
        return f"{key}: {payload!r}"
    if kind == "alert":
        return format_alert(payload)
    if kind == "estimate":
        return format_estimate(payload)
    if kind == "status":
        return format_status(payload)
    return f"{key}: {json.dumps(payload, separators=(',', ':'))}"


def make_verifier(options: SubscribeOptions) -> Verifier | None:
    """The verifier of ``options.trust`` (None when nothing is to be verified)."""
    return Verifier([load_public_key(k) for k in options.trust]) if options.trust else None


def run_subscriber(
    zenoh_settings: ZenohSettings,
    options: SubscribeOptions,
    out: IO[str] | None = None,
    *,
    verifier: Verifier | None = None,
    err: IO[str] | None = None,
) -> int:
    """Subscribe and print until a stop condition; returns the number of messages printed.

    ``verifier`` (default: :func:`make_verifier` of ``options``) checks every sample; rejected ones are
    named on ``err`` (standard error) and not printed."""
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    if verifier is None:
        verifier = make_verifier(options)
    every = options.estimate_every or (1 if options.json_lines else 10)
    inbox: queue.SimpleQueue[tuple[str, bytes, bytes | None]] = queue.SimpleQueue()
    stop = threading.Event()
    session = open_session(zenoh_settings, "subscriber")
    old_term = None
    if threading.current_thread() is threading.main_thread():
        old_term = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    subs = []
    printed = rejected = 0
    seen_estimates: dict[str, int] = {}
    try:
        for key in options.keys:
            subs.append(
                session.declare_subscriber(key, lambda s: inbox.put(
                    (str(s.key_expr), s.payload.to_bytes(), None if s.attachment is None else s.attachment.to_bytes())))
            )
        deadline = None if options.timeout_s is None else time.monotonic() + options.timeout_s
        while not stop.is_set():
            wait = 0.2 if deadline is None else min(0.2, deadline - time.monotonic())
            if wait <= 0:
                break
            try:
                key, data, attachment = inbox.get(timeout=wait)
            except queue.Empty:
                continue
            if verifier is not None:
                verdict = verifier.check(key, data, attachment)
                if not verdict.ok:
                    rejected += 1
                    if rejected <= REJECTS_SHOWN:
                        kid = f" key {verdict.kid}" if verdict.kid else ""
                        more = " (further rejections only counted)" if rejected == REJECTS_SHOWN else ""
                        _write(err, f"rejected {key}: {verdict.reason.replace('_', ' ')}{kid} — {verdict.detail}{more}")
                    continue
            if key.endswith("/estimate"):
                n = seen_estimates.get(key, 0)
                seen_estimates[key] = n + 1
                if n % every:
                    continue
            if options.json_lines:
                line = data.decode("utf-8", errors="replace")
            else:
                line = format_message(key, data)
            try:
                out.write(line + "\n")
                out.flush()
            except BrokenPipeError:
                break
            printed += 1
            if options.count is not None and printed >= options.count:
                break
    except KeyboardInterrupt:
        pass
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
        for sub in subs:
            try:
                sub.undeclare()
            except zenoh.ZError:  # best effort during shutdown
                pass
        session.close()
    return printed


def _write(stream: IO[str], line: str) -> None:
    try:
        stream.write(line + "\n")
        stream.flush()
    except (BrokenPipeError, ValueError):
        pass
