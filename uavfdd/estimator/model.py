"""Kinematic air-data model with turbulence, eqs. (13)–(25) of Lu et al. (2021).

State ``x = [V, α, β, φ, θ, ψ]``, input ``u = [A_x, A_y, A_z, p, q, r]``. All functions are pure and
vectorised over leading axes: ``x`` of shape ``(..., 6)`` and ``u`` of shape ``(..., 6)``.
These are the reference (NumPy) forms; the fused kernel in :mod:`uavfdd.estimator.kernel` is
tested against them.
"""

from __future__ import annotations

import numpy as np

G0 = 9.81
"""Gravity used by the model (m/s²)."""

V_MIN = 1.0
"""Airspeed floor inside the model (m/s): keeps 1/V finite for any sigma point."""
COS_MIN = 1e-6
"""Floor on |cos β| and |cos θ| inside the model: keeps tan and 1/cos finite."""


def _safe_cos(a: np.ndarray) -> np.ndarray:
    c = np.cos(a)
    return np.where(np.abs(c) < COS_MIN, np.copysign(COS_MIN, c), c)


def f_bar(x: np.ndarray, u: np.ndarray, g: float = G0) -> np.ndarray:
    """Process model ``f̄(x, u_m)``, eqs. (13)–(18) (eq. (14) with ``+ q``: the paper prints ``+ a``, a misprint)."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    V = np.maximum(x[..., 0], V_MIN)
    a, b, ph, th = x[..., 1], x[..., 2], x[..., 3], x[..., 4]
    Ax, Ay, Az, p, q, r = (u[..., i] for i in range(6))
    ca, sa = np.cos(a), np.sin(a)
    cb, sb = _safe_cos(b), np.sin(b)
    cp, sp = np.cos(ph), np.sin(ph)
    ct, st = _safe_cos(th), np.sin(th)
    X = Ax - g * st
    Y = Ay + g * sp * ct
    Z = Az + g * cp * ct
    tb = sb / cb
    tt = st / ct
    out = np.empty(np.broadcast_shapes(x.shape, u.shape), dtype=float)
    out[..., 0] = X * ca * cb + Y * sb + Z * sa * cb  # (13)
    out[..., 1] = (Z * ca - X * sa) / (V * cb) + q - (p * ca + r * sa) * tb  # (14)
    out[..., 2] = (-X * ca * sb + Y * cb - Z * sa * sb) / V + p * sa - r * ca  # (15)
    out[..., 3] = p + (q * sp + r * cp) * tt  # (16)
    out[..., 4] = q * cp - r * sp  # (17)
    out[..., 5] = (q * sp + r * cp) / ct  # (18)
    return out


def G_matrix(x: np.ndarray) -> np.ndarray:
    """Input-noise matrix ``G(x) = −∂f̄/∂u`` (6×6), eq. (21)."""
    x = np.asarray(x, dtype=float)
    V = np.maximum(x[..., 0], V_MIN)
    a, b, ph, th = x[..., 1], x[..., 2], x[..., 3], x[..., 4]
    ca, sa = np.cos(a), np.sin(a)
    cb, sb = _safe_cos(b), np.sin(b)
    cp, sp = np.cos(ph), np.sin(ph)
    ct, st = _safe_cos(th), np.sin(th)
    tb, tt = sb / cb, st / ct
    Gm = np.zeros(x.shape[:-1] + (6, 6))
    Gm[..., 0, 0] = -ca * cb
    Gm[..., 0, 1] = -sb
    Gm[..., 0, 2] = -sa * cb
    Gm[..., 1, 0] = sa / (V * cb)
    Gm[..., 1, 2] = -ca / (V * cb)
    Gm[..., 1, 3] = ca * tb
    Gm[..., 1, 4] = -1.0
    Gm[..., 1, 5] = sa * tb
    Gm[..., 2, 0] = ca * sb / V
    Gm[..., 2, 1] = -cb / V
    Gm[..., 2, 2] = sa * sb / V
    Gm[..., 2, 3] = -sa
    Gm[..., 2, 5] = ca
    Gm[..., 3, 3] = -1.0
    Gm[..., 3, 4] = -sp * tt
    Gm[..., 3, 5] = -cp * tt
    Gm[..., 4, 4] = -cp
    Gm[..., 4, 5] = sp
    Gm[..., 5, 4] = -sp / ct
    Gm[..., 5, 5] = -cp / ct
    return Gm


def E_matrix(x: np.ndarray) -> np.ndarray:
    """Turbulence input matrix ``E(x) = ∂f̄/∂d`` (6×3), eq. (21); the last three rows are zero."""
    x = np.asarray(x, dtype=float)
    V = np.maximum(x[..., 0], V_MIN)
    a, b = x[..., 1], x[..., 2]
    ca, sa = np.cos(a), np.sin(a)
    cb, sb = _safe_cos(b), np.sin(b)
    Em = np.zeros(x.shape[:-1] + (6, 3))
    Em[..., 0, 0] = ca * cb
    Em[..., 0, 1] = sb
    Em[..., 0, 2] = sa * cb
    Em[..., 1, 0] = -sa / (V * cb)
    Em[..., 1, 2] = ca / (V * cb)
    Em[..., 2, 0] = -ca * sb / V
    Em[..., 2, 1] = cb / V
    Em[..., 2, 2] = -sa * sb / V
    return Em


def f_with_turbulence(x: np.ndarray, u: np.ndarray, d: np.ndarray, g: float = G0) -> np.ndarray:
    """``f̄(x, u) + E(x) d``: the kinematics driven by the true input and turbulence term ``d`` (eq. 21)."""
    return f_bar(x, u, g) + np.einsum("...ij,...j->...i", E_matrix(x), np.asarray(d, dtype=float))


def turbulence_term(wind_body: np.ndarray, wind_body_dot: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """``d = −V̇_w − ω × V_w`` (eq. 3), all in body axes, vectorised over leading axes."""
    return -np.asarray(wind_body_dot) - np.cross(np.asarray(omega), np.asarray(wind_body))


def air_data_from_body_velocity(v_air_body: np.ndarray) -> np.ndarray:
    """``[V, α, β]`` from the body-axis air velocity ``[u, v, w]``: V=|v|, α=atan2(w,u), β=asin(v/V)."""
    v = np.asarray(v_air_body, dtype=float)
    V = np.linalg.norm(v, axis=-1)
    alpha = np.arctan2(v[..., 2], v[..., 0])
    beta = np.arcsin(np.clip(v[..., 1] / np.maximum(V, 1e-12), -1.0, 1.0))
    return np.stack([V, alpha, beta], axis=-1)


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap to (−π, π] (heading residuals, eq. 25)."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)
