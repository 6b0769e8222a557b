"""What a detector says about one air-data channel at one decision: the one type every detector returns.

The coordinator (:class:`~uavfdd.estimator.online.VehicleEstimator`) collects findings from the
DMAE decision and the other detectors, keeps one per channel (the first in its order of
precedence), and hands them to :class:`~uavfdd.estimator.alerts.AlertTracker`, which confirms and
clears alerts from them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True, slots=True)
class Finding:
    """Channel ``channel`` looks faulty to a detector: by ``bias ± sigma`` (m/s or rad), of this ``kind``."""

    channel: int
    """0 airspeed, 1 AoA, 2 sideslip (:mod:`uavfdd.channels`)."""
    kind: str
    """``bias`` (a model's fault estimate), ``stuck`` (a frozen reading), ``drift`` (the wind triangle),
    ``blockage`` (a sag against the model, :mod:`.sag`)."""
    bias: float
    """The reading minus what the vehicle's motion says it should be (m/s or rad)."""
    sigma: float
    """1σ of ``bias`` (same unit; NaN where the detector has none)."""
    evidence: Mapping[str, Any] = field(default_factory=dict)
    """What the detector saw, for people (plain JSON values)."""


def significant(f: float, sigma: float, z: float, floor: float) -> bool:
    """``|f| ≥ max(z σ, floor)``: statistically and practically significant (NaN ``f`` or ``σ`` never is)."""
    return math.isfinite(f) and abs(f) >= max(z * sigma, floor)  # max(nan, floor) is nan: False


def isolate(fault: bool, f: Sequence[float], f_sigma: Sequence[float], z: float,
            floors: Sequence[float]) -> dict[int, Finding]:
    """A model's findings: while its fault hypothesis wins (``fault``), every channel whose fault
    estimate is significant, ``|f̂_i| ≥ max(z σ_i, floor_i)`` (NaN channels never are)."""
    if not fault:
        return {}
    return {c: Finding(c, "bias", float(f[c]), float(f_sigma[c]))
            for c in range(len(floors)) if significant(float(f[c]), float(f_sigma[c]), z, float(floors[c]))}
