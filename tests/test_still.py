"""The still-reading test (a stuck reading with its noise on), the settling of a stuck reading's
return, and the model's uncertainty while a reading is not fused.

Layers: the ratio's closed forms on synthetic windows (statistics over fixed seeds, tolerances
stated); the test's rules on readings fed one by one; a simulated air-data computer whose pitot
sticks, through the real ingest."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from uavfdd.estimator.counters import Tally
from uavfdd.estimator.sensors import Learned
from uavfdd.estimator.settings import EstimatorSettings, StillSettings, StuckSettings
from uavfdd.estimator.still import StillTest, follow_slope, still_ratio
from uavfdd.estimator.stuck import StuckDetector, settled

N, L, SIGMA = 100, 10, 0.05  # a 10 s window at 10 Hz, increments over 1 s, an air-data computer's noise


def _walk(rng: np.random.Generator, step: float, n: int = N, a: float = 0.72) -> np.ndarray:
    """A random walk of ``step`` per reading seen through a first-order lag ``a`` (0.3 s at 10 Hz): smooth
    from one reading to the next, as a lagged sensor's truth is."""
    w = np.cumsum(rng.normal(0.0, step, n))
    out = np.empty(n)
    acc = w[0]
    for k in range(n):
        acc = a * acc + (1.0 - a) * w[k]
        out[k] = acc
    return out


def test_a_reading_that_follows_the_model_gives_a_ratio_near_one() -> None:
    """``y = ℓ + ν``: ``V_y − 2σ² = V_ℓ`` in expectation, so ``S`` scatters about 1 (over 400 seeds the
    median within 0.1 of 1 and 95 % above 0.5), and the noise estimate is σ within 15 % in the median."""
    rng = np.random.default_rng(1)
    S, q = [], []
    for _ in range(400):
        ell = _walk(rng, 0.1)  # the model moves ~0.3 per 1 s: 4 noise σ of a difference
        y = ell + rng.normal(0.0, SIGMA, N)
        s, vl, q2 = still_ratio(y, ell, L, 0.0)
        S.append(s)
        q.append(math.sqrt(q2))
    assert abs(np.median(S) - 1.0) < 0.1
    assert np.quantile(S, 0.05) > 0.5
    assert np.median(q) == pytest.approx(SIGMA, rel=0.15)


def test_a_held_value_with_its_noise_on_gives_a_ratio_near_zero() -> None:
    """``y = c + ν`` while the model moves: ``S ≈ 0`` (95 % of 400 seeds within ±0.1, the test's ``tol``),
    where the reading's range (~4σ) is far past what the stuck detector's range test tolerates."""
    rng = np.random.default_rng(2)
    S = []
    for _ in range(400):
        ell = _walk(rng, 0.1)
        y = 3.0 + rng.normal(0.0, SIGMA, N)
        S.append(still_ratio(y, ell, L, 0.0)[0])
    S = np.asarray(S)
    assert np.mean(np.abs(S) <= 0.1) >= 0.95


def test_the_follow_slope_is_one_for_a_live_reading_and_zero_for_a_held_one() -> None:
    """``Cov(Δy, Δℓ) / Var(Δℓ)`` over 2 s at half-second increments: live ``y = ℓ + ν`` scatters about 1, held
    ``y = c + ν`` about 0 (the noise only scatters it): over 400 seeds the medians within 0.05 of 1 and 0,
    and each on its side of the release's ``follow`` (0.5) in 97 %."""
    rng = np.random.default_rng(7)
    live, held = [], []
    for _ in range(400):
        ell = _walk(rng, 0.15, 20)
        live.append(follow_slope(ell + rng.normal(0.0, SIGMA, 20), ell, 5)[0])
        held.append(follow_slope(3.0 + rng.normal(0.0, SIGMA, 20), ell, 5)[0])
    live, held = np.asarray(live), np.asarray(held)
    assert abs(np.median(live) - 1.0) < 0.05 and abs(np.median(held)) < 0.05
    assert np.mean(live >= 0.5) >= 0.97 and np.mean(held < 0.5) >= 0.97


def test_a_steady_drift_of_the_model_is_no_movement() -> None:
    """The increments are taken about their mean: a model that drifts steadily (an accelerometer's bias)
    has ``V_ℓ ≈ 0`` and the window is not one where the model moved."""
    rng = np.random.default_rng(3)
    ell = 0.02 * np.arange(N)  # 0.2 per 1 s, steadily
    y = 3.0 + rng.normal(0.0, SIGMA, N)
    s, vl, q2 = still_ratio(y, ell, L, 0.0)
    assert vl < 1e-12 and not (vl >= 4.0 * 2.0 * q2)


def test_quantisation_floors_the_noise() -> None:
    """A reading that only repeats one quantised value has ``q² = res²/12``, not 0."""
    y = np.full(N, 2.5)
    _, _, q2 = still_ratio(y, _walk(np.random.default_rng(4), 0.1), L, 0.01)
    assert q2 == pytest.approx(0.01**2 / 12.0)


