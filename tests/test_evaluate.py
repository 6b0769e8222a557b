"""Evaluation harness: extra metrics on hand-built alert lists, and a tiny set end to end."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest

from uavfdd.channels import DEG_TO_RAD as DEG
from uavfdd.cli import main
from uavfdd.estimator.methods import METHODS
from uavfdd.evaluate import (
    ADC_FAULT_FREE_MIN,
    AIRFRAME_SEED_OFFSET,
    TARGETS,
    EvaluateError,
    EvaluateSettings,
    Scenario,
    default_scenarios,
    delay_vs_threshold,
    evaluate,
    fault_free_seconds,
    isolation,
    ramp_accumulated,
    row_targets,
    simulate_samples,
    stuck_threshold_time,
    validate_methods,
)
from uavfdd.samples import Airspeed, AngleOfAttack, Sideslip
from uavfdd.sim.faults import Fault
from uavfdd.sim.vehicle import build_flight


def _raised(t: float, sensor: str) -> dict:
    return {"t_boot": t, "sensor": sensor, "state": "raised", "bias": 0.0, "bias_sigma": 0.1, "vehicle": "sys1"}


def _cleared(t: float, sensor: str) -> dict:
    return {**_raised(t, sensor), "state": "cleared"}


V_FAULT = [{"sensor": "airspeed", "kind": "bias", "t_on": 100.0, "t_off": 140.0, "bias": 3.0}]


# ---- isolation -------------------------------------------------------------------------------


def test_isolation_right_sensor_only():
    res = isolation(V_FAULT, [_raised(100.5, "airspeed"), _cleared(141.0, "airspeed")])
    assert res == {"per_fault": [{"isolated": True, "first_sensor": "airspeed", "wrong_sensor_alerts": 0}],
                   "isolated": True, "wrong_sensor_alerts": 0}


def test_isolation_other_sensor_during_window_is_wrong():
    res = isolation(V_FAULT, [_raised(100.5, "airspeed"), _raised(120.0, "aoa")])
    assert res["per_fault"][0] == {"isolated": False, "first_sensor": "airspeed", "wrong_sensor_alerts": 1}
    assert res["isolated"] is False and res["wrong_sensor_alerts"] == 1


def test_isolation_first_alert_for_other_sensor():
    res = isolation(V_FAULT, [_raised(100.2, "sideslip"), _raised(100.5, "airspeed")])
    assert res["per_fault"][0]["first_sensor"] == "sideslip"
    assert res["per_fault"][0]["isolated"] is False
    assert res["wrong_sensor_alerts"] == 1


def test_isolation_ignores_alerts_outside_window_and_cleared():
    alerts = [_raised(50.0, "aoa"), _cleared(99.0, "aoa"), _cleared(110.0, "sideslip"),
              _raised(139.9, "airspeed"), _raised(140.1, "aoa")]
    res = isolation(V_FAULT, alerts)
    assert res["isolated"] is True and res["wrong_sensor_alerts"] == 0
    assert res["per_fault"][0]["first_sensor"] == "airspeed"


def test_isolation_missed_and_no_faults():
    assert isolation(V_FAULT, [])["isolated"] is False
    assert isolation(V_FAULT, [_raised(120.0, "aoa")])["per_fault"][0] == {
        "isolated": False, "first_sensor": "aoa", "wrong_sensor_alerts": 1}
    assert isolation([], [_raised(1.0, "aoa")]) == {"per_fault": [], "isolated": False, "wrong_sensor_alerts": 0}


def test_isolation_simultaneous_faults():
    faults = [{"sensor": "airspeed", "t_on": 100.0, "t_off": 140.0},
              {"sensor": "aoa", "t_on": 100.0, "t_off": 140.0}]
    # AoA first is right for both faults (it is faulty), as long as each sensor is raised
    res = isolation(faults, [_raised(100.2, "aoa"), _raised(100.3, "airspeed")])
    assert [p["isolated"] for p in res["per_fault"]] == [True, True] and res["isolated"] is True
    # only AoA raised: the airspeed fault is missed, not isolated; a sideslip alert is wrong for both
    res = isolation(faults, [_raised(100.2, "aoa"), _raised(101.0, "sideslip")])
    assert [p["isolated"] for p in res["per_fault"]] == [False, False]
    assert [p["wrong_sensor_alerts"] for p in res["per_fault"]] == [1, 1]
    assert res["wrong_sensor_alerts"] == 1  # the same alert, counted once per flight


def test_isolation_sensor_faulty_at_alert_time_only():
    faults = [{"sensor": "airspeed", "t_on": 100.0, "t_off": 140.0},
              {"sensor": "aoa", "t_on": 120.0, "t_off": 130.0}]
    res = isolation(faults, [_raised(101.0, "airspeed"), _raised(110.0, "aoa"), _raised(121.0, "aoa")])
    # the AoA alert at 110 s comes before the AoA fault: wrong for the airspeed window
    assert res["per_fault"][0] == {"isolated": False, "first_sensor": "airspeed", "wrong_sensor_alerts": 1}
    assert res["per_fault"][1] == {"isolated": True, "first_sensor": "aoa", "wrong_sensor_alerts": 0}


# ---- ramp, stuck, fault-free time ------------------------------------------------------------


def test_ramp_accumulated_exact():
    assert ramp_accumulated(-0.1, 18.7) == pytest.approx(1.87, abs=1e-12)
    assert ramp_accumulated(0.25, 4.0) == 1.0
    assert ramp_accumulated(-0.1, None) is None
    assert ramp_accumulated(-0.1, -1.0) == 0.0


def test_stuck_threshold_time_exact():
    t = np.arange(200) / 10.0  # exact tenths
    x = 20.0 + 0.5 * t  # reaches 22.0 (2 m/s above a value held at 20.0) at t = 4.0 exactly
    assert stuck_threshold_time(t, x, 20.0, 2.0, 15.0, 2.0) == 4.0
    assert stuck_threshold_time(t, x, 20.0, 2.0, 4.0, 2.0) is None  # window ends before (t < t_off)
    assert stuck_threshold_time(t, x, 21.0, 2.0, 15.0, 2.0) == 6.0
    # decreasing truth: |x - held| counts both ways
    assert stuck_threshold_time(t, 30.0 - t, 27.0, 2.0, 15.0, 2.0) == 5.0
    # angles in rad: 2 deg
    a = np.radians(4.0) + np.radians(0.25) * t
    assert stuck_threshold_time(t, a, math.radians(4.0), 0.0, 20.0, 2.0 * DEG) == pytest.approx(8.0, abs=0.1 + 1e-9)
    assert delay_vs_threshold(7.5, 4.0) == 3.5
    assert delay_vs_threshold(3.0, 4.0) == -1.0
    assert delay_vs_threshold(None, 4.0) is None and delay_vs_threshold(3.0, None) is None
    with pytest.raises(ValueError):
        stuck_threshold_time(t, x[:-1], 20.0, 2.0, 15.0, 2.0)


def test_fault_free_seconds_union():
    faults = [{"t_on": 10.0, "t_off": 20.0}, {"t_on": 15.0, "t_off": 30.0}, {"t_on": 95.0, "t_off": 120.0}]
    # covered: [10, 32] and [95, 100] → 100 - 22 - 5
    assert fault_free_seconds(0.0, 100.0, faults, grace_s=2.0) == pytest.approx(73.0)
    assert fault_free_seconds(0.0, 100.0, []) == 100.0
    assert fault_free_seconds(50.0, 40.0, []) == 0.0


def _row(kind: str, turbulence: str = "moderate", per=None, false_alarms: int = 0) -> dict:
    return {"kind": kind, "turbulence": turbulence, "per_fault": per or [], "false_alarms": false_alarms, "error": None}


def _pf(**kw) -> dict:
    base = {"detected": True, "delay_s": 0.5, "isolated": True, "accumulated_at_detection": None,
            "t_threshold": None, "delay_vs_threshold_s": None}
    return {**base, **kw}


def test_row_targets_exact_limits():
    assert row_targets(_row("step", per=[_pf(delay_s=1.0)]))["step_1s"] is True
    assert row_targets(_row("step", per=[_pf(delay_s=1.01)]))["step_1s"] is False
    assert row_targets(_row("step", per=[_pf(isolated=False)]))["step_1s"] is False
    assert row_targets(_row("step", "severe", per=[_pf()]))["step_1s"] is None
    assert row_targets(_row("simultaneous", "light", per=[_pf(), _pf(detected=False, delay_s=None)]))["step_1s"] is False
    assert row_targets(_row("ramp", "severe", per=[_pf(accumulated_at_detection=2.99)]))["ramp_3ms"] is True
    assert row_targets(_row("ramp", per=[_pf(accumulated_at_detection=3.0)]))["ramp_3ms"] is False
    assert row_targets(_row("ramp", per=[_pf(detected=False)]))["ramp_3ms"] is False
    assert row_targets(_row("stuck", per=[_pf(t_threshold=10.0, delay_vs_threshold_s=3.0)]))["stuck_3s"] is True
    assert row_targets(_row("stuck", per=[_pf(t_threshold=10.0, delay_vs_threshold_s=3.2)]))["stuck_3s"] is False
    assert row_targets(_row("stuck", per=[_pf(t_threshold=None)]))["stuck_3s"] is None
    assert row_targets(_row("fault-free"))["no_false_alarm"] is True
    assert row_targets(_row("fault-free", false_alarms=1))["no_false_alarm"] is False
    t = row_targets(_row("fault-free"))
    assert set(t) == set(TARGETS) and sum(v is not None for v in t.values()) == 1



def test_row_targets_blockage_class_and_fault_ends():
    def blk(turb: str = "light", **kw) -> dict:
        return {**_row("blockage", turb, per=[_pf(**kw)]), "scenario": f"{turb}/airspeed_blocked_sitl"}

    # the blockage target needs an alert of the right class within 4.5 s, in light turbulence only
    assert row_targets(blk(class_delay_s=4.5))["blockage_4_5s"] is True
    assert row_targets(blk(class_delay_s=4.6))["blockage_4_5s"] is False
    assert row_targets(blk(class_delay_s=None, delay_s=1.0))["blockage_4_5s"] is False  # caught, but not named
    assert row_targets(blk("moderate", class_delay_s=1.0))["blockage_4_5s"] is None
    # every fault flight: no false alarm at a fault's end, no alert held past it
    assert row_targets(blk())["no_end_alert"] is True
    assert row_targets({**blk(), "false_alarms_at_end": 1})["no_end_alert"] is False
    assert row_targets({**_row("step", per=[_pf()]), "alerts_held": 1})["no_end_alert"] is False
    assert row_targets(_row("fault-free"))["no_end_alert"] is None


# ---- scenario set and settings ---------------------------------------------------------------


def test_default_scenarios_cover_every_level_kind_and_variant():
    sc = default_scenarios(6)
    assert len({s.id for s in sc}) == len(sc) and len({s.seed for s in sc}) == len(sc)
    assert sc == default_scenarios(6) and sc != default_scenarios(7)
    free = [s for s in sc if s.kind == "fault-free"]
    for level in ("light", "moderate", "severe"):
        mems = [s for s in free if s.turbulence == level and s.sensors == "mems"]
        assert sum(s.duration_s for s in mems if not s.airspeed_only) == 3600.0
        assert sum(s.duration_s for s in mems if s.airspeed_only) == 1200.0
        for sensors in ("adc", "adc-novane"):
            assert sum(s.duration_s for s in free if s.turbulence == level and s.sensors == sensors) == \
                ADC_FAULT_FREE_MIN * 60.0
        kinds = {(s.kind, s.airspeed_only) for s in sc if s.turbulence == level}
        assert {("step", False), ("simultaneous", False), ("ramp", False), ("stuck", False),
                ("step", True), ("ramp", True), ("stuck", True)} <= kinds
    ramp = next(s for s in sc if s.kind == "ramp")
    f = ramp.faults[0]
    assert f.magnitude == -0.1 and abs(f.magnitude) * (f.t_off - f.t_on) > 3.0 and f.t_off <= ramp.duration_s
    assert all(f.sensor == "airspeed" for s in sc if s.airspeed_only for f in s.faults)
    # the physical failures fly in every level and variant, each with the class an alert should name
    phys = {(s.id.split("/")[-1], s.turbulence, s.airspeed_only): s.expected_class for s in sc
            if s.kind in ("blockage", "icing")}
    assert len(phys) == 5 * 3 * 2 and set(phys.values()) == {"blockage", "icing"}
    assert all(f.kind in ("blocked", "trapped", "static", "icing") for s in sc if s.expected_class for f in s.faults)
    quick = default_scenarios(6, quick=True)
    assert {s.turbulence for s in quick} == {"moderate"}
    assert sum(s.duration_s for s in quick if s.kind == "fault-free" and s.sensors == "mems") == 1200.0
    assert {s.sensors for s in quick if s.kind == "fault-free"} == {"mems", "adc", "adc-novane"}


def test_methods_validated():
    assert validate_methods(()) == tuple(METHODS)
    assert validate_methods(["dmae"]) == ("dmae",)
    with pytest.raises(EvaluateError, match="nope"):
        validate_methods(["nope"])
    with pytest.raises(EvaluateError, match="duplicate"):
        validate_methods(["dmae", "dmae"])
    with pytest.raises(EvaluateError):
        Scenario("x", "ramp", "light", 60.0, 1, (Fault("aoa", "bias", 1.0, 2.0, 0.1),), airspeed_only=True)


def test_cli_rejects_unknown_method(tmp_path, capsys):
    assert main(["evaluate", "--method", "nope", "--out", str(tmp_path / "e"), "--no-progress"]) == 2
    assert "nope" in capsys.readouterr().err


def test_cli_only_flies_the_matching_scenarios_with_their_seeds(tmp_path, capsys):
    out = tmp_path / "e"
    assert main(["evaluate", "--method", "dmae-uav", "--only", "as-only/light/airspeed_blocked_sitl", "--out", str(out),
                 "--jobs", "1", "--no-progress"]) == 0
    doc = json.loads((out / "evaluation.json").read_text())
    want = next(s for s in default_scenarios(6) if s.id == "as-only/light/airspeed_blocked_sitl")
    assert [s["id"] for s in doc["settings"]["scenarios"]] == [want.id]
    assert doc["settings"]["scenarios"][0]["seed"] == want.seed
    assert main(["evaluate", "--only", "nothing/*", "--out", str(out), "--no-progress"]) == 2
    assert "no scenario" in capsys.readouterr().err


def test_airspeed_only_flight_has_no_vane_samples():
    sc = Scenario("as-only/x", "fault-free", "light", 8.0, 3, airspeed_only=True)
    _, samples, stats = simulate_samples(sc)
    assert not any(isinstance(s, (AngleOfAttack, Sideslip)) for s in samples)
    assert sum(isinstance(s, Airspeed) for s in samples) >= 70  # 10 Hz
    assert "AOA_SSA" not in stats["per_message"]


# ---- end to end ------------------------------------------------------------------------------


def test_tiny_set_end_to_end(tmp_path):
    stuck = Fault("airspeed", "stuck", 20.0, 55.0, 0.0)
    scenarios = (
        Scenario("moderate/stuck", "stuck", "moderate", 60.0, 11, (stuck,), label="airspeed stuck"),
        Scenario("as-only/light/free", "fault-free", "light", 40.0, 12, (), airspeed_only=True, label="fault-free"),
    )
    out = tmp_path / "eval"
    settings = EvaluateSettings(out=str(out), methods=("dmae", "dmae-ca"), jobs=2, scenarios=scenarios)
    doc = evaluate(settings)
    data = json.loads((out / "evaluation.json").read_text())
    assert data == doc
    rows = data["rows"]
    assert [(r["scenario"], r["method"]) for r in rows] == [
        ("moderate/stuck", "dmae"), ("moderate/stuck", "dmae-ca"),
        ("as-only/light/free", "dmae"), ("as-only/light/free", "dmae-ca")]
    for r in rows:
        assert r["error"] is None and r["estimator_errors"] == 0 and r["epochs"] > 0
        assert set(r["targets"]) == set(TARGETS)
    # the stuck reference from the truth: held value and first 2 m/s moment, same for both methods
    s0, s1 = rows[0]["per_fault"][0], rows[1]["per_fault"][0]
    assert s0["t_threshold"] == s1["t_threshold"] and s0["stuck_value"] == s1["stuck_value"]
    flight = build_flight(scenarios[0].sim_settings())
    t, v = flight.truth.t, flight.truth.x[:, 0]
    k_on = int(np.argmax(t >= 20.0))
    assert s0["stuck_value"] == float(flight.tas[k_on])
    assert s0["t_threshold"] is not None  # moderate turbulence moves the truth 2 m/s within 35 s (seed 11)
    k = int(np.argmin(np.abs(t + 30.0 - s0["t_threshold"])))  # boot clock = flight + 30 s
    assert abs(v[k] - s0["stuck_value"]) >= 2.0
    assert np.all(np.abs(v[k_on:k] - s0["stuck_value"]) < 2.0)
    assert rows[0]["targets"]["stuck_3s"] is not None
    # fault-free flight: time after the 5.5 s start-up, false alarms per hour consistent
    ff = rows[2]
    assert ff["fault_free_s"] == pytest.approx(40.0 - 5.5)
    assert ff["false_alarms_per_h"] == pytest.approx(ff["false_alarms"] / (34.5 / 3600.0))
    assert ff["targets"]["no_false_alarm"] == (ff["false_alarms"] == 0)
    # summary: one entry per method × variant and "all"
    summ = {(s["method"], s["variant"]): s for s in data["summary"]}
    assert set(summ) == {(m, v) for m in ("dmae", "dmae-ca") for v in ("vanes", "airspeed-only", "all")}
    assert summ[("dmae-ca", "all")]["worse_than_reference"] is None
    assert isinstance(summ[("dmae", "all")]["worse_than_reference"], list)
    assert summ[("dmae", "airspeed-only")]["fault_free_hours"] == pytest.approx(34.5 / 3600.0)
    md = (out / "evaluation.md").read_text()
    assert "| method | variant |" in md and "| scenario | turb. | method |" in md
    assert md.count("| airspeed stuck | moderate |") == 2 and md.count("| airspeed-only: fault-free | light |") == 2


# ---- airframes -------------------------------------------------------------------------------


def test_default_scenarios_are_unchanged_without_an_airframe():
    # ids, seeds, durations and kinds of the default sets exactly as on main before the airframe option
    # (80169ba: 144 flights, quick 46)
    for quick, n, digest in ((False, 144, "b4b3770b3887454cde26677db9e3ff14e3b76c261da570c09de00891dfc45dd5"),
                             (True, 46, "62d964c275befcfd5219c4d197d4e4b3cb62db50a779195d81e4f78e51545cce")):
        sc = default_scenarios(6, quick=quick)
        text = "\n".join(f"{s.id} {s.seed} {s.duration_s:g} {s.kind}" for s in sc)
        assert len(sc) == n and hashlib.sha256(text.encode()).hexdigest() == digest
        assert all(s.airframe == "kinematic" and s.sim_settings().airframe == "kinematic" for s in sc)
        assert sc == default_scenarios(6, quick=quick, airframes=("kinematic",)) == EvaluateSettings(quick=quick).scenario_set()


def test_each_airframe_flies_the_set_seeded_apart():
    kin = default_scenarios(6, quick=True)
    both = default_scenarios(6, quick=True, airframes=("kinematic", "linear"))
    assert both[:len(kin)] == kin
    lin = both[len(kin):]
    assert [s.id for s in lin] == [f"linear/{s.id}" for s in kin]
    assert [s.seed for s in lin] == [s.seed + AIRFRAME_SEED_OFFSET for s in kin]
    assert all(s.airframe == "linear" and s.sim_settings().airframe == "linear" for s in lin)
    assert len({s.seed for s in both}) == len(both)
    # the seeds do not depend on which airframes fly or in what order
    assert default_scenarios(6, quick=True, airframes=("linear",)) == lin
    assert default_scenarios(6, quick=True, airframes=("linear", "kinematic")) == lin + kin
    for bad in ((), ("jsbsim",), ("linear", "linear")):
        with pytest.raises(EvaluateError, match="airframes"):
            default_scenarios(airframes=bad)
        with pytest.raises(EvaluateError, match="airframes"):
            EvaluateSettings(airframes=bad)
    with pytest.raises(EvaluateError, match="airframe"):
        Scenario("x", "fault-free", "light", 10.0, 1, airframe="jsbsim")


def test_cli_airframe_chooses_the_set_and_only_matches_its_ids(tmp_path, monkeypatch):
    import uavfdd.evaluate as ev

    seen = []

    def fake(settings, progress=None):
        seen.append(settings)
        return {"summary": [], "classes": [],
                "settings": {"methods": [], "flights": 0, "flight_hours": 0.0, "wall_s": 0.0, "jobs": 1}}

    monkeypatch.setattr(ev, "evaluate", fake)
    out = str(tmp_path / "e")
    assert main(["evaluate", "--quick", "--out", out, "--no-progress"]) == 0
    assert seen[-1].airframes == ("kinematic",) and seen[-1].scenarios is None
    assert main(["evaluate", "--quick", "--airframe", "kinematic", "--airframe", "linear", "--only", "linear/*stuck",
                 "--out", out, "--no-progress"]) == 0
    chosen = seen[-1].scenarios
    assert chosen and all(s.id.startswith("linear/") and s.airframe == "linear" for s in chosen)
    by_id = {s.id: s for s in default_scenarios(6, quick=True)}
    assert all(s.seed == by_id[s.id.removeprefix("linear/")].seed + AIRFRAME_SEED_OFFSET for s in chosen)
    with pytest.raises(SystemExit):
        main(["evaluate", "--airframe", "jsbsim", "--out", out])


def test_two_airframes_end_to_end_are_summarised_apart(tmp_path):
    scenarios = (
        Scenario("light/free", "fault-free", "light", 30.0, 21, label="fault-free"),
        Scenario("linear/light/free", "fault-free", "light", 30.0, 21, label="fault-free", airframe="linear"),
    )
    out = tmp_path / "e"
    doc = evaluate(EvaluateSettings(out=str(out), methods=("dmae-uav",), jobs=1, scenarios=scenarios))
    assert doc["settings"]["airframes"] == ["kinematic", "linear"]
    assert [s["airframe"] for s in doc["settings"]["scenarios"]] == ["kinematic", "linear"]
    assert [r["airframe"] for r in doc["rows"]] == ["kinematic", "linear"] and not any(r["error"] for r in doc["rows"])
    assert {(s["airframe"], s["variant"]) for s in doc["summary"]} == {
        (a, v) for a in ("kinematic", "linear") for v in ("vanes", "all")}
    assert all(s["flights"] == 1 for s in doc["summary"])
    assert {e["airframe"] for e in doc["classes"]} == {"kinematic", "linear"}
    md = (out / "evaluation.md").read_text()
    assert "| dmae-uav | vanes, linear airframe |" in md and "| dmae-uav | vanes |" in md
    assert "linear airframe:" in md and "airframes `kinematic`, `linear`;" in md
