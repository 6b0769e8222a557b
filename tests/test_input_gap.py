"""Lost IMU samples: what the model charges for the input it did not see, and the measurements that
wait for the next sample (uavfdd/estimator/input_gap.py and the coordinator)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers_flight import violent_flight

from uavfdd.estimator import input_gap as G
from uavfdd.estimator.online import VehicleEstimator
from uavfdd.estimator.settings import EstimatorSettings
from uavfdd.samples import AngleOfAttack, Heartbeat, Imu

T = 0.02


# ---- closed forms -------------------------------------------------------------------------------
def test_missing_input_variance_closed_form():
    cv = np.array([1.0, 4.0, 9.0, 0.01, 0.04, 0.09])
    v = 20.0
    got = G.missing_input_variance(cv, T, 2 * T, v)
    m = G.WHITE_GAIN * T * 2 * T * cv
    want = [m[0], m[4] + m[2] / v**2, m[5] + m[1] / v**2, m[3], m[4], m[5]]
    assert got == pytest.approx(want, rel=1e-12)
    # the accelerations' share is capped below V_MIN, and a NaN airspeed is taken as V_MIN
    slow = G.missing_input_variance(cv, T, T, 1.0)
    assert slow[1] == pytest.approx(G.WHITE_GAIN * T * T * (cv[4] + cv[2] / G.V_MIN**2))
    assert G.missing_input_variance(cv, T, T, math.nan)[1] == pytest.approx(slow[1])


def test_white_gain_is_the_miss_of_a_lost_sample_of_a_white_input():
    """For independent samples the trapezoid's miss across a lost sample ``k`` is ``T (u_k − (u_{k−1} +
    u_{k+1}) / 2)``, of variance ``0.75 σ_Δ² T²``: 400,000 draws, the ratio within 1 % (its σ is 0.3 %)."""
    rng = np.random.default_rng(7)
    u = rng.normal(0.0, 3.0, 400_002)
    miss = T * (u[1:-1] - 0.5 * (u[:-2] + u[2:]))
    change_var = np.var(np.diff(u))
    assert np.var(miss) / (G.WHITE_GAIN * change_var * T * T) == pytest.approx(1.0, abs=0.01)


def test_nominal_period_with_lost_samples():
    rng = np.random.default_rng(1)
    for loss in (0.0, 0.2, 0.4):
        ticks = np.flatnonzero(rng.random(400) >= loss) * T
        iv = list(np.diff(ticks)[-G.INTERVALS:])
        assert G.nominal_period(iv) == pytest.approx(T, rel=1e-9)
    assert G.nominal_period([T, T]) is None
    assert G.nominal_period([1e-4] * 5) is None


# ---- InputGaps ----------------------------------------------------------------------------------
def _gaps(n: int = 200, sigma: float = 2.0, seed: int = 3) -> tuple[G.InputGaps, float]:
    rng = np.random.default_rng(seed)
    g = G.InputGaps()
    t = 0.0
    for _ in range(n):
        t += T
        g.imu(t, rng.normal(0.0, sigma, 6))
    return g, t


def test_change_variance_learned_from_nominal_intervals():
    """White input of σ 2: the change's variance is 2σ² = 8 (the mean over 500 intervals: its σ is
    about 8 %; 25 % allowed), and what is charged is never less. It is the plain mean of the last 500
    squared changes; an interval across a lost sample teaches nothing."""
    rng = np.random.default_rng(3)
    g, t, us = G.InputGaps(), 0.0, []
    for _ in range(3000):
        t += T
        us.append(rng.normal(0.0, 2.0, 6))
        g.imu(t, us[-1])
    assert g.period == pytest.approx(T)
    assert g.n == G.LEARN_SAMPLES
    d = np.diff(np.array(us[-G.LEARN_SAMPLES - 1:]), axis=0)
    assert g.long_change_var == pytest.approx((d * d).mean(axis=0), rel=1e-12)
    assert g.long_change_var == pytest.approx(np.full(6, 8.0), rel=0.25)
    assert np.all(g.change_var >= g.long_change_var)
    g.imu(t + 3 * T, np.full(6, 100.0))  # after two lost samples: not a nominal change
    assert g.n == G.LEARN_SAMPLES - 1
    assert g.long_change_var == pytest.approx((d[1:] * d[1:]).mean(axis=0), rel=1e-12)


def test_fast_mean_follows_rough_air():
    g, t = _gaps(1000, sigma=0.1)
    calm = g.change_var.copy()
    rng = np.random.default_rng(5)
    for _ in range(2 * G.FAST_SAMPLES):
        t += T
        g.imu(t, rng.normal(0.0, 3.0, 6))
    assert np.all(g.change_var > 50 * calm)  # rough now: 2·9 = 18 against 0.02 in calm air


def test_uncovered_is_charged_once_and_only_past_a_lost_sample():
    g, t = _gaps()
    assert not g.overdue(t + 1.4 * T) and g.uncovered(t + 1.4 * T) == 0.0  # jitter, no loss
    assert g.overdue(t + 1.6 * T)
    # two samples lost: a measurement in the gap, then the next IMU sample
    assert g.uncovered(t + 2.25 * T) == pytest.approx(1.25 * T)
    assert g.uncovered(t + 3 * T) == pytest.approx(0.75 * T)
    assert g.uncovered(t + 3 * T) == 0.0  # charged already
    assert g.lost_s == pytest.approx(2 * T)
    var = g.variance(t + 3 * T, 20.0)
    assert var is None  # nothing left to charge
    g.imu(t + 3 * T, np.zeros(6))
    assert not g.overdue(t + 4 * T)
    assert g.beyond_hold(t + 3 * T + (G.HOLD_PERIODS + 0.1) * T)
    assert not g.beyond_hold(t + 3 * T + (G.HOLD_PERIODS - 0.1) * T)


def test_variance_of_a_gap_is_the_closed_form():
    g, t = _gaps()
    var = g.variance(t + 2 * T, 22.0)
    assert var == pytest.approx(G.missing_input_variance(g.change_var, T, T, 22.0))


def test_time_going_back_learns_the_period_again():
    g, t = _gaps()
    g.imu(1.0, np.zeros(6))
    assert g.period is None and not g.overdue(5.0)


# ---- the coordinator ----------------------------------------------------------------------------
def _run(samples: list, settings: EstimatorSettings | None = None) -> tuple[VehicleEstimator, list, list]:
    est = VehicleEstimator(1, settings or EstimatorSettings())
    alerts, estimates = [], []
    for s in samples:
        for kind, p in est.feed(s):
            (alerts if kind == "alert" else estimates if kind == "estimate" else []).append(p)
    for kind, p in est.flush():
        (alerts if kind == "alert" else estimates if kind == "estimate" else []).append(p)
    return est, alerts, estimates


def test_measurements_in_a_gap_wait_for_the_next_imu_sample_and_are_all_fused():
    """Every measured sample that comes more than 1.5 periods after the latest IMU sample (once the
    estimator runs) waits for the next one; every measured sample is fused in the end, in order."""
    samples = violent_flight(40.0, seed=2, imu_loss=0.15)
    est = VehicleEstimator(1, EstimatorSettings())
    estimates, t_imu, want_held = [], math.nan, 0
    for s in samples:
        if isinstance(s, Imu):
            t_imu = s.t
        elif est.parts is not None and s.t - t_imu > G.MISSING_AFTER * T:
            want_held += 1
        estimates += [p for kind, p in est.feed(s) if kind == "estimate"]
    estimates += [p for kind, p in est.flush() if kind == "estimate"]
    c = est.status()["counters"]
    assert want_held > 50
    assert c["held_for_imu"] == want_held
    assert c["imu_lost_charges"] >= want_held / 5  # one per gap at least (a gap holds 2–5 samples)
    assert not est._held
    assert c["measurements"] == sum(1 for s in samples if not isinstance(s, (Imu, Heartbeat)))
    ts = [e["t_boot"] for e in estimates]
    assert ts == sorted(ts)


def test_imu_that_stops_does_not_hold_the_measurements_back():
    """The IMU stops for 0.5 s (25 periods; the restart comes at 1 s): past HOLD_PERIODS the
    measurements are fused with the latest input held, as before, and estimates go on."""
    samples = [s for s in violent_flight(40.0, seed=2) if not (isinstance(s, Imu) and 30.0 < s.t < 30.5)]
    est = VehicleEstimator(1, EstimatorSettings())
    times = []
    for s in samples:
        for kind, p in est.feed(s):
            if kind == "estimate":
                times.append(p["t_boot"])
    inside = [t for t in times if 30.0 + G.HOLD_PERIODS * T + 0.05 < t < 30.5]
    assert len(inside) >= 3
    assert est.status()["counters"]["held_for_imu"] < 60  # at most HOLD_PERIODS' worth of samples


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_lost_imu_samples_raise_no_vane_fault_on_a_violent_airframe(seed):
    """The accelerometers move by tens of m/s² from one 20 ms sample to the next, as on a real SITL
    loiter; 10 % of the IMU samples are lost. Before the lost input was charged and the measurements
    waited for the IMU, each of these flights raised 7–13 AoA and sideslip biases; the same flights
    with every sample raise none."""
    _, alerts, _ = _run(violent_flight(120.0, seed=seed, imu_loss=0.1))
    assert [a for a in alerts if a["state"] == "raised"] == []


def test_alpha_estimate_stays_on_the_truth_across_lost_samples():
    """Away from the gaps' own samples, the no-fault α follows the vane within 1° (the vane reads the
    truth with 0.1° noise) on 95 % of the AoA samples with 10 % of the IMU lost."""
    samples = violent_flight(60.0, seed=4, imu_loss=0.1)
    est = VehicleEstimator(1, EstimatorSettings())
    err = []
    for s in samples:
        est.feed(s)
        if isinstance(s, AngleOfAttack) and est.parts is not None and s.t > 25.0:
            err.append(abs(est.parts.main.dmae.nf_x(1) - s.alpha))
    assert np.percentile(np.degrees(err), 95) < 1.0
