"""DMAE: kernel against the NumPy reference, hypothesis maths, consistency, scenarios, robustness."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavfdd.estimator.core import Dmae
from uavfdd.estimator.dmae import ReferenceDmae, hypothesis_update, qd0_estimate
from uavfdd.estimator.methods import get_method
from uavfdd.estimator.params import Q_REF, DmaeParams
from uavfdd.sim.truth import PROFILES, generate_truth, measure

PAPER = PROFILES["paper"]


def paper_flight(duration: float, turbulence=None, seed: int = 0, manoeuvres: bool = True):
    tr = generate_truth(PAPER, duration, turbulence=turbulence, seed=seed, manoeuvres=manoeuvres)
    um, y = measure(tr, PAPER, np.random.default_rng(seed + 1000))
    dt = np.diff(tr.t, prepend=tr.t[0])
    return tr, um, y, dt


# ---- hypothesis update (eq. 26) --------------------------------------------------------------

def test_hypothesis_update_is_bayes_rule() -> None:
    p = np.array([0.9, 0.1])
    L = np.array([0.2, 0.5])
    post = p * L / np.sum(p * L)
    logp, i_max = hypothesis_update(np.log(p), np.log(L), 1e-3, 0.999)
    np.testing.assert_allclose(np.exp(logp), post, rtol=1e-12)
    assert i_max == int(np.argmax(post))


def test_hypothesis_update_clips_and_survives_extreme_likelihoods() -> None:
    logp, i_max = hypothesis_update(np.log([0.5, 0.5]), np.array([-1e6, 0.0]), 0.001, 0.999)
    assert i_max == 1
    np.testing.assert_allclose(np.exp(logp), [0.001, 0.999], rtol=1e-12)
    logp, i_max = hypothesis_update(logp, np.array([0.0, -1e300]), 0.001, 0.999)
    assert i_max == 0 and np.all(np.isfinite(logp))


def test_qd0_is_eq34() -> None:
    assert qd0_estimate(0.05, 0.001, 0.0, 0.01) == pytest.approx(0.039)


# ---- kernel vs reference ---------------------------------------------------------------------

@pytest.mark.parametrize("method", ["dmae", "dmae-ca"])
@pytest.mark.parametrize("channels", [(0, 1, 2), (0, 1), (0,)])
def test_kernel_matches_reference_multirate(method: str, channels: tuple[int, ...]) -> None:
    """Random multi-rate schedule (attitude 50 Hz, AoA 20 Hz, airspeed 10 Hz, decisions per
    airspeed epoch) with a bias fault: the fused kernel reproduces the NumPy reference.

    Tolerances: the kernel sums in another order (fast-math reassociation), so after 600 steps
    estimates agree to 1e-7 (m/s or rad), far below any sensor's noise."""
    tr, um, y, dt = paper_flight(8.0, turbulence=(530.0, 2.0), seed=3)
    y = y.copy()
    y[300:500, 0] += 5.0
    # P0 small on the angles: an angle without a sensor is weakly observable, and from P0 = I rad²
    # its sigma points would sit at ±1 rad, where rounding differences grow chaotically
    p = get_method(method).dmae_params(fault_channels=channels, window=10, P0=(1.0,) + (1e-4,) * 5)
    k = Dmae(p)
    k.reset(y[0])
    r = ReferenceDmae(p, y[0])
    rng = np.random.default_rng(7)
    for i in range(1, 600):
        k.predict(um[i], dt[i], um[i - 1])
        r.predict(um[i - 1], um[i], dt[i])
        mask = np.zeros(6, dtype=bool)
        mask[3:] = i % 2 == 0
        mask[1] = 1 in channels and i % 5 == 0
        mask[2] = 2 in channels and i % 5 == 0
        mask[0] = i % 10 == 0
        if rng.random() < 0.05:
            mask[:] = False
        if mask.any():
            k.update(y[i], mask)
            r.update(y[i], mask)
        if mask[0]:
            dk = k.decide()
            dr = r.decide()
            assert dk.i_max == dr.i_max
            np.testing.assert_allclose([dk.p_nf, dk.p_af], [dr.p_nf, dr.p_af], rtol=1e-7, atol=1e-9)
            np.testing.assert_allclose(np.take(dk.f, list(channels)), dr.f[list(channels)], rtol=1e-5, atol=1e-7)
            np.testing.assert_allclose(dk.qd0, dr.qd0, rtol=1e-5, atol=1e-10)
    np.testing.assert_allclose(k.x_nf, r.x[0], rtol=1e-7, atol=1e-7)
    for Pk, Pr in ((k.P_nf, r.P[0]), (k.P_af, r.P[1])):
        s = np.sqrt(np.diag(Pr))
        np.testing.assert_allclose(np.diag(Pk), np.diag(Pr), rtol=1e-5)
        np.testing.assert_allclose(Pk / np.outer(s, s), Pr / np.outer(s, s), atol=1e-5)  # correlations


def test_batch_run_equals_step_by_step() -> None:
    tr, um, y, dt = paper_flight(5.0, seed=4)
    a = Dmae(DmaeParams())
    a.reset(y[0])
    out = a.run(dt[1:], um[1:], y[1:])
    b = Dmae(DmaeParams())
    b.reset(y[0])
    rows = []
    for i in range(1, len(dt)):
        b.predict(um[i], dt[i], um[i - 1] if i > 1 else um[1])
        b.update(y[i], np.ones(6, dtype=bool))
        d = b.decide()
        rows.append([d.p_af, *d.x, *d.f])
    rows = np.array(rows)
    np.testing.assert_allclose(out[:, 2], rows[:, 0], rtol=1e-12)
    np.testing.assert_allclose(out[:, 4:13], rows[:, 1:], rtol=1e-12, atol=1e-15)


