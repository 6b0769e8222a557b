"""Online estimator: multi-rate fusion, gating, resets, bad samples, stuck sensors, MDF, alerts."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from helpers_estimator import estimator_settings

from uavfdd import payloads
from uavfdd.estimator.alerts import AlertSettings, AlertTracker
from uavfdd.estimator.findings import isolate
from uavfdd.estimator.late_join import LateJoin
from uavfdd.estimator.online import VehicleEstimator
from uavfdd.estimator.settings import AirspeedHypothesisSettings, LateJoinSettings
from uavfdd.samples import Airspeed, AngleOfAttack, Attitude, Heartbeat, Imu, Reboot, Sideslip
from uavfdd.sim.truth import PROFILES, generate_truth, measure

UAV = PROFILES["uav"]


def uav_samples(duration: float = 40.0, seed: int = 0, t0: float = 100.0, aoa: bool = True,
                airspeed_bias: tuple[float, float, float] | None = None, stuck_from: float | None = None,
                aoa_bias: tuple[float, float, float] | None = None, turbulence: tuple[float, float] = (200.0, 0.5),
                stuck: tuple[float, float, float] | None = None, air_gap: tuple[float, float] | None = None):
    """Samples at telemetry rates: IMU/attitude 50 Hz, airspeed 10 Hz, AoA/sideslip 20 Hz. ``stuck``
    ``(from, to, value)``: the airspeed reads ``value`` (m/s) in that span; ``air_gap`` ``(from, to)``:
    no air data then (flight seconds)."""
    tr = generate_truth(UAV, duration, turbulence=turbulence, seed=seed)
    um, y = measure(tr, UAV, np.random.default_rng(seed + 1))
    out = [Heartbeat(t0, 1, 1, 3, True)]
    stuck_val = None
    for k, t in enumerate(tr.t):
        tb = t0 + t
        out.append(Imu(tb, 1, *um[k]))
        out.append(Attitude(tb, 1, *y[k, 3:]))
        if air_gap and air_gap[0] <= t < air_gap[1]:
            continue
        if k % 5 == 0:
            v = y[k, 0]
            if stuck and stuck[0] <= t < stuck[1]:
                v = stuck[2]
            if airspeed_bias and airspeed_bias[0] <= t < airspeed_bias[1]:
                v += airspeed_bias[2]
            if stuck_from is not None and t >= stuck_from:
                stuck_val = v if stuck_val is None else stuck_val
                v = stuck_val
            out.append(Airspeed(tb, 1, v))
        if aoa and k % 5 in (0, 2):
            a = y[k, 1] + (aoa_bias[2] if aoa_bias and aoa_bias[0] <= t < aoa_bias[1] else 0.0)
            out.append(AngleOfAttack(tb, 1, a))
            out.append(Sideslip(tb, 1, y[k, 2]))
    return out


def run(samples, **kw):
    """Feed every sample; every payload emitted must fit its schema (:mod:`uavfdd.payloads`) and encode as JSON."""
    est = VehicleEstimator(1, estimator_settings(**kw))
    outs = []
    for s in samples:
        outs.extend(est.feed(s))
    outs.extend(est.flush())
    for kind, payload in outs:
        payloads.validate(kind, payload)
        json.dumps(payload, allow_nan=False)  # plain JSON, no NaN
    return est, outs


@pytest.mark.parametrize("vane_epochs", [True, False])
def test_each_measurement_is_used_once_and_decisions_follow_air_data_epochs(vane_epochs: bool) -> None:
    samples = uav_samples(20.0)
    est, outs = run(samples, vane_epochs=vane_epochs)
    n_meas_after_start = sum(1 for s in samples if isinstance(s, (Attitude, Airspeed, AngleOfAttack, Sideslip))
                             and s.t >= 100.5)
    c = est.parts.main.dmae.counters
    # one kernel update per measurement sample after the start (the start itself uses the latest ones)
    assert abs(c["updates"] - n_meas_after_start) <= 2
    # one decision per air-data time stamp: the vanes' (the airspeed's coincide with every other
    # one), or the airspeed's with the vanes folded in
    kinds = (Airspeed, AngleOfAttack) if vane_epochs else (Airspeed,)
    n_epochs = len({s.t for s in samples if isinstance(s, kinds) and s.t >= 100.5})
    assert n_epochs == pytest.approx((20 if vane_epochs else 10) * 19.5, abs=2)
    assert abs(c["decisions"] - n_epochs) <= 2
    est_t = [p["t_boot"] for k, p in outs if k == "estimate"]
    assert np.all(np.diff(est_t) > 0)


def test_airspeed_only_vehicle_runs_with_one_fault_state() -> None:
    est, outs = run(uav_samples(20.0, aoa=False))
    assert est.fault_channels == (0,)
    assert est.parts.main.dmae.params.n_f == 1
    assert est.parts.airspeed is None  # its one model already is the airspeed hypothesis
    e = [p for k, p in outs if k == "estimate"][-1]
    assert e["f"]["alpha"] is None and e["f"]["V"] is not None


def _scenario_run(sid: str):
    from uavfdd.evaluate import default_scenarios, run_estimator, simulate_samples

    sc = next(s for s in default_scenarios(airframes=("kinematic", "linear")) if s.id == sid)
    flight, samples, _ = simulate_samples(sc)
    return sc, flight, run_estimator(samples, "dmae-uav")


def test_the_gust_bar_starts_conservative() -> None:
    """Before the sag check has ``early_history_s`` of readings the bar is infinite (no new airspeed bias
    raised before the monitor has seen the air move the reading); without the sag check there is none."""
    from uavfdd.estimator.settings import EstimatorSettings

    assert VehicleEstimator(1, EstimatorSettings()).gust_bar() == math.inf
    assert math.isnan(VehicleEstimator(1, EstimatorSettings(method="dmae")).gust_bar())  # the paper's: no sag check
    from dataclasses import replace

    s = EstimatorSettings()
    off = replace(s, airspeed_hypothesis=replace(s.airspeed_hypothesis, gust_z=0.0))
    assert math.isnan(VehicleEstimator(1, off).gust_bar())  # gust_z = 0: no bar


def test_a_gust_no_larger_than_the_bar_is_no_airspeed_fault() -> None:
    """20 fault-free minutes of moderate turbulence on the airframe the gusts move, without vanes: the
    main model twice took a gust for an airspeed bias of ±1.5 m/s, 1.9–2.0 of the sag check's 1 s
    change scale (0.71–0.77 m/s), and held each 3–4 minutes. The bar (``gust_z`` = 2.576 of that
    scale, measured on this flight) lets neither through, and nothing else is raised."""
    _, _, run = _scenario_run("linear/as-only/moderate/fault_free_1")
    assert run.counters.get("gust_bars", 0) > 0
    assert not [a for a in run.alerts if a["state"] == "raised"]


def test_a_step_past_the_bar_is_raised_at_onset_without_vanes() -> None:
    """A +3 m/s step in the same turbulence and airframe is 3.9 of that scale: raised within 0.5 s, as a
    bias of about its size, and cleared after its end."""
    sc, flight, run = _scenario_run("linear/as-only/moderate/airspeed_step_+3")
    t_on = sc.faults[0].t_on + flight.settings.boot_offset_s
    t_off = sc.faults[0].t_off + flight.settings.boot_offset_s
    assert [(a["sensor"], a["state"]) for a in run.alerts] == [("airspeed", "raised"), ("airspeed", "cleared")]
    raised, cleared = run.alerts
    assert 0.0 <= raised["t_boot"] - t_on <= 0.5 and raised["bias"] == pytest.approx(3.0, abs=0.6)
    assert cleared["t_boot"] > t_off


def test_bad_samples_are_counted_not_fatal() -> None:
    samples = uav_samples(10.0)
    bad = [Imu(105.0, 1, math.nan, 0, -9.8, 0, 0, 0), Airspeed(105.0, 1, math.inf), Attitude(math.nan, 1, 0, 0, 0),
           AngleOfAttack(105.0, 1, math.nan)]
    est, outs = run(samples[:300] + bad + samples[300:])
    assert est.counters.skipped_nonfinite == 4
    for k, p in outs:
        if k == "estimate":
            assert all(v is None or math.isfinite(v) for v in p["x"].values())


def test_reboot_and_imu_gap_restart_cleanly() -> None:
    a = uav_samples(10.0, t0=100.0)
    b = uav_samples(10.0, t0=5.0, seed=2)  # vehicle clock went backwards: reboot
    est, outs = run(a + [Reboot(5.0, 1, 110.0)] + b)
    assert est.counters.reboots == 1 and est.counters.resets >= 1
    assert est.state == "active"
    c = uav_samples(10.0, t0=200.0, seed=3)
    est2, _ = run(a + c)  # 90 s of silence: gap restart
    assert est2.counters.imu_gaps == 1


@pytest.mark.parametrize("V, alpha_deg", [(100.0, 8.0), (22.0, 4.0)])
def test_a_filter_fresh_from_p0_moves_on_its_own(V: float, alpha_deg: float) -> None:
    """Why the model is not trusted in its warm-up: at trim (the input that holds the state, from
    eqs. 13–18) a filter started with ``P₀ = I`` moves α by itself, as the unscented mean of the
    kinematics over sigma points 57° apart (−0.8° in 0.2 s at 100 m/s, −3.8° at 22 m/s); with a
    converged covariance it stays within 10⁻⁶°."""
    from uavfdd.estimator.core import Dmae
    from uavfdd.estimator.model import G_matrix, f_bar

    x0 = np.array([V, math.radians(alpha_deg), 0.0, 0.0, math.radians(alpha_deg), 0.0])
    u = np.linalg.solve(G_matrix(x0[None])[0], f_bar(x0[None], np.zeros((1, 6)))[0])
    moved = []
    for converged in (False, True):
        dm = Dmae()
        dm.reset(x0)
        if converged:
            dm.Pn[:] = np.eye(6) * 1e-8
            dm.Pa[:] = np.eye(9) * 1e-8
        for _ in range(10):
            assert dm.predict(u, 0.02)
        moved.append(abs(math.degrees(dm.air_x()[1]) - alpha_deg))
    assert moved[0] > 0.5 and moved[1] < 1e-6


def test_the_model_judges_readings_only_after_its_warm_up() -> None:
    """After every (re)start the stuck test's window must lie past the models' warm-up before the
    model's prediction may judge a reading (:meth:`VehicleEstimator._model_trusted`)."""
    est, _ = run(uav_samples(10.0, t0=100.0) + uav_samples(20.0, t0=200.0, seed=3))  # a gap: restart
    s = est.settings
    t0 = est.t_started
    assert est.counters.imu_gaps == 1 and 200.0 <= t0 < 201.0
    bar = t0 + s.warmup_s + s.stuck.window_s
    assert not est._model_trusted(bar - 0.05) and est._model_trusted(bar)


