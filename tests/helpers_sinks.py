"""A recording sink for the pipeline tests (a plain :class:`~uavfdd.sinks.base.Sink`, no mock)."""

from __future__ import annotations

from typing import Any

from uavfdd.sinks.base import BaseSink


class Recorder(BaseSink):
    """Keeps every payload; counts flush/close."""

    def __init__(self) -> None:
        self.estimates: list[dict[str, Any]] = []
        self.alerts: list[dict[str, Any]] = []
        self.statuses: list[dict[str, Any]] = []
        self.raw = 0
        self.flushed = 0
        self.closed = 0

    def on_estimate(self, payload: dict[str, Any]) -> None:
        self.estimates.append(payload)

    def on_alert(self, payload: dict[str, Any]) -> None:
        self.alerts.append(payload)

    def on_status(self, payload: dict[str, Any]) -> None:
        self.statuses.append(payload)

    def on_raw(self, message: Any) -> None:
        self.raw += 1

    def flush(self) -> None:
        self.flushed += 1

    def close(self) -> None:
        self.closed += 1
