"""A decision is taken as soon as every input due at its time is in, not when a later sample arrives;
and it is the same decision as the one taken on the later sample (README, "The method")."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from uavfdd.estimator.epochs import Cadence, EpochClock
from uavfdd.estimator.online import VehicleEstimator
from uavfdd.estimator.settings import EstimatorSettings
from uavfdd.ingest import Ingester, open_source
from uavfdd.sim.faults import parse_fault
from uavfdd.sim.vehicle import SimSettings, simulate


def test_cadence_says_what_an_epoch_waits_for() -> None:
    c = Cadence()
    assert c.blocks(1.0) is False  # never seen: nothing to wait for
    c.note(1.00)
    assert c.blocks(1.05) is None  # seen, but its period is not known yet
    for t in (1.05, 1.10, 1.15):
        c.note(t)
    assert c.blocks(1.15) is False  # in
    assert c.blocks(1.20) is True  # due at 1.20 and not in yet
    assert c.blocks(1.175) is False  # not due between two samples
    assert c.blocks(1.40) is False  # three periods late: it has stopped, nothing to wait for
    c.note(0.5)  # time went back (a reboot): the cadence is learnt again
    assert c.times == [0.5]


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("epochs")
    out = {}
    for name, rates in (("vanes", ()), ("airspeed-only", (("AOA_SSA", 0.0),))):
        path = d / f"{name}.tlog"
        simulate(SimSettings(duration=90.0, seed=11, turbulence="moderate", rates=rates, out=str(path),
                             faults=(parse_fault("airspeed:bias:30:45:4"), parse_fault("aoa:bias:60:75:3"))))
        out[name] = path
    return out


def _run(path: Path, method: str) -> tuple[list[tuple[float, float]], list[tuple[str, dict[str, Any]]]]:
    """(time of the sample whose feed produced it, t_boot) of every estimate, and every output."""
    est = VehicleEstimator(1, EstimatorSettings(method=method))
    when, outputs = [], []
    for item in Ingester().samples(open_source(str(path))):
        for kind, payload in est.feed(item):
            outputs.append((kind, payload))
            if kind == "estimate":
                when.append((item.t, payload["t_boot"]))
    outputs += est.flush()
    return when, outputs


@pytest.mark.parametrize("method", ["dmae-uav", "dmae-ca"])
@pytest.mark.parametrize("flight", ["vanes", "airspeed-only"])
def test_decisions_are_taken_on_the_epochs_own_samples_and_unchanged(
        flights: dict[str, Path], method: str, flight: str, monkeypatch: pytest.MonkeyPatch) -> None:
    when, outputs = _run(flights[flight], method)
    assert len(when) > 500
    # every estimate comes out of the sample that completed its epoch: one with the epoch's own time
    # (to the last bit: the µs stamps of AOA_SSA and the ms stamps of the rest differ there)
    assert all(abs(t_sample - t_epoch) < 1e-9 for t_sample, t_epoch in when)
    # the same decisions as when each epoch waits for a later sample
    monkeypatch.setattr(EpochClock, "complete", lambda self: False)
    late_when, late_outputs = _run(flights[flight], method)
    assert all(t_sample > t_epoch + 1e-9 for t_sample, t_epoch in late_when)
    decided = [(k, p) for k, p in outputs if k in ("estimate", "alert")]
    assert decided == [(k, p) for k, p in late_outputs if k in ("estimate", "alert")]
    assert any(k == "alert" for k, _ in decided)