@pytest.mark.parametrize("vanes", [True, False])
@pytest.mark.parametrize("gap", [(30.0, 45.0), None])
def test_a_stuck_airspeed_that_comes_back_is_healthy_again(vanes: bool, gap: tuple[float, float] | None) -> None:
    """A pitot frozen at a low value (the model that calls the airspeed takes the fall for a bias, the
    tracker turns it into a stuck alert), whose healthy return comes as it is or after 15 s without
    air data: the stuck alert clears within 2 s of the return and no airspeed alert stands at the end.
    The model that calls the airspeed let go of the onset's bias while the reading moved again under
    the alert (:meth:`VehicleEstimator._stuck_airspeed_returns`): with vanes the airspeed hypothesis
    follows the main model, without them the main model takes the reading as the airspeed."""
    est, outs = run(uav_samples(70.0, aoa=vanes, stuck=(15.0, 40.0, 12.0), air_gap=gap))
    alerts = [(p["t_boot"] - 100.0, p["state"], p["kind"]) for k, p in outs if k == "alert" and p["sensor"] == "airspeed"]
    back = gap[1] if gap else 40.0
    assert any(s == "raised" and kind == "stuck" and 15.0 < t < 18.0 for t, s, kind in alerts), alerts
    assert alerts[-1][1] == "cleared" and back < alerts[-1][0] < back + 2.0, alerts
    assert not est.alerts.raised(0) and est.counters.resets == 0
    # the models let go of the onset's bias within return_s of the release only (20 decisions per s at most)
    follows = est.counters.extra.get("stuck_return_follows" if vanes else "stuck_return_absorbs", 0)
    assert 1 <= follows <= 20 * est.settings.stuck.return_s + 1