SENSOR = Learned(n=500, rate_hz=10.0, update_hz=10.0, noise=SIGMA, walk=0.05, resolution=0.001, lag_s=0.0,
                 lag_info=0.0, settled=1.0, own_noise=SIGMA)


def _feed(test: StillTest, ell: np.ndarray, y: np.ndarray, t0: float = 0.0, teach: bool = True) -> list[bool]:
    return [test.observe(0, t0 + 0.1 * k, float(y[k]), float(ell[k]), SENSOR.resolution, 10.0, True, teach)
            for k in range(len(y))]


def test_a_channel_is_judged_only_where_its_reading_follows_its_model() -> None:
    """Healthy first, then held: where the healthy reading followed the model the held one is found
    within one window (10 s) plus a judgement; where the model moved four times as much as the healthy
    reading (``S`` about 0.06, as the AoA of an airframe that moves with the gusts), the same held
    reading is never judged."""
    rng = np.random.default_rng(5)
    ell = _walk(rng, 0.1, 1200)
    for share, found in ((1.0, True), (0.25, False)):
        test = StillTest(StillSettings())
        y = np.empty(1200)
        y[:600] = share * ell[:600] + rng.normal(0.0, SIGMA, 600)
        y[600:] = y[599] + rng.normal(0.0, SIGMA, 600)
        states = _feed(test, ell, y)
        assert not any(states[:600])
        if found:
            first = states.index(True)
            assert 600 + 100 < first <= 600 + 160, first
            assert test.evidence[0]["ratio"] <= 0.1 and test.evidence[0]["model_rms"] > 0.2
        else:
            assert not any(states) and not test.tracks(0)


def test_a_held_reading_moving_again_is_let_go_within_a_span() -> None:
    """Once still, a return is seen from the reading's own level: the mean of its last span of readings
    more than ``step_z`` σ of the held noise's mean from the span before. A step of 0.6 (8.5 σ of a
    difference of two readings) is let go by its third reading, one of 0.2 (a held value near the
    true one) within the span; the next window is built from readings after the release, so held
    again, the reading is not found before that window and its confirmation are in."""
    rng = np.random.default_rng(6)
    for step, within in ((0.6, 3), (0.2, 10)):
        ell = _walk(rng, 0.1, 1400)
        y = ell + rng.normal(0.0, SIGMA, 1400)
        y[500:800] = y[499] + rng.normal(0.0, SIGMA, 300)
        test = StillTest(StillSettings())
        assert _feed(test, ell[:800], y[:800])[-1]
        after = [test.observe(0, 80.0 + 0.1 * k, float(y[799] + step + rng.normal(0.0, SIGMA)), float(ell[800 + k]),
                              0.001, 10.0, True, True) for k in range(600)]
        assert after.index(False) < within, (step, after.index(False))
        assert not any(after[after.index(False):after.index(False) + 140]) and any(after), step


def test_a_frozen_reading_is_not_fused_until_its_return_settles() -> None:
    """Through a lag the return comes over several readings: each change above ``settle_z`` σ of the
    reading's own noise between two readings keeps it unfused; a change within it, or ``settle_max_s``
    of moving, ends the settling."""
    s = StuckSettings()
    bar = s.settle_z * math.sqrt(2.0) * SIGMA
    assert not settled(2.3, SENSOR, s, 0.1)
    assert not settled(1.1 * bar, SENSOR, s, 0.5)
    assert settled(0.9 * bar, SENSOR, s, 0.1) and settled(-0.9 * bar, SENSOR, s, 0.1)
    assert settled(5.0, SENSOR, s, s.settle_max_s)


def _held_then_live(c: int) -> list[tuple[bool, bool, float]]:
    """Channel ``c`` frozen after 1 s while the model moves (the model-moved test finds it), then its
    return through a lag (three changes, then still): per observation after that, (not fused, stuck,
    charged)."""
    det = StuckDetector(StuckSettings(), Tally())
    held = [det.observe(c, 0.1 * k, 0.03 * k if k < 10 else 0.3, 0.12 * k, SENSOR) for k in range(40)]
    assert held[-1] and det.stuck[c]
    back = 0.3 + np.cumsum([0.5, 0.5, 0.4, 0.02] + [0.0] * 16)  # through a lag: 3 readings of return, then still
    return [(det.observe(c, 0.1 * k, float(back[k - 40]), 0.12 * k, SENSOR), det.stuck[c], det.held_back.unseen[c])
            for k in range(40, 60)]


