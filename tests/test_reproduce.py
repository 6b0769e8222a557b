"""The paper's Section IV findings, reproduced (fixed seeds; the reference simulation)."""

from __future__ import annotations

import json

import pytest

from uavfdd.reproduce import ReproduceSettings, reproduce, run_one


def test_adaptation_detects_every_fault_without_false_alarm_in_severe_turbulence() -> None:
    r = run_one(4, "consecutive", "dmae-ca").result
    assert [d["detected"] for d in r["detected"]] == [True, True, True]
    assert r["false_alarms"] == 0
    assert r["false_alarm_fraction"] == 0.0
    for d in r["detected"]:  # the bias is estimated: within 10 % of the injected value
        assert d["bias_est"] == pytest.approx(d["bias_true"], rel=0.10)


def test_without_adaptation_false_alarms_grow_with_intensity() -> None:
    """The baseline: raw p_af > p_nf on most fault-free steps in cases 3 and 4, not in case 1."""
    frac = {c: run_one(c, "simultaneous", "dmae").result["false_alarm_fraction"] for c in (1, 3, 4)}
    assert frac[1] < 0.01
    assert frac[3] > 0.5 and frac[4] > frac[3]


def test_reproduce_writes_results_json_one_scored_run_each(tmp_path) -> None:
    doc = reproduce(ReproduceSettings(out=str(tmp_path), cases=(1,), scenarios=("simultaneous",),
                                      methods=("dmae-ca",), figures=True))
    on_disk = json.loads((tmp_path / "results.json").read_text())
    assert on_disk["runs"] == doc["runs"]
    run = on_disk["runs"][0]
    assert {"case", "faults", "method", "injected", "detected", "false_alarms", "false_alarm_fraction",
            "rmse_f_weighted"} <= set(run)
    assert run["injected"][0] == {"sensor": "airspeed", "kind": "bias", "t_on": 10.0, "t_off": 20.0, "bias": 3.0}
    assert all(d["detected"] for d in run["detected"])
    assert (tmp_path / "case1_simultaneous_dmae-ca.png").stat().st_size > 10_000