def test_the_models_let_go_of_a_stuck_airspeeds_bias_for_return_s_after_the_release_only() -> None:
    """The return rule holds while the reading moves again under its raised ``stuck`` alert, for
    ``return_s`` after the release, and not once that has passed (an alert another check holds up
    keeps its models), nor while the reading is still frozen."""
    est, _ = run(uav_samples(40.3, stuck=(15.0, 40.0, 12.0)))  # ends 0.3 s into the return
    assert est.alerts.raised(0) and est.alerts.kind(0) == "stuck" and not est.stuck.stuck[0]
    t_release = est._t_stuck_return
    assert 40.0 <= t_release - 100.0 < 40.3 and est._stuck_airspeed_returns()
    est._t_stuck_return = est.t_filter - est.settings.stuck.return_s - 0.01
    assert not est._stuck_airspeed_returns()
    est2, _ = run(uav_samples(35.0, stuck=(15.0, 40.0, 12.0)))  # still frozen: no release, no return
    assert est2.stuck.stuck[0] and est2._t_stuck_return == -math.inf and not est2._stuck_airspeed_returns()


def test_the_wind_triangle_lets_go_of_a_stuck_airspeeds_offset_when_the_reading_moves_again() -> None:
    """At the release of a stuck pitot under its alert, the drift check is told once, with the alert's
    mean offset squared (:meth:`VehicleEstimator._stuck_airspeed_released`)."""
    est = VehicleEstimator(1, estimator_settings())
    calls: list[tuple[float, float, float]] = []
    now = [0.0]
    spied = set()
    for smp in uav_samples(50.0, stuck=(15.0, 40.0, 12.0)):
        drift = est.parts.drift if est.parts is not None else None
        if drift is not None and id(drift) not in spied:
            spied.add(id(drift))

            def release(var: float, orig=drift.release) -> None:
                calls.append((now[0] - 100.0, var, est.alerts.mean_bias(0)))
                orig(var)
            drift.release = release
        now[0] = smp.t
        est.feed(smp)
    assert est.counters.extra.get("stuck_releases") == 1
    released = [c for c in calls if 39.9 < c[0] < 41.0]
    assert len(released) == 1 and released[0][1] == pytest.approx(released[0][2] ** 2)


