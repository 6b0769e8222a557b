"""``uavfdd benchmark``: a folder of simulated logs with truth files, every method, one table; and the
per-fault-class table it shares with ``uavfdd evaluate``."""

from __future__ import annotations

import csv
import io
import json
import math

import pytest

from uavfdd.benchmark import (
    ALL_FLIGHTS,
    BenchmarkError,
    BenchmarkSettings,
    airborne_spans,
    benchmark,
    class_table,
    fault_free_hours,
    find_flights,
    size_at_detection,
)
from uavfdd.channels import DEG_TO_RAD
from uavfdd.cli import main
from uavfdd.evaluate import EvaluateSettings, Scenario, evaluate
from uavfdd.samples import Airspeed, Heartbeat
from uavfdd.sim.faults import Fault
from uavfdd.sim.vehicle import SimSettings, simulate


def test_size_at_detection_and_the_class_table_of_hand_made_rows() -> None:
    assert size_at_detection("bias", -3.0, 0.2) == 3.0 and size_at_detection("bias", 3.0, None) is None
    assert size_at_detection("ramp", -0.1, 25.0) == pytest.approx(2.5) and size_at_detection("stuck", 0.0, 1.0) is None

    def f(sensor: str, kind: str, mag: float, delay: float | None) -> dict:
        return {"sensor": sensor, "kind": kind, "magnitude": mag, "detected": delay is not None, "delay_s": delay}

    rows = [
        {"method": "a", "per_fault": [f("airspeed", "bias", 3.0, None), f("airspeed", "bias", -6.0, 1.0)],
         "false_alarms": 1, "fault_free_h": 0.5},
        {"method": "a", "per_fault": [f("airspeed", "bias", 10.0, 3.0), f("aoa", "bias", 2 * DEG_TO_RAD, 0.2)],
         "false_alarms": 2, "fault_free_h": 1.5},
        {"method": "a", "per_fault": [], "false_alarms": None, "error": "boom"},
        {"method": "b", "per_fault": [f("airspeed", "ramp", -0.1, 30.0)], "false_alarms": 0, "fault_free_s": 3600.0},
    ]
    t = {(e["method"], e["class"]): e for e in class_table(rows, ["a", "b"])}
    a = t[("a", "airspeed bias")]
    assert (a["faults"], a["detected"], a["median_delay_s"], a["min_size_detected"], a["unit"]) == (3, 2, 2.0, 6.0, "m/s")
    assert t[("a", "aoa bias")]["min_size_detected"] == pytest.approx(2.0) and t[("a", "aoa bias")]["unit"] == "deg"
    assert t[("a", ALL_FLIGHTS)]["false_alarms_per_h"] == pytest.approx(3 / 2.0) and t[("a", ALL_FLIGHTS)]["errors"] == 1
    assert t[("b", "airspeed ramp")]["min_size_detected"] == pytest.approx(3.0)
    assert t[("b", ALL_FLIGHTS)]["fault_free_h"] == 1.0 and ("b", "airspeed bias") not in t


def test_airborne_time_is_the_shared_rule_on_the_measured_airspeed() -> None:
    samples = [Heartbeat(0.0, 1, 1, 3, True)]
    samples += [Airspeed(0.1 * k, 1, 5.0 if k < 100 else 20.0) for k in range(600)]  # airborne from 10 s
    samples += [Heartbeat(60.0, 1, 1, 3, False)] + [Airspeed(65.0 + 0.1 * k, 1, 20.0) for k in range(100)]
    spans = airborne_spans(samples, 8.0, True)
    assert len(spans) == 1 and spans[0][0] == pytest.approx(10.0) and spans[0][1] == pytest.approx(59.9)
    faults = [{"t_on": 20.0, "t_off": 30.0}]
    assert fault_free_hours(spans, faults) * 3600 == pytest.approx(49.9 - 12.0)
    assert len(airborne_spans(samples, 8.0, False)) == 2  # the disarmed stretch counts without the heartbeat rule


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory):
    d = tmp_path_factory.mktemp("flights")
    step = (Fault("airspeed", "bias", 40.0, 70.0, 10.0),)
    for name, faults, seed in (("step10", step, 3), ("free", (), 4)):
        simulate(SimSettings(profile="uav", turbulence="light", duration=90.0, seed=seed, faults=faults,
                             manoeuvres=True, out=str(d / f"{name}.tlog")))
    (d / "notruth.tlog").write_bytes((d / "free.tlog").read_bytes())
    return d


