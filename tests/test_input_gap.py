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
from uavfdd.samples import Attitude, Heartbeat, Imu

T = 0.02


# ---- closed forms -------------------------------------------------------------------------------
def test_missing_input_variance_closed_form():
    mv = np.array([1.0, 4.0, 9.0, 0.01, 0.04, 0.09])
    v = 20.0
    got = G.missing_input_variance(mv, v)
    want = [mv[0], mv[4] + mv[2] / v**2, mv[5] + mv[1] / v**2, mv[3], mv[4], mv[5]]
    assert got == pytest.approx(want, rel=1e-12)
    # the accelerations' share is capped below V_MIN, and a NaN airspeed is taken as V_MIN
    slow = G.missing_input_variance(mv, 1.0)
    assert slow[1] == pytest.approx(mv[4] + mv[2] / G.V_MIN**2)
    assert G.missing_input_variance(mv, math.nan)[1] == pytest.approx(slow[1])


def test_interpolation_miss_is_the_trapezoid_difference():
    rng = np.random.default_rng(2)
    u = rng.normal(0.0, 1.0, (12, 6))
    nominal = np.ones(11, dtype=bool)
    nominal[7] = False  # the interval 7–8 is across a lost sample: no run may span it
    for k in (1, 2, 3):
        got = G.interpolation_miss(u, nominal, k, T)
        want = []
        for j in range(12 - k - 1):
            if not nominal[j:j + k + 1].all():
                continue
            full = T * (0.5 * u[j] + u[j + 1:j + k + 1].sum(axis=0) + 0.5 * u[j + k + 1])
            cut = (k + 1) * T * 0.5 * (u[j] + u[j + k + 1])
            want.append(full - cut)
        assert np.allclose(got, np.array(want), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("k", [1, 2, 3, 5])
def test_miss_of_a_white_input_is_the_closed_form(k):
    """Independent samples of variance s² (changes of variance σ_Δ² = 2 s²): the miss across k lost
    samples has variance ``T² σ_Δ² (k/2 + k²/4)`` (200,000 runs: within 2 %, its σ about 0.5 %)."""
    rng = np.random.default_rng(7 + k)
    u = rng.normal(0.0, 3.0, (200_000, 6))
    m = G.interpolation_miss(u, np.ones(len(u) - 1, dtype=bool), k, T)
    want = T * T * 2 * 9.0 * (k / 2 + k * k / 4)
    assert (m * m).mean(axis=0) == pytest.approx(np.full(6, want), rel=0.02)


def test_miss_of_a_random_walk_grows_faster_than_a_white_inputs():
    """An input that walks (each sample the last plus a step of σ): the miss over k lost samples is
    ``T² σ² (k (k + 1) (k + 2) / 12)``, k³ rather than k²; measured, not assumed (within 3 %)."""
    rng = np.random.default_rng(3)
    u = np.cumsum(rng.normal(0.0, 0.5, (200_000, 6)), axis=0)
    for k in (1, 3, 5):
        m = G.interpolation_miss(u, np.ones(len(u) - 1, dtype=bool), k, T)
        want = T * T * 0.25 * k * (k + 1) * (k + 2) / 12
        assert (m * m).mean(axis=0) == pytest.approx(np.full(6, want), rel=0.03)


def test_nominal_period_with_lost_samples_and_jitter():
    rng = np.random.default_rng(1)
    for loss in (0.0, 0.2, 0.4):
        ticks = np.flatnonzero(rng.random(400) >= loss) * T
        iv = list(np.diff(ticks)[-G.INTERVALS:])
        assert G.nominal_period(iv) == pytest.approx(T, rel=1e-9)
    assert G.nominal_period([0.01, 0.03] * 15) == pytest.approx(T)  # jittered in turn, none lost
    assert G.nominal_period([T, T]) is None
    assert G.nominal_period([1e-4] * 5) is None


# ---- InputGaps ----------------------------------------------------------------------------------
def _gaps(n: int = 200, sigma: float = 2.0, seed: int = 3) -> tuple[G.InputGaps, float, list]:
    rng = np.random.default_rng(seed)
    g = G.InputGaps()
    t, us = 0.0, []
    for _ in range(n):
        t += T
        us.append(rng.normal(0.0, sigma, 6))
        g.imu(t, us[-1])
    return g, t, us


def test_miss_is_measured_on_the_recent_nominal_runs():
    g, t, us = _gaps(3000)
    assert g.period == pytest.approx(T)
    u = np.array(us[-G.LEARN_SAMPLES - 1:])
    want = G.miss_variance(u, np.ones(len(u) - 1, dtype=bool), 2, T)
    assert g.miss_var(2) == pytest.approx(want, rel=1e-12)
    m = G.interpolation_miss(u, np.ones(len(u) - 1, dtype=bool), 2, T)
    assert (m * m).mean(axis=0) == pytest.approx(np.full(6, T * T * 8.0 * 2), rel=0.3)  # white: k/2 + k²/4 = 2
    assert np.all(g.miss_var(2) >= (m * m).mean(axis=0))  # the last runs' mean, where larger
    g.imu(t + 3 * T, np.full(6, 100.0))  # after two lost samples: no run spans that interval
    u2 = np.array(us[-G.LEARN_SAMPLES:])
    assert g.miss_var(2) == pytest.approx(G.miss_variance(u2, np.ones(len(u2) - 1, dtype=bool), 2, T), rel=1e-12)


def test_fast_runs_follow_rough_air():
    g, t, _ = _gaps(1000, sigma=0.1)
    calm = g.miss_var(1)
    rng = np.random.default_rng(5)
    for _ in range(2 * G.FAST_SAMPLES):
        t += T
        g.imu(t, rng.normal(0.0, 3.0, 6))
    assert np.all(g.miss_var(1) > 100 * calm)  # rough now: 900 times the variance in calm air


def test_lost_samples_are_charged_once_and_only_past_a_lost_sample():
    g, t, _ = _gaps()
    assert not g.overdue(t + 1.4 * T) and g.variance(t + 1.4 * T, 20.0) is None  # jitter, no loss
    assert g.overdue(t + 1.6 * T)
    # two samples lost: a measurement in the gap, then the next IMU sample
    first = g.variance(t + 2.25 * T, 20.0)
    second = g.variance(t + 3 * T, 20.0)
    assert g.variance(t + 3 * T, 20.0) is None  # charged already
    whole = G.missing_input_variance(g.miss_var(2), 20.0)
    assert first + second == pytest.approx(whole, rel=1e-9)
    assert first == pytest.approx(G.missing_input_variance(g.miss_var(1) + 0.25 * (g.miss_var(2) - g.miss_var(1)),
                                                           20.0), rel=1e-9)
    assert g.lost_s == pytest.approx(2 * T)
    g.imu(t + 3 * T, np.zeros(6))
    assert not g.overdue(t + 4 * T)
    assert g.beyond_hold(t + 3 * T + (G.HOLD_PERIODS + 0.1) * T)
    assert not g.beyond_hold(t + 3 * T + (G.HOLD_PERIODS - 0.1) * T)
    assert g.beyond_hold(t + 3 * T + 3 * T, max_s=2 * T)


def test_an_imu_sample_behind_the_filter_opens_no_stretch_again():
    """The model moved on 0.2 s without the IMU (charged for it); the IMU sample of that stretch then
    comes: what was charged is not charged again."""
    g, t, _ = _gaps()
    assert g.variance(t + 10 * T, 20.0) is not None
    g.imu(t + 2 * T, np.zeros(6))  # behind the filter
    assert g.variance(t + 10 * T, 20.0) is None
    assert g.lost_s == pytest.approx(9 * T)


def test_time_going_back_learns_the_period_again():
    g, t, _ = _gaps()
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


def _last_estimate(samples: list) -> tuple[float | None, VehicleEstimator]:
    est = VehicleEstimator(1, EstimatorSettings())
    last = None
    for s in samples:
        for kind, p in est.feed(s):
            if kind == "estimate":
                last = p["t_boot"]
    return last, est


def test_a_restart_while_samples_wait_does_not_stall_the_estimator():
    """Two IMU frames lost at 20 s, a measurement held for them, then every frame lost for 1.5 s (the
    estimator restarts on the IMU gap): the held sample goes in as it is and estimates resume."""
    s = violent_flight(60.0, seed=2)
    kept = [x for x in s if not (isinstance(x, Imu) and 20.01 < x.t < 20.05) and not (20.045 < x.t < 21.55)]
    last, est = _last_estimate(kept)
    assert est.status()["counters"]["held_for_imu"] >= 1 and est.status()["counters"]["imu_gaps"] == 1
    assert last is not None and last > 59.0 and not est._held and est.state == "active"


def test_a_disarm_while_samples_wait_does_not_stall_the_estimator():
    """A disarming heartbeat comes while a measurement waits for a lost IMU frame, and the vehicle is
    armed again 1 s later: estimates resume."""
    out = []
    for x in violent_flight(60.0, seed=2):
        if isinstance(x, Imu) and 20.01 < x.t < 20.05:
            continue
        out.append(x)
        if isinstance(x, Attitude) and abs(x.t - 20.04) < 1e-9:
            out.append(Heartbeat(t=x.t, sysid=1, vehicle_type=1, autopilot=3, armed=False))
        if isinstance(x, Attitude) and abs(x.t - 21.04) < 1e-9:
            out.append(Heartbeat(t=x.t, sysid=1, vehicle_type=1, autopilot=3, armed=True))
    last, est = _last_estimate(out)
    assert est.status()["counters"]["held_for_imu"] >= 1
    assert last is not None and last > 59.0 and not est._held


# ---- the input between samples ----------------------------------------------------------------
def _brownian(n: int, fine: int, D: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A Brownian input of diffusion ``D`` (units²/s) on a grid ``fine`` times finer than ``T``: its
    samples every ``T`` (``(n + 1, 6)``) and its exact integral over each interval (``(n, 6)``, by the
    trapezoid on the fine grid, whose own error is ``fine²`` times smaller)."""
    rng = np.random.default_rng(seed)
    h = T / fine
    path = np.concatenate((np.zeros((1, 6)), np.cumsum(rng.normal(0.0, math.sqrt(D * h), (n * fine, 6)), axis=0)))
    c = np.concatenate((np.zeros((1, 6)), np.cumsum(0.5 * h * (path[1:] + path[:-1]), axis=0)))
    return path[::fine], c[fine::fine] - c[:-fine:fine]


def test_between_is_a_brownian_inputs_bridge_miss():
    """Between two samples of a Brownian input the trapezoid misses its integral by ``D T³ / 12``; the
    miss across one sample, ``D T³ / 2``, gives it as ``between_intensity · T`` (50,000 intervals:
    within 4 %, the estimate's σ about 1 %)."""
    D = 40.0
    u, exact = _brownian(50_000, 40, D, seed=3)
    miss = exact - 0.5 * T * (u[1:] + u[:-1])
    assert (miss * miss).mean(axis=0) == pytest.approx(np.full(6, D * T**3 / 12), rel=0.04)
    mid = G.interpolation_miss(u, np.ones(len(u) - 1, dtype=bool), 1, T)
    assert (mid * mid).mean(axis=0) == pytest.approx(np.full(6, D * T**3 / 2), rel=0.04)
    got = G.between_intensity((mid * mid).mean(axis=0), T) * T
    assert got == pytest.approx((miss * miss).mean(axis=0), rel=0.05)


def test_between_is_measured_online_and_follows_rough_air_at_once():
    """Online, on a Brownian input: the intensity's median over 5,000 samples is the closed form within
    15 % (seen: 1.00–1.09 on three seeds), its mean above it by what the 5-sample mean adds when it is
    the larger (1.14–1.27 seen; asked: 1.0–1.4)."""
    D = 40.0
    u, _ = _brownian(6000, 8, D, seed=4)
    g = G.InputGaps()
    seen = []
    for k, row in enumerate(u):
        g.imu(10.0 + k * T, row)
        if k > 1000:
            seen.append(g.between.copy())
    want = D * T**2 / 12  # intensity: the bridge's variance D T³ / 12 per T
    seen = np.array(seen) / want
    assert np.median(seen, axis=0) == pytest.approx(np.ones(6), abs=0.15)
    assert np.all((seen.mean(axis=0) >= 1.0) & (seen.mean(axis=0) <= 1.4))
    calm = g.between.copy()
    rng = np.random.default_rng(5)
    t = 10.0 + (len(u) - 1) * T
    for _ in range(G.BETWEEN_FAST_SAMPLES):  # rough: samples independent, 30 units apart
        t += T
        g.imu(t, u[-1] + rng.normal(0.0, 30.0, 6))
    assert np.all(g.between > 20 * calm)
    g.imu(t + 3 * T, u[-1])  # across two lost samples: no interval of it teaches the input between
    before = g.between.copy()
    g.imu(t + 4 * T, u[-1])
    assert np.array_equal(g.between, before)


def test_the_input_between_samples_goes_into_the_models_q():
    """The main model's IMU noise is the parameters' plus what the input does between samples."""
    s = violent_flight(40.0, seed=2)
    est = VehicleEstimator(1, EstimatorSettings())
    for x in s:
        est.feed(x)
    dm = est.parts.main.dmae
    q = dm.Pm[:6]
    assert q == pytest.approx(np.asarray(dm.params.Q) + est.gaps.between, rel=1e-12)
    assert np.all(est.gaps.between > 0.0)


@pytest.mark.parametrize("seed", [3, 4, 7, 9])
def test_rough_air_from_calm_with_the_imu_at_half_rate_raises_no_vane_fault(seed):
    """Calm until 30 s, then motion up to 12 Hz (twice the amplitudes), the IMU streamed at 25 Hz: the
    input moves between its samples by more than the model's IMU noise says. Before the input between
    samples was charged, 6 of seeds 1–13 raised AoA or sideslip faults (these four within 0.6 s of the
    onset); with it, none of the 13."""
    _, alerts, _ = _run(violent_flight(60.0, seed=seed, f_max=12.0, scale=2.0, onset_s=30.0, imu_every=2,
                                       n_freqs=12))
    assert [a for a in alerts if a["state"] == "raised"] == []
