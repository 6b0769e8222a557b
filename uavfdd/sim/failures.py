"""Physical pitot-static failures, written in the pressures the airspeed sensor measures.

A pitot-static airspeed sensor measures the differential pressure ``Δp = p_line − p_static`` between
the total-pressure line (the ram port, with a small drain hole to let water out) and the static
port. Healthy, ``p_line = p_t = p_s + q`` with ``q`` the dynamic pressure, so ``Δp = q`` and the
indicated (equivalent) airspeed is ``EAS = √(2 Δp / ρ₀)`` (:mod:`uavfdd.atmosphere`, eq. A5). The
failures behind real accidents change what ``p_line`` and ``p_static`` are, not the airspeed
itself; each function below maps the true pressures to the sensed ``Δp`` (Pa) on a time grid:

* ``blocked`` — ram port blocked, drain open: the trapped line bleeds through the drain to ambient
  (static) pressure, ``dp_line/dt = −(p_line − p_s − k q)/τ``: the reading decays toward zero
  (``k = 0``, a full blockage) or toward a fraction ``k`` of the dynamic pressure (a partial one)
  with time constant ``τ`` (s, the fault's ``magnitude``; ``k`` its ``param``, default 0);
* ``trapped`` — ram port and drain blocked: ``p_line`` is held at its value at onset (plus
  ``magnitude`` Pa), so ``Δp = p_line − p_s(t)`` rises as the aircraft climbs and falls as it
  descends, like an altimeter, and no longer follows the airspeed;
* ``static`` — static port blocked: ``p_static`` is held at its onset value, ``Δp = p_t(t) − p_s(t_on)``:
  the reading falls as the aircraft climbs and rises as it descends (and the reported static pressure
  freezes, :func:`static_reading`);
* ``icing`` — ice narrowing the ram port with the drain open, a scale-factor loss growing over tens of
  seconds: ``Δp = q (1 − s τ)²`` for ``τ = t − t_on`` (floored at 0), i.e. the airspeed reads
  ``V (1 − s τ)``, ``s = magnitude`` (1/s; 0.0045/s ≈ −0.1 m/s per s at 22 m/s);
* ``water`` — water in the line: a hydrostatic offset of ``magnitude`` Pa (about 9.8 Pa per mm of
  water column) plus sloshing noise of std ``param`` Pa (default half the offset).

Where each comes from (accident and incident reports) is in the README, "Physical failures".
Everything is SI; ``t`` in s on the flight clock; the failures act on ``t_on ≤ t < t_off``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from .. import atmosphere

PRESSURE_KINDS = ("blocked", "trapped", "static", "icing", "water")
"""Fault kinds modelled in pressures (airspeed only)."""


def _active(t: np.ndarray, t_on: float, t_off: float) -> np.ndarray:
    return (t >= t_on) & (t < t_off)


def blocked(t: np.ndarray, q: np.ndarray, p_s: np.ndarray, dp: np.ndarray, t_on: float, t_off: float,
            tau: float, k: float = 0.0) -> np.ndarray:
    """Ram port blocked, drain open: ``Δp`` relaxes from its value at onset toward ``k q`` with time
    constant ``tau`` (s). The line pressure obeys ``dp_line/dt = −(p_line − c)/τ`` with the target
    ``c = p_s + k q``; with ``c`` linear between grid samples the update is exact,
    ``x₊ = a (x − c) + c₊ − τ ċ (1 − a)``, ``a = e^{−Δt/τ}``, ``ċ = (c₊ − c)/Δt``.
    Returns the sensed ``Δp`` (a copy of ``dp`` outside the failure)."""
    out = np.array(dp, dtype=float, copy=True)
    on = np.flatnonzero(_active(t, t_on, t_off))
    if on.size == 0:
        return out
    c = p_s + k * q
    i0 = on[0]
    x = p_s[i0] + dp[i0]
    out[i0] = x - p_s[i0]
    for i in on[1:]:
        h = t[i] - t[i - 1]
        a = math.exp(-h / tau)
        x = a * (x - c[i - 1]) + c[i] - tau * (c[i] - c[i - 1]) / h * (1.0 - a)
        out[i] = x - p_s[i]
    return out


def trapped(t: np.ndarray, p_s: np.ndarray, dp: np.ndarray, t_on: float, t_off: float,
            offset: float = 0.0) -> np.ndarray:
    """Ram port and drain blocked: ``Δp = p_line − p_s(t)`` with ``p_line`` the total pressure at onset
    plus ``offset`` (Pa)."""
    out = np.array(dp, dtype=float, copy=True)
    on = _active(t, t_on, t_off)
    if on.any():
        i0 = int(np.argmax(on))
        out[on] = p_s[i0] + dp[i0] + offset - p_s[on]
    return out


def static_blocked(t: np.ndarray, p_s: np.ndarray, dp: np.ndarray, t_on: float, t_off: float) -> np.ndarray:
    """Static port blocked: ``Δp = p_t(t) − p_s(t_on)`` with ``p_t = p_s + Δp`` the true total pressure."""
    out = np.array(dp, dtype=float, copy=True)
    on = _active(t, t_on, t_off)
    if on.any():
        i0 = int(np.argmax(on))
        out[on] = p_s[on] + dp[on] - p_s[i0]
    return out


def icing(t: np.ndarray, dp: np.ndarray, t_on: float, t_off: float, rate: float) -> np.ndarray:
    """Scale-factor loss: ``Δp = Δp_true · max(1 − rate (t − t_on), 0)²`` (``rate`` in 1/s of airspeed)."""
    out = np.array(dp, dtype=float, copy=True)
    on = _active(t, t_on, t_off)
    out[on] *= np.maximum(1.0 - rate * (t[on] - t_on), 0.0) ** 2
    return out


def water(t: np.ndarray, dp: np.ndarray, t_on: float, t_off: float, offset: float, noise: float,
          rng: np.random.Generator) -> np.ndarray:
    """Water in the line: ``Δp + offset + N(0, noise²)`` (Pa)."""
    out = np.array(dp, dtype=float, copy=True)
    on = _active(t, t_on, t_off)
    out[on] += offset + noise * rng.standard_normal(int(on.sum()))
    return out


def sensed_pressures(t: np.ndarray, tas: np.ndarray, p_s: np.ndarray, rho: np.ndarray, failures: Iterable,
                     rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The differential pressure the sensor senses (Pa) and the static pressure it reports (Pa) at
    times ``t``, for the true airspeed ``tas`` (m/s), static pressure ``p_s`` (Pa) and density ``rho``
    (kg/m³), with the pressure failures among ``failures`` (:class:`~uavfdd.sim.faults.Fault` of a
    kind in :data:`PRESSURE_KINDS`) applied in list order."""
    t = np.asarray(t, dtype=float)
    q = 0.5 * np.asarray(rho, dtype=float) * np.asarray(tas, dtype=float) ** 2  # = ½ ρ₀ EAS²
    dp = q.copy()
    ps_out = np.array(p_s, dtype=float, copy=True)
    for f in failures:
        if f.kind == "blocked":
            dp = blocked(t, q, p_s, dp, f.t_on, f.t_off, f.magnitude, f.param or 0.0)
        elif f.kind == "trapped":
            dp = trapped(t, p_s, dp, f.t_on, f.t_off, f.magnitude)
        elif f.kind == "static":
            dp = static_blocked(t, p_s, dp, f.t_on, f.t_off)
            ps_out = static_reading(t, ps_out, f.t_on, f.t_off)
        elif f.kind == "icing":
            dp = icing(t, dp, f.t_on, f.t_off, f.magnitude)
        elif f.kind == "water":
            dp = water(t, dp, f.t_on, f.t_off, f.magnitude, abs(f.magnitude) / 2 if f.param is None else f.param, rng)
    return dp, ps_out