def test_benchmark_runs_every_method_on_every_flight_and_writes_one_table(flights, tmp_path) -> None:
    found, notes = find_flights(flights)
    assert [p.name for p, _ in found] == ["free.tlog", "step10.tlog"] and "notruth.tlog" in notes[0]
    out = tmp_path / "b"
    doc = benchmark(BenchmarkSettings(str(flights), str(out), ("px4", "ardupilot")))
    assert json.loads((out / "benchmark.json").read_text()) == doc
    rows = doc["rows"]
    assert [(r["flight"], r["method"]) for r in rows] == [("free", "px4"), ("free", "ardupilot"),
                                                          ("step10", "px4"), ("step10", "ardupilot")]
    assert all(r["error"] is None and r["estimator_errors"] == 0 for r in rows)
    # the same airborne fault-free time for every method on a flight: the shared rule
    assert rows[0]["fault_free_h"] == rows[1]["fault_free_h"] and rows[0]["fault_free_h"] * 3600 > 60.0
    # a 10 m/s step is far above both autopilots' thresholds: both detect it, PX4 about its 2 s + 1 s
    # after the onset (light turbulence moves the innovation), ArduPilot on its 22nd check of 0.3 s
    for r in rows[2:]:
        (p,) = r["per_fault"]
        assert p["detected"] and p["size_at_detection"] == 10.0
    px4, ap = rows[2]["per_fault"][0]["delay_s"], rows[3]["per_fault"][0]["delay_s"]
    assert 2.0 < px4 <= 4.0 and 21 * 0.3 - 1e-6 <= ap <= 22 * 0.3 + 0.5
    table = list(csv.DictReader(io.StringIO((out / "benchmark.csv").read_text())))
    assert [(r["method"], r["class"]) for r in table] == [("px4", "airspeed bias"), ("px4", ALL_FLIGHTS),
                                                           ("ardupilot", "airspeed bias"), ("ardupilot", ALL_FLIGHTS)]
    assert table[0]["detected"] == "1" and float(table[0]["min_size_detected"]) == 10.0
    md = (out / "benchmark.md").read_text()
    assert "| fault class | `px4` | `ardupilot` |" in md and "| airspeed bias | 1/1 ·" in md and "notruth" in md


def test_benchmark_cli_and_bad_input(flights, tmp_path, capsys) -> None:
    assert main(["benchmark", str(flights), "--out", str(tmp_path / "c"), "--method", "px4", "--no-progress"]) == 0
    assert "| airspeed bias | 1/1" in capsys.readouterr().out
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["benchmark", str(empty), "--out", str(tmp_path / "d"), "--no-progress"]) == 2
    assert "no log" in capsys.readouterr().err
    with pytest.raises(BenchmarkError, match="nope"):
        benchmark(BenchmarkSettings(str(flights), str(tmp_path / "e"), ("nope",)))
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "x.tlog").write_bytes(b"\xfe\x09garbage")
    (bad / "x.truth.json").write_text("{not json")
    doc = benchmark(BenchmarkSettings(str(bad), str(tmp_path / "f"), ("px4",)))
    assert doc["rows"][0]["error"] and doc["table"][-1]["errors"] == 1


def test_evaluate_gains_the_baselines_rows_and_the_per_class_table(tmp_path) -> None:
    sc = (Scenario("light/step12", "step", "light", 100.0, 21, (Fault("airspeed", "bias", 40.0, 80.0, 12.0),),
                   label="airspeed +12 m/s step"),)
    doc = evaluate(EvaluateSettings(out=str(tmp_path / "e"), methods=("px4", "ardupilot"), jobs=1, scenarios=sc))
    assert [r["method"] for r in doc["rows"]] == ["px4", "ardupilot"]
    assert all(r["error"] is None and r["detected"] == 1 for r in doc["rows"])
    cls = {(e["method"], e["class"]): e for e in doc["classes"]}
    assert cls[("px4", "airspeed bias")]["detected"] == 1 and cls[("ardupilot", "airspeed bias")]["min_size_detected"] == 12.0
    assert math.isfinite(cls[("px4", ALL_FLIGHTS)]["fault_free_h"])
    md = (tmp_path / "e" / "evaluation.md").read_text()
    assert "## Per fault class" in md and "| airspeed bias | 1/1 ·" in md
