"""The altimeter check (uavfdd/estimator/altimeter.py): closed forms of a blocked port's error, the
GLR's onset and class on synthetic triangle biases, and no finding on healthy ones."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavfdd import atmosphere
from uavfdd.estimator.altimeter import AltimeterCheck, predicted_error
from uavfdd.estimator.settings import AltimeterSettings
from uavfdd.sim import failures

G = 9.81
RATE = 5.0  # Hz, GNSS


def _pressure_reading(kind: str, h: np.ndarray, V: np.ndarray) -> np.ndarray:
    """The TAS a sensor with a port blocked at the first sample reads, from the simulator's pressures."""
    st = atmosphere.isa(atmosphere.geopotential_altitude(100.0 + h))
    rho, p_s = np.asarray(st.density), np.asarray(st.pressure)
    q = 0.5 * rho * V**2
    t = np.arange(h.size) / RATE
    dp = failures.trapped(t, p_s, q, 0.0, 1e9) if kind == "trapped" else failures.static_blocked(t, p_s, q, 0.0, 1e9)
    return failures.tas_from_sensed(dp, rho)


@pytest.mark.parametrize("kind,cls", [("static", "static"), ("trapped", "total")])
def test_the_error_a_blocked_port_predicts_is_the_simulators_pressures(kind, cls):
    # a 20 m climb at a varying airspeed: (A1)/(A2) against the simulator's exact pressure model
    n = 100
    h = np.linspace(0.0, 20.0, n)
    V = 22.0 + 1.5 * np.sin(np.linspace(0.0, 3.0, n))
    e_exact = _pressure_reading(kind, h, V) - (V if kind == "static" else V[0])  # (A2): the height's part
    e = predicted_error(cls, h, 0.0, V, V[0])
    # (A1)/(A2) leave out the density's change over the climb: 0.2 % of the pressure over 20 m
    assert np.max(np.abs(e - e_exact)) <= 0.01 * np.max(np.abs(e_exact))
    assert np.max(np.abs(e_exact)) > 5.0  # 20 m is a large error at 22 m/s: the roots are not linearised


TAU_S = 3.0  # s, the triangle's noise correlation (WindTriangle.tau_s)


def _feed(check: AltimeterCheck, t: np.ndarray, b: np.ndarray, V: np.ndarray, vd: np.ndarray, rho: float,
          home: float = 0.0):
    """Fly north into no wind: the triangle's airspeed is the ground speed ``V``, its bias ``b``."""
    out = []
    d, w = np.array([1.0, 0.0, 0.0]), np.zeros(3)
    for k in range(t.size):
        check.note(float(t[k]), float(V[k] + b[k]), d, np.array([V[k], 0.0, vd[k]]), w, float(vd[k]))
        if check.due is not None:  # the coordinator looks between epochs
            check.look(rho, TAU_S, home)
        out.append(check.finding(float(t[k])))
    return out


def _flight(seconds: float, rng: np.random.Generator, rho: float):
    """A loiter with a climb of 3 m/s from 40 to 48 s and the descent back from 50 to 58 s; the
    triangle's single-sample bias as coloured noise of RMS ``rho`` (correlation 3 s)."""
    t = np.arange(0.0, seconds, 1.0 / RATE)
    vd = np.where((t % 60 >= 40) & (t % 60 < 48), -3.0, 0.0) + np.where((t % 60 >= 50) & (t % 60 < 58), 3.0, 0.0)
    a = math.exp(-1.0 / (RATE * 3.0))
    noise = np.zeros(t.size)
    for k in range(1, t.size):
        noise[k] = a * noise[k - 1] + math.sqrt(1 - a * a) * rho * rng.standard_normal()
    V = 22.0 + 0.5 * np.sin(2 * math.pi * t / 60.0)
    H = np.concatenate([[0.0], np.cumsum(-0.5 * (vd[1:] + vd[:-1]) / RATE)])
    return t, vd, V, H, noise


def _blocked(cls: str, t: np.ndarray, V: np.ndarray, H: np.ndarray, t_on: float, t_off: float = math.inf):
    """The triangle's bias of a port blocked from ``t_on`` to ``t_off`` (the simulator's pressures)."""
    e = np.zeros(t.size)
    on = (t >= t_on) & (t < t_off)
    e[on] = _pressure_reading("static" if cls == "static" else "trapped", H[on], V[on]) - V[on]
    return e


@pytest.mark.parametrize("cls", ["static", "total"])
def test_a_blocked_port_is_found_with_its_class_and_onset(cls):
    rng = np.random.default_rng(3)
    t, vd, V, H, noise = _flight(120.0, rng, 0.6)
    e = _blocked(cls, t, V, H, 30.0)  # by the simulator's pressures (a sealed line's speed part too)
    found = _feed(AltimeterCheck(AltimeterSettings()), t, e + noise, V, vd, 0.6)
    first = next(k for k, f in enumerate(found) if f is not None)
    f = found[first]
    assert f.kind == "blockage" and f.evidence["port"] == cls
    # the climb is 40–48 s at a steady 3 m/s: its error is a drift until the rate changes at 48 s
    assert 48.0 <= t[first] <= 54.0
    # the onset: before the climb (in level flight a blocked port reads true, so not sooner than that)
    assert t[first] - f.evidence["since_s"] <= 40.0


