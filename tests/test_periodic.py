"""Periodic work at each vehicle's own phase (:mod:`uavfdd.estimator.periodic`)."""

from __future__ import annotations

import numpy as np
import pytest

from uavfdd.estimator.periodic import PHASE_SPAN_S, Periodic, phase_of


def _due_times(p: Periodic, t: np.ndarray) -> list[float]:
    return [round(float(x), 6) for x in t if p.tick(float(x))]


def test_without_a_phase_it_falls_due_at_the_first_chance_then_every_period() -> None:
    t = 30.0 + np.arange(0, 400) * 0.1  # 40 s of 10 Hz chances
    assert _due_times(Periodic(10.0), t) == [30.0, 40.0, 50.0, 60.0]


def test_a_phase_delays_the_first_turn_by_its_share_of_the_period() -> None:
    t = 30.0 + np.arange(0, 400) * 0.1
    assert _due_times(Periodic(10.0, 0.25), t) == [32.5, 42.5, 52.5, 62.5]
    p = Periodic(2.0, 0.5)
    assert _due_times(p, np.arange(0, 50) * 0.1) == [1.0, 3.0]
    p.reset()  # a restart: a first chance again, at its phase
    assert _due_times(p, 100.0 + np.arange(0, 30) * 0.1) == [101.0]


def test_without_a_phase_it_is_the_rule_it_replaced() -> None:
    """Phase 0 against ``t − t_last ≥ period`` (``t_last = −inf`` at first and after a restart) on
    2,000 random chances (seed fixed): time going back, repeats, NaN and restarts included."""
    rng = np.random.default_rng(8)
    p, last = Periodic(2.0), -np.inf
    t = 0.0
    for _ in range(2000):
        u = rng.random()
        if u < 0.02:
            p.reset()
            last = -np.inf
            continue
        t = float("nan") if u < 0.04 else max(0.0, t + rng.normal(0.3, 0.5)) if not np.isnan(t) else 5.0
        want = t - last >= 2.0
        if want:
            last = t
        assert p.tick(t) == want


def test_a_long_period_waits_at_most_its_share_of_the_span() -> None:
    """A job of a 10¹² s period (one that runs once) is not put off by its period's share."""
    p = Periodic(1e12, 0.5)
    assert _due_times(p, np.arange(0, 200) * 0.1) == [round(0.5 * PHASE_SPAN_S, 6)]


def test_vehicle_one_has_no_phase_and_any_fleet_is_spread_evenly() -> None:
    """System id 1 runs as without phases; for 2 to 100 vehicles the turns split the period into gaps
    of at most three sizes, the largest at most φ² = 2.618 times the smallest (the three-distance
    theorem for steps of the golden ratio), so none is under 0.45 of an even share nor over 1.9."""
    assert phase_of(1) == 0.0
    for n in range(2, 101):
        p = np.sort([phase_of(k) for k in range(1, n + 1)])
        gaps = np.diff(np.r_[p, p[0] + 1.0])
        assert gaps.min() >= 0.45 / n and gaps.max() <= 1.9 / n, n
        assert gaps.max() / gaps.min() <= (1 + 5**0.5) ** 2 / 4 + 1e-9, n
    assert all(0.0 <= phase_of(k) < 1.0 for k in range(1, 256))


def _first_refits(sysid: int) -> tuple[list[float], float]:
    """Times a refit of the airspeed's sensor fell due, for a 60 s simulated flight sent as ``sysid``."""
    from uavfdd.estimator.online import VehicleEstimator
    from uavfdd.estimator.settings import EstimatorSettings
    from uavfdd.ingest import BytesSource, Ingester, IngestSettings
    from uavfdd.samples import RawMessage
    from uavfdd.sim.vehicle import SimSettings, build_flight, iter_messages

    flight = build_flight(SimSettings(profile="uav", duration=60.0, seed=3, sysid=sysid, turbulence="light"))
    data = b"".join(m.get_msgbuf() for _, m in iter_messages(flight))
    est = VehicleEstimator(sysid, EstimatorSettings(profile="uav"))
    due: list[float] = []
    for s in Ingester(IngestSettings()).samples(BytesSource(data, chunk=65536)):
        if isinstance(s, RawMessage):
            continue
        est.feed(s)
        d = est.sensors.learners[0].due if est.sensors is not None else None
        if d is not None and (not due or d != due[-1]):
            due.append(d)
    return due, est.settings.sensors.every_s


def test_each_vehicle_refits_at_its_phase() -> None:
    """The same flight sent as system ids 1, 2 and 7: every refit a period after the last; each
    vehicle's first one its phase of a period after vehicle 1's (a reading every 0.1 s)."""
    due1, every = _first_refits(1)
    assert len(due1) >= 3 and np.allclose(np.diff(due1), every, atol=0.11)
    for sysid in (2, 7):
        due, _ = _first_refits(sysid)
        assert np.allclose(np.diff(due), every, atol=0.11)
        assert due[0] - due1[0] == pytest.approx(phase_of(sysid) * every, abs=0.11)
