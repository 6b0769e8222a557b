"""Alerts back to the ground station as MAVLink STATUSTEXT (opt-in).

The sink does not own a MAVLink connection: it takes any ``send(severity, text)`` callable (the
ingest side provides ``source.send_statustext``). Texts fit STATUSTEXT's 50 characters, e.g.
``uavfdd: AIRSPEED FAULT +4.8m/s`` (WARNING) and ``uavfdd: airspeed ok`` (NOTICE).

Rate limit: a token bucket (``max_per_s`` sustained, ``burst`` at once) so a flapping sensor cannot
flood the link. Messages that do not fit are not lost blindly: the latest state of each
(vehicle, sensor) is kept and sent as soon as a token is free (on the next call of any sink method),
and only if it differs from what the GCS was last told. So the ground station always ends up with
the current state, and intermediate flaps are coalesced (counted in :attr:`StatustextSink.stats`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20.ardupilotmega import MAV_SEVERITY_NOTICE, MAV_SEVERITY_WARNING

from ..channels import AOA, SENSORS, format_value
from .base import BaseSink

STATUSTEXT_MAX = 50


def alert_text(payload: dict[str, Any], *, prefix: str = "uavfdd", include_vehicle: bool = False) -> str:
    """STATUSTEXT for an alert, at most 50 characters.

    Raised: ``uavfdd: AIRSPEED FAULT +4.8m/s`` / ``uavfdd: AOA FAULT +2.0deg``; cleared:
    ``uavfdd: airspeed ok``. With ``include_vehicle`` the vehicle name follows the prefix.
    """
    sensor = str(payload.get("sensor", "?"))
    head = f"{prefix} {payload.get('vehicle', '?')}" if include_vehicle else prefix
    if payload.get("state") == "raised":
        try:
            bias = float(payload.get("bias"))  # type: ignore[arg-type]
        except (TypeError, ValueError):
            bias = math.nan
        # a sensor name outside SENSORS is shown as an angle, like the vanes
        value = format_value(sensor if sensor in SENSORS else AOA, bias, digits=1, sep="")
        text = f"{head}: {sensor.upper()} FAULT" + (f" {value}" if math.isfinite(bias) else "")
    else:
        text = f"{head}: {sensor} ok"
    return text[:STATUSTEXT_MAX]


class StatustextSink(BaseSink):
    """Send raised/cleared alerts through ``send(severity, text)``, rate-limited and coalesced.

    Raised → WARNING (4); cleared → ``cleared_severity`` (NOTICE, 5, by default).
    Exceptions from ``send`` are counted (``stats["send_errors"]``), never propagated.
    """

    def __init__(
        self,
        send: Callable[[int, str], None],
        *,
        max_per_s: float = 1.0,
        burst: int = 3,
        cleared_severity: int = MAV_SEVERITY_NOTICE,
        prefix: str = "uavfdd",
        include_vehicle: bool = False,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not callable(send):
            raise TypeError("StatustextSink needs a callable send(severity, text)")
        if not max_per_s > 0 or burst < 1:
            raise ValueError(f"StatustextSink: max_per_s must be > 0 and burst >= 1 (got {max_per_s}, {burst})")
        self._send = send
        self.max_per_s = float(max_per_s)
        self.burst = int(burst)
        self.cleared_severity = int(cleared_severity)
        self.prefix = prefix
        self.include_vehicle = include_vehicle
        self._clock = clock
        self._tokens = float(burst)
        self._t_last = clock()
        self._pending: dict[tuple[str, str], tuple[int, str]] = {}  # key → (severity, text), insertion-ordered
        self._told: dict[tuple[str, str], str] = {}  # key → state last sent ("raised"/"cleared")
        self._pending_state: dict[tuple[str, str], str] = {}
        self._closed = False
        self.stats = {"sent": 0, "coalesced": 0, "send_errors": 0}

    def on_alert(self, payload: dict[str, Any]) -> None:
        if self._closed:
            return
        key = (str(payload.get("vehicle", "?")), str(payload.get("sensor", "?")))
        state = "raised" if payload.get("state") == "raised" else "cleared"
        sev = MAV_SEVERITY_WARNING if state == "raised" else self.cleared_severity
        if key in self._pending:
            self.stats["coalesced"] += 1
            del self._pending[key]  # re-insert at the end: newest last
        self._pending[key] = (sev, alert_text(payload, prefix=self.prefix, include_vehicle=self.include_vehicle))
        self._pending_state[key] = state
        self._pump()

    def on_estimate(self, payload: dict[str, Any]) -> None:
        if self._pending:
            self._pump()

    def on_status(self, payload: dict[str, Any]) -> None:
        if self._pending:
            self._pump()

    def flush(self) -> None:
        if self._pending:
            self._pump()

    def close(self) -> None:
        """Send what is still pending (the GCS should know the final state), then stop."""
        if self._closed:
            return
        for key in list(self._pending):
            self._emit(key)
        self._closed = True

    @property
    def pending(self) -> int:
        return len(self._pending)

    def _refill(self) -> None:
        now = self._clock()
        self._tokens = min(float(self.burst), self._tokens + (now - self._t_last) * self.max_per_s)
        self._t_last = now

    def _pump(self) -> None:
        if self._closed:
            return
        self._refill()
        while self._pending and self._tokens >= 1.0:
            key = next(iter(self._pending))
            if self._emit(key):
                self._tokens -= 1.0

    def _emit(self, key: tuple[str, str]) -> bool:
        """Send the pending message for ``key``; returns False if it was redundant (not sent)."""
        sev, text = self._pending.pop(key)
        state = self._pending_state.pop(key)
        if self._told.get(key, "cleared") == state:
            self.stats["coalesced"] += 1  # flapped back to what the GCS already knows
            return False
        try:
            self._send(sev, text)
        except Exception:  # a broken link must not stop the monitor
            self.stats["send_errors"] += 1
            return True
        self._told[key] = state
        self.stats["sent"] += 1
        return True
