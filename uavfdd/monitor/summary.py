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
    ``stopped`` …). ``failures``: what made the run fail, each with its exit code (README, "Exit
    codes"); :attr:`exit_code` is the largest (0: none). ``warm_up_s``: host seconds the estimator's
    kernels took to load (or compile, ``compiled``).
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
    failures: list[tuple[int, str]] = field(default_factory=list)
    first_estimate_s: float | None = None
    """Host seconds from the start of the run to the first estimate."""
    warm_up_s: float | None = None
    compiled: bool | None = None

    def fail(self, code: int, text: str) -> None:
        """The run failed: exit ``code`` (1: it ran but lost data or a sink failed; 2: it could not run)."""
        self.failures.append((int(code), text))

    @property
    def exit_code(self) -> int:
        return max((c for c, _ in self.failures), default=0)

    def as_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "exit_code": self.exit_code}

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
        lines.extend(self._link_lines())
        damage = damage_line(self.ingest.get("counters") or {})
        if damage:
            lines.append(f"damaged input: {damage}")
        for name, n in self.sink_errors.items():
            if n:
                lines.append(f"sink {name}: {n} errors")
        lines.extend(f"error: {e}" for e in self.errors)
        lines.extend(f"FAILED: {text}" for _, text in self.failures if text not in self.errors)
        return "\n".join(lines)

    def _link_lines(self) -> list[str]:
        """MAVLink link health per sender, as MAVProxy shows it (only for MAVLink sources)."""
        stats = self.ingest.get("link_stats") or {}
        senders = stats.get("senders") or {}
        out = []
        for name, st in senders.items():
            out.append(f"link {name}: {link_text(st)}")
        gaps = self.link.get("telemetry_gaps", 0)
        if gaps or self.link.get("lost"):
            out.append(f"link lost {self.link.get('lost', 0) + gaps} time(s), regained "
                       f"{self.link.get('regained', 0) + self.link.get('telemetry_regained', 0)}")
        return out


DAMAGE_KEYS = (
    ("bad_crc", "bad CRC"),
    ("corrupt", "corrupt frames"),
    ("junk_bytes", "junk bytes"),
    ("truncated", "truncated"),
    ("unknown_id", "unknown messages"),
    ("nan", "NaN/inf values"),
    ("absurd", "absurd values"),
    ("duplicate", "duplicates"),
    ("out_of_order", "out of order"),
    ("invalid", "invalid fields"),
    ("reboot", "reboots"),
)
"""Ingest counters that say the input was damaged, and how the summary names them."""


def damage_line(counters: dict[str, Any]) -> str:
    """``"3 bad CRC, 1,024 junk bytes"``: the non-zero damage counters ("" if none)."""
    return ", ".join(f"{int(counters[k]):,} {label}" for k, label in DAMAGE_KEYS if counters.get(k))


def link_text(stats: dict[str, Any]) -> str:
    """``"4,234 packets, 485 lost (10.3 %), 143.0/s"`` from a link-statistics table."""
    pct = stats.get("loss_pct")
    rate = stats.get("rate_hz")
    text = f"{int(stats.get('received') or 0):,} packets, {int(stats.get('lost') or 0):,} lost"
    text += f" ({pct:.1f} %)" if pct is not None else ""
    return text + (f", {rate:.1f}/s" if rate is not None else "")


def print_summary(summary: Summary, stream: IO[str] | None = None) -> None:
    """Print :meth:`Summary.format` on ``stream`` (standard output if None)."""
    print(summary.format(), file=stream or sys.stdout)
