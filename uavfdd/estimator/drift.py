"""The drift check: the GNSS wind triangle (:mod:`.wind`) as a detector of slow airspeed faults.

Slow faults (a drifting, icing pitot) have no onset for DMAE to see. The wind triangle estimates
the airspeed bias against GNSS ground velocity; a ``drift`` finding needs ``|b̂| ≥ max(k σ_b, floor)``
with the level ``k`` following the turbulence the check sees (:meth:`WindCheckSettings.level`).

When the model that calls the airspeed lets go of a bias it held, or heals one, the check is told
(:meth:`DriftCheck.release`): its bias variance is widened by the bias squared, so a converged
bias does not keep a healed pitot's alert up as a "drift".

It is also the independent reference that tells which side of a step is healthy: a fault whose
onset the DMAE missed has moved the triangle's bias by then, so a new airspeed bias that undoes it
is the sensor returning (:meth:`DriftCheck.ends_offset`), not a new fault.
"""

from __future__ import annotations

import math

import numpy as np

from ..payloads import finite
from .findings import Finding, significant
from .settings import WindCheckSettings
from .wind import WindTriangle, air_direction_ned


class DriftCheck:
    """One vehicle's wind triangle and its drift finding (made at each estimator start)."""

    def __init__(self, settings: WindCheckSettings, z: float, floor: float) -> None:
        """``z``, ``floor``: the isolation bar of the main model's airspeed estimate (for :meth:`follow`)."""
        self.settings = settings
        self.triangle = WindTriangle(q_wind=0.01**2, q_bias=0.2**2)
        self.z = z
        self.floor = floor
        self._held = math.nan  # the airspeed bias the main model holds, where it calls the airspeed
        self.level = settings.k_max
        """The drift level in σ at the last decision."""

    def update(self, t: float, v_ground: np.ndarray, airspeed: float, phi: float, theta: float, psi: float,
               alpha: float, beta: float) -> None:
        """One GNSS ground velocity (NED, m/s) with the measured airspeed, the attitude and the
        estimator's α, β (rad) at its time."""
        self.triangle.update(t, v_ground, airspeed, air_direction_ned(phi, theta, psi, alpha, beta))

    def release(self, var: float) -> None:
        """A model that calls the airspeed let go of a bias (m²/s² of its square)."""
        self.triangle.release_bias(var)

    def follow(self, fault: bool, healed: bool, f: float, fs: float) -> None:
        """Where the main model calls the airspeed (no airspeed hypothesis): its decision's airspeed
        estimate ``f ± fs`` while its fault hypothesis won (``fault``), or healed (``healed``).
        Releases the bias it let go of, or healed."""
        sig = significant(f, fs, self.z, self.floor)
        if healed and sig:
            self.release(f * f)
        held = fault and sig
        if not held and math.isfinite(self._held):
            self.release(self._held ** 2)
        self._held = f if held else math.nan

    def ends_offset(self, f: float, sf: float) -> bool:
        """Is a new airspeed bias ``f ± sf`` (m/s) the sensor returning from an offset the triangle holds?
        Its bias ``b̂ ± σ_b`` must be at least ``end_z σ_b`` from zero, of the opposite sign, and undone
        by ``f`` within ``end_k √(sf² + σ_b²)``."""
        w, s = self.triangle, self.settings
        b, sb = w.bias
        if not (w.ready and math.isfinite(b) and math.isfinite(f) and math.isfinite(sf)):
            return False
        return (abs(b) >= s.end_z * sb and b * f < 0.0
                and abs(f + b) <= s.end_k * math.sqrt(sf * sf + sb * sb))

    def agrees(self, f: float) -> bool:
        """The triangle holds an airspeed offset of the sign of ``f``, at least ``end_z σ_b`` from zero."""
        w = self.triangle
        b, sb = w.bias
        return w.ready and math.isfinite(b) and b * f > 0.0 and abs(b) >= self.settings.end_z * sb

    def finding(self) -> Finding | None:
        """A drift finding on the airspeed, or None; sets :attr:`level` for this decision."""
        w = self.triangle
        self.level = self.settings.level(w.turbulence)
        b, sb = w.bias
        if w.ready and significant(b, sb, self.level, self.settings.floor):
            return Finding(0, "drift", b, sb)
        return None

    def payload(self) -> dict:
        """The ``wind`` entry of an estimate."""
        w = self.triangle
        b, sb = w.bias
        return {"ready": w.ready, "airspeed_bias": finite(b), "sigma": finite(sb),
                "residual_rms": finite(w.residual_rms), "turbulence": finite(w.turbulence),
                "alert_k": self.level, "wind_ned": [finite(v) for v in w.x[:3]]}
