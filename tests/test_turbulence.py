"""Dryden turbulence (eqs. 35–37): closed-form spectra, stationary variance, Welch spectrum, V̇_w."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import scipy.signal

from uavfdd.sim.turbulence import (
    TURBULENCE_CASES,
    TURBULENCE_LEVELS,
    continuous_model,
    dryden_filters,
    psd_u,
    psd_v,
    psd_w,
    resolve_turbulence,
    simulate_dryden,
    simulate_dryden_with_rate,
)


def _tf_mag2(A, B, C, omega):
    out = []
    for w in omega:
        H = C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B)
        out.append(abs(H[0, 0]) ** 2)
    return np.array(out)


def test_table_and_levels():
    assert TURBULENCE_CASES == {1: (150.0, 0.25), 2: (530.0, 0.25), 3: (530.0, 2.0), 4: (530.0, 6.4)}
    assert TURBULENCE_LEVELS["none"] is None
    assert resolve_turbulence("moderate") == TURBULENCE_LEVELS["moderate"]
    assert resolve_turbulence("3") == (530.0, 2.0)
    assert resolve_turbulence(4) == (530.0, 6.4)
    assert resolve_turbulence(None) is None
    with pytest.raises(ValueError):
        resolve_turbulence("stormy")
    with pytest.raises(ValueError):
        resolve_turbulence(7)
    with pytest.raises(ValueError):
        resolve_turbulence((-1.0, 1.0))


@pytest.mark.parametrize("V,L,sigma", [(256.0, 150.0, 0.25), (22.0, 200.0, 1.5), (100.0, 530.0, 6.4)])
def test_psd_integrates_to_variance(V, L, sigma):
    # One-sided convention: ∫₀^∞ Φ dω = σ² (quad to 1e-6 relative).
    for psd in (psd_u, psd_v, psd_w):
        val, _ = scipy.integrate.quad(psd, 0, np.inf, args=(V, L, sigma), limit=200)
        assert val == pytest.approx(sigma**2, rel=1e-6)


def test_filters_match_closed_forms():
    # |H(jω)|² with intensity-π noise equals (35)–(37) to 1e-10 relative.
    V, L, sigma = 60.0, 150.0, 2.0
    (Au, Bu, Cu), (Av, Bv, Cv) = dryden_filters(V, L, sigma)
    omega = np.logspace(-3, 3, 40)
    np.testing.assert_allclose(_tf_mag2(Au, Bu, Cu, omega), psd_u(omega, V, L, sigma), rtol=1e-10)
    np.testing.assert_allclose(_tf_mag2(Av, Bv, Cv, omega), psd_v(omega, V, L, sigma), rtol=1e-10)
    with pytest.raises(ValueError):
        dryden_filters(0.0, L, sigma)


def test_stationary_covariance_is_sigma_squared():
    for cutoff in (None, 30.0):
        _, _, C, P = continuous_model(40.0, 200.0, 1.5, cutoff)
        np.testing.assert_allclose(np.diag(C @ P @ C.T), 1.5**2, rtol=1e-9)


# Relative standard error of a sample variance over T seconds of a Gaussian process with
# correlation ρ(τ): sqrt(4 ∫₀^∞ ρ² dτ / T). u: ρ = e^{−aτ} → ∫ρ² = 1/(2a); v, w: ρ = (1 − aτ/2) e^{−aτ}
# → ∫ρ² = 5/(16a); a = V/L. Tolerance: 4 standard errors.
@pytest.mark.parametrize(
    "dt,V,L,cutoff",
    [(0.1, 50.0, 50.0, None), (0.0025, 200.0, 20.0, None), (0.0025, 200.0, 20.0, 200.0), (0.1, 50.0, 50.0, 20.0)],
)
def test_sample_variance(dt, V, L, cutoff):
    n, sigma = 200_000, 2.0
    w = simulate_dryden(n, dt, V, L, sigma, np.random.default_rng(1), cutoff=cutoff)
    assert w.shape == (n, 3)
    a, T = V / L, n * dt
    se = np.sqrt(4.0 * np.array([1 / 2, 5 / 16, 5 / 16]) / (a * T))
    rel = w.var(axis=0) / sigma**2 - 1.0
    assert np.all(np.abs(rel) < 4 * se), (rel, se)
    assert np.all(np.abs(w.mean(axis=0)) < 0.1 * sigma)


def test_first_sample_is_stationary():
    # Start without transient: the first samples of many runs have std σ (2000 runs, 4 SE = 6.3 %).
    rng = np.random.default_rng(2)
    first = np.array([simulate_dryden(1, 0.01, 30.0, 100.0, 1.0, rng)[0] for _ in range(2000)])
    assert np.all(np.abs(first.std(axis=0) - 1.0) < 4 * np.sqrt(0.5 / 2000))


def test_welch_spectrum_matches_dryden():
    # 100 Hz, V/L = 1 rad/s; Welch (Hann, nperseg 4096, ~195 segments: ≈7 % per bin). Compared in
    # bands of ≥ 4 bins between 0.2 and 5 Hz (aliasing below 0.6 % there): each band mean within
    # 10 %, mean |log ratio| over all bands within 4 %.
    dt, V, L, sigma, n = 0.01, 100.0, 100.0, 1.5, 400_000
    w = simulate_dryden(n, dt, V, L, sigma, np.random.default_rng(3))
    f, P = scipy.signal.welch(w, fs=1 / dt, nperseg=4096, axis=0)
    edges = np.geomspace(0.2, 5.0, 6)
    for j, psd in enumerate((psd_u, psd_v, psd_w)):
        ratios = []
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            m = (f >= lo) & (f < hi)
            assert m.sum() >= 4
            ratios.append(np.mean(P[m, j] / (2 * np.pi)) / np.mean(psd(2 * np.pi * f[m], V, L, sigma)))
        ratios = np.array(ratios)
        assert np.all(np.abs(ratios - 1) < 0.10), (j, ratios)
        assert np.mean(np.abs(np.log(ratios))) < 0.04, (j, ratios)


def test_rate_is_exact_derivative():
    # V̇_w from the state space vs central differences at 1 kHz with ω_c = 60 rad/s
    # (ω_c Δt = 0.06: truncation ≲ (ω_c Δt)²/6 of the derivative's scale) → max error < 2 % of max |V̇_w|.
    dt = 0.001
    w, wd = simulate_dryden_with_rate(20_000, dt, 100.0, 50.0, 2.0, np.random.default_rng(4), cutoff=60.0)
    fd = (w[2:] - w[:-2]) / (2 * dt)
    assert np.max(np.abs(fd - wd[1:-1])) < 0.02 * np.max(np.abs(wd))
    # same random draws as simulate_dryden
    w2 = simulate_dryden(20_000, dt, 100.0, 50.0, 2.0, np.random.default_rng(4), cutoff=60.0)
    np.testing.assert_array_equal(w, w2)
    with pytest.raises(ValueError):
        simulate_dryden_with_rate(10, dt, 100.0, 50.0, 2.0, np.random.default_rng(4), cutoff=None)


def test_bad_arguments():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError):
        simulate_dryden(10, 0.0, 10.0, 10.0, 1.0, rng)
    with pytest.raises(ValueError):
        simulate_dryden(10, 0.1, 10.0, -1.0, 1.0, rng)
    with pytest.raises(ValueError):
        simulate_dryden(10, 0.1, 10.0, 10.0, 1.0, rng, cutoff=-3.0)
    assert simulate_dryden(0, 0.1, 10.0, 10.0, 1.0, rng).shape == (0, 3)
