"""DMAE parameters: one frozen dataclass, the paper's reference values (Section IV) as defaults."""

from __future__ import annotations

from dataclasses import dataclass

from ..channels import DEG_TO_RAD
from .ukf import RK2_MAX_DT

P0F_REF = (100.0, 100.0, 100.0)
"""The reference fault prior variances (V, α, β) of Fig. 2: 100 in every channel, m²/s² for the
airspeed but rad² for the angles (the mixed units are the paper's)."""
P0F_CHANNEL = (3.0**2, 100.0, 100.0)
"""``dmae-uav`` fault prior (V, α, β): σ = 3 m/s on the airspeed, in its own unit and the size of
fault worth detecting; the angles keep the reference 100 rad² (README, "The method")."""

Q_REF = (1e-4, 1e-4, 1e-4, 3e-8, 3e-8, 3e-8)
R_REF = (1e-2, 3e-6, 3e-6, 3e-8, 3e-8, 3e-8)
QF_BASELINE = (1e-4, (1e-2 * DEG_TO_RAD) ** 2, (1e-2 * DEG_TO_RAD) ** 2)
"""Fault random-walk intensities (V, α, β) of the baseline without adaptation (Section III-A)."""


@dataclass(frozen=True)
class DmaeParams:
    """Everything the DMAE arithmetic needs. Variances are per second for ``Q``/``Q_f`` (continuous
    intensities, multiplied by Δt in eq. 41) and absolute for ``R``, ``P0``, ``P0_f``.

    ``fault_channels`` lists which air-data channels (0 = V, 1 = α, 2 = β) have a sensor, hence a
    fault state: the fault vector follows the channels actually measured.
    """

    adaptive: bool = True
    """Covariance adaptation against turbulence, eqs. (33)–(34) (DMAE-CA); False is the baseline."""
    Q: tuple[float, ...] = Q_REF
    R: tuple[float, ...] = R_REF
    P0: tuple[float, ...] = (1.0,) * 6
    fault_channels: tuple[int, ...] = (0, 1, 2)
    Qf: tuple[float, ...] | None = None
    """Fault random-walk intensity (V, α, β; per s); ``None`` → 0 with adaptation, else :data:`QF_BASELINE`."""
    x0_f: float = 0.001
    P0_f: tuple[float, ...] = P0F_REF
    """Fault prior variances (V, α, β: m²/s², rad², rad²), one value for all three, or three."""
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
    angle_var_cap: float = (30.0 * DEG_TO_RAD) ** 2
    """Numerical safety net: variance cap of α, β, φ, θ (rad²); ψ capped at π²; V at (50 m/s)²."""
    rk2_max_dt: float = RK2_MAX_DT
    """s: time updates up to this long integrate with Heun's method, longer ones with RK4."""

    def __post_init__(self) -> None:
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
    def n_f(self) -> int:
        return len(self.fault_channels)

    def qf(self) -> tuple[float, float, float]:
        """Fault process intensity for the full (V, α, β) set (eq. 31; 0 with adaptation, eq. 34)."""
        if self.Qf is not None:
            q = tuple(self.Qf)
            if len(q) != 3:
                raise ValueError("Qf needs 3 entries (V, alpha, beta)")
            return q  # type: ignore[return-value]
        return (0.0, 0.0, 0.0) if self.adaptive else QF_BASELINE

    def p0f(self) -> tuple[float, float, float]:
        """Fault prior variances for the full (V, α, β) set."""
        p = tuple(self.P0_f)
        if len(p) == 1:
            p = p * 3
        if len(p) != 3:
            raise ValueError("P0_f needs 1 or 3 entries")
        return p  # type: ignore[return-value]


PAPER = DmaeParams()
"""The reference configuration of the paper's simulation (Section IV)."""