def static_reading(t: np.ndarray, p_s: np.ndarray, t_on: float, t_off: float) -> np.ndarray:
    """The static pressure a blocked static port reports: held at its onset value on ``[t_on, t_off)``."""
    out = np.array(p_s, dtype=float, copy=True)
    on = _active(t, t_on, t_off)
    if on.any():
        out[on] = p_s[int(np.argmax(on))]
    return out


def tas_from_sensed(dp: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """The true airspeed a sensed ``Δp`` (Pa) stands for at density ``rho``: ``EAS √(ρ₀/ρ)`` with
    ``EAS = sign(Δp) √(2 |Δp| / ρ₀)`` (a reversed pressure reads negative, as the simulator's EAS does)."""
    dp = np.asarray(dp, dtype=float)
    eas = np.sign(dp) * np.sqrt(2.0 * np.abs(dp) / atmosphere.RHO0)
    return eas * np.sqrt(atmosphere.RHO0 / np.asarray(rho, dtype=float))


def pitot_static(truth: object, noise: np.ndarray, failures: Iterable, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The airspeed sensor's TAS reading (m/s) and the static pressure reported (Pa) of a truth flight
    (:class:`~uavfdd.sim.truth.Truth`) with the pressure failures among ``failures``: the sensed
    pressures (:func:`sensed_pressures`) as a true airspeed, plus the sensor's own ``noise`` (m/s,
    which a blockage does not stop)."""
    t, tas, p_s, rho = truth.t, truth.x[:, 0], truth.pressure, truth.density  # type: ignore[attr-defined]
    pressure = [f for f in failures if f.kind in PRESSURE_KINDS]
    dp, ps = sensed_pressures(t, tas, p_s, rho, pressure, rng)
    out = tas + noise
    on = np.zeros(t.shape, dtype=bool)
    for f in pressure:
        on |= _active(t, f.t_on, f.t_off)
    out[on] = tas_from_sensed(dp[on], rho[on]) + noise[on]  # outside the failures the reading is untouched
    return out, ps