def test_no_blockage_on_healthy_biases_through_climbs():
    # 40 minutes of the same climbs and descents, the triangle's noise at its RMS: nothing found
    rng = np.random.default_rng(11)
    t, vd, V, H, noise = _flight(2400.0, rng, 0.6)
    found = _feed(AltimeterCheck(AltimeterSettings()), t, noise, V, vd, 0.6)
    assert not any(found)


def test_a_step_is_no_blockage():
    # a +4 m/s step during the climbs: a constant offset explains it better than either port
    rng = np.random.default_rng(5)
    t, vd, V, H, noise = _flight(120.0, rng, 0.6)
    found = _feed(AltimeterCheck(AltimeterSettings()), t, noise + np.where(t >= 30.0, 4.0, 0.0), V, vd, 0.6)
    assert not any(found)


def test_a_port_that_clears_is_no_blockage_and_its_return_is_known():
    # a static port blocked at 30 s clears at 53 s, 15 m up (a step back of 8 m/s): the finding goes
    # within a look or two, and the models' step is the port's return for RETURN_MEMORY_S
    rng = np.random.default_rng(3)
    t, vd, V, H, noise = _flight(120.0, rng, 0.6)
    e = _blocked("static", t, V, H, 30.0, 53.0)
    check = AltimeterCheck(AltimeterSettings())
    found = _feed(check, t, e + noise, V, vd, 0.6)
    k_first = next(k for k, f in enumerate(found) if f is not None)
    assert t[k_first] < 53.0
    gone = next(k for k in range(k_first, t.size) if t[k] >= 53.0 and found[k] is None)
    assert t[gone] <= 53.0 + 2 * 2.0  # two looks
    # at the clearing the port predicts −p at the height now; a bias undoing it is its return
    check2 = AltimeterCheck(AltimeterSettings())
    _feed(check2, t[t < 53.2], (e + noise)[t < 53.2], V[t < 53.2], vd[t < 53.2], 0.6)
    p_now = e[t < 53.0][-1]
    assert p_now < -4.0
    assert check2.ends_offset(53.5, -p_now, 0.4)
    assert not check2.ends_offset(53.5, p_now, 0.4)  # the same sign is no return
    assert not check2.ends_offset(53.0 + 11.0, -p_now, 0.4)  # past the memory
    check2.forget_return()
    assert not check2.ends_offset(53.5, -p_now, 0.4) and check2.finding(53.5) is None


def test_a_drift_during_a_climb_is_no_blockage():
    # −0.1 m/s per s from 30 s through the climbs: a drift explains it at least as well as a port
    for seed in range(3):
        rng = np.random.default_rng(20 + seed)
        t, vd, V, H, noise = _flight(120.0, rng, 0.6)
        ramp = np.where(t >= 30.0, -0.1 * (t - 30.0), 0.0)
        assert not any(_feed(AltimeterCheck(AltimeterSettings()), t, ramp + noise, V, vd, 0.6))


def test_the_error_is_judged_from_home():
    # a healthy pitot that reads 1.7 m/s above the GNSS (the Citation II's triangle home): nothing,
    # where judged from zero the offset is there all along; and a blocked port on top of it is found
    rng = np.random.default_rng(7)
    t, vd, V, H, noise = _flight(120.0, rng, 0.6)
    assert not any(_feed(AltimeterCheck(AltimeterSettings()), t, noise + 1.7, V, vd, 0.6, home=1.7))
    e = _blocked("static", t, V, H, 30.0)
    assert any(_feed(AltimeterCheck(AltimeterSettings()), t, noise + 1.7 + e, V, vd, 0.6, home=1.7))


def test_a_finding_goes_stale_when_the_looks_stop():
    rng = np.random.default_rng(3)
    t, vd, V, H, noise = _flight(53.0, rng, 0.6)  # ends 15 m up, blocked since 30 s
    check = AltimeterCheck(AltimeterSettings())
    found = _feed(check, t, _blocked("static", t, V, H, 30.0) + noise, V, vd, 0.6)
    assert found[-1] is not None
    assert check.finding(float(t[-1]) + 1.0) is not None
    assert check.finding(float(t[-1]) + 10.0) is None  # no GNSS since: no finding


