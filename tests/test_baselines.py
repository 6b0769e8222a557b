"""The autopilot baselines (``px4``, ``ardupilot``) against the closed forms of their documented rules.

Hand-made flights: level flight at a constant true airspeed, a constant wind, the ground velocity
the wind triangle gives, and an airspeed reading that steps, freezes or stays true. Samples are
stamped half a tick off the baselines' 10 Hz schedule, so which tick sees which sample is never a
tie. Where a real flight is needed (ArduPilot's own SITL), the test skips cleanly without the
shared flights folder.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from uavfdd.config import ConfigError, load
from uavfdd.estimator.baselines.airdata import (
    airspeed_prediction,
    body_axes,
    innovation_variance,
    kalman_update,
    sideslip_prediction,
)
from uavfdd.estimator.baselines.ardupilot import (
    AirspeedHealth,
    check_every,
    checks_to_disable,
    checks_to_enable,
    health_step,
    innovation_ratio,
)
from uavfdd.estimator.baselines.base import BaselineEstimator
from uavfdd.estimator.baselines.px4 import innovation_integral, load_factor_ratio, next_valid
from uavfdd.estimator.baselines.settings import ArduPilotSettings, Px4Settings
from uavfdd.estimator.fleet import Fleet, build_estimator
from uavfdd.estimator.methods import METHODS, get_method
from uavfdd.estimator.settings import EstimatorSettings
from uavfdd.payloads import validate
from uavfdd.samples import Airspeed, Attitude, GroundVelocity, Heartbeat, Imu

FLIGHTS = Path("/work/shared/flights")


# ---- a hand-made flight ------------------------------------------------------------------------
def flight(duration: float, reading: Callable[[float], float] = lambda t: 0.0, *, tas: float = 20.0,
           wind: tuple[float, float] = (0.0, 0.0), yaw_rate: float = 0.0, gnss: Callable[[float], bool] = lambda t: True,
           frozen_from: float = math.inf) -> list:
    """Samples of level flight: the reading is ``tas + reading(t)`` plus a 1 mm/s dither (a real
    sensor is never exactly constant; PX4 calls that stuck), held exactly from ``frozen_from``;
    attitude and IMU at 50 Hz, airspeed at 10 Hz, ground velocity at 5 Hz where ``gnss(t)``."""
    out: list = [Heartbeat(0.0, 1, 1, 3, True)]
    held = math.nan
    for k in range(int(duration * 50)):
        t = 0.01 + k / 50.0
        yaw = math.remainder(yaw_rate * t, 2 * math.pi)
        out.append(Imu(t, 1, 0.0, 0.0, -9.81, 0.0, 0.0, yaw_rate))
        out.append(Attitude(t, 1, 0.0, 0.0, yaw))
        if k % 5 == 2:  # 10 Hz, at x.x5 s
            v = tas + reading(t) + 1e-3 * math.sin(7.0 * t)
            if t >= frozen_from:
                held = v if math.isnan(held) else held
                v = held
            out.append(Airspeed(t, 1, v, v, "none", "TEST"))
        if k % 10 == 2 and gnss(t):
            out.append(GroundVelocity(t, 1, tas * math.cos(yaw) + wind[0], tas * math.sin(yaw) + wind[1], 0.0))
    return out


def run(method: str, samples: list, **kw: object) -> tuple[list[dict], list[dict], BaselineEstimator]:
    est = build_estimator(1, EstimatorSettings(method=method, **kw))  # type: ignore[arg-type]
    assert isinstance(est, BaselineEstimator)
    alerts, estimates = [], []
    for s in samples:
        for kind, p in est.feed(s):
            validate(kind, p)
            (alerts if kind == "alert" else estimates if kind == "estimate" else []).append(p)
    return alerts, estimates, est


def raised(alerts: list[dict]) -> list[dict]:
    return [a for a in alerts if a["state"] == "raised"]


# ---- the wind triangle -------------------------------------------------------------------------
def test_airdata_gradients_match_finite_differences() -> None:
    v, w, eps = (18.0, -7.0, 1.5), (3.0, 4.0), 1e-6
    V, h = airspeed_prediction(v, w)
    assert V == pytest.approx(math.sqrt(15**2 + 11**2 + 1.5**2))
    for j in range(2):
        wp = list(w)
        wp[j] += eps
        assert (airspeed_prediction(v, tuple(wp))[0] - V) / eps == pytest.approx(h[j], rel=1e-5)
    x_b, y_b = body_axes(0.3, -0.1, 2.0)
    assert np.dot(x_b, y_b) == pytest.approx(0.0, abs=1e-12) and np.linalg.norm(y_b) == pytest.approx(1.0)
    beta, rx, hb = sideslip_prediction(v, w, x_b, y_b)
    for j in range(2):
        wp = list(w)
        wp[j] += eps
        assert (sideslip_prediction(v, tuple(wp), x_b, y_b)[0] - beta) / eps == pytest.approx(hb[j], rel=1e-5)


def test_the_scalar_kalman_update_is_the_matrix_one() -> None:
    P, h, r, innov = (2.0, 0.3, 1.0), (0.6, -0.8), 1.96, 1.7
    S = innovation_variance(P, h, r)
    Pm, H = np.array([[2.0, 0.3], [0.3, 1.0]]), np.array([[0.6, -0.8]])
    assert S == pytest.approx((H @ Pm @ H.T).item() + r)
    K = Pm @ H.T / S
    w, Pn = kalman_update((1.0, -2.0), P, h, innov, S)
    assert w == pytest.approx(tuple(np.array([1.0, -2.0]) + K[:, 0] * innov))
    Pe = Pm - K @ H @ Pm
    assert Pn == pytest.approx((Pe[0, 0], Pe[0, 1], Pe[1, 1]))


@pytest.mark.parametrize("method", ["px4", "ardupilot"])
def test_both_wind_filters_find_a_constant_wind_in_a_turn(method: str) -> None:
    # one circle every 60 s in a 5 m/s wind from the south-west: airspeed plus zero sideslip pin the wind down
    alerts, est, _ = run(method, flight(150.0, tas=22.0, wind=(3.0, 4.0), yaw_rate=2 * math.pi / 60.0))
    assert alerts == []
    w = est[-1]["baseline"]["wind_ne"]
    assert w == pytest.approx([3.0, 4.0], abs=0.3)
    assert abs(est[-1]["f"]["V"]) < 0.3 and not any(e["fault"] for e in est)


# ---- PX4 ---------------------------------------------------------------------------------------
def test_px4_innovation_integral_of_a_10_ms_step_fails_after_2_s_and_the_sensor_1_s_later() -> None:
    # dt = 0.125 s (exact in binary): the exceedance of 5 m/s adds 0.625 m a step; the integral
    # must pass 10 m, so the check fails on the first step after 2 s, the sensor T_STOP = 1 s later
    s, dt = Px4Settings(), 0.125
    integral, valid, t_passed, t_failed, t = 0.0, True, 0.0, -math.inf, 0.0
    t_fail = t_invalid = None
    while valid:
        t += dt
        integral = innovation_integral(integral, 10.0, dt, s.innov_threshold)
        failed = integral > s.innov_integ_threshold
        if failed:
            t_failed = t
            t_fail = t if t_fail is None else t_fail
        else:
            t_passed = t
        valid = next_valid(valid, t, t_passed, t_failed, failed, False, False, s.t_stop_s, s.t_start_s)
        t_invalid = t
    assert t_fail == 2.0 + dt and t_invalid == 2.0 + 1.0 + dt
    assert innovation_integral(7.0, 4.9, dt, 5.0) == 0.0 and innovation_integral(7.0, -6.0, dt, 5.0) == 7.125


def test_px4_invalid_follows_t_stop_at_once_on_stuck_or_innovation_and_load_together_and_never_recovers() -> None:
    assert next_valid(True, 10.0, 9.5, 10.0, True, False, False, 1.0, -1.0)
    assert not next_valid(True, 10.0, 8.9, 10.0, True, False, False, 1.0, -1.0)
    assert not next_valid(True, 10.0, 9.9, 10.0, False, False, True, 1.0, -1.0)
    assert not next_valid(True, 10.0, 9.9, 10.0, True, True, False, 1.0, -1.0)
    assert not next_valid(False, 100.0, 100.0, 10.0, False, False, False, 1.0, -1.0)  # ASPD_FS_T_START = -1
    assert next_valid(False, 100.0, 100.0, 10.0, False, False, False, 1.0, 5.0)
    # load factor: level flight at twice the stall speed loads 1 g of the 4 g lift allows; at the stall speed 1 of 1
    r = 0.5
    for _ in range(1000):
        r = load_factor_ratio(r, -9.81, 14.0, 7.0)
    assert r == pytest.approx(0.25)  # 1/4, held at the lower bound
    r = 0.5
    for _ in range(1000):
        r = load_factor_ratio(r, -9.81 * 1.5, 7.0, 7.0)
    assert r == pytest.approx(1.5)


def test_px4_method_raises_a_12_ms_step_when_its_integral_and_t_stop_say() -> None:
    s = Px4Settings()
    t_on = 60.05  # the first tick to see it is 60.1
    alerts, est, _ = run("px4", flight(80.0, lambda t: 12.0 if t >= t_on else 0.0))
    (a,) = raised(alerts)
    n = math.floor(s.innov_integ_threshold / ((12.0 - s.innov_threshold) * 0.1)) + 1  # ticks until I > 10 m
    t_passed = (601 + n - 2) / 10  # the last tick (they fall at k / 10 s) with every check passing
    t_expect = next(k / 10 for k in range(601, 1000) if k / 10 - t_passed > s.t_stop_s)  # more than T_STOP later
    assert n == 15 and a["t_boot"] == pytest.approx(t_expect, abs=1e-9)
    assert a["kind"] == "innovation" and a["bias"] == pytest.approx(12.0, abs=0.01) and a["method"] == "px4"
    assert [x["state"] for x in alerts] == ["raised"]  # ASPD_FS_T_START = -1: never valid again in flight


def test_px4_method_stuck_reading_is_invalid_after_2_s_at_once_and_no_check_runs_without_gnss() -> None:
    alerts, _, _ = run("px4", flight(70.0, lambda t: 0.2 * math.sin(t), frozen_from=50.0))
    (a,) = raised(alerts)
    # last change seen at the 50.1 tick (the frozen value's first sample at 50.05), stuck once more than 2 s later
    assert a["kind"] == "stuck" and a["t_boot"] == next(k / 10 for k in range(501, 600) if k / 10 - 50.1 > 2.0)
    alerts, _, _ = run("px4", flight(90.0, lambda t: 12.0 if t >= 60.05 else 0.0, gnss=lambda t: t < 55.0))
    assert raised(alerts) == []  # GNSS invalid: the innovation check does not run
    alerts, _, _ = run("px4", flight(80.0, lambda t: 12.0 if 60.05 <= t < 65.05 else 0.0),
                       px4=Px4Settings(t_start_s=2.0))
    assert [x["state"] for x in alerts] == ["raised", "cleared"]
    # every check passes again from the 65.1 tick (the failure was last seen at 65.0): valid more than 2 s later
    assert alerts[1]["t_boot"] == next(k / 10 for k in range(651, 800) if k / 10 - 65.0 > 2.0)


# ---- ArduPilot ---------------------------------------------------------------------------------
def test_ardupilot_health_probability_closed_forms() -> None:
    assert checks_to_disable(1.0) == 22 and 0.9**21 > 0.1 > 0.9**22
    p = 1.0
    for k in range(1, 23):
        p = health_step(p, True)
        assert (p < 0.1) == (k == 22)
    n = checks_to_enable(p)
    assert 1 - (1 - p) * 0.98 ** (n - 1) <= 0.95 < 1 - (1 - p) * 0.98**n
    assert health_step(0.5, False) == pytest.approx(0.98 * 0.5 + 0.02)
    assert innovation_ratio(-6.0, 1.0) == 6.0 and innovation_ratio(3.0, 0.0) == 0.0
    assert check_every(0.2, 10.0) == 3 and check_every(0.19, 10.0) == 2 and check_every(0.2, 50.0) == 11


def test_ardupilot_test_ratio_held_at_6_disables_on_the_22nd_check_and_the_disabled_gate_is_smaller() -> None:
    h = AirspeedHealth(ArduPilotSettings())
    for k in range(1, 23):
        assert h.check(6.0)
        assert h.enabled == (k < 22)
    assert h.check(4.0)  # 4 > 0.7 × 5 while disabled: still failing
    p = h.p
    n = checks_to_enable(p)
    for k in range(1, n + 1):
        assert not h.check(3.0)
        assert h.enabled == (k == n)
    h.enabled, h.disabled_by_check = False, True
    h.gnss_lost()
    assert h.enabled  # the GPS fall-back


@pytest.mark.parametrize("interval, period", [(0.2, 0.3), (0.19, 0.2)])
def test_ardupilot_method_disables_a_12_ms_step_after_22_checks(interval: float, period: float) -> None:
    # every check from the step on fails (12 m/s against σ ≈ 1.5 m/s): disabled on the 22nd,
    # 21 periods after the first failing check: 6.3 s at 300 ms (22 × 0.3 = 6.6 s from the last pass), 4.2 s at 200 ms
    t_on = 60.05
    alerts, est, _ = run("ardupilot", flight(100.0, lambda t: 12.0 if t >= t_on else 0.0),
                         ardupilot=ArduPilotSettings(check_interval_s=interval))
    first_fail = min(e["t_boot"] for e in est if e["fault"])
    assert t_on < first_fail <= t_on + period + 1e-6
    (a,) = raised(alerts)
    assert a["t_boot"] == pytest.approx(first_fail + 21 * period, abs=1e-6)
    assert a["kind"] == "health" and a["bias"] == pytest.approx(12.0, abs=0.1)
    assert a["p_fault"] == pytest.approx(1 - 0.9**22, abs=1e-6)
    assert all(e["p_af"] is None and e["f_weighted"]["V"] is None for e in est)


def test_ardupilot_method_re_enables_after_the_fault_ends() -> None:
    alerts, est, _ = run("ardupilot", flight(140.0, lambda t: 12.0 if 30.05 <= t < 50.05 else 0.0))
    assert [x["state"] for x in alerts] == ["raised", "cleared"]
    # the probability at the end of the fault, then checks_to_enable passing checks of 0.3 s
    p_end = min(e["baseline"]["health_probability"] for e in est)
    t_pass = min(e["t_boot"] for e in est if e["t_boot"] > 50.05 and not e["fault"])
    assert alerts[1]["t_boot"] == pytest.approx(t_pass + (checks_to_enable(p_end) - 1) * 0.3, abs=1e-6)


# ---- methods, gating, settings -----------------------------------------------------------------
def test_baselines_are_methods_built_by_the_fleet_and_gated_like_the_dmae() -> None:
    assert {"px4", "ardupilot"} <= set(METHODS) and not get_method("px4").is_dmae and get_method("dmae-uav").is_dmae
    fleet = Fleet(EstimatorSettings(method="ardupilot"))
    samples = flight(20.0)
    grounded = [Airspeed(s.t, 1, 5.0, 5.0) if isinstance(s, Airspeed) else s for s in samples]
    outs = [o for s in grounded for o in fleet.feed(s)[1]]
    est = next(iter(fleet))
    assert isinstance(est, BaselineEstimator) and est.counters.epochs == 0  # 5 m/s: below the floor, idle
    assert not any(k == "estimate" for k, _ in outs) and est.state == "grounded"
    disarmed = [Heartbeat(0.0, 2, 1, 3, False)] + [type(s)(*[getattr(s, f) for f in s.__slots__][:1], 2,
                                                            *[getattr(s, f) for f in s.__slots__][2:])
                                                   for s in samples[1:]]
    for s in disarmed:
        fleet.feed(s)
    assert fleet.get(2).counters.epochs == 0 and fleet.get(2).status()["armed"] is False


def test_baseline_settings_are_nested_tables_checked_on_load() -> None:
    data = {"estimator": {"method": "ardupilot", "ardupilot": {"wind_gate": 4.0}, "px4": {"t_stop_s": 2.0}}}
    s = load(EstimatorSettings, "estimator", data, environ={"UAVFDD_ESTIMATOR_PX4_INNOV_THRESHOLD": "6"})
    assert s.ardupilot.wind_gate == 4.0 and s.px4.t_stop_s == 2.0 and s.px4.innov_threshold == 6.0
    with pytest.raises(ConfigError, match="estimator.ardupilot"):
        load(EstimatorSettings, "estimator", {"estimator": {"ardupilot": {"wind_gate": -1.0}}}, environ={})
    with pytest.raises(ConfigError, match="unknown"):
        load(EstimatorSettings, "estimator", {"estimator": {"px4": {"gate": 1.0}}}, environ={})
    with pytest.raises(ValueError, match="disable_below"):
        ArduPilotSettings(disable_below=0.96)


# ---- ArduPilot's own SITL ----------------------------------------------------------------------
@pytest.mark.skipif(not (FLIGHTS / "sitl_stuck10.tlog").is_file(), reason="needs the shared flights folder")
def test_ardupilot_method_lands_within_2_s_of_ardupilots_own_6_6_s_on_its_sitl_flight() -> None:
    from uavfdd.evaluate import run_estimator
    from uavfdd.ingest import Ingester, IngestSettings, open_source
    from uavfdd.samples import RawMessage
    from uavfdd.scoring import faults_on_boot_clock, score

    truth = json.loads((FLIGHTS / "sitl_stuck10.truth.json").read_text())
    (fault,) = faults_on_boot_clock(truth)
    settings = IngestSettings()
    with open_source(str(FLIGHTS / "sitl_stuck10.tlog"), settings) as src:
        samples = [s for s in Ingester(settings).samples(src) if not isinstance(s, RawMessage)]
    r = run_estimator(samples, "ardupilot")
    (det,) = score([fault], r.alerts, r.t, r.fault)["detected"]
    assert det["detected"] and abs(det["delay_s"] - 6.6) <= 2.0
    assert r.errors == 0
