"""Closed forms of the estimator against finite differences, linear-Gaussian oracles and fine integration."""

from __future__ import annotations

import numpy as np
import pytest

from uavfdd.estimator import kernel as K
from uavfdd.estimator.model import E_matrix, G_matrix, f_bar, wrap_angle
from uavfdd.estimator.ukf import (
    RK2_MAX_DT,
    integrate,
    kalman_update,
    rk4,
    sigma_points,
    ukf_weights,
    unscented_transform,
)

RNG = np.random.default_rng(20210501)


def random_states(n: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.column_stack([
        RNG.uniform(15, 300, n), RNG.uniform(-0.3, 0.3, n), RNG.uniform(-0.2, 0.2, n),
        RNG.uniform(-1.0, 1.0, n), RNG.uniform(-0.6, 0.6, n), RNG.uniform(-np.pi, np.pi, n)])
    u = np.column_stack([RNG.normal(0, 2, (n, 3)) + [0, 0, -9.81], RNG.normal(0, 0.3, (n, 3))])
    return x, u


def fd_jacobian(fun, z: np.ndarray, h: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(z.size):
        e = np.zeros_like(z)
        e[i] = h
        cols.append((fun(z + e) - fun(z - e)) / (2 * h))
    return np.column_stack(cols)


@pytest.mark.parametrize("k", range(20))
def test_G_is_minus_df_du(k: int) -> None:
    x, u = random_states(20)
    J = fd_jacobian(lambda uu: f_bar(x[k], uu), u[k])
    np.testing.assert_allclose(G_matrix(x[k]), -J, atol=1e-7, rtol=1e-6)


@pytest.mark.parametrize("k", range(20))
def test_E_is_df_dd(k: int) -> None:
    """E = ∂f̄/∂d: the turbulence term enters as an extra specific force (eq. 21)."""
    x, u = random_states(20)
    fun = lambda d: f_bar(x[k], u[k] + np.concatenate([d, np.zeros(3)]))  # noqa: E731
    J = fd_jacobian(fun, np.zeros(3))
    np.testing.assert_allclose(E_matrix(x[k]), J, atol=1e-7, rtol=1e-6)


def test_steady_level_flight_is_an_equilibrium() -> None:
    """Straight and level at trim: specific force balances gravity, every derivative vanishes."""
    V, a = 30.0, 0.05
    x = np.array([V, a, 0.0, 0.0, a, 0.7])  # θ = α: flight-path angle 0
    g = 9.81
    u = np.array([g * np.sin(a), 0.0, -g * np.cos(a), 0.0, 0.0, 0.0])
    np.testing.assert_allclose(f_bar(x, u), 0.0, atol=1e-12)


def test_coordinated_turn_heading_rate() -> None:
    """Eq. (18): level turn at bank φ with body rates from ψ̇: the model returns that ψ̇."""
    phi, psidot = 0.4, 0.1
    x = np.array([25.0, 0.0, 0.0, phi, 0.0, 0.0])
    u = np.array([0.0, 0.0, -9.81, 0.0, psidot * np.sin(phi), psidot * np.cos(phi)])
    f = f_bar(x, u)
    assert f[5] == pytest.approx(psidot, rel=1e-12)
    assert f[3] == pytest.approx(0.0, abs=1e-12) and f[4] == pytest.approx(0.0, abs=1e-12)


def test_model_never_nan_at_singularities() -> None:
    x = np.array([[0.0, 0.1, np.pi / 2, 0.0, np.pi / 2, 0.0], [-5.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    u = np.tile([0.0, 0.0, -9.81, 0.1, 0.1, 0.1], (2, 1))
    assert np.all(np.isfinite(f_bar(x, u)))
    assert np.all(np.isfinite(G_matrix(x))) and np.all(np.isfinite(E_matrix(x)))


def test_wrap_angle_range() -> None:
    a = np.linspace(-20, 20, 10001)
    w = wrap_angle(a)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)
    assert wrap_angle(np.pi) == pytest.approx(np.pi) and wrap_angle(-np.pi) == pytest.approx(np.pi)


def test_ut_weights_sum_and_spread() -> None:
    for n in (6, 9):
        w = ukf_weights(n)
        assert w.Wm.sum() == pytest.approx(1.0, abs=1e-14)
        assert w.lam == pytest.approx(0.64 * n - n)  # α₀ = 0.8, κ = 0, each filter's own n


def test_unscented_transform_is_exact_for_linear_maps() -> None:
    n = 9
    A = RNG.normal(size=(n, n))
    M = RNG.normal(size=(n, n))
    P = 1e-3 * (M @ M.T + n * np.eye(n))  # small enough that the heading wrap never bites
    x = RNG.normal(size=n)
    x[5] = 0.3
    W = ukf_weights(n)
    chi = sigma_points(x, P, W.lam) @ A.T
    A_mean, A_cov = unscented_transform(chi, W)
    np.testing.assert_allclose(A_mean, A @ x, atol=1e-9)
    np.testing.assert_allclose(A_cov, A @ P @ A.T, rtol=1e-9, atol=1e-9)


def test_ukf_agrees_with_plain_kalman_filter_on_a_linear_model() -> None:
    """Sigma-point time update + exact update on x_{k+1} = A x_k + w, y = H x + v equals the KF."""
    n, m = 6, 4
    A = 0.95 * np.eye(n) + 0.01 * RNG.normal(size=(n, n))  # stable: component 5 (heading) stays in (−π, π]
    H = RNG.normal(size=(m, n))
    Qd = np.diag(RNG.uniform(1e-4, 1e-2, n))
    R = np.diag(RNG.uniform(1e-2, 1e-1, m))
    W = ukf_weights(n)
    x_u = np.zeros(n)
    x_k = np.zeros(n)
    P_u = 0.01 * np.eye(n)  # component 5 is wrapped like a heading: keep its spread well below π
    P_k = 0.01 * np.eye(n)
    x_true = 0.1 * RNG.normal(size=n)
    for _ in range(200):
        x_true = A @ x_true + RNG.multivariate_normal(np.zeros(n), Qd)
        y = H @ x_true + RNG.multivariate_normal(np.zeros(m), R)
        # UKF: sigma points through A (deviations taken about the central point, as in the filter)
        x_u, P_u = unscented_transform(sigma_points(x_u, P_u, W.lam) @ A.T, W)
        P_u = P_u + Qd
        up = kalman_update(x_u, P_u, y, H, R)
        x_u, P_u = up.x, up.P
        # textbook KF with an explicit inverse as the oracle
        x_k = A @ x_k
        P_k = A @ P_k @ A.T + Qd
        S = H @ P_k @ H.T + R
        Kg = P_k @ H.T @ np.linalg.inv(S)
        x_k = x_k + Kg @ (y - H @ x_k)
        P_k = (np.eye(n) - Kg @ H) @ P_k
        P_k = 0.5 * (P_k + P_k.T)
    np.testing.assert_allclose(x_u, x_k, atol=1e-9)
    np.testing.assert_allclose(P_u, P_k, atol=1e-10)


def test_kalman_update_loglik_matches_gaussian_density() -> None:
    from scipy.stats import multivariate_normal

    n, m = 9, 6
    M = RNG.normal(size=(n, n))
    P = M @ M.T + np.eye(n)
    H = np.hstack([np.eye(6), np.vstack([np.eye(3), np.zeros((3, 3))])])
    R = np.diag(RNG.uniform(0.1, 1, m))
    x = RNG.normal(size=n)
    y = RNG.normal(size=m)
    up = kalman_update(x, P, y, H, R)
    ref = multivariate_normal(mean=H @ x, cov=H @ P @ H.T + R).logpdf(y)
    assert up.loglik == pytest.approx(ref, rel=1e-12)
    assert np.all(np.linalg.eigvalsh(up.P) > 0)


@pytest.mark.parametrize("rate", [10.0, 25.0, 50.0, 100.0, 400.0])
def test_integration_accurate_from_10_to_400_hz(rate: float) -> None:
    """One estimator step (RK2 ≤ 12.5 ms, RK4 above) against 2000 RK4 substeps, in a manoeuvre.

    Tolerance: the one-step error is below 1e-5 of the state units (m/s, rad) at every rate —
    at least 25× below the MEMS noise of one sample (0.35 m/s, 4e-3 rad) and 3× below the
    reference R of the paper (0.1 m/s, 1.7e-3 rad).
    """
    dt = 1.0 / rate
    x, _ = random_states(50)
    x[:, 0] = np.clip(x[:, 0], 20, 300)
    u0 = np.column_stack([RNG.normal(0, 3, (50, 3)) + [0, 0, -9.81], RNG.normal(0, 0.5, (50, 3))])
    u1 = u0 + np.column_stack([RNG.normal(0, 3 * dt, (50, 3)), RNG.normal(0, 0.5 * dt, (50, 3))])
    ref = rk4(x, u0, u1, dt, steps=2000)
    got = integrate(x, u0, u1, dt)
    err = np.abs(got - ref)
    err[:, 5] = np.abs(wrap_angle(got[:, 5] - ref[:, 5]))
    assert err.max() < 1e-5
    # and the compiled integrator is the same arithmetic
    out = np.empty(6)
    for i in range(5):
        K.integrate_k(x[i], u0[i], u1[i], dt, RK2_MAX_DT, out)
        np.testing.assert_allclose(out, got[i], rtol=1e-12, atol=1e-12)
