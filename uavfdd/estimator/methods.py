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
``sensors``            each sensor's noise, resolution, rate and lag learned from the flight and used
                       for ``R``, the lag and the stuck test (:mod:`.sensors`)
``wind_check``         the GNSS wind triangle checks the airspeed for slow drifts (:mod:`.drift`)
=====================  ==============================================================================
"""

from __future__ import annotations

from dataclasses import dataclass

from .params import P0F_CHANNEL, P0F_REF, DmaeParams

PARTS = ("vane_epochs", "airspeed_hypothesis", "main_vanes_only", "heal", "late_join", "stuck", "sensors", "wind_check")
"""Every part a method can have."""


@dataclass(frozen=True)
class Method:
    """One estimation method: its DMAE set-up and the parts beside the decision."""

    name: str
    summary: str
    adaptive: bool
    """Covariance adaptation, eqs. (33)–(34)."""
    fault_prior: tuple[float, float, float]
    """``P₀_f`` (V, α, β: m²/s², rad², rad²) of the fault filter's reinitialisation (Fig. 2)."""
    parts: tuple[str, ...] = ()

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