def test_a_vane_bias_while_the_airspeed_is_stuck_waits_and_the_model_goes_back_to_no_fault() -> None:
    """While a ``stuck`` alert is up on the airspeed its reading is not fused, and a new vane bias the
    main model finds then is no evidence: it is not raised and the main model returns to no-fault
    (:meth:`VehicleEstimator._vanes_in_doubt`); a stuck vane is never held back."""
    from uavfdd.estimator import kernel as K
    from uavfdd.estimator.findings import Finding

    est, _ = run(uav_samples(40.0, stuck_from=20.0))
    assert est.alerts.raised(0) and est.alerts.kind(0) == "stuck"
    dm = est.parts.main.dmae
    dm.S[K.LOGP:K.LOGP + 2] = math.log(0.01), math.log(0.99)  # as if the fault filter had won
    findings = {1: Finding(1, "bias", 0.05, 0.005), 2: Finding(2, "stuck", 0.01, 0.002)}
    est._vanes_in_doubt(findings)
    assert list(findings) == [2]  # the stuck vane stands, the bias waits
    assert est.counters.extra.get("vane_doubts") == 1 and est.counters.extra.get("vane_doubt_rearms") == 1
    assert dm.probabilities[1] == pytest.approx(dm.params.p0_af)
    est2, _ = run(uav_samples(40.0))  # no airspeed alert (and no triangle doubt): the bias is raised
    kept = {1: Finding(1, "bias", 0.05, 0.005)}
    est2._vanes_in_doubt(kept)
    assert list(kept) == [1] and not est2.counters.extra.get("vane_doubt_rearms")


def test_a_new_vane_bias_must_stay_in_the_reading() -> None:
    """A vane bias the main model has just found stands while the reading against the model's open-loop
    prediction holds it (``d f > f²/2`` since the reading before the win); one the reading has let go
    of is not raised, and let go for ``rearm_s`` the main model returns to no-fault."""
    from uavfdd.estimator import kernel as K
    from uavfdd.estimator.findings import Finding

    est, _ = run(uav_samples(40.0))
    dm, anchor = est.parts.main.dmae, est.vane_onsets[1]
    t = est.t_filter
    f = math.radians(3.0)
    for shape, r_now in (("step", 0.8 * f), ("gust", 0.3 * f)):
        anchor.restart()
        for k in range(20):
            anchor.note(t + 0.05 * k, 0.0)
        anchor.note(t + 1.0, r_now)
        kept = {1: Finding(1, "bias", f, 0.1 * f)}
        est._vane_onsets(t + 1.0, True, kept)
        assert (list(kept) == [1]) is (shape == "step")
    assert est.counters.extra.get("vane_onset_gusts") == 1 and not est.counters.extra.get("vane_onset_rearms")
    dm.S[K.LOGP:K.LOGP + 2] = math.log(0.01), math.log(0.99)  # the fault filter holds the gust's bias
    rearm_s = est.settings.vane_onset.rearm_s
    anchor.note(t + 1.0 + rearm_s, 0.3 * f)
    later = {1: Finding(1, "bias", f, 0.1 * f)}
    alpha_af = dm.x_af[1]
    est._vane_onsets(t + 1.0 + rearm_s, True, later)
    assert later == {} and est.counters.extra.get("vane_onset_rearms") == 1
    assert dm.probabilities[1] == pytest.approx(dm.params.p0_af)
    assert dm.nf_x(1) == pytest.approx(alpha_af + f)  # back onto the reading, which was right
    assert math.isnan(anchor.r0)


def test_a_vane_onset_is_anchored_when_its_own_bias_is_found_and_a_standing_fault_keeps_the_model() -> None:
    """While the main model's win is another channel's, a vane's anchor waits for that vane's own bias;
    a bias the reading let go of does not rearm the main model while another vane's bias stands."""
    from uavfdd.estimator import kernel as K
    from uavfdd.estimator.findings import Finding

    est, _ = run(uav_samples(40.0))
    dm = est.parts.main.dmae
    t = est.t_filter
    f = math.radians(3.0)
    for c in (1, 2):
        est.vane_onsets[c].restart()
        for k in range(20):
            est.vane_onsets[c].note(t + 0.05 * k, 0.0)
    est._vane_onsets(t + 1.0, True, {})  # the model wins on no vane's bias: no anchor
    assert math.isnan(est.vane_onsets[1].r0) and math.isnan(est.vane_onsets[2].r0)
    dm.S[K.LOGP:K.LOGP + 2] = math.log(0.01), math.log(0.99)
    est.vane_onsets[1].note(t + 1.05, 0.3 * f)  # the AoA's reading let go of its bias
    est.vane_onsets[2].note(t + 1.05, 0.9 * f)  # the sideslip's holds its own
    est._vane_onsets(t + 1.05, True, {1: Finding(1, "bias", f, 0.1 * f), 2: Finding(2, "bias", f, 0.1 * f)})
    rearm_s = est.settings.vane_onset.rearm_s
    findings = {1: Finding(1, "bias", f, 0.1 * f), 2: Finding(2, "bias", f, 0.1 * f)}
    est._vane_onsets(t + 1.05 + rearm_s, True, findings)
    assert list(findings) == [2] and not est.counters.extra.get("vane_onset_rearms")
    assert dm.probabilities[1] == pytest.approx(0.99)


