"""Warm-up: load the estimator's compiled kernels before the first real sample.

Loading them takes a few hundred ms. On a live link the monitor warms up before the link opens, and
for a fast replay in a child process while that process starts, so the first real estimates are not
delayed (see ``MonitorOptions.warm_up``).
"""

from __future__ import annotations

import dataclasses

from ..estimator.alerts import AlertSettings
from ..estimator.fleet import build_estimator
from ..estimator.settings import EstimatorSettings
from ..samples import Airspeed, AngleOfAttack, Attitude, Heartbeat, Imu


def warm_up_estimator(settings: EstimatorSettings, alerts: AlertSettings | None = None, seconds: float = 1.5) -> int:
    """Run a throw-away estimator on ``seconds`` (s) of synthetic level flight (50 Hz), so that its
    compiled kernels are loaded.

    Returns the number of decisions taken (> 0 once the filters ran).
    """
    est = build_estimator(255, dataclasses.replace(settings, warmup_s=0.0), alerts)
    est.feed(Heartbeat(0.0, 255, 1, 3, True))
    v = max(20.0, settings.airspeed_floor * 2.0)
    n = int(seconds * 50)
    for k in range(1, n + 1):
        t = k / 50.0
        est.feed(Imu(t, 255, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0))
        est.feed(Attitude(t, 255, 0.0, 0.0, 0.0))
        if k % 5 == 0:
            est.feed(Airspeed(t, 255, v))
            est.feed(AngleOfAttack(t, 255, 0.0))
    est.flush()
    return est.counters.epochs
