"""Physical pitot-static failures in the pressures the sensor measures: closed forms, parsing, the vehicle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavfdd import atmosphere
from uavfdd.sim.failures import (
    blocked,
    icing,
    sensed_pressures,
    static_blocked,
    tas_from_sensed,
    trapped,
    water,
)
from uavfdd.sim.faults import Fault, FaultSpecError, fault_from_json, parse_fault
from uavfdd.sim.vehicle import SimSettings, build_flight

T = np.arange(0.0, 20.0, 0.01)
Q = np.full(T.size, 300.0)  # Pa, about 22 m/s at sea level
PS = 100_000.0 - 12.0 * np.sin(0.3 * T)  # a gentle climb and descent: ±1 m of altitude


def test_blocked_drain_open_decays_with_its_time_constant():
    # with the static pressure constant the line relaxes exactly as Δp₀ e^{−t/τ} (exact discretisation)
    ps = np.full(T.size, 100_000.0)
    dp = blocked(T, Q, ps, Q, 5.0, 15.0, 2.0)
    on = (T >= 5.0) & (T < 15.0)
    np.testing.assert_allclose(dp[on], 300.0 * np.exp(-(T[on] - 5.0) / 2.0), rtol=1e-9)
    np.testing.assert_array_equal(dp[~on], Q[~on])
    # a partial blockage settles at the fraction k of the dynamic pressure
    dp = blocked(T, Q, ps, Q, 5.0, 20.0, 1.0, k=0.65)
    assert dp[-1] == pytest.approx(0.65 * 300.0, rel=1e-4)


def test_blocked_line_follows_a_linear_target_exactly():
    # the exact update for a target linear between samples: compare a coarse and a fine grid
    t1, t2 = np.arange(0.0, 10.0, 0.1), np.arange(0.0, 10.0, 0.001)
    ps1, ps2 = 100_000.0 + 5.0 * t1, 100_000.0 + 5.0 * t2
    a = blocked(t1, np.full(t1.size, 300.0), ps1, np.full(t1.size, 300.0), 1.0, 9.0, 3.0)
    b = blocked(t2, np.full(t2.size, 300.0), ps2, np.full(t2.size, 300.0), 1.0, 9.0, 3.0)
    np.testing.assert_allclose(a[10:90], b[::100][10:90], rtol=1e-9)


def test_trapped_total_pressure_reads_like_an_altimeter():
    dp = trapped(T, PS, Q, 2.0, 18.0)
    on = (T >= 2.0) & (T < 18.0)
    i0 = int(np.argmax(on))
    np.testing.assert_allclose(dp[on], PS[i0] + Q[i0] - PS[on], rtol=1e-12)
    # climbing (static pressure falling) raises the reading: Δ(Δp) = −Δp_s exactly
    k = np.flatnonzero(on)
    assert np.all(np.sign(np.diff(dp[k])) == -np.sign(np.diff(PS[k])))


def test_static_port_blocked_reads_low_in_a_climb():
    dp = static_blocked(T, PS, Q, 2.0, 18.0)
    on = (T >= 2.0) & (T < 18.0)
    i0 = int(np.argmax(on))
    np.testing.assert_allclose(dp[on], PS[on] + Q[on] - PS[i0], rtol=1e-12)
    k = np.flatnonzero(on)
    assert np.all(np.sign(np.diff(dp[k])) == np.sign(np.diff(PS[k])))


def test_icing_scale_factor_and_water_statistics():
    dp = icing(T, Q, 2.0, 18.0, 0.01)
    on = (T >= 2.0) & (T < 18.0)
    np.testing.assert_allclose(np.sqrt(dp[on] / Q[on]), 1.0 - 0.01 * (T[on] - 2.0), rtol=1e-12)
    t = np.arange(0.0, 1000.0, 0.01)
    dp = water(t, np.full(t.size, 300.0), 0.0, 1000.0, 20.0, 5.0, np.random.default_rng(2))
    # 100 000 samples: mean within 4 SE (0.063 Pa), std within 1 %
    assert np.mean(dp) - 300.0 == pytest.approx(20.0, abs=0.07)
    assert np.std(dp) == pytest.approx(5.0, rel=0.01)


def test_sensed_pressures_round_trip_to_true_airspeed():
    tas = np.full(T.size, 22.0)
    rho = np.full(T.size, 1.2)
    dp, ps = sensed_pressures(T, tas, PS, rho, [], np.random.default_rng(0))
    np.testing.assert_allclose(tas_from_sensed(dp, rho), tas, rtol=1e-12)
    np.testing.assert_array_equal(ps, PS)
    dp, ps = sensed_pressures(T, tas, PS, rho, [Fault("airspeed", "static", 5.0, 10.0)], np.random.default_rng(0))
    on = (T >= 5.0) & (T < 10.0)
    assert np.all(ps[on] == PS[int(np.argmax(on))]) and np.all(ps[~on] == PS[~on])
    # a reversed pressure reads negative
    assert tas_from_sensed(np.array([-300.0]), np.array([atmosphere.RHO0]))[0] < 0


def test_specs_parse_and_round_trip_with_their_second_number():
    f = parse_fault("airspeed:blocked:40:80:2:0.65")
    assert (f.kind, f.magnitude, f.param) == ("blocked", 2.0, 0.65)
    assert parse_fault(f.to_spec()) == f
    assert fault_from_json(f.to_json()) == f
    assert parse_fault("airspeed:trapped:40:80") == Fault("airspeed", "trapped", 40.0, 80.0, 0.0)
    assert "param" not in parse_fault("airspeed:icing:40:80:0.004").to_json()
    for bad in ("aoa:blocked:40:80:2", "airspeed:blocked:40:80:0", "airspeed:blocked:40:80:2:1.5",
                "airspeed:water:40:80:10:-1", "airspeed:icing:40:80:0.01:3", "airspeed:bias:40:80:1:2"):
        with pytest.raises(FaultSpecError):
            parse_fault(bad)


def test_vehicle_reads_the_failed_pressures():
    base = SimSettings(turbulence="light", duration=100.0, seed=4)
    f0 = build_flight(base)
    f1 = build_flight(SimSettings(turbulence="light", duration=100.0, seed=4,
                                  faults=(Fault("airspeed", "blocked", 40.0, 80.0, 2.0),)))
    t = f0.truth.t
    # same noise, same flight; only the failure window differs, and there the reading decays toward zero
    np.testing.assert_array_equal(f1.tas[t < 40.0], f0.tas[t < 40.0])
    np.testing.assert_array_equal(f1.tas[t >= 80.0], f0.tas[t >= 80.0])
    late = (t > 60.0) & (t < 80.0)
    noise = f0.tas - f0.truth.x[:, 0]  # the sensor's own noise, which a blockage does not stop
    # the dynamic pressure decays as e^{−t/τ}, the airspeed as e^{−t/2τ}: 22 e^{−5} ≈ 0.15 m/s at 60 s;
    # what is left lags the static pressure as the manoeuvres climb and descend (Δp ≈ −τ ṗ_s)
    assert np.abs(f1.tas[late] - noise[late]).max() < 1.0
    # the static port blocked: the reported static pressure holds while the truth climbs and descends
    fs = build_flight(SimSettings(turbulence="light", duration=100.0, seed=4, faults=(Fault("airspeed", "static", 20.0, 80.0),)))
    on = (t >= 20.0) & (t < 80.0)
    assert fs.static_pressure is not None and np.ptp(fs.static_pressure[on]) == 0.0
    assert np.ptp(fs.truth.pressure[on]) > 50.0  # the manoeuvres climb and descend several metres
    assert f0.static_pressure is None and not math.isnan(f0.tas[0])
