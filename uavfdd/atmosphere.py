"""International Standard Atmosphere (ISO 2533 / ICAO) and airspeed conversions.

Layers from sea level to 32 km geopotential altitude:

    0–11 km   troposphere,         lapse −6.5 K/km, T₀ = 288.15 K, p₀ = 101325 Pa
    11–20 km  lower stratosphere,  isothermal 216.65 K
    20–32 km  middle stratosphere, lapse +1.0 K/km

with the hydrostatic equation and the ideal gas law ρ = p / (R T)  (A1).
Gradient layers:   p = p_b (T / T_b)^(−g₀ / (R λ))                 (A2)
Isothermal layers: p = p_b exp(−g₀ (h − h_b) / (R T_b))             (A3)

Airspeeds: equivalent airspeed is defined by ½ ρ₀ EAS² = ½ ρ TAS², so

    TAS = EAS √(ρ₀ / ρ),   EAS = TAS √(ρ / ρ₀)                       (A4)

and a pitot tube gives EAS = √(2 q / ρ₀) from the dynamic pressure q (incompressible, A5).
All functions are vectorised with numpy and take SI units (m, Pa, K, m/s).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

G0 = 9.80665
"""Standard gravity (m/s²)."""
R_AIR = 287.05287
"""Specific gas constant of dry air (J/(kg·K))."""
T0 = 288.15
P0 = 101325.0
RHO0 = P0 / (R_AIR * T0)
"""Sea-level density, 1.2250 kg/m³."""
EARTH_RADIUS = 6356766.0
"""Earth radius used for geopotential altitude (m)."""

# (base geopotential altitude m, base temperature K, lapse rate K/m)
_LAYERS = ((0.0, 288.15, -0.0065), (11000.0, 216.65, 0.0), (20000.0, 216.65, 0.001))
_TOP = 32000.0


def _base_pressures() -> tuple[float, ...]:
    out = [P0]
    for (h_b, t_b, lam), (h_n, _, _) in zip(_LAYERS[:-1], _LAYERS[1:], strict=True):
        p_b = out[-1]
        if lam == 0.0:
            out.append(p_b * float(np.exp(-G0 * (h_n - h_b) / (R_AIR * t_b))))
        else:
            t_n = t_b + lam * (h_n - h_b)
            out.append(p_b * (t_n / t_b) ** (-G0 / (R_AIR * lam)))
    return tuple(out)


_P_BASE = _base_pressures()


class IsaState(NamedTuple):
    pressure: np.ndarray | float
    temperature: np.ndarray | float
    density: np.ndarray | float


def geopotential_altitude(z: np.ndarray | float) -> np.ndarray | float:
    """Geopotential altitude h = r z / (r + z) from geometric altitude z (m)."""
    z = np.asarray(z, dtype=float)
    return EARTH_RADIUS * z / (EARTH_RADIUS + z)


def _layer_index(h: np.ndarray) -> np.ndarray:
    return np.clip(np.searchsorted([b[0] for b in _LAYERS], h, side="right") - 1, 0, len(_LAYERS) - 1)


def isa_temperature(h: np.ndarray | float) -> np.ndarray | float:
    """ISA temperature (K) at geopotential altitude h (m), clamped to [−1 km, 32 km]."""
    h = np.clip(np.asarray(h, dtype=float), -1000.0, _TOP)
    i = _layer_index(h)
    hb = np.array([b[0] for b in _LAYERS])[i]
    tb = np.array([b[1] for b in _LAYERS])[i]
    lam = np.array([b[2] for b in _LAYERS])[i]
    out = tb + lam * (h - hb)
    return float(out) if out.ndim == 0 else out


def isa_pressure(h: np.ndarray | float) -> np.ndarray | float:
    """ISA static pressure (Pa) at geopotential altitude h (m), eqs. (A2)/(A3)."""
    h = np.clip(np.asarray(h, dtype=float), -1000.0, _TOP)
    i = _layer_index(h)
    hb = np.array([b[0] for b in _LAYERS])[i]
    tb = np.array([b[1] for b in _LAYERS])[i]
    lam = np.array([b[2] for b in _LAYERS])[i]
    pb = np.array(_P_BASE)[i]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = tb + lam * (h - hb)
        grad = pb * (t / tb) ** np.where(lam != 0.0, -G0 / (R_AIR * np.where(lam != 0.0, lam, 1.0)), 0.0)
    iso = pb * np.exp(-G0 * (h - hb) / (R_AIR * tb))
    out = np.where(lam != 0.0, grad, iso)
    return float(out) if out.ndim == 0 else out


def density(p: np.ndarray | float, t: np.ndarray | float) -> np.ndarray | float:
    """Ideal-gas density ρ = p / (R T) (kg/m³), eq. (A1)."""
    out = np.asarray(p, dtype=float) / (R_AIR * np.asarray(t, dtype=float))
    return float(out) if out.ndim == 0 else out


def isa(h: np.ndarray | float) -> IsaState:
    """ISA pressure (Pa), temperature (K) and density (kg/m³) at geopotential altitude h (m)."""
    p = isa_pressure(h)
    t = isa_temperature(h)
    return IsaState(p, t, density(p, t))


def pressure_altitude(p: np.ndarray | float) -> np.ndarray | float:
    """Geopotential altitude (m) at which the ISA pressure equals p (Pa): inverse of (A2)/(A3)."""
    p = np.asarray(p, dtype=float)
    pb = np.array(_P_BASE)
    # layer: last base pressure >= p (pressures decrease with altitude)
    i = np.clip(np.sum(p[..., None] <= pb, axis=-1) - 1, 0, len(_LAYERS) - 1)
    hb = np.array([b[0] for b in _LAYERS])[i]
    tb = np.array([b[1] for b in _LAYERS])[i]
    lam = np.array([b[2] for b in _LAYERS])[i]
    pbi = pb[i]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = p / pbi
        safe_lam = np.where(lam != 0.0, lam, 1.0)
        grad = hb + tb / safe_lam * (ratio ** (-R_AIR * safe_lam / G0) - 1.0)
        iso = hb - R_AIR * tb / G0 * np.log(ratio)
    out = np.where(lam != 0.0, grad, iso)
    return float(out) if out.ndim == 0 else out


def eas_to_tas(eas: np.ndarray | float, p: np.ndarray | float, t: np.ndarray | float) -> np.ndarray | float:
    """True airspeed from equivalent airspeed, static pressure p (Pa) and temperature T (K), eq. (A4)."""
    out = np.asarray(eas, dtype=float) * np.sqrt(RHO0 / np.asarray(density(p, t), dtype=float))
    return float(out) if out.ndim == 0 else out


def tas_to_eas(tas: np.ndarray | float, p: np.ndarray | float, t: np.ndarray | float) -> np.ndarray | float:
    """Equivalent airspeed from true airspeed, static pressure p (Pa) and temperature T (K), eq. (A4)."""
    out = np.asarray(tas, dtype=float) * np.sqrt(np.asarray(density(p, t), dtype=float) / RHO0)
    return float(out) if out.ndim == 0 else out


def eas_from_dynamic_pressure(q: np.ndarray | float, ratio: float = 2.0 / RHO0) -> np.ndarray | float:
    """EAS = √(ratio · q) for dynamic pressure q (Pa), eq. (A5); q ≤ 0 gives 0.

    The physical ratio is 2/ρ₀ (≈ 1.633 m³/kg). ArduPilot calls its calibrated factor ``ARSPD_RATIO``
    (default 1.9936) and applies it the same way, so pass that to reproduce its airspeed.
    """
    q = np.asarray(q, dtype=float)
    out = np.sqrt(np.maximum(q, 0.0) * ratio)
    return float(out) if out.ndim == 0 else out