def test_rearm_returns_to_the_no_fault_hypothesis_from_the_given_state() -> None:
    """After ``rearm(x, P)`` both filters start from ``(x, P)`` (fault states at their prior), the
    hypotheses are back at their priors, and the adaptation windows are untouched."""
    from uavfdd.estimator import kernel as K

    tr, um, y, dt = paper_flight(3.0, turbulence=(300.0, 1.0), seed=5)
    d = Dmae(get_method("dmae-uav").dmae_params(fault_channels=(0,)))
    d.reset(y[0])
    d.run(dt[1:], um[1:], y[1:])
    win = d.S[K.WIN:].copy()
    qdr = d.qd_rate
    rng = np.random.default_rng(0)
    A = rng.normal(size=(6, 6))
    P = A @ A.T + np.eye(6)
    x = y[-1] + 0.1
    d.rearm(x, P)
    np.testing.assert_array_equal(d.x_nf, x)
    np.testing.assert_allclose(d.P_nf, P, rtol=1e-15)
    np.testing.assert_array_equal(d.x_af[:6], x)
    np.testing.assert_allclose(d.P_af[:6, :6], P, rtol=1e-15)
    assert d.x_af[6] == d.params.x0_f and d.P_af[6, 6] == d.params.p0f()[0]
    np.testing.assert_array_equal(d.P_af[6, :6], 0.0)
    assert math.exp(d.S[K.LOGP + 1]) == pytest.approx(d.params.p0_af, rel=1e-12)
    np.testing.assert_array_equal(d.S[K.WIN:], win)
    np.testing.assert_array_equal(d.qd_rate, qdr)


# ---- statistical consistency (fault-free, turbulence-free) -----------------------------------

def test_nees_and_nis_consistent_on_fault_free_flights() -> None:
    """With the filter's Q matching the simulated input noise (Q Δt per step, eq. 41, so the
    reference Q per sample is passed as Q·Δt), the no-fault filter's time-averaged NEES and NIS over
    5 flights × 30 s (15 000 steps after 10 s of convergence) lie in the 99 % band of χ²(6)/N.

    The band for the mean of N≈15 000 correlated values is taken wide: 6 ± 0.6 (10 %)."""
    nees, nis = [], []
    for seed in range(5):
        tr, um, y, dt = paper_flight(30.0, seed=seed)
        d = Dmae(DmaeParams(adaptive=False, Q=tuple(np.array(Q_REF) * 0.01), Qf=(0.0, 0.0, 0.0)))
        d.reset(y[0])
        for i in range(1, len(dt)):
            d.predict(um[i], dt[i], um[i - 1])
            d.update(y[i], np.ones(6, dtype=bool))
            inn = d.innovations()
            g = inn["gamma_nf"]
            d.decide()
            if tr.t[i] > 10.0:
                e = d.x_nf - tr.x[i]
                e[5] = math.remainder(e[5], 2 * math.pi)
                nees.append(e @ np.linalg.solve(d.P_nf, e))
                nis.append(np.sum(g * g / inn["S_nf"]))
    assert abs(np.mean(nees) - 6.0) < 0.6
    assert abs(np.mean(nis) - 6.0) < 0.6


# ---- scenarios: the right hypothesis wins ------------------------------------------------------

@pytest.mark.parametrize("sensor,mag", [(0, 5.0), (1, math.radians(2.0)), (2, math.radians(2.0))])
def test_bias_fault_is_detected_and_estimated(sensor: int, mag: float) -> None:
    """Paper profile, Table I case 1 turbulence, DMAE-CA: during the fault p_af wins and the fault
    estimate of that sensor is within 10 % of the bias; outside it p_nf wins."""
    tr, um, y, dt = paper_flight(30.0, turbulence=(150.0, 0.25), seed=11)
    y = y.copy()
    on = (tr.t >= 10.0) & (tr.t < 20.0)
    y[on, sensor] += mag
    d = Dmae(DmaeParams())
    d.reset(y[0])
    out = d.run(dt, um, y)
    t = tr.t
    during = (t >= 10.5) & (t < 20.0)
    outside = (t > 2.0) & ((t < 10.0) | (t >= 21.0))
    assert np.mean(out[during, 2] > out[during, 1]) > 0.95
    assert np.mean(out[outside, 2] > out[outside, 1]) < 0.01
    f = np.median(out[during, 10 + sensor])
    assert f == pytest.approx(mag, rel=0.10)


def test_same_seed_same_numbers() -> None:
    runs = []
    for _ in range(2):
        tr, um, y, dt = paper_flight(5.0, turbulence=(530.0, 2.0), seed=5)
        d = Dmae(DmaeParams())
        d.reset(y[0])
        runs.append(d.run(dt, um, y))
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.slow
def test_hour_of_data_keeps_P_symmetric_positive_definite() -> None:
    """One hour at 100 Hz in severe turbulence with faults on and off: no NaN, P stays SPD."""
    tr, um, y, dt = paper_flight(600.0, turbulence=(530.0, 6.4), seed=9)
    d = Dmae(DmaeParams())
    d.reset(y[0])
    for rep in range(6):
        yy = y.copy()
        yy[20000:30000, rep % 3] += 3.0 if rep % 3 == 0 else math.radians(2)
        out = d.run(dt if rep == 0 else np.r_[0.01, dt[1:]], um, yy)
        assert np.all(np.isfinite(out[:, :10]))
        for P in (d.P_nf, d.P_af):
            np.testing.assert_allclose(P, P.T, atol=0)
            assert np.linalg.eigvalsh(P).min() > 0
    assert d.counters["cholesky_failures"] == 0
