"""Zenoh output (the README's *Live monitor*): alerts, estimates and status as JSON, a state queryable, a liveliness token.

Per vehicle ``<v>`` (``payload["vehicle"]``, e.g. ``sys1``):

- ``uavfdd/<v>/alert``    every raised/cleared alert; reliable, congestion control BLOCK (never dropped);
- ``uavfdd/<v>/estimate`` estimates (every ``estimate_decimation``-th one); congestion control DROP;
- ``uavfdd/<v>/status``   status payloads; BLOCK;
- ``uavfdd/<v>/state``    queryable answering ``{"estimate": latest, "active_alerts": [...], "status": latest}``;
- ``uavfdd/<v>/alive``    liveliness token while the monitor runs (gone on close or crash).

Payload bytes are ``payloads.dumps`` of the dict (NaN → ``null``), encoding ``application/json``,
identical to what goes into MCAP.

Networking defaults stay on this machine: multicast scouting is off, and when neither ``connect`` nor
``listen`` (nor a config file) is given, the monitor listens on ``tcp/127.0.0.1:7447`` and
``uavfdd subscribe`` connects to it. So ``uavfdd monitor …`` and ``uavfdd subscribe`` started with
defaults on one machine find each other. To reach other machines, listen on a routable address
(``--zenoh-listen tcp/0.0.0.0:7447``), connect to a router (``--zenoh-connect tcp/host:7447``), or
give a Zenoh JSON5 config file (``--zenoh-config``); explicit endpoints are applied on top of the file.

With ``signing_key`` (an Ed25519 key from ``uavfdd keys new``) every alert, estimate, status and state
reply carries a signature attachment (:mod:`uavfdd.trust.signed`), which ``uavfdd subscribe --trust``
checks; the payload bytes are unchanged.
"""

from __future__ import annotations

import json
import threading
from dataclasses import dataclass, field
from typing import Any, Literal

import zenoh

from ..trust import KeyFileError, Signer, load_secret_key
from ._common import CloseGuard, encode
from .base import BaseSink

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MODES = ("peer", "client", "router")
KEY_PREFIX = "uavfdd"
Role = Literal["monitor", "subscriber"]


class ZenohSinkError(RuntimeError):
    """The Zenoh session could not be configured or opened (the message says why and what to try)."""


@dataclass(frozen=True)
class ZenohSettings:
    """``[zenoh]`` settings.

    ``mode`` ``None`` means ``peer`` (or whatever the config file says). ``estimate_decimation`` k
    publishes every k-th estimate (the state queryable always has the latest).
    """

    enabled: bool = True
    mode: str | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: str | None = None
    scouting_multicast: bool = False
    publish_estimates: bool = True
    estimate_decimation: int = 1
    publish_status: bool = True
    signing_key: str | None = None
    """Ed25519 secret key file that signs every payload (README, "Security"); None: unsigned."""

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in MODES:
            raise ValueError(f"zenoh.mode must be one of {MODES}, got {self.mode!r}")
        if self.estimate_decimation < 1:
            raise ValueError(f"zenoh.estimate_decimation must be >= 1, got {self.estimate_decimation}")
        for ep in (*self.connect, *self.listen):
            if "/" not in ep:
                raise ValueError(f"zenoh endpoint {ep!r} must look like tcp/127.0.0.1:7447")


def make_zenoh_config(settings: ZenohSettings, role: Role = "monitor") -> zenoh.Config:
    """Build the ``zenoh.Config`` for ``settings`` (used by the sink and by ``uavfdd subscribe``).

    Start from the JSON5 ``config_file`` if given, then apply mode, endpoints and
    ``scouting/multicast/enabled`` with ``insert_json5``. With no endpoints and no file, a monitor
    listens on :data:`DEFAULT_ENDPOINT` and a subscriber connects to it; a side given only
    ``connect`` does not listen at all (Zenoh's own default would listen on every interface).
    """
    try:
        cfg = zenoh.Config.from_file(settings.config_file) if settings.config_file else zenoh.Config()
    except (zenoh.ZError, OSError) as exc:
        raise ZenohSinkError(f"cannot read zenoh config file {settings.config_file!r}: {exc}") from exc
    connect, listen = list(settings.connect), list(settings.listen)
    if not settings.config_file and not connect and not listen:
        if role == "monitor":
            listen = [DEFAULT_ENDPOINT]
        else:
            connect = [DEFAULT_ENDPOINT]
    try:
        mode = settings.mode or (None if settings.config_file else "peer")
        if mode:
            cfg.insert_json5("mode", json.dumps(mode))
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(bool(settings.scouting_multicast)))
        if connect:
            cfg.insert_json5("connect/endpoints", json.dumps(connect))
        if listen:
            cfg.insert_json5("listen/endpoints", json.dumps(listen))
        elif not settings.config_file:
            cfg.insert_json5("listen/endpoints", "[]")
    except zenoh.ZError as exc:
        raise ZenohSinkError(f"invalid zenoh settings {settings}: {exc}") from exc
    return cfg


