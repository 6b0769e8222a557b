"""The airframe that responds to turbulence: stable closed loop, kinematic consistency, gusts the IMU feels,
and a flight in segments that is the same flight."""

from __future__ import annotations

import numpy as np
import pytest

from uavfdd.sim.airframe import (
    AirframeParams,
    AirframeStream,
    _foh,
    climb_rate,
    is_stable,
    respond,
    system,
)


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
    with pytest.raises(ValueError, match="trim"):
        system(0.0, 0.0, 1.2)
