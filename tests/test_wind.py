"""Wind-triangle airspeed check: closed forms, the filter against a batch least-squares oracle, and
a drifting pitot seen against GNSS while a healthy one is not."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavfdd.estimator import kernel as K
from uavfdd.estimator.online import VehicleEstimator
from uavfdd.estimator.settings import EstimatorSettings, WindCheckSettings
from uavfdd.estimator.wind import (
    RES_MIN,
    WindTriangle,
    air_direction_ned,
    body_y_ned,
    kf_step,
    noise_sq,
    path_alpha,
)
from uavfdd.samples import Airspeed, AngleOfAttack, Attitude, GroundVelocity, Heartbeat, Imu, Sideslip
from uavfdd.sim.truth import PROFILES, generate_truth, measure


def test_air_direction_closed_forms() -> None:
    for psi in np.linspace(-3, 3, 7):
        np.testing.assert_allclose(air_direction_ned(0, 0, psi, 0, 0), [math.cos(psi), math.sin(psi), 0], atol=1e-15)
    # wings level, pitch = α: the air velocity is horizontal; a climb angle γ = θ − α points it up (−z)
    np.testing.assert_allclose(air_direction_ned(0, 0.1, 0, 0.1, 0), [1, 0, 0], atol=1e-15)
    d = air_direction_ned(0, 0.15, 0, 0.05, 0)
    assert d[2] == pytest.approx(-math.sin(0.1))
    # sideslip to the right at zero bank and heading: the air velocity has a +east component
    assert air_direction_ned(0, 0, 0, 0, 0.1)[1] == pytest.approx(math.sin(0.1))
    for args in np.random.default_rng(1).normal(0, 0.5, (20, 5)):
        assert np.linalg.norm(air_direction_ned(*args)) == pytest.approx(1.0)


def test_path_alpha_inverts_the_air_direction() -> None:
    """With β = 0 and no vertical wind, the air velocity's down component is ``V d_z`` of
    ``air_direction_ned(φ, θ, ψ, α, 0)``: :func:`path_alpha` gives back α from it, at any bank
    (wings level: α = θ − γ)."""
    rng = np.random.default_rng(4)
    for _ in range(200):
        phi, theta = rng.uniform(-1.0, 1.0), rng.uniform(-0.4, 0.4)
        alpha, psi, V = rng.uniform(-0.1, 0.3), rng.uniform(-3.0, 3.0), rng.uniform(12.0, 60.0)
        d = air_direction_ned(phi, theta, psi, alpha, 0.0)
        assert path_alpha(phi, theta, V * d[2], V) == pytest.approx(alpha, abs=1e-9)
    assert path_alpha(0.0, 0.1, -22.0 * math.sin(0.04), 22.0) == pytest.approx(0.06)  # θ 0.1, climbing at γ 0.04
    for phi in (math.pi, -2.5, 2.0):  # inverted: the solution nearer 0 is the flight's
        d = air_direction_ned(phi, 0.1, 0.3, 0.05, 0.0)
        assert path_alpha(phi, 0.1, 22.0 * d[2], 22.0) == pytest.approx(0.05, abs=1e-9)


def test_draw_angles_moves_each_filter_from_its_own_value() -> None:
    """``Dmae.draw_angles``: each filter's α, β the fraction ``k`` of the way to the target (None
    leaves one), the covariances untouched."""
    from uavfdd.estimator.core import Dmae

    dm = Dmae()
    dm.reset(np.array([22.0, 0.0, 0.0, 0.0, 0.05, 0.0]))
    dm.S[K.XNF + 1], dm.S[K.XAF + 1], dm.S[K.XNF + 2], dm.S[K.XAF + 2] = 0.2, 0.4, 0.1, -0.1
    P = dm.P_nf.copy()
    dm.draw_angles(0.0, None, 0.25)
    assert (dm.S[K.XNF + 1], dm.S[K.XAF + 1]) == pytest.approx((0.15, 0.3))
    assert (dm.S[K.XNF + 2], dm.S[K.XAF + 2]) == pytest.approx((0.1, -0.1))
    dm.draw_angles(None, 0.0, 1.0)
    assert (dm.S[K.XNF + 2], dm.S[K.XAF + 2]) == (0.0, 0.0)
    np.testing.assert_array_equal(dm.P_nf, P)


def test_noise_is_measured_along_the_air_direction_where_it_has_no_gust_angles() -> None:
    """A gust ``g`` (isotropic, σ per axis) on an aircraft whose inertial path does not feel it:
    vanes see the air velocity ``V d − g`` and the apparent wind holds all of ``g`` (``|r|²/3`` is
    σ²); a direction from the flight path (``d``) leaves only ``(g·d) d`` in it, so ``(r·d)²`` is σ²
    where ``|r|²/3`` would be σ²/3. The triangle's noise (``residual_rms``) is σ both ways."""
    rng = np.random.default_rng(8)
    sigma, V, w = 1.2, 22.0, np.array([2.0, -3.0, 0.0])
    rms = {}
    for vanes in (True, False):
        tri = WindTriangle(gust_angles=vanes, window_s=400.0)
        loose = []
        for k in range(3000):
            d = air_direction_ned(0.3, 0.05, 0.02 * k, 0.03, 0.0)
            g = rng.normal(0.0, sigma, 3)
            air = V * d - g  # the air-relative velocity
            v_g = V * d + w
            V_m = float(np.linalg.norm(air))
            d_used = air / V_m if vanes else d
            tri.update(0.1 * k, v_g, V_m, d_used)
            r = (v_g - V_m * d_used) - w
            loose.append(noise_sq(r, d_used, True))
        rms[vanes] = tri.residual_rms
        if not vanes:
            assert math.sqrt(np.mean(loose)) == pytest.approx(sigma / math.sqrt(3.0), rel=0.1)
    assert rms[True] == pytest.approx(sigma, rel=0.1) and rms[False] == pytest.approx(sigma, rel=0.1)
    r, d = np.array([[0.0, 2.0, 0.0], [3.0, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    np.testing.assert_allclose(noise_sq(r, d, False), [0.0, 9.0])
    np.testing.assert_allclose(noise_sq(r, d, True), [4.0 / 3.0, 3.0])


def test_without_vanes_the_model_alpha_follows_the_flight_path() -> None:
    """An airspeed-only vehicle: nothing measures α or β, so the main model's α is drawn to the flight
    path's and β to 0 (time constant ``PATH_TAU_S``); over the last 20 s of 150 s of light
    turbulence and manoeuvres α stays within 3° RMS of the truth (the simulated aircraft flies
    without sideslip) and β within 3° of 0 (integrated freely, as before, α wandered 10–30° on
    such flights)."""
    truth: list = []
    samples = _samples(150.0, vanes=False, truth=truth)
    tr = truth[0]
    est = VehicleEstimator(1, EstimatorSettings())
    err, betas = [], []
    k = 0
    for s in samples:
        est.feed(s)
        if isinstance(s, GroundVelocity) and est.parts is not None and s.t >= 130.0:
            while k + 1 < len(tr.t) and 100.0 + tr.t[k] < s.t - 1e-9:
                k += 1
            err.append(est.parts.main.dmae.nf_x(1) - tr.x[k, 1])
            betas.append(est.parts.main.dmae.nf_x(2))
    assert est.fault_channels == (0,) and len(err) > 500
    assert math.degrees(math.sqrt(np.mean(np.square(err)))) < 3.0
    assert max(abs(b) for b in betas) < math.radians(3.0)


def test_without_vanes_a_bias_the_reading_let_go_of_is_not_raised() -> None:
    """The main model calls the airspeed of a vehicle without vanes: its new airspeed bias must stay
    in the reading (:mod:`uavfdd.estimator.onset`). A reading back at its level from before the onset
    drops the finding (``onset_gusts``); let go for ``rearm_s``, the model returns to no-fault
    (``onset_rearms``); a reading that holds the bias keeps it."""
    from uavfdd.estimator.findings import Finding

    est = VehicleEstimator(1, EstimatorSettings())
    for s in _samples(60.0, vanes=False):
        est.feed(s)
    assert est.parts.airspeed is None and est.onset is not None
    rearm_s = est.settings.airspeed_hypothesis.rearm_s
    t = est.t_filter
    est.onset.restart()
    est.onset.note(t - 0.5, 0.1)
    est.onset.note(t - 0.2, 0.0)
    est.onset.note(t, 2.0)  # the reading moved +2 m/s since the onset ...
    est.onset.follow(True)
    found = {0: Finding(0, "bias", 2.0, 0.3)}
    est._main_onset(t, True, found)
    assert 0 in found  # ... and holds it: the bias stands
    est.onset.note(t + 0.1, 0.1)  # the reading let go of it: a gust
    found = {0: Finding(0, "bias", 2.0, 0.3)}
    est._main_onset(t + 0.1, True, found)
    assert found == {} and est.counters.extra.get("onset_gusts") == 1
    dm = est.parts.main.dmae
    dm.S[K.LOGP], dm.S[K.LOGP + 1] = math.log(0.001), math.log(0.999)  # its fault hypothesis won
    found = {0: Finding(0, "bias", 2.0, 0.3)}
    est._main_onset(t + 0.1 + rearm_s, True, found)
    assert found == {} and est.counters.extra.get("onset_rearms") == 1
    assert dm.probabilities[0] > 0.5  # back to no-fault


def test_a_sideslip_no_vane_observes_is_set_back_when_it_runs_off() -> None:
    """With an AoA vane but no sideslip vane the model keeps its own β, until it leaves the envelope
    (``BETA_FREE_MAX``): a β of 60° is back at 0 after the next time update, and counted. (On this
    light-turbulence flight the model's own β ran off 4 times in its first 30 s.)"""
    from uavfdd.estimator.online import BETA_FREE_MAX

    est = VehicleEstimator(1, EstimatorSettings())
    samples = _samples(60.0, sideslip=False)
    for s in samples[: len(samples) // 2]:
        est.feed(s)
    assert est.fault_channels == (0, 1)
    dm = est.parts.main.dmae
    assert abs(dm.nf_x(2)) <= BETA_FREE_MAX
    pins = est.counters.extra.get("beta_pins", 0)
    dm.pin_angles(dm.nf_x(1), math.radians(60.0))
    for s in samples[len(samples) // 2:]:
        est.feed(s)
        if isinstance(s, Imu):
            break
    assert abs(dm.nf_x(2)) < math.radians(1.0) and est.counters.extra.get("beta_pins") == pins + 1


def test_kf_without_process_noise_is_weighted_least_squares() -> None:
    """With q = 0, the sequential filter equals the batch solution of z_k = w − b d_k + n."""
    rng = np.random.default_rng(3)
    w, b = np.array([3.0, 1.5, 0.0]), -2.0
    x, P = np.zeros(4), np.eye(4) * 1e6
    A, Z = [], []
    for k in range(200):
        psi = 0.05 * k
        d = air_direction_ned(0.0, 0.02, psi, 0.02, 0.0)
        z = w - b * d + rng.normal(0, 0.5, 3)
        x, P, _ = kf_step(x, P, z, d, 0.25, np.zeros(4), 0.2)
        A.append(np.hstack([np.eye(3), -d.reshape(3, 1)]))
        Z.append(z)
    sol = np.linalg.lstsq(np.vstack(A), np.concatenate(Z), rcond=None)[0]
    np.testing.assert_allclose(x, sol, atol=1e-4)
    assert x[3] == pytest.approx(b, abs=0.2)


def test_kf_leaves_out_what_a_sideslip_no_vane_measures() -> None:
    """``kf_step``'s ``lateral``: with ``R_lat = 0`` it is the isotropic step; with a very large one the
    apparent wind's component along ``l`` moves nothing (the step of ``z + c l`` is the step of ``z``)."""
    rng = np.random.default_rng(8)
    x0, P0 = np.array([3.0, -1.0, 0.2, 0.5]), np.diag([4.0, 4.0, 1.0, 0.5])
    for _ in range(20):
        phi, theta, psi = rng.uniform(-0.5, 0.5), rng.uniform(-0.2, 0.2), rng.uniform(-3, 3)
        d = air_direction_ned(phi, theta, psi, 0.05, 0.0)
        lat = body_y_ned(phi, theta, psi)
        np.testing.assert_allclose(lat, (air_direction_ned(phi, theta, psi, 0.05, 1e-6) - d) / 1e-6, atol=1e-5)  # ∂d/∂β
        z = rng.normal(0.0, 3.0, 3)
        iso = kf_step(x0, P0, z, d, 2.0, np.zeros(4), 0.2)
        same = kf_step(x0, P0, z, d, 2.0, np.zeros(4), 0.2, lat, 0.0)
        np.testing.assert_allclose(same[0], iso[0], atol=1e-12)
        a = kf_step(x0, P0, z, d, 2.0, np.zeros(4), 0.2, lat, 1e10)[0]
        b = kf_step(x0, P0, z + 7.0 * lat, d, 2.0, np.zeros(4), 0.2, lat, 1e10)[0]
        np.testing.assert_allclose(a, b, atol=1e-6)


def _legs(dc, seed: int, beta_in, heading_err_deg: float = 0.0, duration: float = 900.0) -> float:
    """A 55 m/s aircraft with a healthy pitot flying 90° turns every 70 s in a (5, −3) m/s wind, GNSS
    at 5 Hz, into ``dc`` (a DriftCheck); ``beta_in(t)``: the β (rad) the estimator would hand it; the
    air's true heading is off the reported one by a per-leg error within ``±heading_err_deg``. Returns
    the largest ``|b̂| / σ_b`` once the triangle is ready."""
    rng = np.random.default_rng(seed)
    w, V, dt, psi, zmax = np.array([5.0, -3.0, 0.0]), 55.0, 0.2, 0.0, 0.0
    errs = np.radians(heading_err_deg) * rng.uniform(-1.0, 1.0, 100)
    for k in range(int(duration / dt)):
        t = k * dt
        leg = int(t // 70.0)
        rate = math.radians(9.0) if t - 70.0 * leg < 10.0 else 0.0
        psi = (psi + rate * dt + math.pi) % (2 * math.pi) - math.pi
        phi = math.atan(V * rate / 9.81)
        vg = w + V * air_direction_ned(phi, 0.03, psi + errs[leg], 0.03, 0.0) + rng.normal(0.0, 0.7, 3)
        dc.update(t, vg, V + rng.normal(0.0, 0.3), phi, 0.03, psi, 0.03, beta_in(t))
        if dc.triangle.ready:
            b, sb = dc.triangle.bias
            zmax = max(zmax, abs(b) / sb)
    return zmax


def test_without_a_sideslip_vane_the_triangle_takes_beta_zero_give_or_take() -> None:
    """An AoA vane but no sideslip vane: the kinematic model's β is unobserved and wanders (−12° on a
    JSBSim Cessna 172 whose β stayed within ±2°: a false drift alert at +6.4 m/s), so the triangle takes
    β = 0, and the component of the apparent wind a sideslip moves is worth ``V σ_β`` less (a real
    Citation II's heading and sideslip were ~2° off: with plain β = 0 four false drift alerts)."""
    from uavfdd.estimator.drift import DriftCheck

    def wander(t: float) -> float:
        return math.radians(10.0) * math.sin(2.0 * math.pi * t / 400.0)

    def zero(t: float) -> float:
        return 0.0

    vaned = _legs(DriftCheck(WindCheckSettings(), 3.0, 1.0, vanes=(True, True)), 0, wander)
    novane = _legs(DriftCheck(WindCheckSettings(), 3.0, 1.0, vanes=(True, False)), 0, wander)
    calm = _legs(DriftCheck(WindCheckSettings(), 3.0, 1.0, vanes=(True, False)), 0, zero)
    assert vaned > 2.0  # the control: a β 10° off turns the air direction 10° and biases the triangle
    assert novane == calm < 1.0  # the β handed in is not used
    plain, kept = [], []
    for seed in range(4):  # the heading off by up to 3° per leg
        dc = DriftCheck(WindCheckSettings(), 3.0, 1.0, vanes=(True, False))
        dc.triangle.sideslip_sigma = 0.0
        plain.append(_legs(dc, seed, zero, 3.0))
        kept.append(_legs(DriftCheck(WindCheckSettings(), 3.0, 1.0, vanes=(True, False)), seed, zero, 3.0))
    assert max(kept) < 1.6 and np.mean(kept) < 0.6 * np.mean(plain), (kept, plain)


def _let_go_times(t_end: float, seed: int = 1) -> tuple[float | None, bool]:
    """A +3 m/s pitot bias from 200 s to ``t_end`` on the flight of :func:`_legs` (healthy AoA and sideslip
    vanes), its ``bias`` alert standing throughout with the model's +2.9 ± 0.6 m/s: when the triangle
    first lets go of it (None: never), and whether it agreed with it before."""
    from uavfdd.estimator.drift import DriftCheck

    rng = np.random.default_rng(seed)
    dc = DriftCheck(WindCheckSettings(), 3.0, 1.0)
    w, V, dt, psi = np.array([5.0, -3.0, 0.0]), 55.0, 0.2, 0.0
    agreed = False
    for k in range(int(900.0 / dt)):
        t = k * dt
        rate = math.radians(9.0) if t % 70.0 < 10.0 else 0.0
        psi = (psi + rate * dt + math.pi) % (2 * math.pi) - math.pi
        phi = math.atan(V * rate / 9.81)
        vg = w + V * air_direction_ned(phi, 0.03, psi, 0.03, 0.0) + rng.normal(0.0, 0.7, 3)
        bias = 3.0 if 200.0 <= t < t_end else 0.0
        dc.update(t, vg, V + bias + rng.normal(0.0, 0.3), phi, 0.03, psi, 0.03, 0.0, teach=t < 200.0)
        if t >= 200.0:
            dc.watch(2.9)
            agreed = agreed or dc.agrees(2.9)
            if dc.let_go(2.9, 0.6):
                return t, agreed
    return None, agreed


def test_the_triangle_lets_go_of_a_bias_alert_it_agreed_with_once_the_reading_is_back() -> None:
    """:meth:`DriftCheck.let_go`: a bias alert whose model took the reading's return into its airspeed
    ends on the triangle's word, once it had agreed with the alert and is back home; while the bias
    lasts it never lets go (the control), and an alert it never agreed with it does not judge."""
    from uavfdd.estimator.drift import DriftCheck

    t, agreed = _let_go_times(320.0)
    assert agreed and t is not None and 320.0 < t < 420.0, t
    assert _let_go_times(2000.0) == (None, True)  # the bias outlasts the flight: held throughout
    dc = DriftCheck(WindCheckSettings(), 3.0, 1.0)
    _legs(dc, 1, lambda t: 0.0, duration=300.0)  # ready, at home
    dc.watch(2.9)  # an alert the triangle does not agree with
    b, sb = dc.triangle.bias
    assert dc.triangle.ready and not dc.holds_offset() and abs(2.9 - b) >= 2.0 * math.hypot(0.6, sb)
    assert not dc.let_go(2.9, 0.6)  # it never agreed: not judged
    dc._confirmed = True  # had it agreed, the same numbers are a let-go
    assert dc.let_go(2.9, 0.6)


def _samples(duration: float, ramp: float = 0.0, t_ramp: float = 30.0, seed: int = 0,
             step: tuple[float, float, float] | None = None, vanes: bool = True, sideslip: bool = True,
             truth: list | None = None):
    """A simulated flight's samples (light turbulence, manoeuvres); ``truth`` gets its :class:`Truth`."""
    prof = PROFILES["uav"]
    tr = generate_truth(prof, duration, turbulence=(200.0, 0.5), seed=seed)
    if truth is not None:
        truth.append(tr)
    um, y = measure(tr, prof, np.random.default_rng(seed + 1))
    out = [Heartbeat(100.0, 1, 1, 3, True)]
    for k, t in enumerate(tr.t):
        tb = 100.0 + t
        out += [Imu(tb, 1, *um[k]), Attitude(tb, 1, *y[k, 3:])]
        if k % 5 == 0:
            b = (ramp * (t - t_ramp) if t > t_ramp else 0.0) + (step[2] if step and step[0] <= t < step[1] else 0.0)
            out.append(Airspeed(tb, 1, y[k, 0] + b))
            if vanes:
                out.append(AngleOfAttack(tb, 1, y[k, 1]))
                if sideslip:
                    out.append(Sideslip(tb, 1, y[k, 2]))
        if k % 10 == 0:
            out.append(GroundVelocity(tb, 1, *tr.vel_ned[k]))
    return out


def _drift_alerts(samples, **kw):
    est = VehicleEstimator(1, EstimatorSettings(**kw))
    outs = []
    for s in samples:
        outs += est.feed(s)
    return [p for k, p in outs if k == "alert" and p["state"] == "raised" and p.get("kind") == "drift"], est


def test_pitot_drift_is_seen_against_gnss_and_a_healthy_pitot_is_not() -> None:
    """A −0.1 m/s per s pitot drift from 30 s (light turbulence, manoeuvres): a drift alert for the
    airspeed, reading low; the same flight without the drift raises none."""
    raised, est = _drift_alerts(_samples(150.0, ramp=-0.1))
    assert raised and raised[0]["sensor"] == "airspeed" and raised[0]["bias"] < -2.0
    assert est.parts.drift is not None and est.parts.drift.triangle.ready
    healthy, _ = _drift_alerts(_samples(150.0))
    assert healthy == []
    off, est_ca = _drift_alerts(_samples(150.0, ramp=-0.1), method="dmae-ca")  # the paper's method: no check
    assert off == [] and est_ca.parts.drift is None


def _through_step_end(samples, t_end: float):
    """Feed a flight: the estimator, its airspeed alerts, and the wind bias just before ``t_end``."""
    est = VehicleEstimator(1, EstimatorSettings())
    alerts, before_end = [], None
    for s in samples:
        alerts += [p for k, p in est.feed(s) if k == "alert" and p["sensor"] == "airspeed"]
        if before_end is None and s.t >= t_end - 0.1 and est.parts is not None and est.parts.drift is not None:
            before_end = est.parts.drift.triangle.bias
    return est, alerts, before_end


def test_the_wind_check_lets_go_when_the_airspeed_hypothesis_sees_a_step_end() -> None:
    """A +4 m/s pitot step at 30–100 s. By its end the wind triangle has converged on it (b̂ above
    5σ, beyond its alert level), and its random walk would hold it there for seconds after the pitot heals,
    keeping the alert up as a "drift". The airspeed hypothesis sees the step end at once and widens
    the wind filter's bias variance: the alert clears 1 s after the end, as for any bias."""
    est, alerts, before_end = _through_step_end(_samples(150.0, step=(30.0, 100.0, 4.0)), 200.0)
    assert before_end is not None and before_end[0] >= max(5.0 * before_end[1], 2.0)
    assert [(a["state"], a["kind"]) for a in alerts] == [("raised", "bias"), ("cleared", "bias")]
    assert 130.0 <= alerts[0]["t_boot"] <= 130.3 and 200.9 <= alerts[1]["t_boot"] <= 201.5
    b, sb = est.parts.drift.triangle.bias
    assert abs(b) < 5.0 * sb


def test_the_wind_check_lets_go_when_the_main_model_sees_a_step_end_without_vanes() -> None:
    """The same on an airspeed-only vehicle, where the main model calls the airspeed (no airspeed
    hypothesis): a +5 m/s step at 30–200 s, the wind triangle converged on it by its end; the main
    model letting go of the bias widens the wind filter's bias variance, so the alert clears 1 s
    after the end instead of being held as a "drift" (without the release it cleared 2.4 s after
    the end on this seed)."""
    est, alerts, before_end = _through_step_end(_samples(260.0, step=(30.0, 200.0, 5.0), vanes=False), 300.0)
    assert est.parts.airspeed is None and est.fault_channels == (0,)
    assert before_end is not None and before_end[0] >= max(5.0 * before_end[1], 2.0)
    assert [(a["state"], a["kind"]) for a in alerts] == [("raised", "bias"), ("cleared", "bias")]
    assert 130.0 <= alerts[0]["t_boot"] <= 130.3 and 300.9 <= alerts[1]["t_boot"] <= 301.5


def test_wind_triangle_needs_enough_samples_before_it_speaks() -> None:
    w = WindTriangle(min_samples=10)
    d = air_direction_ned(0, 0, 0, 0, 0)
    for k in range(10):
        w.update(float(k), np.array([25.0, 0.0, 0.0]), 22.0, d)
    assert not w.ready  # the first sample only initialises the wind
    w.update(10.0, np.array([25.0, 0.0, 0.0]), 22.0, d)
    assert w.ready and math.isfinite(w.bias[1])


def test_the_drift_alert_level_follows_the_turbulence() -> None:
    """``k = clip(3.5 + 1.25 (ρ − 0.5), 3.5, 6.5)`` in the slow residual RMS ρ; unknown ρ → the highest."""
    es = WindCheckSettings()
    assert [es.level(r) for r in (0.1, 0.5, 1.3, 2.9, 10.0)] == pytest.approx([3.5, 3.5, 4.5, 6.5, 6.5])
    assert es.level(math.nan) == 6.5


def test_light_turbulence_lowers_the_drift_level_and_flags_a_ramp_sooner() -> None:
    """A −0.1 m/s per s pitot drift from 30 s in light turbulence (8 seeds): the check sees ρ ≈ 0.7 m/s,
    so its level is ~3.8σ, and the drift is flagged a median 30 s into it (23–44 s); a fixed 5σ flags
    it never sooner and a median 8 s later."""
    first, gap = [], []
    for seed in range(8):
        samples = _samples(150.0, ramp=-0.1, seed=seed)
        (a, *_), est = _drift_alerts(samples)
        (fixed, *_), _ = _drift_alerts(samples, wind_check=WindCheckSettings(k_min=5.0, k_max=5.0))
        drift = est.parts.drift
        assert drift is not None and 3.5 <= est.settings.wind_check.level(drift.triangle.turbulence) <= 4.0
        assert fixed["t_boot"] >= a["t_boot"]
        first.append(a["t_boot"] - 130.0)
        gap.append(fixed["t_boot"] - a["t_boot"])
    assert float(np.median(first)) <= 35.0 and float(np.median(gap)) >= 5.0


def test_slow_residual_rms_is_a_running_then_exponential_mean() -> None:
    """The slow RMS against an oracle built from the windowed variance after every update: their
    running mean from the moment the filter is ready until ``rms_tau_s``, then an exponential mean
    with that time constant; after 200 s of 1 m/s residuals per axis it is 1 m/s within 10 %, and a
    step to 3 m/s moves it by ``1 − e^(−1)`` of the way in one time constant (within 20 %)."""
    rng = np.random.default_rng(3)
    w = WindTriangle(min_samples=20, window_s=2.0, rms_tau_s=10.0)
    d = air_direction_ned(0, 0, 0, 0, 0)
    t, t0, m = 0.0, math.nan, math.nan
    for k in range(2100):  # 1 m/s per axis for 200 s, then 3 m/s for 10 s
        t += 0.1
        w.update(t, np.array([5.0, 0.0, 0.0]) + rng.normal(0.0, 1.0 if k < 2000 else 3.0, 3), 22.0, d)
        if w.ready:
            v = w.residual_rms ** 2
            if math.isnan(m):
                t0, m = t, v
            else:
                m += 0.1 / min(10.0, max(t - t0, 0.1)) * (v - m)
            assert w.turbulence ** 2 == pytest.approx(m, rel=1e-9)
        if k == 1999:
            assert w.turbulence == pytest.approx(1.0, rel=0.1)
            before = w.turbulence ** 2
    assert (w.turbulence ** 2 - before) / (9.0 - before) == pytest.approx(1.0 - math.exp(-1.0), rel=0.2)


@pytest.mark.parametrize("sigma_w", [0.5, 1.5])
def test_bias_sigma_is_calibrated_on_fault_free_flights(sigma_w: float) -> None:
    """On a fault-free 20-minute flight the bias estimate over its own σ spreads by 0.5–1.1 (fixed seed;
    measured 0.70 / 0.91 on three seeds): σ_b is neither far too cautious (a slow check) nor
    overconfident (false drift alerts). The slow residual RMS (the turbulence the check sees) is σ_w
    within 20 %, and ``|b̂|/σ_b`` never reaches the alert level it sets."""
    prof = PROFILES["uav"]
    tr = generate_truth(prof, 1200.0, turbulence=(200.0, sigma_w), seed=100)
    _, y = measure(tr, prof, np.random.default_rng(101))
    w = WindTriangle()
    z = []
    for k in range(0, len(tr.t), 10):  # GNSS at 5 Hz
        w.update(tr.t[k], tr.vel_ned[k], y[k, 0], air_direction_ned(y[k, 3], y[k, 4], y[k, 5], y[k, 1], y[k, 2]))
        if w.ready:
            b, sb = w.bias
            z.append(b / sb)
    z = np.asarray(z)
    assert len(z) > 5000
    assert 0.5 <= float(np.std(z)) <= 1.1
    assert w.turbulence == pytest.approx(sigma_w, rel=0.2)  # 0.56 and 1.50 measured
    assert float(np.max(np.abs(z))) < WindCheckSettings().level(w.turbulence)


def _circle(n: int, rng: np.random.Generator, w: np.ndarray, b: float, sigma: float, turns: float = 1.0):
    psi = np.linspace(0.0, 2.0 * math.pi * turns, n)
    d = np.array([air_direction_ned(0.0, 0.03, p, 0.03, 0.0) for p in psi])
    return w - b * d + rng.normal(0.0, sigma, (n, 3)), d


def test_wind_fit_is_the_least_squares_solution_and_its_condition_tells_a_circle_from_a_line() -> None:
    from uavfdd.estimator.wind import residuals, wind_fit

    rng = np.random.default_rng(7)
    w, b = np.array([0.5, 6.0, 0.0]), 0.7
    z, d = _circle(600, rng, w, b, 0.5)
    x, A_inv, ms, cond = wind_fit(z, d)
    H = np.vstack([np.hstack([np.eye(3), -dk.reshape(3, 1)]) for dk in d])
    np.testing.assert_allclose(x, np.linalg.lstsq(H, z.reshape(-1), rcond=None)[0], atol=1e-9)
    np.testing.assert_allclose(A_inv, np.linalg.inv(H.T @ H), rtol=1e-9, atol=1e-12)
    assert ms == pytest.approx(np.mean(residuals(z, d, x) ** 2)) and ms == pytest.approx(0.25, rel=0.1)
    # σ of b from (HᵀH)⁻¹ σ²: the error is within 4 of them (fixed seed)
    assert abs(x[3] - b) < 4.0 * math.sqrt(A_inv[3, 3] * 0.25)
    assert cond < 1.5
    z_line, d_line = _circle(600, rng, w, b, 0.5, turns=0.02)  # 7° of heading: wind and bias not separable
    assert wind_fit(z_line, d_line)[3] > 20.0


def test_a_filter_whose_wind_converged_wrong_is_re_seeded_and_a_consistent_one_is_not() -> None:
    """A takeoff roll cannot crab: the filter's wind converges on the wrong air direction and, with its
    residual inflating ``R``, stays wrong through a loiter. The fit over one circle re-seeds it."""
    rng = np.random.default_rng(11)
    w_true, b = np.array([0.0, 6.0, 0.0]), 0.3
    for start_right in (False, True):
        tri = WindTriangle()
        tri.update(0.0, np.zeros(3), 0.0, np.array([1.0, 0.0, 0.0]))
        tri.x[:3] = w_true if start_right else np.array([0.5, 0.2, 0.0])
        tri.P = np.diag([0.03, 0.03, 0.03, 0.5])  # as confident as after a straight climb
        z, d = _circle(1200, rng, w_true, b, 0.6, turns=4.0)  # 120 s of loiter at 10 Hz
        V = 22.0
        for k in range(z.shape[0]):
            tri.update(0.1 * (k + 1), z[k] + V * d[k], V, d[k])
        if start_right:
            assert tri.reseeds == 0
        else:
            assert tri.reseeds >= 1
        np.testing.assert_allclose(tri.x[:3], w_true, atol=0.5)
        assert tri.residual_rms == pytest.approx(0.6, rel=0.25)


def test_the_triangle_circles_only_while_the_heading_goes_round_and_doubts_only_then() -> None:
    """``circling``: a fit window in the last two whose heading went round (condition ≤ 3); a straight
    leg after it ends it once the fit windows hold too little of the circle. ``doubts``: an offset from home of at least
    ``end_z σ_b`` while circling, not on the straight leg."""
    from uavfdd.estimator.drift import DriftCheck

    rng = np.random.default_rng(5)
    w_true, V = np.array([0.0, 6.0, 0.0]), 22.0
    dc = DriftCheck(WindCheckSettings(), 3.0, 0.5)
    tri = dc.triangle
    z, d = _circle(600, rng, w_true, 0.0, 0.5, turns=2.0)  # 60 s of loiter at 10 Hz
    line_z, line_d = _circle(600, rng, w_true, 0.0, 0.5, turns=0.01)  # then 60 s straight
    t = 0.0
    for k in range(z.shape[0]):
        t += 0.1
        tri.update(t, z[k] + V * d[k], V, d[k])
    assert tri.circling and math.isfinite(tri.circled_t)
    b, sb = tri.bias
    tri.x[3] = dc.home + 2.5 * sb  # an offset of 2.5 σ_b from home
    assert dc.holds_offset() and dc.doubts()
    tri.x[3] = dc.home + 1.5 * sb
    assert dc.holds_offset() is False and not dc.doubts()
    tri.x[3] = b
    t_turned = t
    for k in range(line_z.shape[0]):
        t += 0.1
        tri.update(t, line_z[k] + V * line_d[k], V, line_d[k])
    assert tri.circled_t <= t_turned + tri.fit_window_s  # the last window that still holds some of the circle
    assert not tri.circling
    tri.x[3] = dc.home + 2.5 * tri.bias[1]
    assert dc.holds_offset() and not dc.doubts()  # on a straight leg the offset is the filter's memory


def test_the_heading_goes_round_whether_or_not_the_samples_teach() -> None:
    """Under an airspeed alert the samples do not teach (no fit, no home), but the heading still goes
    round: ``circling`` is the geometry of every sample's air direction, so it holds through 60 s of
    loiter that teaches nothing (it ended 20 s after the last taught window, and with it the vanes'
    doubt of a drifting pitot)."""
    rng = np.random.default_rng(5)
    w_true, V = np.array([0.0, 6.0, 0.0]), 22.0
    tri = WindTriangle()
    z, d = _circle(1200, rng, w_true, 0.0, 0.5, turns=4.0)  # 120 s of loiter at 10 Hz
    t = 0.0
    for k in range(z.shape[0]):
        t += 0.1
        tri.update(t, z[k] + V * d[k], V, d[k], teach=k < 600)
    assert tri.circling and tri.circled_t >= t - tri.fit_every_s


@pytest.mark.parametrize("rate_hz", [1.0, 10.0])
def test_the_noise_window_is_a_span_whatever_the_gnss_rate(rate_hz: float) -> None:
    """The residual variance behind ``R`` is the mean over the last ``window_s`` seconds: 200 s of calm
    air (σ 0.3 m/s per axis) and then 40 s of rough (σ 2 m/s), at 1 Hz as at 10 Hz, leave a residual RMS
    of the rough air alone (with 150 samples, at 1 Hz the window still held 110 s of calm air). Each
    rate's RMS is that of the rough samples within 25 % (31 samples at 1 Hz, over 3 axes). After a
    60 s GNSS gap the window keeps its last ``RES_MIN`` samples: one calm sample then leaves the RMS
    within 25 % of the rough air's, not one sample's."""
    rng = np.random.default_rng(9)
    w_true, V = np.array([2.0, 5.0, 0.0]), 22.0
    tri = WindTriangle()
    n_calm, n_rough = int(200 * rate_hz), int(40 * rate_hz)
    z, d = _circle(n_calm + n_rough, rng, w_true, 0.0, 1.0, turns=4.0)
    z = w_true + (z - w_true) * np.where(np.arange(z.shape[0]) < n_calm, 0.3, 2.0)[:, None]
    for k in range(z.shape[0]):
        tri.update((k + 1) / rate_hz, z[k] + V * d[k], V, d[k])
    assert tri.residual_rms == pytest.approx(2.0, rel=0.25)
    t_back = (z.shape[0] + 1) / rate_hz + 60.0
    tri.update(t_back, tri.x[:3] + V * d[-1], V, d[-1])
    assert tri.residual_rms == pytest.approx(2.0, rel=0.25) and len(tri._res) == RES_MIN


def test_the_return_from_a_drift_is_judged_from_home_and_from_the_offset_now() -> None:
    """The triangle's offset is measured from its home (the median of its bias over the last 10 min),
    and a lagging filter is helped by the offset of the last seconds."""
    from uavfdd.estimator.drift import HOME_MIN_S, DriftCheck

    dc = DriftCheck(WindCheckSettings(), 3.0, 0.5)
    w = dc.triangle
    w.n = w.min_samples  # ready
    w.initialised = True
    for k in range(int(HOME_MIN_S) + 30):  # a healthy +1.7 m/s calibration offset, then the wind filter's bias
        dc._hist.append((float(k), 1.7, 1.7))
    dc._now.clear()
    dc._home_now = dc.home = 1.7
    w.x[3], w.P[3, 3] = -4.3, 1.2**2  # lagging a −10 m/s drift: 6 m/s from home
    assert not dc.ends_offset(-3.0, 0.1)  # a step away from home is no return
    assert dc.ends_offset(6.0, 0.1)  # undoes the filter's offset
    assert not dc.ends_offset(10.0, 0.1)  # overshoots the filter's offset ...
    dc._now.extend([(100.0, -8.3), (100.5, -8.3)])
    assert dc.offset_now() == pytest.approx(-10.0)
    assert dc.ends_offset(10.0, 0.1)  # ... but undoes the offset of the last seconds
    w.x[3] = 1.0  # the filter near home: no offset to return from, whatever the last seconds say
    assert not dc.ends_offset(10.0, 0.1)
    w.x[3] = -4.3
    dc.returned()  # back home, the variance widened by the offset held
    assert w.x[3] == pytest.approx(1.7) and w.P[3, 3] == pytest.approx(1.2**2 + 6.0**2)


def test_the_home_learns_only_without_an_airspeed_alert_and_only_from_a_long_history() -> None:
    """Circling at 22 m/s in a 5 m/s wind with a pitot that reads 2 m/s low: the home is the
    triangle's −2 m/s, learnt from ``HOME_MIN_S`` of alert-free samples (an alert's span between
    them does not count). Until then the first ``HOME_EARLY_S`` of them give a second home for the
    return test, which a missed fault after them does not move."""
    from uavfdd.estimator.drift import HOME_EARLY_S, HOME_EVERY_S, HOME_MIN_S, DriftCheck

    dc = DriftCheck(WindCheckSettings(), 3.0, 0.5)
    rng = np.random.default_rng(5)
    wind = np.array([0.0, 5.0, 0.0])
    t = 0.0

    def fly(seconds: float, teach: bool, reads: float = 20.0) -> None:
        nonlocal t
        for _ in range(int(round(seconds / 0.1))):
            t += 0.1
            psi = 2.0 * math.pi * t / 30.0
            d = air_direction_ned(0.0, 0.0, psi, 0.0, 0.0)
            dc.update(t, 22.0 * d + wind + rng.normal(0.0, 0.3, 3), reads, 0.0, 0.0, psi, 0.0, 0.0, teach)

    fly(60.0, True)
    assert dc.triangle.ready and dc.home == 0.0
    first = list(dc._hist)[: int(HOME_EARLY_S / HOME_EVERY_S)]
    assert dc.early == (float(np.median([e[1] for e in first])), float(np.median([e[2] for e in first])))
    assert dc.early[0] == pytest.approx(-2.0, abs=0.5)
    n0 = len(dc._hist)
    fly(400.0, False, 23.0)  # an airspeed alert all along: nothing learnt, however long
    assert len(dc._hist) == n0 and dc.home == 0.0
    fly(60.0, True, 23.0)  # a +3 m/s fault missed after the early level: the triangle holds about +1
    assert dc.triangle.bias[0] == pytest.approx(1.0, abs=0.5) and dc.early[0] == pytest.approx(-2.0, abs=0.5)
    assert dc._returns_to(-3.0, 0.3, *dc.early) and not dc._returns_to(-3.0, 0.3, 0.0, dc.home_now)
    assert dc.ends_offset(-3.0, 0.3)  # the reading's return is no new fault, by the early level
    assert not dc.ends_offset(3.0, 0.3)  # a step away from both homes is no return
    fly(HOME_MIN_S - 120.0, True)
    assert n0 < len(dc._hist) < HOME_MIN_S / HOME_EVERY_S and dc.home == 0.0 and dc.early is not None
    fly(120.0, True)
    assert dc.home == pytest.approx(-2.0, abs=0.3) and dc.early is None
    assert dc.offset_now() == pytest.approx(0.0, abs=0.5)


def test_the_early_home_is_set_once_from_the_first_entries() -> None:
    """An airspeed alert longer than ``HOME_S`` before the home is learnt empties the history at the
    next alert-free sample; the early home stays what the first entries said, and a fault that
    follows does not become it."""
    from uavfdd.estimator.drift import HOME_EARLY_S, HOME_S, DriftCheck

    dc = DriftCheck(WindCheckSettings(), 3.0, 0.5)
    rng = np.random.default_rng(7)
    t = 0.0

    def fly(seconds: float, teach: bool, reads: float) -> None:
        nonlocal t
        for _ in range(int(round(seconds / 0.1))):
            t += 0.1
            psi = 2.0 * math.pi * t / 30.0
            d = air_direction_ned(0.0, 0.0, psi, 0.0, 0.0)
            dc.update(t, 22.0 * d + np.array([0.0, 5.0, 0.0]) + rng.normal(0.0, 0.3, 3), reads, 0.0, 0.0,
                      psi, 0.0, 0.0, teach)

    fly(HOME_EARLY_S + 40.0, True, 20.0)  # 2 m/s low
    early = dc.early
    assert early is not None and early[0] == pytest.approx(-2.0, abs=0.5)
    fly(HOME_S + 100.0, False, 25.0)  # a long alert on a +3 m/s fault
    fly(HOME_EARLY_S + 10.0, True, 25.0)  # the fault goes on, missed: the history is now all fault
    assert len(dc._hist) <= HOME_EARLY_S + 11.0 and dc.triangle.bias[0] > 2.0
    assert dc.early == early


def test_a_bias_alert_its_model_let_go_of_ends_with_the_triangle() -> None:
    """A ``bias`` alert whose model let go of its bias (+2.8 m/s raised; the triangle holds +3.0 ± 0.7):
    a new bias of the other sign that undoes the triangle's offset (−2.75 m/s) is the return, and the
    triangle goes home. One of the same sign, one the triangle does not hold, or one that only eases
    the offset (the looser test, kept for alerts that stand on the triangle from the start) is not."""
    from uavfdd.estimator.findings import Finding

    est = VehicleEstimator(1, EstimatorSettings())
    for smp in _samples(60.0, seed=4):
        est.feed(smp)
    dr = est.parts.drift
    assert dr is not None and dr.triangle.ready

    def raise_bias(b: float) -> None:
        est.alerts = type(est.alerts)(est.alerts.settings)
        for k in range(40):
            est.alerts.update(100.0 + 0.05 * k, {0: Finding(0, "bias", b, 0.45)}, [0.99, 0.0, 0.0])
        assert est.alerts.kind(0) == "bias"

    def hold(b: float, sb: float) -> None:
        dr.home, dr.triangle.x[3], dr.triangle.P[3, 3] = 0.0, b, sb * sb

    ret = Finding(0, "bias", -2.75, 0.44)
    raise_bias(2.8)
    hold(3.0, 0.7)
    assert est._drift_returns(Finding(0, "bias", 2.75, 0.44)) is False  # same sign: the model's own
    assert est._drift_returns(ret) is True and dr.triangle.x[3] == 0.0  # the triangle went home
    hold(0.6, 0.7)
    assert est._drift_returns(ret) is False  # the triangle holds no offset
    hold(7.0, 0.7)  # eased (|f + o| < |o| + ...), not undone (|f + o| = 4.25 > max(end_k σ, |o|/2))
    assert dr.eases(ret.bias, ret.sigma) and not dr.ends_offset(ret.bias, ret.sigma)
    assert est._drift_returns(ret) is False


@pytest.mark.parametrize("scenario", ["light/airspeed_ramp_-0.1", "light/airspeed_icing"])
def test_a_drift_alert_clears_when_the_reading_returns(scenario: str) -> None:
    """The evaluation's light-turbulence ramp and icing (vanes): raised as drift by the wind triangle,
    and cleared when the reading returns (a new bias that undoes the triangle's offset from home);
    before, the model held the return as a new bias and the alert stood past the fault's end."""
    from uavfdd.evaluate import default_scenarios, run_scenario

    sc = next(s for s in default_scenarios() if s.id == scenario)
    row = run_scenario(sc, ["dmae-uav"])[0]
    assert row["detected"] == 1 and "drift" in row["per_fault"][0]["alert_kinds"]
    assert row["false_alarms"] == 0 and row["alerts_held"] == 0
    assert row["estimator_counters"].get("alert_returns", 0) >= 1


@pytest.mark.parametrize("scenario", ["moderate/airspeed_blocked_sitl", "as-only/moderate/airspeed_trapped"])
def test_a_missed_fault_in_the_first_minutes_ends_without_an_alert(scenario: str) -> None:
    """The evaluation's moderate-turbulence SITL-like blockage (vanes) and trapped total pressure
    (airspeed only), 60 s into the flight: both missed, and the triangle's offset from 0 too small to
    vouch for the return (on the blockage −2.5 m/s at σ_b 0.84 against a +4.9 m/s step); from its
    early level (+1.2 m/s there) it is the return, no new fault. Before, each end was raised as a new
    airspeed fault."""
    from uavfdd.evaluate import default_scenarios, run_scenario

    sc = next(s for s in default_scenarios() if s.id == scenario)
    row = run_scenario(sc, ["dmae-uav"])[0]
    assert row["false_alarms"] == 0 and row["end_alerts"] == 0 and row["alerts_raised"] == 0
    c = row["estimator_counters"]  # healed as a return: by the airspeed hypothesis, or the main model
    assert c.get("reference_heals", 0) + c.get("heals", 0) >= 1


def test_a_new_vane_bias_waits_while_the_airspeed_is_in_doubt() -> None:
    """While the GNSS triangle doubts the airspeed (or its alert is up), the main model's new bias on a
    vane is held back (``vane_doubts``): a pitot that is off, not yet called so, moves the modelled
    angles too. A stuck vane, and a vane alert already raised, go on; without doubt nothing is held."""
    from uavfdd.estimator.findings import Finding

    est = VehicleEstimator(1, EstimatorSettings())
    for s in _samples(30.0):
        est.feed(s)
    p = est.parts
    assert p is not None and p.drift is not None
    tri = p.drift.triangle

    def held(findings: dict[int, Finding], circling: bool, offset_z: float) -> dict[int, Finding]:
        tri.circled_t = tri.t if circling else -math.inf
        tri.n = max(tri.n, tri.min_samples)
        tri.x[3] = p.drift.home + offset_z * tri.bias[1]
        out = dict(findings)
        est._vanes_in_doubt(out)
        return out

    aoa, beta_stuck = Finding(1, "bias", 0.05, 0.005), Finding(2, "stuck", 0.0, 0.001)
    before = est.counters.extra.get("vane_doubts", 0)
    assert held({1: aoa, 2: beta_stuck}, True, 3.0) == {2: beta_stuck}
    assert est.counters.extra.get("vane_doubts", 0) == before + 1
    assert held({1: aoa}, False, 3.0) == {1: aoa}  # a straight leg: the offset is the filter's memory
    assert held({1: aoa}, True, 1.0) == {1: aoa}  # circling, but no offset
