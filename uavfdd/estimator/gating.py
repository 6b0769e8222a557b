"""When a vehicle's estimator runs: the airborne rule every method shares (README, "Live monitor").

An estimator runs only while the vehicle is airborne: its measured airspeed above
``airspeed_floor`` and, where a heartbeat says so, armed. The DMAE coordinator
(:class:`~uavfdd.estimator.online.VehicleEstimator`) and the autopilot baselines
(:mod:`uavfdd.estimator.baselines`) both gate on this one rule, so every method is judged on the
same stretch of every flight.
"""

from __future__ import annotations

from typing import Protocol

GROUNDED = "on the ground (airspeed below floor or disarmed): estimator idle"
"""The status message of an idle estimator."""


class GateSettings(Protocol):
    """The two settings the rule reads (:class:`~uavfdd.estimator.settings.EstimatorSettings` has them)."""

    airspeed_floor: float
    require_armed: bool


def airborne(airspeed: float | None, armed: bool | None, settings: GateSettings) -> bool:
    """The latest measured airspeed (m/s; ``None`` if none yet) is above ``airspeed_floor``, and the
    vehicle is not known to be disarmed when ``require_armed`` (``armed`` is ``None`` before any
    heartbeat)."""
    if airspeed is None or not airspeed > settings.airspeed_floor:
        return False
    return not (settings.require_armed and armed is False)
