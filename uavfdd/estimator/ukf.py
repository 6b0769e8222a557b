"""Unscented Kalman filter pieces, Appendix eqs. (38)–(49) of Lu et al. (2021). Reference NumPy forms.

Arrays in, arrays out: no state lives here. The fused kernel (:mod:`uavfdd.estimator.kernel`)
implements the same arithmetic for speed and is tested against these functions.
The first six state components are the kinematic state of :mod:`uavfdd.estimator.model`
(component 5, ψ, is an angle wrapped to (−π, π]); any further components are fault biases
with dynamics ``ḟ = 0`` (eq. 30).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg

from .model import f_bar, wrap_angle

PSI = 5
"""Index of the heading state ψ: its residuals and means are wrapped."""


class Weights(NamedTuple):
    lam: float
    Wm: np.ndarray
    Wc: np.ndarray


def ukf_weights(n: int, alpha: float = 0.8, beta: float = 2.0, kappa: float = 0.0) -> Weights:
    """Scaled-UT weights, eqs. (38)–(40): ``λ = α²(n+κ) − n`` with the filter's own ``n``."""
    lam = alpha**2 * (n + kappa) - n
    Wm = np.full(2 * n + 1, 1.0 / (2.0 * (n + lam)))
    Wc = Wm.copy()
    Wm[0] = lam / (n + lam)
    Wc[0] = lam / (n + lam) + (1.0 - alpha**2 + beta)
    return Weights(lam, Wm, Wc)


def sigma_points(x: np.ndarray, P: np.ndarray, lam: float) -> np.ndarray:
    """Sigma points ``χ = [x, x + √((n+λ)P)_j, x − √((n+λ)P)_j]``, eq. (38); shape ``(2n+1, n)``.

    The matrix square root is the lower Cholesky factor (Cholesky, never an inverse).
    """
    n = x.shape[0]
    L = np.linalg.cholesky((n + lam) * P)
    return np.vstack([x, x + L.T, x - L.T])


RK2_MAX_DT = 0.0125
"""Steps up to this length (≥ 80 Hz input) use Heun's RK2; longer steps classical RK4."""


def rk4(x6: np.ndarray, u0: np.ndarray, u1: np.ndarray, dt: float, steps: int = 1) -> np.ndarray:
    """Classical RK4 of ``ẋ = f̄(x, u)`` over ``dt``, input linear from ``u0`` to ``u1``; rows vectorised."""
    h = dt / steps
    x = np.array(x6, dtype=float)
    u0 = np.asarray(u0, dtype=float)
    du = np.asarray(u1, dtype=float) - u0
    for i in range(steps):
        ua, um, ub = u0 + du * (i / steps), u0 + du * ((i + 0.5) / steps), u0 + du * ((i + 1) / steps)
        k1 = f_bar(x, ua)
        k2 = f_bar(x + 0.5 * h * k1, um)
        k3 = f_bar(x + 0.5 * h * k2, um)
        k4 = f_bar(x + h * k3, ub)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def heun(x6: np.ndarray, u0: np.ndarray, u1: np.ndarray, dt: float) -> np.ndarray:
    """One step of Heun's method (explicit trapezoid, RK2), input ``u0`` at the start, ``u1`` at the end."""
    x = np.array(x6, dtype=float)
    k1 = f_bar(x, u0)
    k2 = f_bar(x + dt * k1, u1)
    return x + 0.5 * dt * (k1 + k2)


def integrate(x6: np.ndarray, u0: np.ndarray, u1: np.ndarray, dt: float,
              rk2_max_dt: float = RK2_MAX_DT) -> np.ndarray:
    """The estimator's integrator of ``f̄`` over one input interval: RK2 for short steps, RK4 above."""
    return heun(x6, u0, u1, dt) if dt <= rk2_max_dt else rk4(x6, u0, u1, dt)


def unscented_transform(chi: np.ndarray, W: Weights) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean and covariance of propagated sigma points, eqs. (42)–(43); ψ averaged on the circle.

    Deviations of ψ are taken relative to the central point and wrapped, so a heading near ±π
    averages correctly.
    """
    dev = chi - chi[0]
    dev[:, PSI] = wrap_angle(dev[:, PSI])
    mean_dev = W.Wm @ dev
    x = chi[0] + mean_dev
    x[PSI] = wrap_angle(x[PSI])
    D = dev - mean_dev
    P = (W.Wc[:, None] * D).T @ D
    return x, 0.5 * (P + P.T)


def predict(
    x: np.ndarray,
    P: np.ndarray,
    u0: np.ndarray,
    u1: np.ndarray,
    dt: float,
    W: Weights,
    Qc: np.ndarray,
    rk2_max_dt: float = RK2_MAX_DT,
) -> tuple[np.ndarray, np.ndarray]:
    """UKF time update, eqs. (41)–(43): propagate each sigma point's kinematic part (:func:`integrate`).

    ``Qc`` is the additive process covariance *for this step*, already multiplied by ``dt``:
    ``G Q Gᵀ Δt + E Q_d Eᵀ Δt`` (eq. 41), block-diagonal with ``Q_f Δt`` for fault states (eq. 31).
    """
    chi = sigma_points(x, P, W.lam)
    chi_p = chi.copy()
    chi_p[:, :6] = integrate(chi[:, :6], u0, u1, dt, rk2_max_dt)
    xp, Pp = unscented_transform(chi_p, W)
    Pp = Pp + Qc
    return xp, 0.5 * (Pp + Pp.T)


class Update(NamedTuple):
    x: np.ndarray
    P: np.ndarray
    gamma: np.ndarray
    S: np.ndarray
    loglik: float


def kalman_update(x: np.ndarray, P: np.ndarray, y: np.ndarray, H: np.ndarray, R: np.ndarray,
                  angle_rows: np.ndarray | None = None) -> Update:
    """Exact Kalman measurement update for the linear model ``y = H x + ν`` (eqs. 44–49).

    ``S = H P Hᵀ + R``, ``K = P Hᵀ S⁻¹`` by Cholesky solve, Joseph-form covariance (stays symmetric
    positive definite). ``angle_rows`` flags rows of ``y`` whose residual is wrapped (heading).
    Returns the innovation ``γ``, its covariance ``S`` and ``log N(γ; 0, S)`` (eq. 26).
    """
    gamma = y - H @ x
    if angle_rows is not None and np.any(angle_rows):
        gamma = np.where(angle_rows, wrap_angle(gamma), gamma)
    S = H @ P @ H.T + R
    S = 0.5 * (S + S.T)
    cf = scipy.linalg.cho_factor(S, lower=True)
    PHt = P @ H.T
    K = scipy.linalg.cho_solve(cf, PHt.T).T
    xn = x + K @ gamma
    IKH = np.eye(x.shape[0]) - K @ H
    Pn = IKH @ P @ IKH.T + K @ R @ K.T
    Pn = 0.5 * (Pn + Pn.T)
    m = y.shape[0]
    z = scipy.linalg.solve_triangular(cf[0], gamma, lower=True)
    logdet = 2.0 * np.sum(np.log(np.diag(cf[0])))
    loglik = -0.5 * (z @ z + logdet + m * np.log(2.0 * np.pi))
    if xn.shape[0] > PSI:
        xn[PSI] = wrap_angle(xn[PSI])
    return Update(xn, Pn, gamma, S, float(loglik))
