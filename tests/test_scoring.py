"""Scoring definitions: detection window, delay, false alarms, false-alarm fraction, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavfdd.scoring import faults_on_boot_clock, normalise_faults, score, summary_counts, true_fault_vector


def alert(t, sensor="airspeed", state="raised", bias=5.0, sigma=0.3):
    return {"vehicle": "sys1", "t_boot": t, "sensor": sensor, "state": state, "bias": bias, "bias_sigma": sigma}


FAULTS = [
    {"sensor": "airspeed", "kind": "bias", "t_on": 10.0, "t_off": 20.0, "magnitude": 5.0},
    {"sensor": "aoa", "kind": "bias", "t_on": 30.0, "t_off": 40.0, "magnitude": math.radians(2.0)},
]


def test_detection_window_and_delay():
    alerts = [alert(10.25), alert(21.0, state="cleared", bias=4.8, sigma=0.25)]
    r = score(FAULTS, alerts, [], [])
    a, b = r["detected"]
    assert a["detected"] and a["delay_s"] == pytest.approx(0.25, abs=1e-12)
    # the estimate is the mean reported on clearing
    assert a["bias_est"] == 4.8 and a["bias_sigma"] == 0.25 and a["bias_error"] == pytest.approx(-0.2)
    assert not b["detected"] and b["delay_s"] is None and "bias_error" not in b
    assert r["false_alarms"] == 0
    assert summary_counts(r) == {"detected": 1, "missed": 1, "false_alarms": 0, "alerts_held": 0}


def test_a_false_alarm_is_any_alert_for_a_sensor_without_a_fault_at_that_moment():
    assert score(FAULTS, [alert(20.0)], [], [])["detected"][0]["detected"]
    assert score(FAULTS, [alert(10.0)], [], [])["detected"][0]["delay_s"] == 0.0
    # an alert on the wrong sensor does not detect, and is a false alarm whatever the airspeed is doing
    r = score(FAULTS, [alert(12.0, sensor="sideslip")], [], [])
    assert not r["detected"][0]["detected"] and r["false_alarms"] == 1
    assert r["false_alarms_wrong_sensor"] == 1 and r["false_alarm_list"][0]["why"] == "wrong_sensor"
    # raised after t_off: the sensor is healthy again, so it is no detection and a false alarm
    r = score(FAULTS, [alert(21.5)], [], [])
    assert not r["detected"][0]["detected"] and r["false_alarms"] == 1 and r["false_alarms_at_end"] == 1


def test_false_alarms_are_split_by_where_they_fall():
    alerts = [alert(5.0), alert(22.01), alert(25.0, state="cleared"), alert(41.9, sensor="aoa"), alert(50.0, "sideslip")]
    r = score(FAULTS, alerts, [], [])
    # every raised alert is a false alarm here (cleared alerts never count): 41.9 is 1.9 s after the
    # AoA fault ended (at its end), the others outside every fault window and its grace
    assert r["false_alarms"] == 4
    assert (r["false_alarms_at_end"], r["false_alarms_wrong_sensor"], r["false_alarms_fault_free"]) == (1, 0, 3)


def test_alerts_held_past_a_fault_and_raised_at_its_end():
    t = np.arange(0.0, 60.0, 0.1)
    flag = np.zeros(t.size, dtype=bool)
    # airspeed: raised in its window, cleared 1 s after its end (not held); aoa: raised, never
    # cleared, data go on for 20 s after its end (held 19.9 s); a sideslip alert 0.5 s after the
    # airspeed fault's end (a false alarm at an end), cleared at 21.5 s
    alerts = [alert(10.2), alert(21.0, state="cleared"), alert(30.2, sensor="aoa"), alert(20.5, sensor="sideslip"),
              alert(21.5, sensor="sideslip", state="cleared")]
    r = score(FAULTS, alerts, t, flag)
    air, aoa = r["detected"]
    assert air["held_after_s"] == pytest.approx(1.0) and not air["held"]
    assert aoa["held_after_s"] == pytest.approx(59.9 - 40.0) and aoa["held"]
    assert r["end_alerts"] == 1 and r["false_alarms"] == 1 and r["alerts_held"] == 1
    # time an alert was up for a healthy sensor: the AoA's past its grace, the sideslip's whole second
    assert r["false_alert_s"] == pytest.approx((59.9 - 40.0 - 2.0) + 1.0)
    # a fault that runs to the end of the data is never held
    assert not score(FAULTS, [alert(30.2, sensor="aoa")], t[t <= 41.0], flag[t <= 41.0])["detected"][1]["held"]


def test_the_issue_review_cases_score_their_false_alarms():
    """A missed +5 m/s step whose end is raised as −4.6 m/s and held to the end of the log; and a
    caught one whose end brings a small AoA alert with no AoA fault: both are false alarms."""
    step = [{"sensor": "airspeed", "kind": "bias", "t_on": 40.0, "t_off": 55.0, "magnitude": 5.0}]
    t = np.arange(30.0, 150.0, 0.1)
    flag = np.zeros(t.size, dtype=bool)
    r = score(step, [alert(55.2, bias=-4.59)], t, flag)
    assert not r["detected"][0]["detected"] and r["false_alarms"] == 1 and r["false_alarms_at_end"] == 1
    assert r["false_alert_s"] == pytest.approx(t[-1] - 55.2)
    step = [dict(step[0], t_on=70.0, t_off=85.0)]
    alerts = [alert(70.2, bias=5.6), alert(86.0, state="cleared"), alert(85.2, sensor="aoa", bias=-0.0147),
              alert(109.1, sensor="aoa", state="cleared")]
    r = score(step, alerts, t, flag)
    assert r["detected"][0]["detected"] and r["false_alarms"] == 1
    assert r["false_alarm_list"] == [{"t_boot": 85.2, "sensor": "aoa", "bias": -0.0147, "kind": None, "why": "at_end"}]


def test_false_alarm_fraction_counts_only_fault_free_epochs():
    t = np.arange(0.0, 60.0, 0.1)
    flag = np.zeros(t.size, dtype=bool)
    flag[(t >= 10) & (t < 20)] = True  # during the fault: not counted
    flag[(t >= 50) & (t < 51)] = True  # 10 fault-free epochs flagged
    free = ~(((t >= 10) & (t <= 22)) | ((t >= 30) & (t <= 42)))
    r = score(FAULTS, [], t, flag)
    assert r["fault_free_epochs"] == int(free.sum())
    assert r["false_alarm_fraction"] == pytest.approx(10 / free.sum(), rel=1e-12)
    assert score(FAULTS, [], [], [])["false_alarm_fraction"] is None
    with pytest.raises(ValueError, match="differ in length"):
        score(FAULTS, [], t, flag[:-1])


def test_rmse_f_weighted_closed_form():
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 60.0, 0.01)
    truth, known = true_fault_vector(t, normalise_faults(FAULTS))
    assert known.all()
    noise = rng.normal(0.0, [0.3, 0.001, 0.002], size=(t.size, 3))
    r = score(FAULTS, [], t, np.zeros(t.size, bool), estimates_f_weighted=truth + noise)
    # RMSE of N(0, σ²) noise with 6000 samples: within 5 % of σ (≈ 4 standard errors of the estimate)
    for key, sigma in zip(("V", "alpha", "beta"), (0.3, 0.001, 0.002), strict=True):
        assert r["rmse_f_weighted"][key] == pytest.approx(sigma, rel=0.05)
    # a constant offset e gives exactly |e|
    r = score(FAULTS, [], t, np.zeros(t.size, bool), estimates_f_weighted=truth + [0.5, 0.0, 0.0])
    assert r["rmse_f_weighted"]["V"] == pytest.approx(0.5, rel=1e-12)
    assert r["rmse_f_weighted"]["alpha"] == 0.0


def test_non_bias_faults_are_scored_for_detection_only():
    faults = [{"sensor": "airspeed", "kind": "ramp", "t_on": 10.0, "t_off": 20.0, "magnitude": 0.5}]
    t = np.arange(0.0, 30.0, 0.5)
    r = score(faults, [alert(15.0)], t, np.zeros(t.size, bool), estimates_f_weighted=np.zeros((t.size, 3)))
    assert r["detected"][0]["detected"] and "bias_error" not in r["detected"][0]
    assert r["injected"][0]["bias"] is None
    # epochs under the ramp are excluded from the airspeed RMSE; zeros elsewhere are exact
    assert r["rmse_f_weighted"]["V"] == 0.0


def test_truth_file_times_move_to_boot_clock_and_bad_input_is_named():
    truth = {"boot_offset_s": 30.0, "faults": [dict(FAULTS[0])]}
    f = faults_on_boot_clock(truth)
    assert f[0]["t_on"] == 40.0 and f[0]["t_off"] == 50.0 and f[0]["bias"] == 5.0
    # the 'injected' entries of a score result carry 'bias' and no kind
    assert normalise_faults([{"sensor": "aoa", "t_on": 1, "t_off": 2, "bias": 0.03}])[0]["bias"] == 0.03
    with pytest.raises(ValueError, match="sensor"):
        normalise_faults([{"sensor": "pitot", "t_on": 1, "t_off": 2}])
    with pytest.raises(ValueError, match="t_on"):
        normalise_faults([{"sensor": "aoa", "t_on": "soon", "t_off": 2}])
    with pytest.raises(ValueError, match="t_on <= t_off"):
        normalise_faults([{"sensor": "aoa", "t_on": 3, "t_off": 2}])
