"""What one vehicle's estimator counted: the coordinator's fixed counters and the parts' own tallies."""

from __future__ import annotations

from dataclasses import dataclass, field


class Tally(dict):
    """Counts by name that the parts keep (``heals``, ``stuck_detected`` …); a name appears once counted."""

    def add(self, name: str, n: int = 1) -> None:
        self[name] = self.get(name, 0) + n


@dataclass
class Counters:
    """One vehicle's counters over its whole flight (they survive the estimator's restarts)."""

    samples: int = 0
    imu: int = 0
    measurements: int = 0
    skipped_nonfinite: int = 0
    skipped_late: int = 0
    skipped_backwards: int = 0
    resets: int = 0
    reboots: int = 0
    imu_gaps: int = 0
    numerical_failures: int = 0
    epochs: int = 0
    alerts: int = 0
    extra: Tally = field(default_factory=Tally)
    """The parts' tallies."""

    def as_dict(self) -> dict[str, int]:
        d = {k: v for k, v in self.__dict__.items() if k != "extra"}
        d.update(self.extra)
        return d
