"""What a pipeline run did: :class:`Summary`, returned by the runners, and the lines printed at its end."""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field
from typing import IO, Any


@dataclass
class Summary:
    """What a pipeline run did (returned by :func:`~uavfdd.monitor.runner.run_monitor` and
    :func:`~uavfdd.monitor.runner.run_replay`): counts, the alerts raised and cleared, each vehicle's last
    status, the ingest, link and sink statistics, and the errors that did not stop it.

    ``wall_time_s``: host seconds from start to stop. ``reason``: why it ended (``end of log``,
    ``stopped`` …).
    The worker updates the counts while the run goes on.
    """

    source: str
    reason: str = ""
    wall_time_s: float = 0.0
    samples: int = 0
    imu_samples: int = 0
    raw_messages: int = 0
    estimates: int = 0
    statuses: int = 0
    alerts: list[dict[str, Any]] = field(default_factory=list)
    dropped: int = 0
    queue_max_depth: int = 0
    vehicles: dict[str, dict[str, Any]] = field(default_factory=dict)
    ingest: dict[str, Any] = field(default_factory=dict)
    link: dict[str, Any] = field(default_factory=dict)
    sink_errors: dict[str, int] = field(default_factory=dict)
    sink_stats: dict[str, Any] = field(default_factory=dict)
    estimator_errors: int = 0
    mcap_path: str | None = None
    errors: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def format(self) -> str:
        """A few human lines for the end of a run."""
        rate = self.imu_samples / self.wall_time_s if self.wall_time_s > 0 else math.nan
        lines = [
            f"{self.source}: {self.reason or 'done'} after {self.wall_time_s:.1f} s — "
            f"{self.samples} samples ({self.imu_samples} IMU, {rate:,.0f} IMU/s), {self.estimates} estimates, "
            f"{len(self.alerts)} alert events, dropped {self.dropped}",
        ]
        for a in self.alerts:
            lines.append(f"  {a.get('t_boot', math.nan):9.2f} s {a.get('vehicle')} {a.get('state'):7s} {a.get('message')}")
        if self.mcap_path:
            lines.append(f"MCAP: {self.mcap_path}")
        for name, n in self.sink_errors.items():
            if n:
                lines.append(f"sink {name}: {n} errors")
        lines.extend(f"error: {e}" for e in self.errors)
        return "\n".join(lines)


def print_summary(summary: Summary, stream: IO[str] | None = None) -> None:
    """Print :meth:`Summary.format` on ``stream`` (standard output if None)."""
    print(summary.format(), file=stream or sys.stdout)
