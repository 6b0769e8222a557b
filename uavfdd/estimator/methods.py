"""Estimation methods: each one a named set of parts around the DMAE decision.

A method says how its DMAE is set up (covariance adaptation on or off, the fault prior) and which
parts run beside it. The parts are the rooms of :mod:`uavfdd.estimator`; the README section
"Architecture" says what each does and where a new one goes:

=====================  ==============================================================================
part                   what it does (module)
=====================  ==============================================================================
``vane_epochs``        every AoA/sideslip sample opens its own decision epoch (:mod:`.online`)
``airspeed_hypothesis`` a second DMAE whose fault model biases the airspeed alone (:mod:`.airspeed`)
``main_vanes_only``    the all-channel model serves the vanes; an airspeed bias it wins is absorbed
                       (:mod:`.main`)
``heal``               the end of a fault a model missed is no new fault (:mod:`.heal`)
``late_join``          a channel joins a running fault late only above its minimum detectable fault
                       (:mod:`.late_join`)
``stuck``              a frozen reading is not fused and is alerted as stuck (:mod:`.stuck`)
``still_check``        with ``stuck``: a reading that stopped following the model while its noise goes on,
                       as behind an air-data computer, is stuck too (:mod:`.still`)
``sensors``            each sensor's noise, resolution, rate and lag learned from the flight and used
                       for ``R``, the lag and the stuck test (:mod:`.sensors`)
``wind_check``         the GNSS wind triangle checks the airspeed for slow drifts (:mod:`.drift`)
``sag_check``          an airspeed falling away from the model within seconds, against the spread of
                       such drops measured on the flight: a blocked pitot (:mod:`.sag`)
``altimeter_check``    an airspeed whose error follows the height climbed, as a blocked static port or a
                       sealed pitot line makes it: a GLR against the wind triangle (:mod:`.altimeter`)
``input_between``      what the IMU's input does between its samples, measured, goes into the model's
                       IMU noise ``Q`` (:mod:`.input_gap`)
``vane_onset``         with ``sensors``: a new vane bias stands only while the reading holds it against
                       the model's open-loop prediction (:mod:`.onset`)
=====================  ==============================================================================

A method also says which per-vehicle estimator it builds (:attr:`Method.estimator`): the DMAE
methods build :class:`~uavfdd.estimator.online.VehicleEstimator`; the autopilot baselines ``px4``
and ``ardupilot`` build their own (:mod:`uavfdd.estimator.baselines`), with the same
``feed``/``flush``/``status`` interface (:class:`PerVehicle`) and the same payloads.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from .params import P0F_CHANNEL, P0F_REF, DmaeParams

if TYPE_CHECKING:
    from .alerts import AlertSettings
    from .counters import Counters
    from .settings import EstimatorSettings
    from .vehicle_file import VehicleSettings

PARTS = ("vane_epochs", "airspeed_hypothesis", "main_vanes_only", "heal", "late_join", "stuck", "still_check", "sensors",
         "wind_check", "sag_check", "altimeter_check", "input_between", "vane_onset")
"""Every part a method can have."""


class PerVehicle(Protocol):
    """One vehicle's estimator, whatever the method: samples in, ``(kind, payload)`` outputs out."""

    sysid: int
    vehicle: str
    counters: Counters

    def feed(self, sample: Any) -> list[tuple[str, dict[str, Any]]]: ...

    def flush(self) -> list[tuple[str, dict[str, Any]]]: ...

    def status(self, **extra: Any) -> dict[str, Any]: ...


EstimatorFactory = Callable[[int, "EstimatorSettings", "AlertSettings | None", "VehicleSettings | None"], PerVehicle]
"""``(sysid, settings, alert settings, vehicle file) -> PerVehicle``."""


def dmae_estimator(sysid: int, settings: EstimatorSettings, alerts: AlertSettings | None,
                   vehicle_file: VehicleSettings | None = None) -> PerVehicle:
    """The DMAE coordinator of the methods built around it, starting from ``vehicle_file``'s sensors."""
    from .online import VehicleEstimator

    return VehicleEstimator(sysid, settings, alerts, vehicle_file=vehicle_file)


def px4_estimator(sysid: int, settings: EstimatorSettings, alerts: AlertSettings | None,
                   vehicle_file: VehicleSettings | None = None) -> PerVehicle:
    """PX4's airspeed validator as a baseline (:mod:`uavfdd.estimator.baselines.px4`)."""
    from .baselines.px4 import px4_estimator as make

    return make(sysid, settings, alerts)


def ardupilot_estimator(sysid: int, settings: EstimatorSettings, alerts: AlertSettings | None,
                   vehicle_file: VehicleSettings | None = None) -> PerVehicle:
    """ArduPilot's airspeed health check as a baseline (:mod:`uavfdd.estimator.baselines.ardupilot`)."""
    from .baselines.ardupilot import ardupilot_estimator as make

    return make(sysid, settings, alerts)


@dataclass(frozen=True)
class Method:
    """One estimation method: its DMAE set-up and the parts beside the decision, or, for a method
    that is no DMAE, the estimator it builds instead."""

    name: str
    summary: str
    adaptive: bool = True
    """Covariance adaptation, eqs. (33)–(34)."""
    fault_prior: tuple[float, float, float] = P0F_REF
    """``P₀_f`` (V, α, β: m²/s², rad², rad²) of the fault filter's reinitialisation (Fig. 2)."""
    parts: tuple[str, ...] = ()
    estimator: EstimatorFactory = dmae_estimator
    """What one vehicle's estimator is (:class:`PerVehicle`)."""

    @property
    def is_dmae(self) -> bool:
        """Built around the DMAE (the paper's methods and ``dmae-uav``), not an autopilot baseline."""
        return self.estimator is dmae_estimator

    def dmae_params(self, **kw: object) -> DmaeParams:
        """This method's DMAE parameters (the paper's reference values unless ``kw`` says otherwise)."""
        return DmaeParams(adaptive=self.adaptive, P0_f=self.fault_prior, **kw)  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        unknown = [p for p in self.parts if p not in PARTS]
        if unknown:
            raise ValueError(f"method {self.name}: unknown part(s) {unknown}; known: {list(PARTS)}")


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method("dmae-ca", "the paper's DMAE with covariance adaptation (Section III-B)", True, P0F_REF),
        Method("dmae", "the paper's baseline DMAE without adaptation (Section III-A)", False, P0F_REF),
        Method("dmae-uav", "DMAE-CA for UAV telemetry: the airspeed prior in its own unit, and every part",
               True, P0F_CHANNEL, PARTS),
        Method("px4", "baseline: PX4 airspeed_selector's checks (innovation integral, data stuck) and wind "
               "estimator, at their defaults", estimator=px4_estimator),
        Method("ardupilot", "baseline: ArduPilot AP_Airspeed health probability on an EKF3-like wind "
               "filter's test ratio, at its defaults", estimator=ardupilot_estimator),
    )
}
"""The methods by name (the evaluation runs them in this order)."""

DEFAULT_METHOD = "dmae-uav"
"""The method the monitor, review and the evaluation's reference tables use unless told otherwise."""


def get_method(name: str) -> Method:
    """The method called ``name`` (``ValueError`` naming the known ones otherwise)."""
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; choose one of {list(METHODS)}") from None
