"""One estimator per vehicle: the driver that the live monitor, review and the evaluation share.

Samples carry the MAVLink system id of the vehicle that sent them; :class:`Fleet` routes each to
that vehicle's estimator (made on the first sample, of the kind its method builds: the DMAE's
:class:`~uavfdd.estimator.online.VehicleEstimator` or an autopilot baseline) and
hands back what it produced. A sample that makes an estimator raise is counted per vehicle, the
first few errors kept as text, and never stops the others: bad data must not end a monitor.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from .alerts import AlertSettings
from .methods import PerVehicle, get_method
from .online import Output
from .settings import EstimatorSettings
from .vehicle_file import VehicleSettings


def build_estimator(sysid: int, settings: EstimatorSettings, alerts: AlertSettings | None = None,
                    vehicle_file: VehicleSettings | None = None) -> PerVehicle:
    """Vehicle ``sysid``'s estimator, of the kind its method builds (:attr:`~.methods.Method.estimator`:
    the DMAE coordinator, or an autopilot baseline with the same interface); ``vehicle_file``: the
    sensors a DMAE method starts from (the baselines learn nothing and ignore it)."""
    return get_method(settings.method).estimator(sysid, settings, alerts, vehicle_file)


MAX_ERROR_TEXTS = 3
"""Error texts kept per fleet (every error is counted)."""


@dataclass
class FleetErrors:
    """Estimator exceptions: how many, per vehicle, and the first few as text."""

    count: int = 0
    per_vehicle: dict[str, int] = field(default_factory=dict)
    texts: list[str] = field(default_factory=list)

    def add(self, est: PerVehicle, exc: BaseException, where: str = "") -> None:
        self.count += 1
        self.per_vehicle[est.vehicle] = self.per_vehicle.get(est.vehicle, 0) + 1
        if len(self.texts) < MAX_ERROR_TEXTS:
            self.texts.append(f"estimator {est.vehicle}{where}: {type(exc).__name__}: {exc}")


class Fleet:
    """The vehicles' estimators, by system id; ``feed`` a sample, ``flush`` at the end of data."""

    def __init__(self, settings: EstimatorSettings | None = None, alerts: AlertSettings | None = None,
                 vehicle: VehicleSettings | None = None) -> None:
        """``vehicle``: the sensors every vehicle's estimator starts from (``VEHICLE.toml``)."""
        self.settings = settings or EstimatorSettings()
        self.alert_settings = alerts or AlertSettings()
        self.vehicle = vehicle
        self.estimators: dict[int, PerVehicle] = {}
        self.errors = FleetErrors()

    def __len__(self) -> int:
        return len(self.estimators)

    def __iter__(self) -> Iterator[PerVehicle]:
        return iter(list(self.estimators.values()))

    def get(self, sysid: int) -> PerVehicle:
        """The estimator of vehicle ``sysid`` (made on first use)."""
        est = self.estimators.get(sysid)
        if est is None:
            est = self.estimators[sysid] = build_estimator(sysid, self.settings, self.alert_settings,
                                                            vehicle_file=self.vehicle)
        return est

    def feed(self, sample: Any) -> tuple[PerVehicle, list[Output]]:
        """Route one sample to its vehicle; returns that estimator and what it produced (``[]`` if it raised)."""
        est = self.estimators.get(sample.sysid) or self.get(sample.sysid)
        try:
            return est, est.feed(sample)
        except Exception as exc:  # noqa: BLE001 - bad data must never stop the other vehicles
            self.errors.add(est, exc)
            return est, []

    def flush_one(self, est: PerVehicle) -> list[Output]:
        """End of one vehicle's data (its link went quiet): take its pending decision, report status."""
        try:
            return est.flush()
        except Exception as exc:  # noqa: BLE001
            self.errors.add(est, exc, " (flush)")
            return []

    def flush(self) -> Iterator[tuple[PerVehicle, list[Output]]]:
        """End of data: every vehicle's last outputs."""
        for est in self:
            yield est, self.flush_one(est)