def test_the_stuck_test_gets_the_model_only_after_the_warm_up() -> None:
    """The readings after a restart reach the stuck test with the model not trusted until the whole
    window lies past the warm-up (:meth:`VehicleEstimator._model_trusted`), then trusted."""
    samples = uav_samples(10.0, t0=100.0) + uav_samples(20.0, t0=200.0, seed=3)  # a gap: restart
    est = VehicleEstimator(1, estimator_settings())
    seen = []
    observe = est.stuck.observe

    def spy(c, t, y, m, sensor, model_ok=True, idle=True, copy=False):
        seen.append((t, model_ok))
        return observe(c, t, y, m, sensor, model_ok, idle, copy)

    est.stuck.observe = spy
    for x in samples:
        est.feed(x)
    bar = est.t_started + est.settings.warmup_s + est.settings.stuck.window_s
    after = [(t, ok) for t, ok in seen if t >= est.t_started]
    assert after and all(not ok for t, ok in after if t < bar)
    assert any(ok for t, ok in after if t >= bar)


def test_gating_idles_on_the_ground() -> None:
    samples = [s if not isinstance(s, Airspeed) else Airspeed(s.t, 1, 3.0) for s in uav_samples(5.0)]
    est, outs = run(samples)
    assert est.parts is None and est.state == "grounded"
    disarmed = [Heartbeat(100.0, 1, 1, 3, False)] + uav_samples(5.0)[1:]
    est, _ = run(disarmed)
    assert est.parts is None


def test_airspeed_bias_raises_and_clears_one_alert() -> None:
    est, outs = run(uav_samples(40.0, airspeed_bias=(15.0, 25.0, 6.0)))
    alerts = [p for k, p in outs if k == "alert"]
    raised = [a for a in alerts if a["state"] == "raised"]
    cleared = [a for a in alerts if a["state"] == "cleared"]
    assert [a["sensor"] for a in raised] == ["airspeed"] and [a["sensor"] for a in cleared] == ["airspeed"]
    assert 115.0 <= raised[0]["t_boot"] <= 116.0
    assert 125.0 <= cleared[0]["t_boot"] <= 127.0
    assert raised[0]["bias"] == pytest.approx(6.0, abs=1.0)


def test_vane_step_on_the_airspeed_time_stamp_is_caught_estimated_and_cleared() -> None:
    """A +6° AoA step whose first sample shares the airspeed's time stamp (AoA 20 Hz, airspeed
    10 Hz). With every vane sample opening its own epoch (dmae-uav) the fault filter meets it with
    its fresh prior: raised within 0.3 s on all 4 flights, the bias within 0.5°, cleared within 1.5 s
    of the end. Folded into the airspeed epoch (vane_epochs off), the prior had been spent on the
    vane sample before, and the same flights catch it at most once."""
    caught = {True: 0, False: 0}
    for seed in range(4):
        samples = uav_samples(40.0, seed=seed, aoa_bias=(15.0, 25.0, math.radians(6.0)))
        for on in (True, False):
            est, outs = run(samples, vane_epochs=on)
            alerts = [p for k, p in outs if k == "alert"]
            raised = [a for a in alerts if a["state"] == "raised" and 115.0 <= a["t_boot"] <= 115.3]
            caught[on] += bool(raised)
            if on:
                assert [(a["sensor"], a["state"]) for a in alerts] == [("aoa", "raised"), ("aoa", "cleared")]
                assert math.degrees(raised[0]["bias"]) == pytest.approx(6.0, abs=0.5)
                assert 125.0 <= alerts[1]["t_boot"] <= 126.5
    assert caught == {True: 4, False: caught[False]} and caught[False] <= 1