def open_session(settings: ZenohSettings, role: Role = "monitor") -> zenoh.Session:
    """Open a session with :func:`make_zenoh_config`; failures raise :class:`ZenohSinkError`."""
    cfg = make_zenoh_config(settings, role)
    try:
        return zenoh.open(cfg)
    except zenoh.ZError as exc:
        where = f"listen={list(settings.listen) or None} connect={list(settings.connect) or None}"
        hint = " (is another monitor already listening there? use --zenoh-listen or --no-zenoh)"
        raise ZenohSinkError(f"cannot open zenoh session ({where}): {exc}{hint if role == 'monitor' else ''}") from exc


def payload_signer(settings: ZenohSettings) -> Signer | None:
    """The :class:`~uavfdd.trust.Signer` of ``settings.signing_key`` (None without one); a missing,
    malformed or world-readable key file raises :class:`ZenohSinkError`."""
    if not settings.signing_key:
        return None
    try:
        return Signer(load_secret_key(settings.signing_key))
    except KeyFileError as exc:
        raise ZenohSinkError(f"zenoh signing key: {exc}") from exc


@dataclass
class _Vehicle:
    name: str
    publishers: dict[str, Any] = field(default_factory=dict)
    queryable: Any = None
    token: Any = None
    estimate: dict[str, Any] | None = None
    status: dict[str, Any] | None = None
    active_alerts: dict[str, dict[str, Any]] = field(default_factory=dict)
    n_estimates: int = 0


