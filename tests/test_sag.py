"""The sag check (uavfdd/estimator/sag.py): the drop scale against its closed form, the check on
synthetic residuals with fixed seeds, and a simulated SITL-like blocked pitot end to end."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavfdd.estimator.sag import SagCheck, drop_scale
from uavfdd.estimator.settings import SagSettings

RATE_HZ = 10.0


def test_drop_scale_of_white_noise_is_sqrt2_sigma():
    """Drops of i.i.d. N(0, σ²) are N(0, 2σ²): the robust σ is √2 σ (20,000 pairs: within 3 %)."""
    rng = np.random.default_rng(1)
    t = np.arange(20000) / RATE_HZ
    r = rng.normal(0.0, 0.4, t.size)
    assert drop_scale(t, r, 10, 1.0) == pytest.approx(math.sqrt(2) * 0.4, rel=0.03)


def test_drop_scale_of_a_random_walk_grows_as_sqrt_lag():
    """A random walk of σ_w per reading drops by N(0, L σ_w²) over L readings."""
    rng = np.random.default_rng(2)
    t = np.arange(40000) / RATE_HZ
    r = np.cumsum(rng.normal(0.0, 0.05, t.size))
    for lag in (10, 40):
        assert drop_scale(t, r, lag, lag / RATE_HZ) == pytest.approx(0.05 * math.sqrt(lag), rel=0.04)


def test_drop_scale_skips_pairs_across_a_gap():
    """A level change across a gap in the readings is no drop: the pairs spanning it are left out."""
    t = np.concatenate([np.arange(300), np.arange(300) + 400]) / RATE_HZ
    r = np.concatenate([np.zeros(300), np.full(300, -10.0)]) + np.random.default_rng(3).normal(0, 0.1, 600)
    assert drop_scale(t, r, 10, 1.0) == pytest.approx(math.sqrt(2) * 0.1, rel=0.15)


def feed(check: SagCheck, r: np.ndarray, t0: float = 0.0, idle: bool = True, lag_s: float = 0.0):
    """Feed residuals at 10 Hz from ``t0``; the first finding and when it came (or None, None)."""
    for k, rk in enumerate(r):
        t = t0 + k / RATE_HZ
        check.note(t, float(rk), use=True)
        if check.due is not None:  # the coordinator refits between epochs
            check.refit()
        fd = check.finding(t, lag_s, idle)
        if fd is not None:
            return fd, t
    return None, None


def healthy(n: int, seed: int, sigma: float = 0.35, walk: float = 0.05) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, sigma, n) + np.cumsum(rng.normal(0.0, walk, n))


def test_no_sag_in_twenty_minutes_of_healthy_residual():
    check = SagCheck(SagSettings())
    fd, _ = feed(check, healthy(12000, seed=4))
    assert check.ready and fd is None


def test_sitl_like_blockage_is_found_as_blockage_within_bound():
    """A sag of 4 m/s with τ = 2 s after 2 min of healthy flight: named ``blockage`` within 4.5 s."""
    n0 = 1200
    base = healthy(n0 + 100, seed=5)
    tt = np.arange(100) / RATE_HZ
    sag = np.concatenate([np.zeros(n0), -4.0 * (1.0 - np.exp(-tt / 2.0))])
    fd, t = feed(SagCheck(SagSettings()), base + sag)
    assert fd is not None and fd.kind == "blockage" and fd.channel == 0
    assert 0.0 < t - n0 / RATE_HZ <= 4.5
    assert fd.bias < -SagSettings().floor


def test_a_step_is_named_a_bias():
    n0 = 1200
    r = healthy(n0 + 50, seed=6)
    r[n0:] -= 4.0
    fd, t = feed(SagCheck(SagSettings()), r)
    assert fd is not None and fd.kind == "bias" and t - n0 / RATE_HZ <= 0.5


def test_no_judging_before_the_scales_are_measured():
    r = np.zeros(300)
    r[200:] = -10.0  # 20 s in: less than min_history_s of readings
    fd, _ = feed(SagCheck(SagSettings()), r)
    assert fd is None


def test_a_drop_that_began_while_the_airspeed_was_busy_is_its_alerts_end():
    """The end of a fault read high is a drop: it is not judged while that alert runs, nor after."""
    check = SagCheck(SagSettings())
    n0 = 1200
    r = healthy(n0 + 60, seed=7)
    r[n0:] -= 4.0
    assert feed(check, r[: n0 - 5])[0] is None
    assert feed(check, r[n0 - 5: n0 + 10], t0=(n0 - 5) / RATE_HZ, idle=False)[0] is None
    assert feed(check, r[n0 + 10:], t0=(n0 + 10) / RATE_HZ, idle=True)[0] is None
    control = SagCheck(SagSettings())  # the same readings, never busy: found
    assert feed(control, r)[0] is not None


def test_the_return_undoes_the_sag_held():
    check = SagCheck(SagSettings())
    n0 = 1200
    r = healthy(n0 + 60, seed=8)
    r[n0:] -= 4.0
    fd, t = feed(check, r)
    assert fd is not None and check.holding
    assert check.ends_offset(t, +4.0, 0.5)
    assert not check.ends_offset(t, -4.0, 0.5)
    assert not check.ends_offset(t, +0.5, 0.1)


def test_a_sag_is_held_while_the_reading_stays_down_and_at_most_hold_s():
    s = SagSettings(hold_s=5.0)
    check = SagCheck(s)
    n0 = 1200
    r = healthy(n0 + 200, seed=9)
    r[n0:] -= 4.0
    fd, t = feed(check, r[: n0 + 20])
    assert fd is not None
    held = []
    for k in range(n0 + 20, n0 + 200):
        tk = k / RATE_HZ
        check.note(tk, float(r[k]), use=False)
        held.append((tk, check.finding(tk) is not None))
    last = max(tk for tk, h in held if h)
    assert 4.5 <= last - t <= 5.1  # held from its detection for hold_s (the readings every 0.1 s)


def test_scenario_sitl_like_blockage_in_light_turbulence():
    """The evaluation's SITL-like blocked pitot (light turbulence, vanes): raised as ``blockage``
    within 4.5 s of onset, no alert on a healthy sensor, none held past the end."""
    from uavfdd.evaluate import default_scenarios, run_scenario

    sc = next(s for s in default_scenarios() if s.id == "light/airspeed_blocked_sitl")
    row = run_scenario(sc, ["dmae-uav"])[0]
    pf = row["per_fault"][0]
    assert pf["class_delay_s"] is not None and pf["class_delay_s"] <= 4.5
    assert row["false_alarms"] == 0 and row["alerts_held"] == 0


def test_settings_are_validated():
    with pytest.raises(ValueError):
        SagSettings(windows_s=())
    with pytest.raises(ValueError):
        SagSettings(k=0)
    with pytest.raises(ValueError):
        SagSettings(min_history_s=400.0, history_s=300.0)


def _full_blockage_run(cut_s: float | None = None):
    """The evaluation's full blockage (light turbulence, vanes) through the estimator; with ``cut_s``
    the samples end there with a heartbeat that says disarmed."""
    from uavfdd.evaluate import default_scenarios, run_estimator, simulate_samples
    from uavfdd.samples import Heartbeat

    sc = next(s for s in default_scenarios() if s.id == "light/airspeed_blocked")
    flight, samples, _ = simulate_samples(sc)
    if cut_s is not None:
        samples = [s for s in samples if getattr(s, "t", 0.0) < cut_s]
        samples.append(Heartbeat(cut_s, samples[0].sysid, 1, 3, False))
    f = sc.faults[0]
    boot = flight.settings.boot_offset_s  # the fault on the vehicle clock
    return (f.t_on + boot, f.t_off + boot), run_estimator(samples, "dmae-uav")


def test_an_airspeed_alert_stands_while_its_reading_is_below_the_floor():
    """A ram port bleeding toward zero takes the reading under ``airspeed_floor``: the estimator idles,
    but the airspeed alert raised before stays until the reading is back (within the 2 s grace)."""
    (t_on, t_off), run = _full_blockage_run()
    ev = [(a["t_boot"], a["state"]) for a in run.alerts if a["sensor"] == "airspeed"]
    assert ev[0][1] == "raised" and 0.0 < ev[0][0] - t_on <= 4.5
    assert ev[1][1] == "cleared" and 0.0 <= ev[1][0] - t_off <= 2.0
    assert run.counters.get("airspeed_alert_kept", 0) >= 1


def test_a_kept_airspeed_alert_ends_when_the_vehicle_disarms():
    _, run = _full_blockage_run(cut_s=120.0)
    cleared = [a for a in run.alerts if a["sensor"] == "airspeed" and a["state"] == "cleared"]
    assert len(cleared) == 1 and cleared[0]["t_boot"] == 120.0 and "disarmed" in cleared[0]["message"]