@pytest.mark.slow
def test_the_end_of_a_missed_step_heals_instead_of_raising() -> None:
    """+2.5° AoA steps at 15–25 s on 40 flights (light turbulence). Without ``heal``, on some flights
    the onset is missed and the sensor healing at 25 s is raised as a fault of the opposite sign
    (5 of the 40 on the machine the README's figures come from); with it, most of those return to
    no-fault at once with a heal counted (4 of 5 there: the fifth left no near miss of 4.5σ), and a
    caught onset's alerts are the same with or without it (15 of 40). Which flights fall where
    depends on the last bits of the arithmetic, so the test counts over the set."""
    caught = ended = healed = 0
    for seed in range(40):
        samples = uav_samples(30.0, seed=seed, aoa_bias=(15.0, 25.0, math.radians(2.5)))
        off = [(a["sensor"], a["state"], round(a["t_boot"], 1), a["bias"]) for k, a in run(samples, heal=False)[1]
               if k == "alert"]
        at_onset = bool(off) and off[0][:2] == ("aoa", "raised") and 115.0 <= off[0][2] <= 115.5
        at_end = not at_onset and any(a[:2] == ("aoa", "raised") and 125.0 <= a[2] <= 125.5 and a[3] < 0 for a in off)
        if not (at_onset or at_end):
            continue
        est, outs = run(samples, heal=True)
        on = [(a["sensor"], a["state"], round(a["t_boot"], 1), a["bias"]) for k, a in outs if k == "alert"]
        heals = est.counters.extra.get("heals", 0)
        if at_onset:
            caught += 1
            assert on == off and heals == 0
        else:
            ended += 1
            healed += on == [] and heals >= 1
    assert caught >= 5 and ended >= 1 and healed >= ended / 2


def test_a_fault_undoes_a_near_miss_only_with_the_opposite_sign_and_its_size() -> None:
    from uavfdd.estimator.heal import undoes as _undoes

    near = (10.0, 2.0, 0.25)  # γ = +2 with S = 0.25 (σ 0.5) at t = 10
    sf = 0.3  # 3 sqrt(S + sf²) = 1.749
    assert _undoes(near, -2.0, sf, 20.0, 300.0)
    assert _undoes(near, -2.0 - 1.74, sf, 20.0, 300.0) and not _undoes(near, -2.0 - 1.76, sf, 20.0, 300.0)
    assert _undoes(near, -0.26, sf, 20.0, 300.0) and not _undoes(near, -0.24, sf, 20.0, 300.0)
    assert not _undoes(near, +2.0, sf, 20.0, 300.0)  # same sign: a second step, not the end of one
    assert not _undoes(near, -2.0, sf, 310.1, 300.0) and not _undoes(None, -2.0, sf, 20.0, 300.0)


@pytest.mark.parametrize("method,expect", [("dmae-uav", True), ("dmae-ca", False)])
def test_stuck_airspeed(method: str, expect: bool) -> None:
    """A frozen reading is detected by dmae-uav within ~1 s (window) and not fused any more; the
    paper's methods have no stuck detector."""
    est, outs = run(uav_samples(40.0, stuck_from=20.0), method=method)
    raised = [p for k, p in outs if k == "alert" and p["state"] == "raised" and p.get("kind") == "stuck"]
    if expect:
        assert raised and raised[0]["sensor"] == "airspeed"
        assert 120.0 < raised[0]["t_boot"] <= 121.5
        # not fused: a reading repeated exactly is a copy (no new measurement), a frozen one is skipped
        assert est.counters.extra.get("stuck_samples", 0) + est.counters.extra.get("copies", 0) > 100
    else:
        assert not raised


def test_minimum_detectable_fault_is_the_onset_threshold() -> None:
    """Closed form: at a step of exactly the MDF, the onset epoch's log-likelihood ratio (gain on the
    faulty channel minus the fresh fault priors' cost on every channel) lifts ``p_af`` from its
    clip ``1 − p_max`` to even odds. On a vane vehicle the airspeed's MDF is the airspeed
    hypothesis's (it pays only the airspeed prior, from its own clip), and the all-channel model
    needs more."""
    est, outs = run(uav_samples(15.0), method="dmae-uav")
    mdf = est.mdf()
    S = np.array(est.innovation_var)

    def llr(p, channels, b, S=S):
        Sa = S + np.array(p.p0f())
        cost = 0.5 * sum(math.log(Sa[j] / S[j]) for j in channels)
        return 0.5 * b**2 * (1 / S - 1 / Sa) - cost

    p, pv = est.parts.main.dmae.params, est.parts.airspeed.dmae.params
    odds = math.log(p.p_max / (1 - p.p_max))
    floors = AlertSettings().floors()
    for c in (1, 2):
        if mdf[c] > floors[c] + 1e-12:
            assert llr(p, (0, 1, 2), mdf[c])[c] == pytest.approx(odds, rel=1e-9)
    assert mdf[0] > est.settings.airspeed_hypothesis.floor + 1e-12
    Sv = np.array([est.parts.airspeed.dmae.innovations()["S_nf"][0], 1.0, 1.0])  # its own airspeed innovation variance
    assert llr(pv, (0,), mdf[0], Sv)[0] == pytest.approx(math.log(pv.p_max / (1 - pv.p_max)), rel=1e-9)
    assert llr(p, (0, 1, 2), mdf[0])[0] < odds
    e = [p for k, p in outs if k == "estimate"][-1]
    assert set(e["mdf"]) == {"V", "alpha", "beta"} and all(v > 0 for v in e["mdf"].values())


