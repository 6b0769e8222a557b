"""Sensors learned from the vehicle's data: the statistics on synthetic data with known answers, the
online learner, absent channels, the vehicle file, the simulator's sensor models and calibrate."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter

from uavfdd.channels import DEG_TO_RAD
from uavfdd.config import ConfigError
from uavfdd.estimator.alerts import AlertTracker
from uavfdd.estimator.findings import Finding
from uavfdd.estimator.online import VehicleEstimator
from uavfdd.estimator.sensors import (
    LAG_WINDOW_S,
    TAUS,
    Learned,
    SensorLearner,
    fit_lag,
    fit_sensor,
    lag_costs,
    lagged,
    merge_copies,
    moving_sum,
    own_noise,
    resolution,
    robust_var,
    trimmed_ms,
    variogram_fit,
)
from uavfdd.estimator.settings import EstimatorSettings, StuckSettings
from uavfdd.estimator.stuck import ERRORS_MIN, PredictionErrors, judge
from uavfdd.estimator.vehicle_file import SensorSpec, VehicleSettings, to_toml
from uavfdd.samples import Airspeed, AngleOfAttack, Attitude, Heartbeat, Imu, Sideslip
from uavfdd.settings import read_vehicle
from uavfdd.sim.vehicle import SimSettings, build_flight

RNG = np.random.default_rng(11)


def _walk_plus_noise(n: int, sigma: float, g: float, seed: int = 1) -> np.ndarray:
    """Increments of a reading = random walk (variance g per step) + white noise σ."""
    r = np.random.default_rng(seed)
    x = np.cumsum(r.standard_normal(n + 1) * math.sqrt(g))
    y = x + r.standard_normal(n + 1) * sigma
    return np.diff(y)


def test_robust_variance_ignores_a_few_steps() -> None:
    x = RNG.standard_normal(20000) * 0.3
    assert robust_var(x) == pytest.approx(0.09, rel=0.05)
    x[::100] += 5.0  # 1 % steps of 17 σ
    assert robust_var(x) == pytest.approx(0.09, rel=0.08)
    assert np.mean(x * x) > 3 * 0.09  # the mean square would learn them as noise (0.34)


def test_variogram_separates_white_noise_from_the_walk() -> None:
    """V(L) = 2σ² + L g: σ = 0.3 and g = 0.2² recovered within 10 % (20,000 increments, seed fixed)."""
    s2, g = variogram_fit(_walk_plus_noise(20000, 0.3, 0.04))
    assert math.sqrt(s2) == pytest.approx(0.3, rel=0.1) and math.sqrt(g) == pytest.approx(0.2, rel=0.1)
    s2, g = variogram_fit(_walk_plus_noise(20000, 0.0, 0.04))
    assert math.sqrt(s2) < 0.05 and math.sqrt(g) == pytest.approx(0.2, rel=0.1)


def test_own_noise_bounds_the_white_noise_from_the_reading_alone() -> None:
    """Var(Δ²y) = 6σ² + 2g for white noise σ on a walk of g per step, so the estimate is √(σ² + g/3)
    (within 5 %: its sd is about 1 % at 20,000 increments, seed fixed), √(g/3) for a walk alone (a
    first difference's √(Var(Δy)/2) would give √(g/2), 22 % more); never below σ, and small for a
    smooth reading (a lagged walk: 0.0012 expected)."""
    sigma, g = 0.3, 0.2**2
    own = own_noise(_walk_plus_noise(20000, sigma, g))
    assert own == pytest.approx(math.sqrt(sigma**2 + g / 3.0), rel=0.05) and own >= sigma
    assert own_noise(_walk_plus_noise(20000, 0.0, g)) == pytest.approx(math.sqrt(g / 3.0), rel=0.05)
    smooth = lfilter([1 - 0.72], [1, -0.72], np.cumsum(RNG.standard_normal(20001) * 0.01))  # a lagged walk
    assert own_noise(np.diff(smooth)) < 0.0025
    assert math.isnan(own_noise(np.zeros(5)))


def _window(y: np.ndarray) -> list[tuple[float, float, float]]:
    """A stuck-test window of readings ``y`` at 10 Hz against a still model."""
    return [(0.1 * k, float(v), 0.0) for k, v in enumerate(y)]


def test_the_roughness_test_looks_for_the_noise_the_reading_itself_carries() -> None:
    """A smooth AoA in a calm second (0.02° up and down, 0.01° steps) whose noise against the model is
    0.38° (the model's own fast error on an airframe moving with the gusts) is not frozen when its
    second differences allow 0.08°: its roughness, 0.0144 deg² over the window, is below 1 % of
    what 0.38° gives (0.078) and above 1 % of what 0.08° gives (0.0035), the walk gate passing in
    both (3 · 0.08² ≥ 0.1²). A reading that stops moving is frozen whichever noise is the smaller."""
    d = DEG_TO_RAD
    calm = (2.0 + 0.02 * (np.arange(11) % 2)) * d
    smooth = Learned(500, 10.0, 10.0, 0.38 * d, 0.1 * d, 0.01 * d, 0.3, 0.9, 1.0)
    assert judge(_window(calm), smooth, StuckSettings(), True).quiet  # the learned noise alone: "frozen"
    assert not judge(_window(calm), replace(smooth, own_noise=0.08 * d), StuckSettings(), True).quiet
    noisy = Learned(500, 10.0, 10.0, 0.3 * d, 0.1 * d, 0.01 * d, 0.0, 0.0, 1.0, 0.31 * d)
    for sensor in (noisy, replace(noisy, own_noise=0.2 * d)):
        assert judge(_window(np.full(11, 2.0 * d)), sensor, StuckSettings(), True).quiet
    live = 2.0 * d + RNG.standard_normal(11) * 0.3 * d
    assert not judge(_window(live), noisy, StuckSettings(), True).quiet


def test_the_model_moved_test_takes_the_error_the_vehicle_shows() -> None:
    """``PredictionErrors``: once per window, ``|D − Δy|`` of a healthy window; its σ is the normal σ
    with the same 99th percentile: for normal errors of σ 0.3° over 600 windows within 15 %, NaN
    before ``ERRORS_MIN`` windows, and a second window within ``window_s`` is not taken. A smooth
    vane that holds still while the model predicts 0.3° (5σ_D is 0.16°, from a walk of 0.01° per
    reading over 10 steps) is stuck against the learned walk, and not against a measured σ of 0.1°
    (bar 0.5°); a reading that stops moving while the model predicts 1° is stuck either way."""
    d = DEG_TO_RAD
    errs = PredictionErrors(1.0)
    rng = np.random.default_rng(21)
    for k in range(600):
        e = rng.normal(0.0, 0.3 * d)
        errs.note(1, float(k), [(k - 1.0, 0.0, 0.0), (float(k), 0.0, e)])
        errs.note(1, k + 0.5, [(k - 0.5, 0.0, 0.0), (k + 0.5, 0.0, 10.0)])  # within the window: not taken
        if k == ERRORS_MIN - 2:
            assert math.isnan(errs.sigma[1])
    assert errs.sigma[1] == pytest.approx(0.3 * d, rel=0.15) and math.isnan(errs.sigma[0])
    smooth = Learned(500, 10.0, 10.0, 0.0, 0.01 * d, 0.0, 0.0, 0.0, 1.0, 0.0)
    still = [(0.1 * k, 2.0 * d, 0.03 * d * k) for k in range(11)]  # the model moves 0.3°, the vane 0
    assert judge(still, smooth, StuckSettings(), True).moved
    assert not judge(still, smooth, StuckSettings(), True, 0.1 * d).moved
    far = [(0.1 * k, 2.0 * d, 0.1 * d * k) for k in range(11)]
    assert judge(far, smooth, StuckSettings(), True, 0.1 * d).moved


def test_resolution_is_the_smallest_step() -> None:
    y = np.round(np.cumsum(RNG.standard_normal(5000) * 0.03) / 0.01) * 0.01
    assert resolution(np.diff(y)) == pytest.approx(0.01, rel=1e-6)
    assert math.isnan(resolution(np.zeros(10)))


def test_lag_recovered_from_manoeuvres() -> None:
    """A reading lagged by τ = 0.3 s behind a manoeuvring true value at 10 Hz, with turbulence the
    model does not see and white noise: fit_lag finds τ within 10 %."""
    h, tau = 0.1, 0.3
    t = np.arange(6000) * h
    x = 3.0 * np.sin(2 * np.pi * t / 30.0) + 1.5 * np.sign(np.sin(2 * np.pi * t / 47.0))  # model sees this
    a = math.exp(-h / tau)
    gust = np.cumsum(RNG.standard_normal(t.size) * 0.02)
    y = lfilter([1 - a], [1, -a], x + gust - x[0]) + x[0] + RNG.standard_normal(t.size) * 0.05
    fit, _ = fit_lag(np.diff(y), np.diff(x), h)
    assert fit == pytest.approx(tau, rel=0.1)
    assert fit_lag(np.diff(x + RNG.standard_normal(t.size) * 0.05), np.diff(x), h)[0] < 0.05  # no lag


def test_the_compiled_lag_gives_scipys_numbers() -> None:
    """lagged (a compiled loop, so the monitor need not import scipy.signal) against lfilter: the same
    numbers to the last bit, bad data included (seed fixed)."""
    r = np.random.default_rng(7)
    for n, h, tau in ((1, 0.1, 0.3), (40, 0.1, 0.3), (3000, 0.1, 1.7), (777, 0.05, 0.05)):
        dm = r.standard_normal(n) * 0.05
        a = math.exp(-h / tau)
        assert np.array_equal(lagged(dm, h, tau), lfilter([1 - a], [1, -a], dm))
    dm[280:290] = [np.inf, -np.inf, np.nan, 0.0, np.inf, 1.0, np.nan, np.inf, -np.inf, 0.0]
    a = math.exp(-0.05 / 0.05)
    with np.errstate(invalid="ignore"):
        assert np.array_equal(lagged(dm, 0.05, 0.05), lfilter([1 - a], [1, -a], dm), equal_nan=True)
    assert lagged(np.zeros(0), 0.1, 0.3).size == 0


def test_all_lags_at_once_give_the_numbers_of_one_lag_at_a_time() -> None:
    """The compiled pass over every τ (lag_costs) against lagged, moving_sum and trimmed_ms per τ:
    the same numbers to the last bit, on four sizes and rates (seed fixed)."""
    r = np.random.default_rng(5)
    for n, h in ((40, 0.1), (3000, 0.1), (777, 0.05), (1200, 0.02)):
        dm = r.standard_normal(n) * 0.05
        dy = np.round(lagged(dm, h, 0.3) + r.standard_normal(n) * 0.1, 2)
        L = max(1, min(int(round(LAG_WINDOW_S / h)), n // 4))
        want = [trimmed_ms(moving_sum(dy - lagged(dm, h, t), L)) for t in TAUS]
        assert np.array_equal(lag_costs(dy, dm, h, TAUS, L), want)
    dm[280:290] = [np.inf, -np.inf, np.nan, 0.0, np.inf, 1.0, np.nan, np.inf, -np.inf, 0.0]  # bad data alike
    dm[1000] = np.inf
    with np.errstate(invalid="ignore"):  # inf − inf in the sums: NaN, as it should be
        want = [trimmed_ms(moving_sum(dy - lagged(dm, h, t), L)) for t in TAUS]
    assert np.array_equal(lag_costs(dy, dm, h, TAUS, L), want, equal_nan=True)
    with pytest.raises(ValueError):
        lag_costs(dy[:300], dm[:290], h, TAUS, L)


def test_copies_are_folded_and_told_from_quantised_repeats() -> None:
    dy = np.array([0.0, 0.4, 0.0, -0.2, 0.0, 0.3])
    dm = np.array([0.1, 0.1, 0.1, 0.1, 0.1, 0.1])
    h = np.full(6, 0.05)
    my, mm, mh = merge_copies(dy, dm, h)
    assert my.tolist() == [0.4, -0.2, 0.3] and mm == pytest.approx([0.2, 0.2, 0.2]) and mh == pytest.approx([0.1] * 3)
    fine = _walk_plus_noise(4000, 0.2, 0.01)
    doubled = np.ravel(np.column_stack([np.zeros_like(fine), fine]))  # each reading sent twice
    assert fit_sensor(doubled, np.zeros_like(doubled), np.full(doubled.size, 0.05))[1] is True
    coarse = np.diff(np.round(np.cumsum(RNG.standard_normal(4000) * 0.01) / 0.01) * 0.01)  # 0.01 steps
    learned, copies = fit_sensor(coarse, np.zeros_like(coarse), np.full(coarse.size, 0.1))
    assert copies is False and learned.resolution == pytest.approx(0.01)


def test_learner_settles_online_and_reports_rates() -> None:
    """Readings at 20 Hz, each value sent twice (a 10 Hz sensor): the rate is 20 Hz, new values 10 Hz,
    the noise 0.3 within 10 %, settled after n_full new values."""
    ln = SensorLearner(every_s=5.0, min_n=100, n_full=1000)
    r = np.random.default_rng(4)
    v = 20.0
    for k in range(4000):
        if k % 2 == 0:
            v = 20.0 + r.standard_normal() * 0.3
        ln.observe(0.05 * k, v, 0.0)
    L = ln.learned
    assert L.rate_hz == pytest.approx(20.0, rel=0.01) and L.update_hz == pytest.approx(10.0, rel=0.01)
    assert L.noise == pytest.approx(0.3, rel=0.1) and L.settled == 1.0 and ln.copies


def _flight(ssa: float | None, n: int = 2000) -> list:
    """Straight and level at 22 m/s, 50 Hz IMU, airspeed 10 Hz, AoA (and SSA) 20 Hz."""
    r = np.random.default_rng(2)
    out = [Heartbeat(0.0, 1, 1, 3, True)]
    for k in range(n):
        t = 1.0 + 0.02 * k
        out += [Imu(t, 1, 0.0, 0.0, -9.80665, 0.0, 0.0, 0.0), Attitude(t, 1, 0.0, 0.0, 0.5)]
        if k % 5 == 0:
            out.append(Airspeed(t, 1, 22.0 + 0.3 * r.standard_normal()))
        if k % 5 in (0, 2):
            out.append(AngleOfAttack(t, 1, 0.0 + 0.004 * r.standard_normal()))
            if ssa is not None:
                out.append(Sideslip(t, 1, ssa))
    return out


def test_a_sideslip_that_never_moves_is_absent_not_stuck() -> None:
    """AOA_SSA's sideslip exactly 0 all flight: reported absent in status, left out of the fault
    vector, never alerted (a vehicle without the vane)."""
    est = VehicleEstimator(1, EstimatorSettings())
    outs = [o for s in _flight(0.0) for o in est.feed(s)] + est.flush()
    status = [p for k, p in outs if k == "status"][-1]
    assert status["absent_channels"] == ["sideslip"] and status["channels"] == ["airspeed", "aoa"]
    assert est.parts is not None and est.parts.main.channels == (0, 1)
    assert not [p for k, p in outs if k == "alert"]
    assert "sideslip" not in status["sensors"] and status["sensors"]["airspeed"]["n"] > 0


def test_refits_and_status_wait_for_a_call_between_epochs() -> None:
    """The sensors' refits (a few ms each) and the status never run in a call that decides an epoch
    or leaves one open, one refit per call; they all still happen (every 10 s per channel, the
    status every second, each within a second of falling due). Airspeed and AoA, no sideslip."""
    est = VehicleEstimator(1, EstimatorSettings())
    calls: list[tuple[float, bool, int, bool]] = []  # (t, decided or epoch open, refits, status)
    refits = [0]
    for ln in est.sensors.learners if est.sensors else []:
        real = ln.refit

        def counted(real=real) -> bool:
            done = real()
            refits[0] += int(done)
            return done

        ln.refit = counted
    for s in _flight(None, 3000):
        before = refits[0]
        out = est.feed(s)
        busy = est.epochs.pending or any(k == "estimate" for k, _ in out)
        calls.append((s.t, busy, refits[0] - before, any(k == "status" for k, _ in out)))
    assert all(n <= 1 for _, _, n, _ in calls)
    assert not [c for c in calls if c[1] and (c[2] or c[3])]
    t_end = calls[-1][0] - calls[0][0]
    assert refits[0] >= 2 * int((t_end - 10.0) / 10.0)  # both channels, every 10 s after their first 100 values
    status_t = [c[0] for c in calls if c[3]]
    assert len(status_t) >= int(t_end) - 1 and max(np.diff(status_t)) <= 2.0


def test_an_absent_channel_that_starts_moving_joins_the_fault_vector() -> None:
    est = VehicleEstimator(1, EstimatorSettings())
    samples = _flight(0.0, 600) + [Sideslip(13.0 + 0.05 * k, 1, 0.001 * (k % 3)) for k in range(5)]
    for s in sorted(samples, key=lambda s: s.t):
        est.feed(s)
    assert est.absent() == [] and 2 in est.fault_channels


def test_a_bias_alert_whose_reading_froze_is_raised_again_as_stuck() -> None:
    tr = AlertTracker()
    p = [0.9, 0.9, 0.9]
    ev = []
    for k in range(5):
        ev += tr.update(10.0 + 0.1 * k, {0: Finding(0, "bias", -3.0, 0.4)}, p)
    ev += tr.update(10.5, {0: Finding(0, "stuck", -2.0, 0.4, {"predicted_change": 6.0, "observed_change": -0.2,
                                                               "expected_rms": 0.4, "observed_rms": 0.02,
                                                               "window_s": 1.0})}, p)
    assert [(e["state"], e["kind"]) for e in ev] == [("raised", "bias"), ("raised", "stuck")]
    assert "predicted +6.00 m/s" in ev[1]["message"] and ev[1]["evidence"]["observed_change"] == -0.2


# ---- the vehicle file ---------------------------------------------------------------------------------
def _vehicle() -> VehicleSettings:
    return VehicleSettings(channels=("airspeed", "aoa"), absent=("sideslip",), source=("a.tlog",),
                           airspeed=SensorSpec("m/s", 0.05, 0.3, 0.01, 10.0, 10.0, 0.3, 0.9, 0.2, 5000),
                           aoa=SensorSpec("deg", 0.05, 0.2, 0.01, 10.0, 10.0, 0.3, 0.5, 0.2, 5000))


def test_vehicle_file_round_trip(tmp_path) -> None:
    path = tmp_path / "v.toml"
    path.write_text(to_toml(_vehicle()))
    assert read_vehicle(path) == _vehicle()
    start = _vehicle().start()
    assert start[2] is None and start[1].noise == pytest.approx(0.05 * DEG_TO_RAD)
    assert math.isnan(start[0].own_noise)  # not in the file: not known
    with_own = replace(_vehicle(), airspeed=replace(_vehicle().airspeed, own_noise=0.04))
    path.write_text(to_toml(with_own))
    assert read_vehicle(path) == with_own and with_own.start()[0].own_noise == pytest.approx(0.04)


@pytest.mark.parametrize("edit,field", [
    (('unit = "deg"\nnoise = 0.05', 'unit = "m/s"\nnoise = 0.05'), r"\[vehicle\.aoa\]\.unit"),
    (("noise = 0.05", "noise = -1.0", 1), r"\[vehicle\.airspeed\]: noise"),
    (("walk = 0.3", "wlak = 0.3"), r"\[vehicle\.airspeed\]: unknown setting.*wlak"),
    (('channels = ["airspeed", "aoa"]', 'channels = ["airspeed", "aoa", "yaw"]'), r"\[vehicle\]\.channels.*yaw"),
    (('channels = ["airspeed", "aoa"]', 'channels = ["airspeed", "aoa", "sideslip"]'), r"both list"),
    (("readings = 5000\n", "readings = 5000\n[", 1), r"v\.toml"),
])
def test_a_malformed_vehicle_file_names_the_field(tmp_path, edit, field) -> None:
    text = to_toml(_vehicle())
    old, new, *count = edit
    path = tmp_path / "v.toml"
    path.write_text(text.replace(old, new, *count))
    with pytest.raises(ConfigError, match=field):
        read_vehicle(path)


def test_a_vehicle_file_for_other_sensors_is_not_used_and_says_why() -> None:
    """The file says airspeed and AoA; the vehicle also has a sideslip vane: status names the field
    and the estimator learns from the profile instead."""
    est = VehicleEstimator(1, EstimatorSettings(), vehicle_file=_vehicle())
    samples = _flight(None, 800)
    samples += [Sideslip(s.t, 1, 0.002 * math.sin(s.t)) for s in samples if isinstance(s, AngleOfAttack)]
    for s in sorted(samples, key=lambda s: s.t):
        est.feed(s)
    st = est.status()
    assert "[vehicle].channels" in st["vehicle_file"] and est.counters.extra["vehicle_file_mismatch"] == 1
    assert est.sensors.start == [None, None, None]
    fits = VehicleEstimator(1, EstimatorSettings(), vehicle_file=_vehicle())
    for s in _flight(0.0, 800):
        fits.feed(s)
    assert fits.status()["vehicle_file"] == "used" and fits.sensors.sensor(0).noise == pytest.approx(0.05, rel=0.5)


# ---- the simulator's sensor models ----------------------------------------------------------------------
def test_adc_sensor_model_lags_quantises_and_may_have_no_vane() -> None:
    base = dict(turbulence=None, duration=40.0, seed=3, manoeuvres=True)
    mems = build_flight(SimSettings(**base))
    adc = build_flight(SimSettings(**base, sensors="adc"))
    novane = build_flight(SimSettings(**base, sensors="adc-novane"))
    assert adc.rates["AOA_SSA"] == 10.0 and adc.rates["AIRSPEED"] == 10.0 and mems.rates["AOA_SSA"] == 20.0
    deg = adc.aoa / DEG_TO_RAD
    assert np.allclose(deg, np.round(deg / 0.01) * 0.01, atol=1e-9)
    eas = adc.airspeed
    assert np.allclose(eas, np.round(eas / 0.01) * 0.01, atol=1e-9)
    assert np.all(novane.ssa == 0.0) and not np.all(adc.ssa == 0.0)
    # the lag, in closed form: a unit step through the noise-free model reads 1 - a^k after k samples,
    # a = exp(-dt/tau), so 1 - 1/e one time constant after the step
    from uavfdd.sim.sensors import SENSOR_MODELS, SensorModel

    tau, dt = SENSOR_MODELS["adc"].lag_s, 0.02
    t = np.arange(0.0, 3.0, dt)
    step = np.zeros((t.size, 3))
    step[1:, :] = 1.0
    y = SensorModel("lag only", lag_s=tau, noise=(0.0, 0.0, 0.0)).sense(t, step, np.random.default_rng(0),
                                                                       np.zeros(3))
    a = math.exp(-dt / tau)
    k = np.arange(t.size)
    expect = np.where(k >= 1, 1.0 - a ** np.maximum(k, 0), 0.0)
    assert np.allclose(y[:, 0], expect, atol=1e-12) and np.allclose(y[:, 2], expect, atol=1e-12)
    assert abs(y[round(tau / dt), 0] - (1.0 - math.exp(-1.0))) < 1e-12  # tau after the last zero reading
    mems_again = build_flight(SimSettings(**base))
    assert np.array_equal(mems.tas, mems_again.tas)  # the MEMS model is the simulator as it was


@pytest.mark.slow
def test_learned_noise_of_simulated_sensors_within_20_percent() -> None:
    """The online learner on simulated flights (light turbulence, 5 min): MEMS noise 0.35 m/s, 0.25°,
    0.25°; the air-data computer's airspeed noise 0.05 m/s, its vanes' 0.01° resolution and its
    10 Hz: each within 20 %. (The air-data computer's vane noise is not separable from the lagged
    turbulence the simulated IMU does not see; README, "Real sensors".)"""
    from uavfdd.evaluate import Scenario, simulate_samples

    for sensors, noise in (("mems", (0.35, 0.25, 0.25)), ("adc", (0.05,))):
        _, samples, _ = simulate_samples(Scenario("x", "fault-free", "light", 300.0, 9, sensors=sensors))
        est = VehicleEstimator(1, EstimatorSettings())
        for s in samples:
            est.feed(s)
        got = est.status()["sensors"]
        for name, want in zip(("airspeed", "aoa", "sideslip")[: len(noise)], noise, strict=True):
            assert got[name]["noise"] == pytest.approx(want, rel=0.2), (sensors, name, got[name])
        if sensors == "adc":
            assert got["aoa"]["resolution"] == pytest.approx(0.01, rel=0.2)
            assert got["airspeed"]["update_hz"] == pytest.approx(10.0, rel=0.02)


def _stuck_airspeed_alerts(seed: int) -> list[dict]:
    """A 110 s air-data-computer flight in light turbulence whose manoeuvres change the airspeed by
    8 m/s every 30 s, the airspeed stuck from 40 to 70 s (flight clock); its alerts."""
    import dataclasses

    from uavfdd.ingest import BytesSource, Ingester, IngestSettings
    from uavfdd.samples import RawMessage
    from uavfdd.sim.faults import Fault
    from uavfdd.sim.truth import PROFILES, ManoeuvreSettings
    from uavfdd.sim.vehicle import iter_messages

    prof = dataclasses.replace(PROFILES["uav"], manoeuvre=ManoeuvreSettings(speed_delta=8.0, period_s=30.0,
                                                                            transition_s=0.5))
    flight = build_flight(SimSettings(profile=prof, turbulence="light", duration=110.0, seed=seed, sensors="adc",
                                      faults=(Fault("airspeed", "stuck", 40.0, 70.0, 0.0),)))
    data = b"".join(m.get_msgbuf() for _, m in iter_messages(flight))
    est = VehicleEstimator(1, EstimatorSettings())
    outs = [o for s in Ingester(IngestSettings()).samples(BytesSource(data, chunk=65536))
            if not isinstance(s, RawMessage) for o in est.feed(s)] + est.flush()
    off = flight.settings.boot_offset_s
    return [{**p, "t": p["t_boot"] - off} for k, p in outs if k == "alert"]


@pytest.mark.slow
def test_a_stuck_airspeed_that_ends_is_cleared_and_its_end_raises_nothing() -> None:
    """A smooth sensor stuck while the model moves is found by the model-moved test, which can only
    judge while the model moves; held stuck until the reading moves again, it is not fused in
    between, so nothing learns the frozen value as the airspeed and the alert clears once the
    reading tracks the aircraft. Over 6 seeds: every stuck raised within 3 s of the first
    manoeuvre in the fault (52.5 s), every alert cleared by the first manoeuvre after it (82.5 s,
    + 3 s) and most within 3 s of the end; no alert raised after the fault's end, none on a vane.
    (Before: the stuck alert became the airspeed hypothesis's bias once the model stopped moving and
    held to the end of every flight.)"""
    quick = 0
    for seed in range(1, 7):
        alerts = _stuck_airspeed_alerts(seed)
        raised = [a for a in alerts if a["state"] == "raised"]
        cleared = [a for a in alerts if a["state"] == "cleared"]
        assert [a["sensor"] for a in alerts] == ["airspeed", "airspeed"], (seed, alerts)
        assert raised[0]["kind"] == "stuck" and 52.0 <= raised[0]["t"] <= 55.5, (seed, raised)
        assert cleared and 70.0 < cleared[0]["t"] <= 85.5, (seed, alerts)
        quick += cleared[0]["t"] <= 73.0
    assert quick >= 4


FLIGHTS = Path("/work/shared/flights")


@pytest.mark.slow
@pytest.mark.skipif(not (FLIGHTS / "sitl_stuck10.tlog").is_file(), reason="needs the shared flights folder")
def test_the_sitl_flights_with_default_settings() -> None:
    """ArduPlane SITL, default settings: no alert in the fault-free flight (takeoff, climb, loiter in
    turbulence); the stuck pitot raised within 3 s (ArduPilot's own check: 6.6 s), cleared within
    the scoring's grace of the fault's end, and nothing raised after it."""
    from uavfdd.estimator.methods import DEFAULT_METHOD
    from uavfdd.evaluate import run_estimator
    from uavfdd.ingest import Ingester, IngestSettings, open_source
    from uavfdd.samples import RawMessage
    from uavfdd.scoring import GRACE_S, faults_on_boot_clock, score

    for name in ("sitl_nofault", "sitl_stuck10"):
        settings = IngestSettings()
        with open_source(str(FLIGHTS / f"{name}.tlog"), settings) as src:
            samples = [s for s in Ingester(settings).samples(src) if not isinstance(s, RawMessage)]
        faults = faults_on_boot_clock(json.loads((FLIGHTS / f"{name}.truth.json").read_text()))
        r = run_estimator(samples, DEFAULT_METHOD)
        res = score(faults, r.alerts, r.t, r.fault)
        assert res["false_alarms"] == 0 and res["end_alerts"] == 0 and r.errors == 0, (name, r.alerts)
        for d in res["detected"]:
            assert d["detected"] and d["delay_s"] <= 3.0 and d["held_after_s"] <= GRACE_S, (name, d)


def test_the_warm_up_loads_the_sensor_refits_kernel() -> None:
    """A fresh process: after the monitor's warm-up the refit's compiled kernel is loaded, so the first
    refit, minutes into a flight, does not compile (numba loads a kernel only on its first call)."""
    import subprocess
    import sys

    code = ("from uavfdd.estimator.settings import EstimatorSettings\n"
            "from uavfdd.estimator import sensors\n"
            "from uavfdd.monitor.warm_up import warm_up_estimator, kernels_cached\n"
            "assert not sensors.lag_windows.signatures\n"
            "warm_up_estimator(EstimatorSettings())\n"
            "print(len(sensors.lag_windows.signatures), kernels_cached())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["1", "True"]
