"""What the estimator itself adds to the latency of many vehicles: its periodic work and its queue.

    python tools/bench_stalls.py                      # 10 vehicles, 120 s each
    python tools/bench_stalls.py --vehicles 10 30 50 --seconds 120 --json

No link, no sinks, no threads: the N simulated small UAVs of ``tools/bench_fleet.py`` (each its own
system id and seed, light turbulence, vehicle ``k`` shifted by ``(k − 1)/N`` of an IMU period) are
decoded once, in the order they are sent, and fed through one :class:`~uavfdd.estimator.fleet.Fleet`, one
sample at a time, each call timed. Reported:

- ``jobs``: the periodic work that decides nothing, per call (mean, p99, max in ms): a sensor refit
  (:meth:`SensorLearner.fit`), the sag check's refit, the altimeter check's look, the wind triangle's
  re-seed test, a status; each runs between epochs, so its cost is how long the next vehicle waits;
- ``calls over 1 ms`` and the estimator's busy share of one core;
- ``queue latency``: a single server fed at the send times with the measured costs, from a sample's
  arrival to the end of the call that produced its estimate (p50 / p99 / max, ms; the first 10 s left
  out): what the estimator alone would make of ``bench_fleet.py``'s epoch latency, the pipe, the sinks
  and the interpreter lock's turns left out.

The jobs are timed by wrapping the methods of this process's classes; nothing else is changed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench_fleet import IMU_PERIOD_S, fleet_frames  # noqa: E402  (tools/, beside this script)

from uavfdd.estimator import altimeter, online, sag, sensors, wind  # noqa: E402
from uavfdd.estimator.fleet import Fleet  # noqa: E402
from uavfdd.estimator.settings import EstimatorSettings  # noqa: E402
from uavfdd.ingest import BytesSource, Ingester, IngestSettings  # noqa: E402
from uavfdd.samples import RawMessage  # noqa: E402

SKIP_S = 10.0
"""s of the run left out of the latency (the estimators start)."""
JOBS = {
    "sensor refit": (sensors.SensorLearner, "fit"),
    "sag refit": (sag.SagCheck, "refit"),
    "altimeter look": (altimeter.AltimeterCheck, "look"),
    "wind re-seed test": (wind.WindTriangle, "_check_fit"),
    "status": (online.VehicleEstimator, "status"),
}
"""The periodic jobs timed: name → (class, method)."""


def fleet_samples(n: int, seconds: float) -> list[tuple[float, Any]]:
    """``(send time, sample)`` of ``n`` simulated vehicles: ``bench_fleet.py``'s frames, decoded in the
    order they are sent (a sample's send time is its vehicle time plus its vehicle's shift)."""
    data = b"".join(frame for _, _, _, frame in fleet_frames(n, seconds))
    return [(s.t + (s.sysid - 1) / n * IMU_PERIOD_S, s)
            for s in Ingester(IngestSettings()).samples(BytesSource(data, chunk=65536))
            if not isinstance(s, RawMessage) and hasattr(s, "t")]


def timed_jobs() -> tuple[dict[str, list[float]], Callable[[], None]]:
    """Wrap the jobs' methods to record each call's ms; returns the records and an undo."""
    times: dict[str, list[float]] = defaultdict(list)
    saved = []
    for name, (cls, attr) in JOBS.items():
        f = getattr(cls, attr)
        saved.append((cls, attr, f))

        def timed(*a: Any, _f: Callable[..., Any] = f, _name: str = name, **k: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return _f(*a, **k)
            finally:
                times[_name].append((time.perf_counter() - t0) * 1e3)

        setattr(cls, attr, timed)

    def undo() -> None:
        for cls, attr, f in saved:
            setattr(cls, attr, f)

    return times, undo


def run(n: int, seconds: float) -> dict[str, Any]:
    items = fleet_samples(n, seconds)
    settings = EstimatorSettings(profile="uav")
    warm = Fleet(settings)  # kernels loaded, caches warm
    for _, s in items[: len(items) // 10]:
        warm.feed(s)
    times, undo = timed_jobs()
    fleet = Fleet(settings)
    cost = np.empty(len(items))
    makes = np.zeros(len(items), dtype=bool)
    pc = time.perf_counter
    try:
        for i, (_, s) in enumerate(items):
            t0 = pc()
            _, outs = fleet.feed(s)
            cost[i] = pc() - t0
            makes[i] = any(kind == "estimate" for kind, _ in outs)
    finally:
        undo()
    arrive = np.array([a for a, _ in items])
    arrive -= arrive[0]
    done = np.empty_like(arrive)
    free = 0.0
    for i in range(arrive.size):  # one server: a call starts when it arrives and the last one is done
        free = max(arrive[i], free) + cost[i]
        done[i] = free
    keep = makes & (arrive > SKIP_S)
    lat = (done - arrive)[keep] * 1e3
    span = float(arrive[-1])
    return {
        "vehicles": n, "seconds": seconds, "samples": len(items), "busy_cores": float(cost.sum() / span),
        "calls_over_1ms": int(np.sum(cost > 1e-3)), "calls_over_1ms_per_s": float(np.sum(cost > 1e-3) / span),
        "queue_latency_ms": {"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
                             "max": float(lat.max())},
        "jobs": {k: {"calls": len(v), "mean_ms": float(np.mean(v)), "p99_ms": float(np.percentile(v, 99)),
                     "max_ms": float(np.max(v))} for k, v in times.items() if v},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vehicles", type=int, nargs="+", default=[10])
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    results = [run(n, a.seconds) for n in a.vehicles]
    if a.json:
        print(json.dumps(results, indent=2))
        return
    for r in results:
        q = r["queue_latency_ms"]
        print(f"{r['vehicles']} vehicles, {r['seconds']:g} s: {r['samples']:,} samples, estimator busy "
              f"{r['busy_cores']:.3f} cores, {r['calls_over_1ms']} calls over 1 ms "
              f"({r['calls_over_1ms_per_s']:.2f}/s); queue latency p50 {q['p50']:.2f} ms, p99 {q['p99']:.2f} ms, "
              f"max {q['max']:.2f} ms")
        for k, j in r["jobs"].items():
            print(f"  {k:18s} {j['calls']:6d} calls, mean {j['mean_ms']:.3f} ms, p99 {j['p99_ms']:.3f} ms, "
                  f"max {j['max_ms']:.3f} ms")


if __name__ == "__main__":
    main()