def test_airspeed_hypothesis_isolates_a_step_at_onset() -> None:
    """+3 m/s on a vane vehicle in light turbulence: the airspeed hypothesis wins once, at onset,
    and the alert is raised after the 0.2 s confirmation, for the airspeed alone, with the bias and
    the airspeed hypothesis's fault probability; the estimates publish its bias for the airspeed."""
    est, outs = run(uav_samples(40.0, airspeed_bias=(20.0, 40.0, 3.0)))
    raised = [p for k, p in outs if k == "alert" and p["state"] == "raised"]
    assert [a["sensor"] for a in raised] == ["airspeed"]
    assert 120.0 < raised[0]["t_boot"] <= 120.5
    assert raised[0]["bias"] == pytest.approx(3.0, abs=1.0) and raised[0]["kind"] == "bias"
    assert raised[0]["p_fault"] > 0.99
    late = [p for k, p in outs if k == "estimate" and 125.0 <= p["t_boot"] <= 135.0]
    assert late and all(p["f_weighted"]["V"] == pytest.approx(3.0, abs=1.0) for p in late)
    assert est.counters.extra["airspeed_onsets"] == 1
    assert "airspeed_rearms" not in est.counters.extra


def test_airspeed_hypothesis_keeps_time_while_the_pitot_is_stuck() -> None:
    """A frozen airspeed is not fused, so the airspeed hypothesis gets no airspeed sample for 20 s:
    it predicts on its own every ``airspeed_hypothesis_max_dt_s`` instead of one 20-s step."""
    est, _ = run(uav_samples(40.0, stuck_from=20.0))
    assert est.counters.numerical_failures == 0 and est.counters.resets == 0
    hyp, max_dt = est.parts.airspeed, est.settings.airspeed_hypothesis.max_dt_s
    assert hyp is not None
    assert hyp.dmae.t == pytest.approx(est.parts.main.dmae.t, abs=max_dt)
    assert hyp.dmae.counters["predictions"] >= 20.0 / max_dt


def test_airspeed_hypothesis_rearms_when_it_wins_without_a_significant_bias() -> None:
    """Winning with a bias under the floor is taken for a gust: after ``airspeed_hypothesis_rearm_s``
    the hypothesis returns to no-fault from the main filter's state instead of locking in."""
    est, outs = run(uav_samples(40.0, airspeed_bias=(20.0, 40.0, 3.0)), airspeed_hypothesis=AirspeedHypothesisSettings(floor=5.0))
    assert not [p for k, p in outs if k == "alert" and p["state"] == "raised"]
    assert est.counters.extra["airspeed_rearms"] >= 1
    status = [p for k, p in outs if k == "status"][-1]
    assert status["counters"]["airspeed_rearms"] == est.counters.extra["airspeed_rearms"]
    assert est.parts.airspeed.dmae.t == pytest.approx(est.parts.main.dmae.t, abs=0.2)
    est_off, _ = run(uav_samples(5.0), airspeed_hypothesis=False)
    assert est_off.parts.airspeed is None


def test_alert_tracker_confirms_and_clears_without_flicker() -> None:
    tr = AlertTracker(AlertSettings(confirm_s=0.2, clear_s=1.0))
    floors = AlertSettings().floors()

    def update(t: float, fault: bool, f, s, p: float) -> list[dict]:  # the main model's isolation, then the tracker
        return tr.update(t, isolate(fault, f, s, 3.0, floors), [p] * 3)

    f = np.array([5.0, 0.0, 0.0])
    s = np.array([0.3, 0.01, 0.01])
    ev = []
    t = 0.0
    for _ in range(3):  # 0.1 s blips shorter than the confirmation time
        ev += update(t, True, f, s, 0.9)
        ev += update(t + 0.1, False, f, s, 0.1)
        t += 0.2
    assert ev == []
    for k in range(4):
        ev += update(10.0 + 0.1 * k, True, f, s, 0.9)
    assert [e["state"] for e in ev] == ["raised"] and ev[0]["t_boot"] == pytest.approx(10.2)
    for k in range(9):  # absent for 0.8 s, then back: same fault, no new event
        ev += update(10.4 + 0.1 * k, False, f, s, 0.1)
    ev += update(11.3, True, f, s, 0.9)
    assert len(ev) == 1
    for k in range(12):
        ev += update(11.4 + 0.1 * k, False, f, s, 0.1)
    assert [e["state"] for e in ev] == ["raised", "cleared"]
    assert ev[1]["bias"] == pytest.approx(5.0)
    # isolation: a fault flag with an insignificant estimate is not a sensor alert
    assert update(20.0, True, np.array([0.5, 0.0, 0.0]), s, 0.9) == []


def _flight(seed: int, *faults, duration: float = 300.0):
    """Samples of a simulated MAVLink flight (light turbulence, manoeuvres)."""
    from uavfdd import evaluate as E

    return E.simulate_samples(E.Scenario("t", "step", "light", duration, seed, tuple(faults)))[1]


