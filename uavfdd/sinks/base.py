"""The sink protocol: what the monitor's worker hands every estimate, alert, status and raw record to.

Sinks share one small protocol (like python-can's ``Listener``): each receives estimates, alerts,
status and the raw telemetry record as plain payloads, the typed samples that the Foxglove topics
show (position and air-data readings, :data:`~uavfdd.sinks.topics.SAMPLE_TYPES`), and
``flush``/``close`` at the end
(:meth:`uavfdd.monitor.monitor.Monitor.stop` flushes and closes every sink).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from ..samples import RawMessage


@runtime_checkable
class Sink(Protocol):
    def on_estimate(self, payload: dict[str, Any]) -> None: ...
    def on_alert(self, payload: dict[str, Any]) -> None: ...
    def on_status(self, payload: dict[str, Any]) -> None: ...
    def on_raw(self, message: RawMessage) -> None: ...
    def on_sample(self, sample: Any) -> None: ...
    def flush(self) -> None: ...
    def close(self) -> None: ...


class BaseSink:
    """No-op implementation of :class:`Sink`; subclasses override what they need."""

    def on_estimate(self, payload: dict[str, Any]) -> None:
        pass

    def on_alert(self, payload: dict[str, Any]) -> None:
        pass

    def on_status(self, payload: dict[str, Any]) -> None:
        pass

    def on_raw(self, message: RawMessage) -> None:
        pass

    def on_sample(self, sample: Any) -> None:
        pass

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.flush()
