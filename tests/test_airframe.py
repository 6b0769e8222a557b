"""The airframe that responds to turbulence: stable closed loop, kinematic consistency, gusts the IMU feels,
and a flight in segments that is the same flight."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from uavfdd.commands import simulate as simulate_cmd
from uavfdd.estimator.model import f_with_turbulence, wrap_angle
from uavfdd.sim.airframe import (
    AIRFRAMES,
    AirframeParams,
    AirframeStream,
    _foh,
    altitude_loop,
    climb_rate,
    is_stable,
    respond,
    system,
)
from uavfdd.sim.truth import TruthStream, generate_truth
from uavfdd.sim.vehicle import SimSettings, build_flight, truth_document


def test_closed_loop_is_stable_with_a_short_period_and_a_damped_phugoid():
    A, B = system(22.0, np.radians(4.0), 1.21)
    ev = np.linalg.eigvals(A)
    assert is_stable(A)
    fast = ev[np.abs(ev.imag) > 5.0]  # short period and roll/Dutch roll: several rad/s, damped
    assert fast.size >= 2 and np.all(-fast.real / np.abs(fast) > 0.3)
    # without the autopilot the bare airframe keeps a slow (phugoid/spiral) mode of its own
    bare = system(
        22.0,
        np.radians(4.0),
        1.21,
        AirframeParams(k_theta=0, k_q=0, k_h=0, k_V=0, k_phi=0, k_p=0, k_psi=0, k_r=0),
    )[0]
    assert np.abs(np.linalg.eigvals(bare)).min() < 0.5


def test_first_order_hold_is_exact_for_a_linear_input():
    # a ramp input: the discrete solution at 10 Hz equals the one at 1 kHz on the common samples
    A, B = system(22.0, np.radians(4.0), 1.21)
    t1, t2 = np.arange(0.0, 20.0, 0.1), np.arange(0.0, 20.0, 0.001)
    g1 = np.outer(t1, [0.05, -0.02, 0.03])
    g2 = np.outer(t2, [0.05, -0.02, 0.03])
    x1, _ = respond(A, B, g1, 0.1)
    x2, _ = respond(A, B, g2, 0.001)
    np.testing.assert_allclose(x1, x2[::100], rtol=1e-6, atol=1e-9)


def test_chunks_carry_the_state_and_the_last_gust_sample():
    # the same gust in uneven chunks: the same trajectory as one call, and across every joint the state
    # moves by exactly one step of eq. (H1) from the chunk before's last sample
    A, B = system(22.0, np.radians(4.0), 1.21)
    dt = 0.02
    g = np.random.default_rng(7).standard_normal((2000, 3)).cumsum(axis=0) * 0.05
    whole, whole_d = respond(A, B, g, dt)
    stream = AirframeStream(A, B, dt)
    cuts = [0, 1, 334, 1334, 2000]
    parts = [stream.next(g[a:b]) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    x = np.concatenate([p[0] for p in parts])
    np.testing.assert_allclose(x, whole, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.concatenate([p[1] for p in parts]), whole_d, rtol=0, atol=1e-12)
    Phi, Ga, Gb, _ = _foh(A.tobytes(), B.tobytes(), dt)
    scale = np.abs(whole).max()
    for k in cuts[1:-1]:
        step = Phi @ x[k - 1] + Ga @ g[k - 1] + Gb @ g[k]
        assert np.abs(x[k] - step).max() < 1e-12 * scale
    # what the carry prevents: a chunk restarted from rest jumps at the joint by far more than that
    restarted = respond(A, B, g[1334:], dt)[0]
    assert np.abs(restarted[0] - whole[1334]).max() > 1e-3 * scale


def test_chunks_with_the_exact_climb_rate_carry_its_correction():
    # with a nominal path (a turn, a climb) Δh follows the exact climb rate (H2): chunked as one call,
    # the correction carried over the joints; the other states' rates stay A x + B g
    A, B = system(22.0, np.radians(4.0), 1.21)
    dt, n = 0.02, 2000
    t = np.arange(n) * dt
    g = np.random.default_rng(8).standard_normal((n, 3)).cumsum(axis=0) * 0.05
    a = np.radians(4.0)
    phi, theta = 0.4 * np.sin(0.1 * t), a + 0.05 * np.sin(0.05 * t)
    v = 22.0 * np.column_stack([np.full(n, np.cos(a)), np.zeros(n), np.full(n, np.sin(a))])
    whole, whole_d = respond(A, B, g, dt, (phi, theta, v))
    stream = AirframeStream(A, B, dt)
    cuts = [0, 1, 700, 2000]
    parts = [
        stream.next(g[i:j], (phi[i:j], theta[i:j], v[i:j])) for i, j in zip(cuts[:-1], cuts[1:], strict=True)
    ]
    np.testing.assert_allclose(np.concatenate([p[0] for p in parts]), whole, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.concatenate([p[1] for p in parts]), whole_d, rtol=0, atol=1e-12)
    lin = whole @ A.T + g @ B.T
    others = [i for i in range(10) if i != 4]
    np.testing.assert_array_equal(whole_d[:, others], lin[:, others])
    # Δh is the integral of the exact climb-rate perturbation (trapezoid, to the step's size)
    exact = climb_rate(phi + whole[:, 8], theta + whole[:, 3], v + whole[:, [0, 5, 1]]) - climb_rate(
        phi, theta, v
    )
    np.testing.assert_allclose(whole_d[:, 4], exact, rtol=0, atol=1e-9)
    h = np.concatenate([[0.0], np.cumsum(0.5 * (exact[1:] + exact[:-1]) * dt)])
    assert np.abs(whole[:, 4] - h).max() < 0.01 * np.abs(h).max()
    # without the nominal path it is the linear system (L5)
    assert np.abs(respond(A, B, g, dt)[0][:, 4] - whole[:, 4]).max() > 0.01


def test_airframe_params_are_checked():
    with pytest.raises(ValueError, match=r"\[airframe\]\.mass"):
        AirframeParams(mass=0.0)
    with pytest.raises(ValueError, match=r"\[airframe\]\.k_h"):
        AirframeParams(k_h=float("nan"))
    with pytest.raises(ValueError, match=r"\[airframe\]\.pitch_limit_deg"):
        AirframeParams(pitch_limit_deg=0.0)
    with pytest.raises(ValueError, match="trim"):
        system(0.0, 0.0, 1.2)


def test_truth_on_the_linear_airframe_satisfies_eq21():
    # the linear model decides how the aircraft moves; the truth still obeys eqs. (13)–(21) exactly:
    # central differences at 2 kHz against f̄ + E d, within 1 % per air-data component (measured ≤ 0.1 %)
    tr = generate_truth("uav", 30.0, "moderate", seed=3, rate_hz=2000.0, airframe="linear")
    x, dt = tr.x, 1.0 / tr.rate_hz
    fd = (x[2:] - x[:-2]) / (2 * dt)
    fd[:, 5] = wrap_angle(x[2:, 5] - x[:-2, 5]) / (2 * dt)
    f = f_with_turbulence(x[1:-1], tr.u[1:-1], tr.d[1:-1])
    scale = np.abs(f).max(axis=0)
    err = np.abs(fd - f).max(axis=0)
    assert np.all(err < 0.01 * scale), (err, scale)
    assert tr.airframe == "linear"


def test_a_segmented_linear_flight_is_the_whole_flight():
    # the airframe's state, last gust sample and climb-rate correction carry over between segments as the
    # turbulence does: the segmented flight agrees with the whole one to 1e-9 (the turbulence's own
    # tolerance across joints; measured: x, u and the velocity identical, the position, integrated
    # across the joints, to 1e-12 m)
    whole = generate_truth("uav", 40.0, "moderate", seed=2, rate_hz=100.0, airframe="linear")
    parts = list(
        TruthStream("uav", 40.0, "moderate", seed=2, rate_hz=100.0, segment_s=7.0, airframe="linear")
    )
    assert [len(p) for p in parts] == [700] * 5 + [501] and all(p.airframe == "linear" for p in parts)
    for name in ("x", "u", "d", "vel_ned"):
        np.testing.assert_allclose(
            np.concatenate([getattr(p, name) for p in parts]),
            getattr(whole, name),
            rtol=0,
            atol=1e-9,
            err_msg=name,
        )
    for name in ("pos_ned", "alt"):
        np.testing.assert_allclose(
            np.concatenate([getattr(p, name) for p in parts]),
            getattr(whole, name),
            rtol=0,
            atol=1e-6,
            err_msg=name,
        )
    # and the aircraft does move in the segments (not a kinematic flight by accident)
    kin = np.concatenate(
        [p.x for p in TruthStream("uav", 40.0, "moderate", seed=2, rate_hz=100.0, segment_s=7.0)]
    )
    assert np.abs(np.concatenate([p.x for p in parts])[:, 4] - kin[:, 4]).max() > np.radians(0.5)


def test_a_long_linear_flight_is_built_in_segments_like_the_whole(monkeypatch):
    # the vehicle passes the airframe on to its segments (the sensor noise is drawn segment by segment,
    # so it is the truth that is the same flight)
    from uavfdd.sim import vehicle

    s = SimSettings(duration=60.0, seed=3, turbulence="moderate", airframe="linear")
    whole = build_flight(s).truth
    monkeypatch.setattr(vehicle, "SEGMENT_S", 20.0)
    segs = [f.truth for f in vehicle.flight_segments(s)]
    assert len(segs) == 4 and all(
        t.airframe == "linear" for t in segs
    )  # 20 s, 20 s, 20 s and the last sample
    for name in ("x", "u", "pos_ned"):
        got = np.concatenate([getattr(t, name) for t in segs])
        np.testing.assert_allclose(got, getattr(whole, name), rtol=0, atol=1e-6, err_msg=name)


def test_gusts_move_the_aircraft_and_the_imu_feels_them():
    k = generate_truth("uav", 600.0, "moderate", seed=5, rate_hz=50.0)
    lin = generate_truth("uav", 600.0, "moderate", seed=5, rate_hz=50.0, airframe="linear")
    # the option's default is the kinematic airframe, and the kinematic flight's first minute is that of
    # a one-minute flight
    assert np.array_equal(
        generate_truth("uav", 600.0, "moderate", seed=5, rate_hz=50.0, airframe="kinematic").x, k.x
    )
    np.testing.assert_array_equal(generate_truth("uav", 60.0, "moderate", seed=5, rate_hz=50.0).x, k.x[:3001])
    # the same gusts drive both
    assert np.array_equal(lin.turbulence_body, k.turbulence_body)
    # the IMU feels the heave and the pitching (vertical specific force and pitch rate), the aircraft
    # wanders in altitude by metres, and it heaves with the vertical gusts so the AoA they cause shrinks
    assert lin.u[:, 2].std() > 1.5 * k.u[:, 2].std()
    assert lin.u[:, 4].std() > 1.5 * k.u[:, 4].std()
    assert 1.0 < np.std(lin.alt - k.alt) < 10.0
    assert lin.x[:, 1].std() < 0.6 * k.x[:, 1].std()
    # the autopilot holds the path over minutes: altitude, heading and speed stay near the kinematic
    # ones. The altitude loop holds the aircraft's altitude (eq. H2; measured: 1.2 m below on average,
    # where the linearised climb rate alone let it sink 48 m); the loops are proportional, so the pitch-up
    # that holds it against the climb rate's second-order sink costs airspeed (measured: 0.71 m/s)
    assert abs(np.mean(lin.alt - k.alt)) < 5.0
    assert np.degrees(np.abs(wrap_angle(lin.x[:, 5] - k.x[:, 5]))).max() < 15.0
    assert abs(np.mean(lin.x[:, 0]) - np.mean(k.x[:, 0])) < 1.0


def test_without_turbulence_the_linear_airframe_flies_the_path():
    a = generate_truth("uav", 20.0, None, seed=1)
    b = generate_truth("uav", 20.0, None, seed=1, airframe="linear")
    for name in ("x", "u", "pos_ned"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_sim_settings_and_the_command_line_name_the_airframe():
    assert SimSettings(airframe="linear").airframe == "linear"
    assert SimSettings().airframe == "kinematic"
    with pytest.raises(ValueError, match="airframe"):
        SimSettings(airframe="jsbsim")
    with pytest.raises(ValueError, match="airframe"):
        generate_truth("uav", 1.0, airframe="jsbsim")
    assert truth_document(SimSettings(airframe="linear"))["airframe"] == "linear"
    parser = argparse.ArgumentParser()
    simulate_cmd.add_parser(parser.add_subparsers())
    (action,) = [
        a for a in parser._subparsers._group_actions[0].choices["simulate"]._actions if a.dest == "airframe"
    ]
    assert tuple(action.choices) == AIRFRAMES and action.default == "kinematic"


def test_the_pitch_limit_is_the_saturated_system():
    # eq. (L6): past the limit the excess command is an input held over each step; against a fine
    # integration of ẋ = A x + B g + b s(Δh) with s the command the limit takes away, under a steady
    # downdraft that drives the altitude error far past it
    from scipy.integrate import solve_ivp

    A, B = system(22.0, np.radians(4.0), 1.21)
    loop = altitude_loop(22.0, 1.21)
    # the excess enters as the altitude error's own elevator term does, per rad of command (eq. L3)
    np.testing.assert_allclose(loop.b, A[:, 4] / loop.k_h, rtol=1e-12, atol=0)
    dt, n = 0.002, 20_001
    g = np.tile([0.0, 0.0, 6.0], (n, 1))  # w_g 6 m/s down the body z axis for 40 s
    x, xd = respond(A, B, g, dt, loop=loop)

    def rhs(_t, y):
        return A @ y + B @ g[0] + loop.b * float(loop.excess(y[4]))

    ref = solve_ivp(rhs, (0.0, (n - 1) * dt), np.zeros(10), t_eval=np.arange(n) * dt, rtol=1e-9, atol=1e-12,
                    max_step=0.01).y.T
    assert np.abs(loop.k_h * x[:, 4]).max() > 2.0 * loop.limit  # the limit acts
    assert np.abs(x - ref).max(axis=0)[3] < 1e-3 * np.abs(ref[:, 3]).max()  # Δθ within 0.1 %
    np.testing.assert_allclose(xd[-1], rhs(0.0, x[-1]), rtol=1e-9, atol=1e-12)
    unlimited = respond(A, B, g, dt)[0]
    assert np.abs(unlimited[:, 3] - ref[:, 3]).max() > 10.0 * np.abs(x[:, 3] - ref[:, 3]).max()
    # within the limit nothing changes, bit for bit
    small = np.tile([0.0, 0.0, 0.05], (2000, 1))
    assert np.array_equal(respond(A, B, small, dt, loop=loop)[0], respond(A, B, small, dt)[0])


@pytest.mark.parametrize("seed", [4, 106053])
def test_severe_turbulence_leaves_the_linear_airframe_flying(seed):
    # without the limit these downdrafts' altitude loss commanded ever more pitch: the speed bled to
    # 7 m/s and the angle of attack passed 60° (154° with seed 106053) on an airframe that cannot stall
    tr = generate_truth("uav", 150.0, "severe", seed=seed, rate_hz=50.0, airframe="linear")
    assert np.degrees(np.abs(tr.x[:, 1])).max() < 20.0
    assert tr.x[:, 0].min() > 14.0
    # with the limit acting, the flight built in segments is still the whole flight
    parts = list(TruthStream("uav", 150.0, "severe", seed=seed, rate_hz=50.0, segment_s=7.0, airframe="linear"))
    np.testing.assert_allclose(np.concatenate([p.x for p in parts]), tr.x, rtol=0, atol=1e-12)