def _alerts(samples, **kw) -> list[tuple[str, str, float, float]]:
    """(sensor, state, time, bias in m/s or deg) of every alert of a dmae-uav run."""
    from uavfdd import evaluate as E

    r = E.run_estimator(samples, "dmae-uav", "uav", settings=estimator_settings(**kw))
    return [(a["sensor"], a["state"], round(a["t_boot"], 1),
             round(a["bias"] if a["sensor"] == "airspeed" else math.degrees(a["bias"]), 2)) for a in r.alerts]


def test_a_healthy_vane_does_not_join_a_long_fault_late() -> None:
    """A +4° AoA fault of 180 s. The main model holds its fault hypothesis throughout, and its
    estimate of the healthy sideslip wanders. With ``late_join`` the sideslip, not a candidate at the
    onset and below its minimum detectable fault, stays quiet: one AoA alert, raised at the onset and
    cleared at the end. Without it, sideslip alerts of about +1° come late in the fault on some
    flights (this one raised one at 202 s, or three from 112 s into the fault, depending on the last
    bits of the arithmetic); any that come are late and small."""
    from uavfdd.sim.faults import Fault

    samples = _flight(535356, Fault("aoa", "bias", 60.0, 240.0, math.radians(4.0)))
    on, off = _alerts(samples), _alerts(samples, late_join=False)
    assert [a[:2] for a in on] == [("aoa", "raised"), ("aoa", "cleared")]
    assert 90.0 <= on[0][2] <= 90.5 and 270.5 <= on[1][2] <= 271.5 and on[0][3] == pytest.approx(4.0, abs=0.6)
    late = [a for a in off if a[0] == "sideslip" and a[1] == "raised"]
    assert all(t > 150.0 and 0.5 <= b <= 1.5 for _, _, t, b in late)
    assert [a for a in off if a[0] == "aoa"] == [a for a in on if a[0] == "aoa"]


def test_a_vane_fault_during_a_long_airspeed_fault_is_seen_at_its_onset() -> None:
    """A +5° AoA fault at 150–200 s inside a −4 m/s airspeed fault at 60–240 s (three flights: each
    sign of the airspeed fault, and a −4° sideslip fault instead). With ``main_vanes_only`` the main
    model, whose fault the airspeed alone explained, went back to no-fault at the airspeed onset, so
    the vane fault meets a fresh prior: raised at its onset with its size, cleared at its end. When
    the main model instead holds the airspeed fault (off), its fault filter has no prior left for
    the vane: missed, or only its end raised (as a fault of the opposite sign) and held."""
    from uavfdd.sim.faults import Fault

    d = math.radians
    for seed, air, vane, size in ((525266, -4.0, "aoa", 5.0), (525255, 4.0, "aoa", 5.0),
                                  (525262, -4.0, "sideslip", -4.0)):
        samples = _flight(seed, Fault("airspeed", "bias", 60.0, 240.0, air), Fault(vane, "bias", 150.0, 200.0, d(size)))
        on = [a for a in _alerts(samples) if a[0] == vane]
        assert [a[1:3] for a in on] == [("raised", 180.2), ("cleared", 231.0)]
        assert on[0][3] == pytest.approx(size, abs=0.6)
        off = [a for a in _alerts(samples, main_vanes_only=False) if a[0] == vane]
        assert not any(st == "raised" and 180.0 <= t <= 181.0 for _, st, t, _ in off)


def test_late_joiners_need_their_minimum_detectable_fault() -> None:
    """The rule itself: within ``late_join_s`` of the main model's fault onset any significant
    channel is a candidate (and stays one); afterwards a new one only with ``|f̂| ≥ MDF``; a new
    fault episode starts the window again."""
    late = LateJoin(LateJoinSettings(), (0, 1, 2), 3.0, AlertSettings().floors())

    def admit(t: float, fault: bool, f: list[float], fs: list[float], mdf: list[float]) -> list[float]:
        return late.admit(t, fault, f, fs, mdf, idle=lambda c: True)

    d = math.radians
    fs, mdf = [0.1, d(0.1), d(0.1)], [2.0, d(2.6), d(2.6)]
    f = [3.0, d(1.0), d(1.0)]
    assert admit(10.0, True, [3.0, d(1.0), 0.0], fs, mdf) == [3.0, d(1.0), 0.0]  # onset: AoA joins
    out = admit(12.0, True, f, fs, mdf)  # 2 s later: sideslip may not join at 1°
    assert out[:2] == f[:2] and math.isnan(out[2])
    assert admit(13.0, True, [3.0, d(1.0), d(3.0)], fs, mdf)[2] == d(3.0)  # above its MDF
    assert admit(14.0, True, f, fs, mdf) == f  # and it stays a candidate
    assert admit(15.0, False, f, fs, mdf) == f  # no fault: nothing to filter
    assert admit(16.0, True, f, fs, mdf) == f  # a new episode: its window
    assert admit(17.5, True, f, fs, mdf) == f  # both joined within it
    assert math.isnan(admit(17.6, True, [3.0, d(1.0), float("nan")], fs, mdf)[2])  # NaN stays NaN