def test_odd_input_loses_nothing_else():
    rng = np.random.default_rng(3)
    t, vd, V, H, noise = _flight(45.0, rng, 0.6)
    e = _blocked("static", t, V, H, 30.0) + noise
    d, w = np.array([1.0, 0.0, 0.0]), np.zeros(3)
    check = AltimeterCheck(AltimeterSettings())
    for k in range(t.size):
        tk = float(t[k])
        vdk = math.nan if 42.0 <= tk < 42.5 else float(vd[k])  # the vertical velocity lost for 0.5 s
        check.note(tk, float(V[k] + e[k]), d, np.array([V[k], 0.0, vd[k]]), w, vdk)
        check.note(tk - 5.0, float(V[k]), d, np.array([V[k], 0.0, 0.0]), w, 0.0)  # time going back: ignored
        if check.due is not None:
            check.look(0.6, TAU_S)
    # the height could not be followed through the gap: the history starts after it, the height finite
    assert check._hist.first(0) >= 42.5 and math.isfinite(check._H)
    n = len(check._hist)
    check.note(50.0, 22.0, d, np.array([-30.0, 0.0, 0.0]), w, 0.0)  # flying backwards: not looked at
    check.note(51.0, 22.0, d, np.array([22.0, 0.0, 0.0]), np.full(3, math.nan), 0.0)  # no wind yet: neither
    assert len(check._hist) == n
    check.restart()
    assert check._H == 0.0 and not check._hist and check.finding(51.0) is None


def test_settings_are_validated():
    with pytest.raises(ValueError, match="lam"):
        AltimeterSettings(lam=0.0)
    with pytest.raises(ValueError, match="floor"):
        AltimeterSettings(floor=math.nan)


def test_scenario_blocked_static_port_in_light_turbulence():
    """The evaluation's blocked static port (light turbulence, vanes), through the simulator's MAVLink
    and the estimator: raised as a ``blockage`` of the static port once the aircraft climbs, the
    estimate the error that the climb predicts, nothing raised on a healthy sensor or after the end."""
    from uavfdd.evaluate import default_scenarios, run_estimator, simulate_samples

    sc = next(s for s in default_scenarios() if s.id == "light/airspeed_static")
    flight, samples, _ = simulate_samples(sc)
    boot = flight.settings.boot_offset_s
    f = sc.faults[0]
    t_on, t_off = f.t_on + boot, f.t_off + boot
    run = run_estimator(samples, "dmae-uav")
    raised = [a for a in run.alerts if a["state"] == "raised"]
    assert raised and all(a["sensor"] == "airspeed" and t_on <= a["t_boot"] < t_off for a in raised)
    alt = [a for a in raised if a.get("kind") == "blockage" and a.get("evidence", {}).get("port") == "static"]
    assert alt, raised
    a = alt[0]
    # the truth's height change since the onset, and the error (A1) predicts from it
    tr = flight.truth
    k_on, k = (int(np.searchsorted(tr.t, x - boot)) for x in (t_on, a["t_boot"]))
    climbed = float(tr.alt[k] - tr.alt[k_on])
    assert a["evidence"]["climbed_m"] == pytest.approx(climbed, abs=1.5)
    V = float(tr.x[k, 0])
    assert a["bias"] == pytest.approx(math.sqrt(V * V - 2 * G * climbed) - V, abs=1.0)


@pytest.mark.parametrize("sid", ["adc/light/airspeed_step_+3", "linear/as-only/light/airspeed_icing",
                                 "adc/light/airspeed_step_-3", "light/airspeed_blocked_sitl"])
def test_scenario_an_alert_on_the_triangle_clears_when_the_reading_returns(sid: str):
    """An airspeed alert the wind triangle's offset holds up at the fault's end clears within the
    scoring's 2 s grace, and nothing is raised after it. On an air-data computer's lagged reading (a
    +3 m/s step, light turbulence, vanes) no model takes the return for a step: the sag check's move
    sends the triangle home (before, it took 6.2 s to let go). Without vanes (icing, light turbulence,
    the linear airframe) the main model then finds the return as a bias of the other sign, which
    must count as the return (:meth:`~uavfdd.estimator.sag.SagCheck.left`; without it that bias was
    held to the end of the flight). A `blockage` the sag check held hands over to the triangle when
    its reading comes back up (the −3 m/s step, 3.0 s past the end before), or when the airspeed
    hypothesis's return undoes it (the SITL-like blockage): both release the triangle."""
    from uavfdd.evaluate import default_scenarios, run_estimator, simulate_samples

    sc = next(s for s in default_scenarios(airframes=("kinematic", "linear")) if s.id == sid)
    flight, samples, _ = simulate_samples(sc)
    t_off = sc.faults[0].t_off + flight.settings.boot_offset_s
    run = run_estimator(samples, "dmae-uav")
    air = [a for a in run.alerts if a["sensor"] == "airspeed"]
    assert [a["state"] for a in air] == ["raised", "cleared"] and air[0]["t_boot"] < t_off
    assert t_off < air[1]["t_boot"] <= t_off + 2.0
    assert not [a for a in run.alerts if a["state"] == "raised" and a["t_boot"] > t_off]