class ZenohSink(BaseSink):
    """Publish the monitor's payloads on Zenoh (see the module docstring).

    Opens its own session from ``settings`` unless ``session`` is given (then it is not closed here).
    Publishers, queryable and token are declared once per vehicle, when it first appears.
    Publication errors are counted in :attr:`stats`, never raised.
    """

    def __init__(self, settings: ZenohSettings, *, session: zenoh.Session | None = None) -> None:
        self.settings = settings
        self.signer = payload_signer(settings)  # a bad key file fails here, before a session is opened
        """Signs every payload (None: unsigned)."""
        self._own_session = session is None
        self.session = open_session(settings, "monitor") if session is None else session
        self._vehicles: dict[str, _Vehicle] = {}
        self._state_lock = threading.Lock()  # guards the state the queryable reads (zenoh threads)
        self._guard = CloseGuard(self._close_now)
        self.stats = {"published": 0, "publish_errors": 0, "queries": 0, "declare_errors": 0}

    # -- Sink protocol ---------------------------------------------------------------------------
    def on_alert(self, payload: dict[str, Any]) -> None:
        self._guard.run(self._alert, payload)

    def on_estimate(self, payload: dict[str, Any]) -> None:
        self._guard.run(self._estimate, payload)

    def on_status(self, payload: dict[str, Any]) -> None:
        self._guard.run(self._status, payload)

    def close(self) -> None:
        self._guard.close()

    @property
    def closed(self) -> bool:
        return self._guard.closed

    def has_subscribers(self, vehicle: str, kind: str = "alert") -> bool:
        """Whether a subscriber matches ``uavfdd/<vehicle>/<kind>`` (False before the vehicle is seen)."""
        v = self._vehicles.get(vehicle)
        pub = v.publishers.get(kind) if v else None
        if pub is None or self.closed:
            return False
        try:
            return bool(pub.matching_status.matching)
        except zenoh.ZError:
            return False

    def state(self, vehicle: str) -> dict[str, Any]:
        """The reply of the ``uavfdd/<vehicle>/state`` queryable."""
        with self._state_lock:
            v = self._vehicles.get(vehicle)
            if v is None:
                return {"estimate": None, "active_alerts": [], "status": None}
            return {
                "estimate": v.estimate,
                "active_alerts": list(v.active_alerts.values()),
                "status": v.status,
            }

    # -- internals -------------------------------------------------------------------------------
    def _vehicle(self, payload: dict[str, Any]) -> _Vehicle:
        name = str(payload.get("vehicle") or "unknown")
        v = self._vehicles.get(name)
        if v is None:
            v = _Vehicle(name)
            base = f"{KEY_PREFIX}/{name}"
            json_enc = zenoh.Encoding.APPLICATION_JSON
            try:
                v.publishers["alert"] = self.session.declare_publisher(
                    f"{base}/alert",
                    encoding=json_enc,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    priority=zenoh.Priority.INTERACTIVE_HIGH,
                    reliability=zenoh.Reliability.RELIABLE,
                )
                v.publishers["status"] = self.session.declare_publisher(
                    f"{base}/status",
                    encoding=json_enc,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    reliability=zenoh.Reliability.RELIABLE,
                )
                v.publishers["estimate"] = self.session.declare_publisher(
                    f"{base}/estimate",
                    encoding=json_enc,
                    congestion_control=zenoh.CongestionControl.DROP,
                    priority=zenoh.Priority.DATA,
                )
                key = f"{base}/state"
                v.queryable = self.session.declare_queryable(key, lambda q, _n=name, _k=key: self._answer(q, _n, _k))
                v.token = self.session.liveliness().declare_token(f"{base}/alive")
            except zenoh.ZError:
                self.stats["declare_errors"] += 1
            with self._state_lock:
                self._vehicles[name] = v
        return v

    def _put(self, v: _Vehicle, kind: str, payload: dict[str, Any]) -> None:
        pub = v.publishers.get(kind)
        if pub is None:
            self.stats["publish_errors"] += 1
            return
        try:
            data = encode(payload)
            if self.signer is None:
                pub.put(data)
            else:
                pub.put(data, attachment=self.signer.attachment(str(pub.key_expr), data))
            self.stats["published"] += 1
        except (zenoh.ZError, ValueError, TypeError):
            self.stats["publish_errors"] += 1

    def _alert(self, payload: dict[str, Any]) -> None:
        v = self._vehicle(payload)
        sensor = str(payload.get("sensor", "?"))
        with self._state_lock:
            if payload.get("state") == "raised":
                v.active_alerts[sensor] = payload
            else:
                v.active_alerts.pop(sensor, None)
        self._put(v, "alert", payload)

    def _estimate(self, payload: dict[str, Any]) -> None:
        v = self._vehicle(payload)
        with self._state_lock:
            v.estimate = payload
        v.n_estimates += 1
        if self.settings.publish_estimates and (v.n_estimates - 1) % self.settings.estimate_decimation == 0:
            self._put(v, "estimate", payload)

    def _status(self, payload: dict[str, Any]) -> None:
        v = self._vehicle(payload)
        with self._state_lock:
            v.status = payload
        if self.settings.publish_status:
            self._put(v, "status", payload)

    def _answer(self, query: zenoh.Query, vehicle: str, key: str) -> None:
        """Queryable callback (runs on a Zenoh thread)."""
        self.stats["queries"] += 1
        try:
            data = encode(self.state(vehicle))
            attachment = None if self.signer is None else self.signer.attachment(key, data)
            query.reply(key, data, encoding=zenoh.Encoding.APPLICATION_JSON, attachment=attachment)
        except (zenoh.ZError, ValueError, TypeError):
            pass
        finally:
            try:
                query.drop()
            except zenoh.ZError:
                pass

    def _close_now(self) -> None:
        for v in list(self._vehicles.values()):
            for obj in (v.token, v.queryable, *v.publishers.values()):
                if obj is None:
                    continue
                try:
                    obj.undeclare()
                except zenoh.ZError:
                    pass
        if self._own_session:
            try:
                self.session.close()
            except zenoh.ZError:
                pass
