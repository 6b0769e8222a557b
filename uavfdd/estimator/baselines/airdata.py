"""The wind triangle both autopilots' wind filters rest on: pure functions on plain floats.

Ground velocity ``v`` (NED, m/s), horizontal wind ``w = (w_n, w_e)`` (the vertical wind is taken as
0, as both autopilots do), air velocity ``r = v − w``:

- true airspeed ``V = |r|``, with ``∂V/∂w_j = −r_j / V`` (j = n, e);
- synthetic sideslip ``β ≈ r_y / r_x`` in body axes (the small-angle form both use for the
  zero-sideslip pseudo-measurement), ``r_x = x_b · r``, ``r_y = y_b · r`` with ``x_b, y_b`` the body
  axes in NED, so ``∂β/∂w_j = (r_y x_b,j − r_x y_b,j) / r_x²``.

A two-state filter on ``w`` keeps its covariance as ``(p_nn, p_ne, p_ee)``; :func:`kalman_update`
is the scalar measurement update both use. Everything here is SI and allocation-light: the
baselines step at 10 Hz per vehicle.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
Cov2 = tuple[float, float, float]
"""A symmetric 2×2 covariance ``(p_nn, p_ne, p_ee)``."""


def body_axes(roll: float, pitch: float, yaw: float) -> tuple[Vec3, Vec3]:
    """The body x and y axes in NED for Euler angles (rad, z-y-x): the first two columns of the
    body-to-NED rotation."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    x_b = (cp * cy, cp * sy, -sp)
    y_b = (sr * sp * cy - cr * sy, sr * sp * sy + cr * cy, sr * cp)
    return x_b, y_b


def airspeed_prediction(v: Vec3, w: tuple[float, float]) -> tuple[float, tuple[float, float]]:
    """``(V, (∂V/∂w_n, ∂V/∂w_e))``: the true airspeed ``|v − w|`` (m/s) and its gradient in the wind."""
    rn, re, rd = v[0] - w[0], v[1] - w[1], v[2]
    V = math.sqrt(rn * rn + re * re + rd * rd)
    if V <= 0.0:
        return 0.0, (0.0, 0.0)
    return V, (-rn / V, -re / V)


def sideslip_prediction(v: Vec3, w: tuple[float, float], x_b: Vec3, y_b: Vec3
                        ) -> tuple[float, float, tuple[float, float]]:
    """``(β, r_x, (∂β/∂w_n, ∂β/∂w_e))``: the small-angle sideslip ``r_y / r_x`` (rad) of the air
    velocity, its body-x component (m/s; the caller checks it is well away from 0) and the gradient."""
    rn, re, rd = v[0] - w[0], v[1] - w[1], v[2]
    rx = x_b[0] * rn + x_b[1] * re + x_b[2] * rd
    ry = y_b[0] * rn + y_b[1] * re + y_b[2] * rd
    if rx == 0.0:
        return 0.0, 0.0, (0.0, 0.0)
    rx2 = rx * rx
    return ry / rx, rx, ((ry * x_b[0] - rx * y_b[0]) / rx2, (ry * x_b[1] - rx * y_b[1]) / rx2)


def innovation_variance(P: Cov2, h: tuple[float, float], r: float) -> float:
    """``S = h P hᵀ + r`` for a scalar measurement with gradient ``h`` in the wind."""
    return h[0] * h[0] * P[0] + 2.0 * h[0] * h[1] * P[1] + h[1] * h[1] * P[2] + r


def kalman_update(w: tuple[float, float], P: Cov2, h: tuple[float, float], innov: float, s: float
                  ) -> tuple[tuple[float, float], Cov2]:
    """The Kalman update of ``(w, P)`` by a scalar innovation ``innov`` (measured − predicted) with
    variance ``s`` (from :func:`innovation_variance`): ``K = P hᵀ / s``, ``w + K innov``, ``P − K h P``."""
    ph0 = P[0] * h[0] + P[1] * h[1]
    ph1 = P[1] * h[0] + P[2] * h[1]
    k0, k1 = ph0 / s, ph1 / s
    return ((w[0] + k0 * innov, w[1] + k1 * innov),
            (P[0] - k0 * ph0, P[1] - k0 * ph1, P[2] - k1 * ph1))


def rejected(innov: float, s: float, gate: float) -> bool:
    """The innovation fails its consistency gate: ``innov² > gate² s`` (both autopilots' test)."""
    return innov * innov > gate * gate * s
