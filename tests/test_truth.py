"""Truth generator: kinematic consistency with eqs. (13)–(21) and measurement noise statistics."""

from __future__ import annotations

import numpy as np
import pytest

from uavfdd import atmosphere
from uavfdd.estimator.model import G0, f_bar, f_with_turbulence, wrap_angle
from uavfdd.sim.truth import PROFILES, Profile, generate_truth, get_profile, measure


def _central_diff(truth):
    x, dt = truth.x, 1.0 / truth.rate_hz
    fd = (x[2:] - x[:-2]) / (2 * dt)
    fd[:, 5] = wrap_angle(x[2:, 5] - x[:-2, 5]) / (2 * dt)
    return fd


@pytest.mark.parametrize("profile", ["uav", "paper"])
def test_no_turbulence_matches_f_bar(profile):
    # At 1 kHz the central-difference truncation is (Δt²/6) x''' ≈ 1e-7 here: require |FD − f̄| below
    # 1e-6 absolute (SI) on every component, over 120 s of manoeuvres (two full cycles).
    tr = generate_truth(profile, 120.0, None, manoeuvres=True, rate_hz=1000.0)
    f = f_bar(tr.x[1:-1], tr.u[1:-1])
    err = np.abs(_central_diff(tr) - f)
    assert err.max() < 1e-6, err.max(axis=0)
    assert np.all(tr.d == 0)
    # the manoeuvres are real: bank, turn, pitch and speed changes
    assert np.degrees(np.abs(tr.x[:, 3])).max() > 15
    assert np.ptp(tr.x[:, 0]) > 2


@pytest.mark.parametrize("profile,turb", [("uav", "moderate"), ("paper", 3)])
def test_turbulence_matches_eq21(profile, turb):
    # With turbulence (smoothed Dryden, C² path): |FD − (f̄ + E d)| < 1 % of max |f̄ + E d| per
    # component at 2 kHz (measured: ≤ 0.1 % uav, ≤ 0.27 % paper);
    # without the E d term the residual is large (> 20 %): d matters.
    tr = generate_truth(profile, 30.0, turb, seed=3, rate_hz=2000.0)
    f = f_with_turbulence(tr.x[1:-1], tr.u[1:-1], tr.d[1:-1])
    fd = _central_diff(tr)
    scale = np.abs(f).max(axis=0)
    err = np.abs(fd - f).max(axis=0)
    assert np.all(err[:3] < 0.01 * scale[:3]), (err, scale)
    assert np.all(err[3:] < 1e-6)
    err0 = np.abs(fd - f_bar(tr.x[1:-1], tr.u[1:-1])).max(axis=0)
    assert np.all(err0[:3] > 0.2 * scale[:3])
    assert tr.turbulence is not None


def test_straight_and_level():
    tr = generate_truth("uav", 10.0, None, manoeuvres=False)
    prof = PROFILES["uav"]
    a = np.radians(prof.manoeuvre.alpha_trim_deg)
    np.testing.assert_allclose(tr.x[:, 0], prof.airspeed)
    np.testing.assert_allclose(tr.x[:, 1], a)
    np.testing.assert_allclose(tr.x[:, 4], a)  # θ = α in level flight
    np.testing.assert_allclose(tr.u[:, 3:], 0.0, atol=1e-15)
    np.testing.assert_allclose(tr.u[:, :3], np.tile([G0 * np.sin(a), 0.0, -G0 * np.cos(a)], (len(tr), 1)), atol=1e-12)
    np.testing.assert_allclose(tr.vel_ned[:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(tr.alt, prof.altitude, atol=1e-9)
    # ground velocity = air velocity + steady wind
    hdg = np.radians(prof.manoeuvre.heading0_deg)
    v_air = prof.airspeed * np.array([np.cos(hdg), np.sin(hdg)])
    np.testing.assert_allclose(tr.vel_ned[0, :2], v_air + np.array(prof.wind_ned[:2]), atol=1e-12)
    st = atmosphere.isa(atmosphere.geopotential_altitude(prof.altitude))
    np.testing.assert_allclose(tr.pressure, st.pressure)
    np.testing.assert_allclose(tr.eas, tr.x[:, 0] * np.sqrt(st.density / atmosphere.RHO0))
    assert tr.t[1] - tr.t[0] == pytest.approx(1 / prof.base_rate_hz)
    assert len(tr) == 501


def test_measure_noise_statistics():
    # 20 000 samples: sample std within 4 standard errors (√(1/2n) ≈ 0.5 %) → 2 % tolerance;
    # quantisation to 1 mG / 1 mrad/s adds step²/12 to the variance (accounted for).
    prof = get_profile("uav")
    tr = generate_truth(prof, 400.0, None, manoeuvres=False)
    um, y = measure(tr, prof, np.random.default_rng(7))
    q = np.array([prof.imu_quant[0]] * 3 + [prof.imu_quant[1]] * 3)
    np.testing.assert_allclose(np.round(um / q) * q, um, atol=1e-12)
    exp_u = np.sqrt(np.asarray(prof.input_noise_std) ** 2 + q**2 / 12)
    np.testing.assert_allclose((um - tr.u).std(axis=0), exp_u, rtol=0.02)
    dy = y - tr.x
    dy[:, 5] = wrap_angle(dy[:, 5])
    np.testing.assert_allclose(dy.std(axis=0), prof.meas_noise_std, rtol=0.02)
    assert np.all((y[:, 5] > -np.pi) & (y[:, 5] <= np.pi))
    # the paper profile has no quantisation
    p = get_profile("paper")
    tr = generate_truth(p, 20.0, None)
    um, _ = measure(tr, p, np.random.default_rng(1))
    np.testing.assert_allclose((um - tr.u).std(axis=0), p.input_noise_std, rtol=0.05)


def test_profiles_and_errors():
    assert PROFILES["paper"].base_rate_hz == 100.0
    assert PROFILES["paper"].input_noise_std[0] == pytest.approx(1e-2)
    assert PROFILES["paper"].meas_noise_std[1] == pytest.approx(np.sqrt(3e-6))
    assert PROFILES["uav"].rates["AOA_SSA"] == 20.0
    assert isinstance(get_profile("uav"), Profile)
    with pytest.raises(ValueError):
        get_profile("jet")
    with pytest.raises(ValueError):
        generate_truth("uav", -1.0)
    with pytest.raises(ValueError):
        generate_truth("uav", 1.0, turbulence="hurricane")


def test_turbulence_deterministic_by_seed():
    a = generate_truth("uav", 5.0, "light", seed=11)
    b = generate_truth("uav", 5.0, "light", seed=11)
    c = generate_truth("uav", 5.0, "light", seed=12)
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.allclose(a.x, c.x)