def test_a_vane_that_moves_again_clears_at_once_and_is_fused_once_settled() -> None:
    """Released, a vane's reading is no longer stuck (its alert can clear) while it is not fused until its
    return has settled; the model is charged ``w²`` per reading for what it did not see through both. The airspeed
    is fused as soon as it is released (its return is the wind triangle's and the sag check's to judge)
    and charged while frozen only."""
    out = _held_then_live(1)
    first_live = next(i for i, (_, st, _) in enumerate(out) if not st)
    fused = next(i for i, (h, _, _) in enumerate(out) if not h)
    assert first_live == 0 and fused == 3  # changes of 0.5, 0.5, 0.4 (over 5√2 σ = 0.35) held back, 0.02 fused
    assert all(u == pytest.approx(SENSOR.walk**2) for _, _, u in out[:fused])
    out = _held_then_live(0)
    first_live = next(i for i, (_, st, _) in enumerate(out) if not st)
    assert not any(h or u for h, _, u in out[first_live:first_live + 3])


def test_the_stuck_detector_raises_lets_go_and_restarts_the_still_test() -> None:
    """Wired into the stuck detector: a reading held with its noise on is stuck (evidence from the still
    test, the roughness and range tests finding nothing), stays stuck although its range passes the
    range test's live bar, is let go when it moves again, and a restart forgets the windows."""
    rng = np.random.default_rng(8)
    det = StuckDetector(StuckSettings(), Tally(), StillTest(StillSettings()))
    ell = _walk(rng, 0.1, 1500)
    y = ell + rng.normal(0.0, SIGMA, 1500)
    y[600:1000] = y[599] + rng.normal(0.0, SIGMA, 400)
    sensor = replace(SENSOR, noise=0.005)  # the learned noise of a smoothed reading: a live range of 0.035
    got = [det.observe(0, 0.1 * k, float(y[k]), float(ell[k]), sensor) for k in range(1000)]
    first = got.index(True)
    assert 700 < first <= 770 and all(got[first:1000]) and "model_rms" in det.evidence[0]
    after = [det.observe(0, 0.1 * k, float(y[k] + 0.5), float(ell[k]), sensor) for k in range(1000, 1020)]
    assert not after[-1] and not det.stuck[0]
    det.restart()
    assert not any(det.still.still) and not any(len(h) for h in det.still._hist)


def test_still_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="release"):
        StillSettings(tol=0.3, release=0.3)
    with pytest.raises(ValueError, match="q_low"):
        StillSettings(q_low=1.0)
    with pytest.raises(ValueError, match="3 spans"):
        StillSettings(window_s=2.5, span_s=1.0, confirm_s=1.0)
    with pytest.raises(ValueError, match="confirm_s"):
        StillSettings(confirm_s=10.0)
    with pytest.raises(ValueError, match="keep_windows"):
        StillSettings(keep_windows=5)
    with pytest.raises(ValueError, match="gate"):
        StillSettings(gate=0.0)


@pytest.mark.slow
def test_an_air_data_computers_stuck_pitot_is_found_and_cleared() -> None:
    """A simulated air-data computer (0.3 s lag, 0.05 m/s noise after it, 0.01 steps) on the airframe that
    moves with the gusts, its pitot stuck from 60 to 120 s of the flight: the reading keeps its noise,
    so the roughness test cannot see it, and the model's change in any one second stays under five σ
    of its prediction. Seeds 1–4 in light and 1–2 in moderate turbulence (measured over seeds 1–8:
    raised 13–22 s after onset in moderate, 15–52 s in light turbulence, where the model moves less;
    cleared 1.3–2.0 s after the end): each raised as `stuck` by the still test within 55 s, cleared
    within 2.5 s of the end, no other alert. Without the part (``without = ["still_check"]``) none is
    found."""
    from uavfdd.evaluate import Scenario, run_estimator, simulate_samples
    from uavfdd.sim.faults import Fault

    for turbulence, seed in (("light", 1), ("light", 2), ("light", 3), ("light", 4), ("moderate", 1), ("moderate", 2)):
        sc = Scenario("x", "stuck", turbulence, 180.0, seed, faults=(Fault("airspeed", "stuck", 60.0, 120.0, 0.0),),
                      sensors="adc", airframe="linear")
        flight, samples, _ = simulate_samples(sc)
        off = flight.settings.boot_offset_s
        alerts = run_estimator(samples, "dmae-uav").alerts
        got = [(a["sensor"], a["state"], a.get("kind"), a["t_boot"] - off) for a in alerts]
        assert [g[:3] for g in got] == [("airspeed", "raised", "stuck"), ("airspeed", "cleared", "stuck")], (seed, got)
        assert 60.0 < got[0][3] <= 115.0 and "noise on" in alerts[0]["message"], (seed, got)
        assert 120.0 < got[1][3] <= 122.5, (seed, got)
        if seed == 1:
            off_settings = replace(EstimatorSettings(), without=("still_check",))
            assert not run_estimator(samples, "dmae-uav", settings=off_settings).alerts, (turbulence, seed)
