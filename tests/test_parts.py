"""Each part of a method on its own: hand-made readings, innovations and decisions, no simulated flight.

The closed forms are the parts' own rules (README, "The method"); a synthetic level flight (the
IMU reading −g, a constant airspeed) drives the two DMAE models where a rule needs a real decision.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from uavfdd.config import ConfigError, load
from uavfdd.estimator.airspeed import AirspeedHypothesis
from uavfdd.estimator.alerts import AlertSettings, AlertTracker
from uavfdd.estimator.core import Dmae
from uavfdd.estimator.counters import Tally
from uavfdd.estimator.drift import DriftCheck
from uavfdd.estimator.epochs import EpochClock, rate_hz
from uavfdd.estimator.findings import Finding, isolate, significant
from uavfdd.estimator.heal import HealMemory, kept_near, near_miss, undoes
from uavfdd.estimator.late_join import LateJoin
from uavfdd.estimator.main import MainModel
from uavfdd.estimator.methods import METHODS, PARTS, get_method
from uavfdd.estimator.onset import OnsetAnchor, anchor_length, persists
from uavfdd.estimator.sensors import UNKNOWN, Learned
from uavfdd.estimator.settings import (
    AirspeedHypothesisSettings,
    EstimatorSettings,
    HealSettings,
    LateJoinSettings,
    StuckSettings,
    WindCheckSettings,
)
from uavfdd.estimator.stuck import StuckDetector

D = math.radians
FLOORS = AlertSettings().floors()


# ---- findings and alerts -------------------------------------------------------------------------
def test_significance_is_z_sigma_and_the_floor_and_never_nan() -> None:
    assert significant(3.0, 1.0, 3.0, 1.0) and not significant(2.99, 1.0, 3.0, 1.0)
    assert significant(-1.0, 0.1, 3.0, 1.0) and not significant(0.99, 0.1, 3.0, 1.0)
    assert not significant(math.nan, 0.1, 3.0, 1.0) and not significant(5.0, math.nan, 3.0, 1.0)
    out = isolate(True, [5.0, D(0.3), math.nan], [0.5, D(0.05), 0.1], 3.0, FLOORS)
    assert list(out) == [0] and out[0] == Finding(0, "bias", 5.0, 0.5)
    assert isolate(False, [5.0, 1.0, 1.0], [0.1, 0.1, 0.1], 3.0, FLOORS) == {}


def test_alert_tracker_takes_kind_and_size_from_the_finding_and_reports_the_callers_probability() -> None:
    tr = AlertTracker(AlertSettings(confirm_s=0.2, clear_s=1.0))
    p = [0.7, 0.2, 0.2]
    ev = []
    for k in range(3):
        ev += tr.update(10.0 + 0.1 * k, {1: Finding(1, "stuck", D(2.0), math.nan)}, p)
    assert [(e["sensor"], e["state"], e["kind"]) for e in ev] == [("aoa", "raised", "stuck")]
    assert ev[0]["bias"] == pytest.approx(D(2.0)) and ev[0]["bias_sigma"] == 0.0 and ev[0]["p_fault"] == 0.2
    assert not tr.idle(1) and tr.idle(0)
    for k in range(11):
        ev += tr.update(10.3 + 0.1 * k, {}, p)
    assert [e["state"] for e in ev] == ["raised", "cleared"] and "stuck cleared" in ev[1]["message"]


# ---- stuck --------------------------------------------------------------------------------------
def _sensor(noise: float, walk: float, res: float = 1e-6, lag: float = 0.0) -> Learned:
    return Learned(500, 10.0, 10.0, noise, walk, res, lag, 0.9, 1.0)


def test_a_noisy_reading_that_goes_quiet_is_stuck_and_a_live_one_is_not() -> None:
    """White noise σ = 0.35 m/s (and a walk of 0.1): a reading whose second differences fall below
    tol = 0.1 of 6σ² in RMS over the 1 s window (≥ 5 readings, 90 % of it) is stuck; noise of σ is not."""
    tally = Tally()
    det = StuckDetector(StuckSettings(window_s=1.0, tol=0.1), tally)
    s = _sensor(0.35, 0.1)
    frozen = [det.observe(0, 0.1 * k, 20.0 + 0.01 * (k % 2), 0.0, s) for k in range(12)]  # 0.01 wiggle
    assert frozen[:9] == [False] * 9 and all(frozen[9:])  # t = 0.9 s: 90 % of the window, 10 readings
    assert det.names == [0] and tally == {"stuck_detected": 1}
    rng = np.random.default_rng(3)
    live = StuckDetector(StuckSettings(), Tally())
    assert not any(live.observe(0, 0.1 * k, 20.0 + 0.35 * rng.standard_normal(), 0.0, s) for k in range(600))
    f = det.findings({0: (1.1, 20.01)}, [19.0, 0.0, 0.0], [0.25, 1e-4, 1e-4])
    assert f[0].kind == "stuck" and f[0].bias == pytest.approx(1.01) and f[0].sigma == pytest.approx(0.5)
    assert f[0].evidence["observed_rms"] < 0.1 * f[0].evidence["expected_rms"]


def test_a_smooth_sensor_is_stuck_only_when_the_model_says_it_moved() -> None:
    """An air-data computer's output (σ 0, walk 0.02 per reading, 0.01 steps) sitting on one value is
    healthy in steady flight (the model predicts no change) and stuck once the model predicts more
    than 5 σ of its own prediction (√(10 · 0.02²) = 0.063) plus 3 steps; the evidence says so."""
    s = _sensor(0.0, 0.02, res=0.01)
    det = StuckDetector(StuckSettings(), Tally())
    assert not any(det.observe(0, 0.1 * k, 30.0, 0.001 * k, s) for k in range(40))  # model: 0.01 m/s/s
    det = StuckDetector(StuckSettings(), Tally())
    got = [det.observe(0, 0.1 * k, 30.0, 0.05 * k, s) for k in range(20)]  # model: 0.5 m/s per s
    assert not any(got[:9]) and all(got[10:])
    ev = det.evidence[0]
    assert ev["predicted_change"] == pytest.approx(0.5, abs=0.06) and ev["observed_change"] == 0.0
    det = StuckDetector(StuckSettings(), Tally())  # the same reading tracking the model: healthy
    assert not any(det.observe(0, 0.1 * k, 30.0 + round(0.05 * k, 2), 0.05 * k, s) for k in range(20))
    det = StuckDetector(StuckSettings(), Tally())  # another sensor alerting: the model is not trusted
    assert not any(det.observe(0, 0.1 * k, 30.0, 0.05 * k, s, model_ok=False) for k in range(20))


def test_a_frozen_reading_stays_stuck_until_it_moves_again() -> None:
    """Found frozen while the model moved, a reading stays stuck once the model stops moving (the
    model-moved test alone would let it go, and the reading would be fused again), and is released
    when it moves past the live range or follows a change the model calls; a reading found frozen by
    its noise vanishing is released when the noise is back."""
    s = _sensor(0.0, 0.02, res=0.01)
    for moves in ("jump", "follows"):
        tally = Tally()
        det = StuckDetector(StuckSettings(), tally)
        got = [det.observe(0, 0.1 * k, 30.0, 0.05 * k, s) for k in range(20)]  # found while the model moves
        got += [det.observe(0, 0.1 * k, 30.0, 1.0, s) for k in range(20, 60)]  # the model still: held
        assert all(got[10:]) and not any(det.released)
        if moves == "jump":  # a range past max(0.1 · 5 · σ_D, 3 · 0.01) = 0.03 m/s
            got = [det.observe(0, 0.1 * k, 30.5, 1.0, s) for k in range(60, 62)]
        else:  # the model moves 0.05 m/s per reading again and the reading follows it
            got = [det.observe(0, 0.1 * k, 30.0 + round(0.05 * (k - 60), 2), 1.0 + 0.05 * (k - 60), s)
                   for k in range(60, 75)]
        assert got[0] is (moves != "jump") and got[-1] is False and det.names == []
        assert tally == {"stuck_detected": 1, "stuck_released": 1}
    det = StuckDetector(StuckSettings(), Tally())
    noisy = _sensor(0.35, 0.1)
    assert all([det.observe(0, 0.1 * k, 20.0 + 0.01 * (k % 2), 0.0, noisy) for k in range(12)][9:])
    rng = np.random.default_rng(5)
    back = [det.observe(0, 0.1 * k, 20.0 + 0.35 * rng.standard_normal(), 0.0, noisy) for k in range(12, 30)]
    assert back[-1] is False and not any(back[10:])


def test_nothing_is_stuck_before_the_sensor_is_learned() -> None:
    det = StuckDetector(StuckSettings(), Tally())
    assert not any(det.observe(0, 0.1 * k, 20.0, 0.5 * k, UNKNOWN) for k in range(30))


# ---- onset persistence --------------------------------------------------------------------------
def test_an_onset_stands_while_the_reading_holds_it_and_a_gust_lets_go() -> None:
    """Residuals against the model at 10 Hz: flat at 0.3 (noise-free), then a +2 m/s step or a
    one-reading +1.6 m/s gust that decays through a 0.23 s lag (SITL's loiter): the fault
    estimate +2 stands after the step and not once the gust has let go (d f > f²/2); without an
    anchor, or once the model lets go, nothing is judged."""
    assert persists(1.01, 2.0) and not persists(0.99, 2.0) and not persists(-3.0, 2.0) and persists(-2.0, -2.0)
    a = math.exp(-0.1 / 0.23)
    for shape, want in (("step", True), ("gust", False)):
        anchor = OnsetAnchor(1.0)
        for k in range(20):
            anchor.note(0.1 * k, 0.3)
        assert anchor.stands(2.0)  # no onset running
        r = [2.3 if shape == "step" else 0.3 + 1.6 * a**j for j in range(5)]
        anchor.note(2.0, r[0])
        anchor.follow(True)  # the model won at this reading
        assert anchor.r0 == pytest.approx(0.3)
        for j, v in enumerate(r[1:], start=1):
            anchor.note(2.0 + 0.1 * j, v)
            anchor.follow(True)  # the anchor stays while the model keeps winning
        assert anchor.r0 == pytest.approx(0.3) and anchor.stands(2.0) is want
        anchor.follow(False)
        assert math.isnan(anchor.r0) and anchor.stands(2.0)


def test_the_time_a_reading_has_let_go_of_an_onset_counts_from_the_first_time() -> None:
    """``let_go_for`` is 0 at the first let-go and the vehicle time since then after it, whatever the
    reading does in between; it starts again once the model stops winning or restarts."""
    anchor = OnsetAnchor(1.0)
    for k in range(12):
        anchor.note(0.1 * k, 0.0)
    anchor.follow(True)
    assert anchor.let_go_for(1.2) == 0.0
    assert anchor.let_go_for(1.7) == pytest.approx(0.5)
    anchor.note(1.8, 2.0)  # the reading holds the bias again for a moment: the clock keeps running
    assert anchor.stands(2.0) and anchor.let_go_for(2.2) == pytest.approx(1.0)
    anchor.follow(False)
    assert math.isnan(anchor.t_let_go) and anchor.let_go_for(3.0) == 0.0
    anchor.restart()
    assert math.isnan(anchor.t_let_go)


@pytest.mark.parametrize("sigma, walk, want", [(0.2, 0.2, 1), (0.5, 0.2, 4), (1.0, 0.5, 3), (0.0, 1.0, 1)])
def test_an_onsets_anchor_length_is_root_two_sigma_over_walk_from_the_residuals_variogram(sigma, walk, want) -> None:
    """``anchor_length``: ``√2 σ / w`` from the variogram at lags 1 and 2 of residuals that are a walk
    of ``w`` per reading plus white noise of ``σ`` (4,000 readings, seed fixed; within one reading on
    seeds 0–9 where ``σ ≤ 2.5 w``: beyond that ``w²`` is the small difference of two large terms and
    the estimate may say anything from several readings to all, which is then about as good), 1 for
    a walk alone; all of them for a residual that rings from reading to reading; None under 4."""
    rng = np.random.default_rng(7)
    n = 4000
    r = np.cumsum(rng.normal(0.0, walk, n)) + rng.normal(0.0, sigma, n) if walk else rng.normal(0.0, sigma, n)
    assert abs(anchor_length(r.tolist()) - want) <= 1
    assert anchor_length([(-1.0) ** k for k in range(20)]) == 20
    assert anchor_length([0.0, 1.0, 2.0]) is None


def test_an_onset_anchored_on_its_last_readings_takes_their_median() -> None:
    """An anchor whose :meth:`~OnsetAnchor.anchor_readings` says ``n`` takes the median of the ``n``
    residuals before the latest; a reading that wandered over the window (a vane in gusts the IMU
    does not see) is judged from where it was."""

    class LastThree(OnsetAnchor):
        def anchor_readings(self, before):
            return 3

    anchor = LastThree(1.0)
    for k, r in enumerate([3.0] * 15 + [1.0, 1.2, 0.8, 1.1]):
        anchor.note(0.05 * k, r)
    anchor.note(1.0, 3.0)  # the onset: +2 from where the reading was
    anchor.follow(True)
    assert anchor.r0 == pytest.approx(1.1) and anchor.stands(2.0)
    whole = OnsetAnchor(1.0)
    for k, r in enumerate([3.0] * 15 + [1.0, 1.2, 0.8, 1.1]):
        whole.note(0.05 * k, r)
    whole.note(1.0, 3.0)
    whole.follow(True)
    assert whole.r0 == pytest.approx(3.0) and not whole.stands(2.0)


# ---- heal memory -----------------------------------------------------------------------------------
def test_near_misses_are_k_sigma_innovations_while_watching() -> None:
    assert near_miss(5.0, 2.25, 0.25, True, 4.5, None) == (5.0, 2.25, 0.25)  # 4.5 σ exactly
    assert near_miss(5.0, 2.2, 0.25, True, 4.5, None) is None
    assert near_miss(5.0, -3.0, 0.25, False, 4.5, "prev") == "prev"  # warm-up or a fault held: no
    assert kept_near("old", "new", won=False) == "new" and kept_near("old", "new", won=True) == "old"
    assert kept_near("old", None, won=False) == "old"
    near = (10.0, 2.0, 0.25)  # γ = +2 with σ 0.5; 3 sqrt(S + sf²) = 1.749 for sf = 0.3
    assert undoes(near, -2.0 - 1.74, 0.3, 20.0, 300.0) and not undoes(near, -2.0 - 1.76, 0.3, 20.0, 300.0)
    assert not undoes(near, 2.0, 0.3, 20.0, 300.0) and not undoes(near, -2.0, 0.3, 310.1, 300.0)


def test_heal_memory_keeps_the_near_miss_of_a_missed_epoch_until_it_is_spent() -> None:
    mem = HealMemory(HealSettings(k=4.5, memory_s=300.0), 3)
    model = SimpleNamespace(nf_innovation=lambda c: (3.0, 0.25), watching=True)  # 6 σ on every row
    mem.observe(1, 10.0, model)
    mem.commit(won=True)  # a caught onset is no near miss
    assert mem.near == [None, None, None]
    mem.observe(1, 11.0, model)
    mem.commit(won=False)
    assert mem.near[1] == (11.0, 3.0, 0.25) and mem.undoes(1, -3.0, 0.1, 50.0)
    mem.forget(1)
    assert not mem.undoes(1, -3.0, 0.1, 50.0)


# ---- late joiners -----------------------------------------------------------------------------------
def test_late_joiners_within_the_window_or_above_their_mdf() -> None:
    late = LateJoin(LateJoinSettings(window_s=1.0), (0, 1, 2), 3.0, FLOORS)
    fs, mdf = [0.1, D(0.1), D(0.1)], [2.0, D(2.6), D(2.6)]
    busy = {2}
    out = late.admit(0.0, True, [3.0, 0.0, 0.0], fs, mdf, idle=lambda c: c not in busy)
    assert out == [3.0, 0.0, 0.0] and late.joined == {0}
    out = late.admit(5.0, True, [3.0, D(1.0), D(1.0)], fs, mdf, idle=lambda c: c not in busy)
    assert math.isnan(out[1]) and out[2] == D(1.0)  # AoA idle and under its MDF; sideslip already alerting
    assert late.joined == {0, 2}
    assert late.admit(6.0, False, [3.0, D(1.0), 0.0], fs, mdf, idle=lambda c: True)[1] == D(1.0)
    assert math.isnan(late.t0)


# ---- drift check ------------------------------------------------------------------------------------
def _ready(check: DriftCheck, bias: float, sigma: float) -> None:
    w = check.triangle
    w.n = w.min_samples
    w.x[3] = bias
    w.P[3, 3] = sigma**2


def test_drift_finding_needs_the_level_in_sigma_and_the_floor() -> None:
    check = DriftCheck(WindCheckSettings(), 3.0, 1.0)
    _ready(check, -2.5, 0.5)  # 5 σ, above the floor; turbulence unknown → the highest level 6.5
    assert check.finding() is None and check.level == 6.5
    check.triangle._slow = 0.5**2  # light turbulence: level 3.5
    assert check.finding() == Finding(0, "drift", -2.5, 0.5) and check.level == 3.5
    _ready(check, -1.9, 0.1)
    assert check.finding() is None  # under the 2 m/s floor
    assert check.payload()["alert_k"] == 3.5 and check.payload()["airspeed_bias"] == -1.9


def test_eases_is_a_move_toward_home_that_passes_it_by_no_more_than_the_offset() -> None:
    """``eases(f, σ_f)``: the triangle holds ``o = b̂ − home`` of at least ``2 σ_b`` (default ``end_z``),
    ``f`` of the other sign, and ``|f + o| < |o| + 2 √(σ_f² + σ_b²)`` (default ``end_k``): a part of the
    return (which ``ends_offset`` refuses) passes, so does the whole of it; the same sign, an
    overshoot past the bound, no offset, or NaN do not."""
    check = DriftCheck(WindCheckSettings(), 3.0, 1.0)
    assert not check.eases(2.0, 0.1)  # not ready
    _ready(check, -4.8, 0.5)
    assert check.eases(2.0, 0.1) and not check.ends_offset(2.0, 0.1)  # 42 % of the way home
    assert check.eases(4.8, 0.1)
    lim = 2.0 * 4.8 + 2.0 * math.hypot(0.1, 0.5)
    assert check.eases(lim - 1e-6, 0.1) and not check.eases(lim + 1e-6, 0.1)
    assert not check.eases(-2.0, 0.1) and not check.eases(math.nan, 0.1)
    _ready(check, -0.9, 0.5)  # under 2 σ_b: no offset held
    assert not check.eases(0.9, 0.1)


def test_the_drift_check_lets_go_of_what_the_caller_held_or_healed() -> None:
    check = DriftCheck(WindCheckSettings(), 3.0, 1.0)
    P = check.triangle.P
    v0 = P[3, 3]
    check.follow(True, False, 4.0, 0.2)  # the main model holds +4 m/s
    assert P[3, 3] == v0
    check.follow(True, False, 4.1, 0.2)
    check.follow(False, False, 0.1, 0.2)  # and lets go: the last held bias squared
    assert P[3, 3] == pytest.approx(v0 + 4.1**2)
    check.follow(False, True, -3.0, 0.2)  # healed the end of a missed one
    assert P[3, 3] == pytest.approx(v0 + 4.1**2 + 9.0)
    check.release(1.0)
    assert P[3, 3] == pytest.approx(v0 + 4.1**2 + 10.0)


def test_the_wind_triangle_says_when_a_step_ends_an_offset_it_holds() -> None:
    """A new bias ``f ± σ_f`` ends the triangle's ``b̂ ± σ_b`` (home 0 on a short flight) when
    ``|b̂| ≥ 2 σ_b``, the signs differ and ``|f + b̂| ≤ max(2 √(σ_f² + σ_b²), |b̂|/2)`` (the default
    ``end_z``, ``end_k``; no instantaneous biases yet)."""
    check = DriftCheck(WindCheckSettings(), 3.0, 1.0)
    assert not check.ends_offset(3.0, 0.3)  # not ready
    _ready(check, -2.0, 0.5)  # 4 σ_b, its half (1.0) inside the σ bound
    lim = 2.0 * math.hypot(0.3, 0.5)
    assert check.ends_offset(2.0, 0.3) and check.ends_offset(2.0 + lim - 1e-9, 0.3)
    assert not check.ends_offset(2.0 + lim + 1e-6, 0.3) and not check.ends_offset(2.0 - lim - 1e-6, 0.3)
    _ready(check, -6.0, 0.5)  # a larger offset: within half of it
    assert check.ends_offset(6.0 + 3.0 - 1e-9, 0.3) and not check.ends_offset(6.0 + 3.0 + 1e-6, 0.3)
    _ready(check, -3.0, 0.5)
    assert not check.ends_offset(-3.0, 0.3)  # the same sign: a second offset, not the end of one
    assert not check.ends_offset(math.nan, 0.3)
    _ready(check, -0.99, 0.5)  # under 2 σ_b: no offset held
    assert not check.ends_offset(0.99, 0.3)


# ---- epochs -----------------------------------------------------------------------------------------
def test_epochs_open_close_and_their_rates() -> None:
    e = EpochClock(vane_epochs=True)
    assert not e.due(1.0) and e.airspeed_rate() == 10.0 and e.rate() == 10.0
    e.open(1.0, 1.2)
    assert e.t == 1.2 and not e.due(1.2) and e.due(1.21)
    assert e.close(1.3) == 1.2 and not e.pending
    for k in range(5):
        e.note_airspeed(0.1 * k)
        e.note_vane(0.05 * k)
        e.note_vane(0.05 * k)  # the same time stamp counts once
    assert e.airspeed_rate() == pytest.approx(10.0) and e.rate() == pytest.approx(20.0)
    assert EpochClock(vane_epochs=False).rate() == 10.0 and rate_hz([0.0, 0.0, 0.0]) is None


# ---- the two DMAE models on a synthetic level flight ------------------------------------------------
U_LEVEL = np.array([0.0, 0.0, -9.81, 0.0, 0.0, 0.0])


def _level(model_update, predict, steps: int, v: float, t0: float = 0.0, dt: float = 0.02):
    """``steps`` IMU steps of straight and level flight; ``model_update(t, k)`` at every 5th."""
    for k in range(steps):
        assert predict(dt)
        if k % 5 == 4:
            model_update(t0 + (k + 1) * dt, k)


def _main(absorb: bool, tally: Tally) -> MainModel:
    s = EstimatorSettings()
    m = MainModel(s.dmae_params((0, 1, 2), 10.0), 3.0, FLOORS, HealMemory(HealSettings()), calls_airspeed=False,
                  absorb_airspeed=absorb, tally=tally)
    m.dmae.reset(np.array([22.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 0.0)
    return m


@pytest.mark.parametrize("absorb", [True, False])
def test_main_model_absorbs_an_airspeed_bias_alone_when_the_airspeed_is_called_elsewhere(absorb: bool) -> None:
    """A +6 m/s airspeed step on noiseless level flight: the main model's fault hypothesis wins with
    an airspeed bias and none on the vanes. With the rule it returns to no-fault at once with the
    bias absorbed (its state moved onto the measurement); without, it holds the fault."""
    tally = Tally()
    m = _main(absorb, tally)
    verdicts = []

    def step(t: float, k: int) -> None:
        v = 22.0 + (6.0 if t > 8.0 else 0.0)
        assert m.update((0, 1, 2, 3, 4, 5), (v, 0.0, 0.0, 0.0, 0.0, 0.0))
        verdicts.append(m.decide(t, idle=lambda c: True))

    _level(step, lambda dt: m.dmae.predict(U_LEVEL, dt), 500, 22.0)
    won = [v for v in verdicts if v.verdict.won]
    assert won and won[0].verdict.f[0] == pytest.approx(6.0, abs=0.5)
    if absorb:
        assert not won[0].fault and tally["airspeed_absorbed"] >= 1 and won[0].x[0] == pytest.approx(28.0, abs=0.5)
    else:
        assert won[0].fault and "airspeed_absorbed" not in tally


def test_airspeed_hypothesis_finds_a_step_and_releases_it_when_it_ends() -> None:
    """Airspeed +5 m/s at 15–21 s (after its 100-decision warm-up) on noiseless level flight: a
    ``bias`` finding of +5 m/s held between its decisions while the step lasts; when the step ends it
    lets go, and says by how much."""
    s = EstimatorSettings()
    tally = Tally()
    hyp = AirspeedHypothesis(s.airspeed_params(10.0), AirspeedHypothesisSettings(), 3.0, None, tally)
    hyp.reset(np.array([22.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 0.0)
    said = []

    def main_nf() -> tuple[np.ndarray, np.ndarray, float]:
        return np.array([22.0, 0, 0, 0, 0, 0.0]), np.eye(6) * 0.01, 0.0

    def step(t: float, k: int) -> None:
        v = 22.0 + (5.0 if 15.0 < t <= 21.0 else 0.0)
        assert hyp.step(t, {0: (t, v), 3: (t, 0.0), 4: (t, 0.0), 5: (t, 0.0)})
        said.append((t, hyp.verdict(t, main_nf, idle=lambda c: True)))

    _level(step, lambda dt: hyp.follow(dt, U_LEVEL, U_LEVEL), 1500, 22.0)
    during = [a for t, a in said if 15.5 < t <= 21.0]
    assert during and all(a.finding is not None and a.finding.bias == pytest.approx(5.0, abs=0.5) for a in during)
    assert all(a.p_fault > 0.5 for a in during)
    after = [a for t, a in said if t > 21.0]
    releases = [a.release for a in after if a.release is not None]
    assert releases and releases[0] == pytest.approx(25.0, rel=0.2)
    assert after[-1].finding is None and tally["airspeed_onsets"] == 1


def test_airspeed_hypothesis_integrates_the_input_it_was_given_between_its_steps() -> None:
    """Over one epoch of five IMU steps whose ``a_x`` jumps from sample to sample (as a real SITL
    airframe's does), the airspeed hypothesis's one time update moves V as the main model's five do,
    within 1 mm/s: it takes the steps' mean input, not the line from the first to the last sample
    (both 0 here: that line missed all of ``Σ Δt ā_x`` = 0.26 m/s)."""
    s = EstimatorSettings()
    x0 = np.array([22.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    hyp = AirspeedHypothesis(s.airspeed_params(10.0), AirspeedHypothesisSettings(), 3.0, None, Tally())
    hyp.reset(x0, 0.0)
    main = Dmae(s.airspeed_params(10.0))
    main.reset(x0, 0.0)
    for dm in (hyp.dmae, main):  # converged: the unscented mean is the mean's own motion (not P₀'s)
        dm.Pn[:] = np.eye(6) * 1e-8
        dm.Pa[:] = np.eye(9) * 1e-8
    ax = [0.0, 6.0, -2.0, 5.0, 4.0, 0.0]  # m/s² at the six samples bounding five steps
    for a, b in zip(ax[:-1], ax[1:], strict=True):
        u0, u1 = U_LEVEL + [a, 0, 0, 0, 0, 0], U_LEVEL + [b, 0, 0, 0, 0, 0]
        assert hyp.follow(0.02, u0, u1) and main.predict(u1, 0.02, u0)
    assert hyp._predict()
    assert hyp.dmae.nf_x(0) == pytest.approx(main.nf_x(0), abs=1e-3)
    assert main.nf_x(0) - 22.0 == pytest.approx(0.02 * sum(0.5 * (a + b) for a, b in zip(ax[:-1], ax[1:], strict=True)), abs=2e-3)


def test_airspeed_hypothesis_heals_a_step_its_reference_calls_the_sensor_returning() -> None:
    """The same +5 m/s step with a reference that calls a positive bias a return (the wind triangle
    holding an offset of −5): no finding, the model back at no-fault on the reading, the step's size
    released, counted as a reference heal; a reference that says no leaves the finding."""
    s = EstimatorSettings()
    for says, healed in ((True, True), (False, False)):
        tally = Tally()
        hyp = AirspeedHypothesis(s.airspeed_params(10.0), AirspeedHypothesisSettings(), 3.0, None, tally)
        hyp.reference = lambda f, sf, says=says: says and f > 0.0
        hyp.reset(np.array([22.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 0.0)
        said = []

        def main_nf() -> tuple[np.ndarray, np.ndarray, float]:
            return np.array([22.0, 0, 0, 0, 0, 0.0]), np.eye(6) * 0.01, 0.0

        def step(t: float, k: int, hyp=hyp, said=said) -> None:
            v = 22.0 + (5.0 if t > 15.0 else 0.0)
            assert hyp.step(t, {0: (t, v), 3: (t, 0.0), 4: (t, 0.0), 5: (t, 0.0)})
            said.append((t, hyp.verdict(t, main_nf, idle=lambda c: True)))

        _level(step, lambda dt, hyp=hyp: hyp.follow(dt, U_LEVEL, U_LEVEL), 1500, 22.0)
        after = [a for t, a in said if t > 16.0]
        if healed:
            assert all(a.finding is None for a in after) and tally["reference_heals"] == 1
            assert [a.release for _, a in said if a.release is not None][0] == pytest.approx(25.0, rel=0.2)
            assert hyp.dmae.nf_x(0) == pytest.approx(27.0, abs=0.5)
        else:
            assert after and all(a.finding is not None for a in after) and "reference_heals" not in tally


def test_airspeed_hypothesis_forgets_its_held_finding_when_the_coordinator_rearms_it() -> None:
    """The +5 m/s step found and held between decisions; the coordinator calls it a return and rearms
    the model on the reading: the verdicts until the model's next decision hold no finding (before,
    the spent finding was handed on once more and became a candidacy of its own)."""
    s = EstimatorSettings()
    hyp = AirspeedHypothesis(s.airspeed_params(10.0), AirspeedHypothesisSettings(), 3.0, None, Tally())
    hyp.reset(np.array([22.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 0.0)
    seen: list[tuple[float, object]] = []

    def main_nf() -> tuple[np.ndarray, np.ndarray, float]:
        return np.array([22.0, 0, 0, 0, 0, 0.0]), np.eye(6) * 0.01, 0.0

    def step(t: float, k: int) -> None:
        v = 22.0 + (5.0 if t > 15.0 else 0.0)
        assert hyp.step(t, {0: (t, v), 3: (t, 0.0), 4: (t, 0.0), 5: (t, 0.0)})
        a = hyp.verdict(t, main_nf, idle=lambda c: True)
        if a.finding is not None and not seen:
            hyp.rearm(*hyp.dmae.on_measurement({0: (a.finding.bias, a.finding.sigma)}), None)
            seen.append((t, hyp.verdict(t, main_nf, idle=lambda c: True).finding))  # no airspeed sample since

    _level(step, lambda dt: hyp.follow(dt, U_LEVEL, U_LEVEL), 1500, 22.0)
    assert seen and seen[0][0] > 15.0 and seen[0][1] is None
    assert hyp.dmae.nf_x(0) == pytest.approx(27.0, abs=0.5)


# ---- methods and settings ---------------------------------------------------------------------------
def test_methods_are_named_sets_of_parts_with_one_default() -> None:
    assert list(METHODS) == ["dmae-ca", "dmae", "dmae-uav", "px4", "ardupilot"]
    assert set(get_method("dmae-uav").parts) == set(PARTS) and get_method("dmae-ca").parts == ()
    assert EstimatorSettings().method == "dmae-uav" and EstimatorSettings().parts == frozenset(PARTS)
    assert not EstimatorSettings(without=("heal",)).has("heal")
    with pytest.raises(ValueError, match="has no part"):
        EstimatorSettings(method="dmae-ca", without=("heal",))
    with pytest.raises(ValueError, match="unknown method"):
        EstimatorSettings(method="dmae-x")
    assert not get_method("dmae").adaptive and get_method("dmae-uav").fault_prior[0] == 9.0


def test_part_settings_load_from_nested_tables_and_the_environment_and_are_validated() -> None:
    s = load(EstimatorSettings, "estimator", {"estimator": {"stuck": {"window_s": 2.0}, "without": ["heal"]}},
             {"profile": "paper"}, {"UAVFDD_ESTIMATOR_WIND_CHECK_K_MIN": "4"})
    assert s.stuck.window_s == 2.0 and s.wind_check.k_min == 4.0 and s.profile == "paper" and not s.has("heal")
    with pytest.raises(ConfigError, match="UAVFDD_ESTIMATOR_BOGUS"):
        load(EstimatorSettings, "estimator", {}, None, {"UAVFDD_ESTIMATOR_BOGUS": "1"})
    with pytest.raises(ConfigError, match=r"estimator\.stuck.*tol"):
        load(EstimatorSettings, "estimator", {}, None, {"UAVFDD_ESTIMATOR_STUCK_TOL": "nan"})
    with pytest.raises(ConfigError, match=r"\[estimator\.heal\]: unknown"):
        load(EstimatorSettings, "estimator", {"estimator": {"heal": {"kk": 1}}})
    for bad in ({"airspeed_floor": "nan"}, {"window": 0}, {"warmup_s": -1}):
        with pytest.raises(ConfigError):
            load(EstimatorSettings, "estimator", {}, bad, {})
    # no nested table's variables can be mistaken for a plain setting's
    flat = {f.upper() for f in EstimatorSettings.__dataclass_fields__}
    nested = {"AIRSPEED_HYPOTHESIS", "STUCK", "WIND_CHECK", "HEAL", "LATE_JOIN"}
    assert not [f for f in flat - nested for n in nested if f.startswith(n + "_")]
