"""Estimator parameters: one frozen dataclass, SPEC §3–6 reference values as defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

METHODS = ("dmae-ca", "dmae", "dmae-uav")
"""``dmae-ca``: covariance adaptation (Section III-B, the default); ``dmae``: the paper's baseline;
``dmae-uav``: DMAE-CA with fault priors in each channel's own units (:data:`P0F_CHANNEL`); the
monitor adds stuck-sensor detection on top of it (:mod:`uavfdd.estimator.online`)."""

DEG = math.pi / 180.0
P0F_CHANNEL = (3.0**2, 100.0, 100.0)
"""dmae-uav fault prior: σ = 3 m/s on airspeed (the size of fault worth detecting, in its own unit,
instead of the reference 100 m²/s²); the angles keep the reference 100 rad². Measured with
``uavfdd evaluate``: priors of 2° or 3° on the angles catch more vane steps but let turbulence
gusts lock the fault filter in (14–25 false alarms in 3 fault-free hours), see the README."""

Q_REF = (1e-4, 1e-4, 1e-4, 3e-8, 3e-8, 3e-8)
R_REF = (1e-2, 3e-6, 3e-6, 3e-8, 3e-8, 3e-8)
QF_BASELINE = (1e-4, (1e-2 * math.pi / 180) ** 2, (1e-2 * math.pi / 180) ** 2)
FAULT_NAMES = ("V", "alpha", "beta")


@dataclass(frozen=True)
class DmaeParams:
    """Everything the DMAE arithmetic needs. Variances are per second for ``Q``/``Q_f`` (continuous
    intensities, multiplied by Δt in eq. 41) and absolute for ``R``, ``P0``, ``P0_f``.

    ``fault_channels`` lists which air-data channels (0 = V, 1 = α, 2 = β) have a sensor, hence a
    fault state: the fault vector follows the channels actually measured.
    """

    method: str = "dmae-ca"
    Q: tuple[float, ...] = Q_REF
    R: tuple[float, ...] = R_REF
    P0: tuple[float, ...] = (1.0,) * 6
    fault_channels: tuple[int, ...] = (0, 1, 2)
    Qf: tuple[float, ...] | None = None
    """Fault random-walk intensity; ``None`` → the method's reference (0 with adaptation, else QF_BASELINE)."""
    x0_f: float = 0.001
    P0_f: tuple[float, ...] | None = None
    """Fault prior variances (V, α, β); ``None`` → the method's: the reference 100 for all three for
    ``dmae``/``dmae-ca``, :data:`P0F_CHANNEL` for ``dmae-uav``."""
    p0_af: float = 0.1
    p_min: float = 0.001
    p_max: float = 0.999
    window: int = 40
    warmup: int = 0
    """Decisions after a (re)start during which the hypotheses stay at their priors and the fault
    filter is reinitialised from the no-fault filter: lets the filters converge from ``P₀`` and the
    adaptation window fill before anything is decided. 0 = decide from the first step (the paper)."""
    ut_alpha: float = 0.8
    ut_beta: float = 2.0
    ut_kappa: float = 0.0
    angle_var_cap: float = math.radians(30.0) ** 2
    """Numerical safety net: variance cap of α, β, φ, θ (rad²); ψ capped at π²; V at (50 m/s)²."""
    extra: dict = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}; choose one of {METHODS}")
        if len(self.Q) != 6 or len(self.R) != 6 or len(self.P0) != 6:
            raise ValueError("Q, R and P0 need 6 diagonal entries")
        if not self.fault_channels or any(c not in (0, 1, 2) for c in self.fault_channels):
            raise ValueError("fault_channels must be a non-empty subset of (0, 1, 2)")
        if len(set(self.fault_channels)) != len(self.fault_channels):
            raise ValueError("fault_channels has duplicates")
        if not 1 <= self.window <= 4000:
            raise ValueError("window must be in 1..4000")
        if any(v <= 0 for v in self.R) or any(v <= 0 for v in self.P0) or any(v <= 0 for v in self.p0f()):
            raise ValueError("R, P0 and P0_f must be positive")

    @property
    def adaptive(self) -> bool:
        return self.method in ("dmae-ca", "dmae-uav")

    @property
    def n_f(self) -> int:
        return len(self.fault_channels)

    def qf(self) -> tuple[float, float, float]:
        """Fault process intensity for the full (V, α, β) set (SPEC §5)."""
        if self.Qf is not None:
            q = tuple(self.Qf)
            if len(q) != 3:
                raise ValueError("Qf needs 3 entries (V, alpha, beta)")
            return q  # type: ignore[return-value]
        return (0.0, 0.0, 0.0) if self.adaptive else QF_BASELINE

    def p0f(self) -> tuple[float, float, float]:
        if self.P0_f is None:
            return P0F_CHANNEL if self.method == "dmae-uav" else (100.0, 100.0, 100.0)
        p = tuple(self.P0_f)
        if len(p) == 1:
            p = p * 3
        if len(p) != 3:
            raise ValueError("P0_f needs 1 or 3 entries")
        return p  # type: ignore[return-value]


PAPER = DmaeParams()
"""The reference configuration of the paper's simulation (Section IV)."""
