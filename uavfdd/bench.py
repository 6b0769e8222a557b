"""Estimator throughput benchmark (``uavfdd bench``).

Measures, on one core:
- ``dmae_steps_per_s``: full DMAE-CA steps (both filters, the 9-state one included; prediction,
  update with all six channels, hypothesis update, adaptation, reinitialisation) through the
  compiled batch path, on the paper's 100 Hz flight in Table I case 3 turbulence;
- ``dmae_live_steps_per_s``: the same step driven one call at a time from Python, as the live
  monitor does;
- ``filterpy_ukf_steps_per_s``: filterpy's ``UnscentedKalmanFilter`` on the same 6-state model
  (same sigma-point parameters, same integrator), predict + update, as a reference point.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass

import numpy as np

from .estimator.core import Dmae
from .estimator.methods import get_method
from .estimator.model import wrap_angle
from .estimator.ukf import integrate


@dataclass(frozen=True)
class BenchResult:
    dmae_steps_per_s: float
    dmae_us_per_step: float
    dmae_live_steps_per_s: float
    filterpy_ukf_steps_per_s: float | None
    hour_at_100hz_s: float
    steps: int
    method: str
    cpu: str

    def as_dict(self) -> dict:
        return asdict(self)


def _flight(seconds: float, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from .sim.truth import PROFILES, generate_truth, measure

    prof = PROFILES["paper"]
    tr = generate_truth(prof, seconds, turbulence=(530.0, 2.0), seed=seed)
    um, y = measure(tr, prof, np.random.default_rng(seed))
    dt = np.diff(tr.t, prepend=tr.t[0])
    return dt, um, y


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return os.uname().machine


def _filterpy_rate(dt: np.ndarray, um: np.ndarray, y: np.ndarray, n: int) -> float | None:
    try:
        from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
    except ImportError:
        return None
    from .estimator.params import Q_REF, R_REF

    def fx(x: np.ndarray, h: float, u0: np.ndarray, u1: np.ndarray) -> np.ndarray:
        return integrate(x, u0, u1, h)

    def hx(x: np.ndarray) -> np.ndarray:
        return x

    pts = MerweScaledSigmaPoints(6, alpha=0.8, beta=2.0, kappa=0.0)
    ukf = UnscentedKalmanFilter(dim_x=6, dim_z=6, dt=0.01, fx=fx, hx=hx, points=pts,
                                residual_z=lambda a, b: np.r_[a[:5] - b[:5], wrap_angle(a[5] - b[5])])
    ukf.x = y[0].copy()
    ukf.P = np.eye(6)
    ukf.Q = np.diag(Q_REF) * 0.01
    ukf.R = np.diag(R_REF)
    n = min(n, len(dt) - 1)
    t0 = time.perf_counter()
    for k in range(1, n + 1):
        ukf.predict(dt=dt[k], u0=um[k - 1], u1=um[k])
        ukf.update(y[k])
    return n / (time.perf_counter() - t0)


def run_bench(seconds: float = 600.0, method: str = "dmae-ca", filterpy_steps: int = 3000,
              live_steps: int = 20000, seed: int = 0) -> BenchResult:
    """Time the estimator; ``seconds`` of 100 Hz flight go through the batch path."""
    dt, um, y = _flight(seconds, seed)
    est = Dmae(get_method(method).dmae_params())
    est.reset(y[0])
    est.run(dt[1:50], um[1:50], y[1:50])  # compile / load the cached kernel outside the timing
    est.reset(y[0])
    t0 = time.perf_counter()
    est.run(dt[1:], um[1:], y[1:])
    batch = (len(dt) - 1) / (time.perf_counter() - t0)

    est.reset(y[0])
    mask = np.ones(6, dtype=np.bool_)
    n_live = min(live_steps, len(dt) - 3)
    est.predict(um[1], dt[1], um[0])
    est.update(y[1], mask)
    est.decide()
    t0 = time.perf_counter()
    for k in range(2, n_live + 2):
        est.predict(um[k], dt[k], um[k - 1])
        est.update(y[k], mask)
        est.decide()
    live = n_live / (time.perf_counter() - t0)

    fp = _filterpy_rate(dt, um, y, filterpy_steps)
    return BenchResult(
        dmae_steps_per_s=batch,
        dmae_us_per_step=1e6 / batch,
        dmae_live_steps_per_s=live,
        filterpy_ukf_steps_per_s=fp,
        hour_at_100hz_s=360000.0 / batch,
        steps=len(dt) - 1,
        method=method,
        cpu=_cpu_name(),
    )


def format_result(r: BenchResult) -> str:
    lines = [
        f"DMAE ({r.method}, both filters, 9-state included), {r.steps} steps at 100 Hz on one core ({r.cpu}):",
        f"  batch    {r.dmae_steps_per_s:12,.0f} steps/s  ({r.dmae_us_per_step:.2f} µs/step; 1 h of 100 Hz in {r.hour_at_100hz_s:.2f} s)",
        f"  live     {r.dmae_live_steps_per_s:12,.0f} steps/s  (one Python call per predict/update/decide)",
    ]
    if r.filterpy_ukf_steps_per_s is not None:
        lines.append(f"  filterpy {r.filterpy_ukf_steps_per_s:12,.0f} steps/s  (UnscentedKalmanFilter, 6-state model only)")
    else:
        lines.append("  filterpy not installed: pip install filterpy")
    return "\n".join(lines)
