"""Fault injection: exact effect of each kind, parsing round trips, schedules, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uavfdd.channels import DEG_TO_RAD as DEG
from uavfdd.sim.faults import (
    Fault,
    FaultSpecError,
    apply_channel,
    apply_faults,
    fault_vector,
    load_schedule,
    paper_schedule,
    parse_fault,
    schedule_to_json,
)

T = np.arange(0, 10.0, 0.5)  # 0, 0.5, …, 9.5


def _y():
    rng = np.random.default_rng(0)
    return np.column_stack([20 + rng.standard_normal(T.size), 0.05 + 0.01 * rng.standard_normal(T.size), 0.01 * rng.standard_normal(T.size)])


def test_bias_exact():
    y = _y()
    out = apply_faults(T, y, [Fault("airspeed", "bias", 2.0, 4.0, 5.0)], np.random.default_rng(1))
    on = (T >= 2.0) & (T < 4.0)
    np.testing.assert_array_equal(out[on, 0], y[on, 0] + 5.0)
    np.testing.assert_array_equal(out[~on, 0], y[~on, 0])
    np.testing.assert_array_equal(out[:, 1:], y[:, 1:])
    assert on.sum() == 4


def test_ramp_exact():
    y = _y()
    out = apply_faults(T, y, [Fault("aoa", "ramp", 3.0, 6.0, 0.1 * DEG)], np.random.default_rng(1))
    on = (T >= 3.0) & (T < 6.0)
    np.testing.assert_allclose(out[on, 1], y[on, 1] + 0.1 * DEG * (T[on] - 3.0), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(out[~on, 1], y[~on, 1])


def test_stuck_holds_value_at_onset():
    y = _y()
    out = apply_faults(T, y, [Fault("sideslip", "stuck", 2.2, 5.0)], np.random.default_rng(1))
    on = (T >= 2.2) & (T < 5.0)
    first = np.argmax(on)  # t = 2.5
    assert T[first] == 2.5
    np.testing.assert_array_equal(out[on, 2], y[first, 2])
    np.testing.assert_array_equal(out[~on, 2], y[~on, 2])


def test_noise_statistics():
    # 100 000 active samples: extra std 2.0 within 4 SE (≈ 0.9 %) → 1 %.
    t = np.arange(200_000) * 0.01
    y = np.zeros((t.size, 3))
    out = apply_faults(t, y, [Fault("airspeed", "noise", 500.0, 1500.0, 2.0)], np.random.default_rng(5))
    on = (t >= 500.0) & (t < 1500.0)
    assert out[on, 0].std() == pytest.approx(2.0, rel=0.01)
    assert np.all(out[~on] == 0)


def test_faults_apply_in_order_and_per_channel():
    y = _y()
    faults = [Fault("airspeed", "bias", 0.0, 10.0, 1.0), Fault("airspeed", "stuck", 5.0, 7.0)]
    out = apply_channel(T, y[:, 0], "airspeed", faults, np.random.default_rng(0))
    np.testing.assert_array_equal(out[(T >= 5) & (T < 7)], np.full(4, y[T == 5.0, 0][0] + 1.0))
    np.testing.assert_array_equal(out[T < 5], y[T < 5, 0] + 1.0)
    with pytest.raises(ValueError):
        apply_channel(T, y[:3, 0], "airspeed", faults, np.random.default_rng(0))
    with pytest.raises(ValueError):
        apply_faults(T, y[:, :2], faults, np.random.default_rng(0))


def test_fault_vector():
    f = fault_vector(T, [Fault("airspeed", "bias", 1.0, 2.0, 4.0), Fault("aoa", "ramp", 0.0, 1.0, 2.0)])
    assert f[T == 1.0, 0] == 4.0 and f[T == 2.0, 0] == 0.0
    assert f[T == 0.5, 1] == 1.0 and f[T == 1.0, 1] == 0.0


def test_parse_degrees_and_round_trip():
    f = parse_fault("aoa:bias:80:95:3")
    assert f == Fault("aoa", "bias", 80.0, 95.0, 3 * DEG)
    g = parse_fault("airspeed:bias:40:60:4")
    assert g.magnitude == 4.0
    assert parse_fault("sideslip:stuck:1:2") == Fault("sideslip", "stuck", 1.0, 2.0, 0.0)
    for spec in ("aoa:ramp:10:20:0.5", "airspeed:noise:1:2.5:1.5", "sideslip:bias:0:9:-2"):
        h = parse_fault(spec)
        back = parse_fault(h.to_spec())
        assert (back.sensor, back.kind, back.t_on, back.t_off) == (h.sensor, h.kind, h.t_on, h.t_off)
        assert back.magnitude == pytest.approx(h.magnitude, rel=1e-11)


@pytest.mark.parametrize(
    "spec",
    ["airspeed:bias:10:20", "pitot:bias:1:2:3", "aoa:drift:1:2:3", "aoa:bias:5:2:1", "aoa:bias:a:2:1", "airspeed:noise:1:2:-1", ""],
)
def test_bad_specs(spec):
    with pytest.raises(FaultSpecError):
        parse_fault(spec)


def test_schedule_file_round_trip(tmp_path):
    faults = paper_schedule("simultaneous") + [Fault("aoa", "stuck", 70.0, float("inf"))]
    p = tmp_path / "sched.json"
    p.write_text(json.dumps(schedule_to_json(faults)))
    assert json.loads(p.read_text())["faults"][-1]["t_off"] is None
    assert load_schedule(p) == faults
    (tmp_path / "bad.json").write_text('{"faults": [{"sensor": "aoa", "kind": "bias", "t_on": 1}]}')
    with pytest.raises(FaultSpecError):
        load_schedule(tmp_path / "bad.json")
    (tmp_path / "bad2.json").write_text("{not json")
    with pytest.raises(FaultSpecError):
        load_schedule(tmp_path / "bad2.json")
    with pytest.raises(FaultSpecError):
        load_schedule(tmp_path / "missing.json")


def test_paper_schedules():
    c = paper_schedule("consecutive")
    assert [(f.sensor, f.t_on, f.t_off) for f in c] == [("airspeed", 10, 20), ("aoa", 30, 40), ("sideslip", 50, 60)]
    assert c[1].magnitude == pytest.approx(np.radians(2.0))
    s = paper_schedule("simultaneous")
    assert len(s) == 6 and s[0].magnitude == 3.0 and s[3].magnitude == -3.0
    with pytest.raises(FaultSpecError):
        paper_schedule("random")
