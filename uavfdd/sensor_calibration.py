"""``uavfdd calibrate``: each air-data sensor of a vehicle learned from its clean flights, offline.

Every log runs through the ingest path and the monitor's estimator (its default method) with a
sensor learner that keeps every reading against the model's running prediction
(:mod:`uavfdd.estimator.sensors`); readings while a channel was frozen or alerting are left out.
Then, per channel, the flight is cut into ``segment_s`` segments and each is fitted alone: a
segment whose disagreement with the model is far from the others' (a stuck sensor is too quiet, a
noisy or faulty one too loud: ``|ln σ_seg − median| > k`` robust σ of the segments and a factor 2)
is rejected and reported, and the sensor is fitted on the segments kept. The robust statistics of
the fit itself (medians, trimmed means) keep a step or a spike inside a kept segment from being
learned as noise. Returns :class:`~uavfdd.estimator.vehicle_file.VehicleSettings`, written as
``VEHICLE.toml`` by the command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .channels import CHANNELS, SENSORS
from .estimator.sensors import fit_delay, fit_sensor, merge_copies, trimmed_ms
from .estimator.settings import EstimatorSettings
from .estimator.vehicle_file import SensorSpec, VehicleSettings

KEEP_ALL = 10**8
"""Readings a learner keeps offline: all of them."""


@dataclass
class Segment:
    """One stretch of one channel's readings and its fit."""

    log: str
    t0: float
    t1: float
    n: int
    sigma: float
    """RMS disagreement of the reading's increments with the model's (robust), SI."""
    move: float
    """RMS increment of the reading itself (trimmed), SI."""
    why: str = ""
    """Why it was rejected (empty: kept)."""


@dataclass
class Calibration:
    """What ``uavfdd calibrate`` found: the vehicle, and per channel its segments."""

    vehicle: VehicleSettings
    segments: dict[str, list[Segment]] = field(default_factory=dict)
    unused: dict[str, int] = field(default_factory=dict)
    """Readings the monitor left out per channel (frozen or alerting)."""

    def report(self) -> str:
        """Text for people: the values learned and the segments rejected."""
        v = self.vehicle
        lines = [f"sensors: {', '.join(v.channels) or 'none'}" + (f"; absent: {', '.join(v.absent)}" if v.absent else "")]
        for ch in CHANNELS:
            if ch.sensor not in v.channels:
                continue
            s: SensorSpec = getattr(v, ch.sensor)
            segs = self.segments.get(ch.sensor, [])
            bad = [g for g in segs if g.why]
            lines.append(f"  {ch.sensor}: noise {s.noise:.4g} {ch.unit} (its own changes allow {s.own_noise:.4g} {ch.unit}), "
                         f"walk {s.walk:.4g} {ch.unit}/reading, "
                         f"resolution {s.resolution:.3g} {ch.unit}, {s.rate_hz:.1f} Hz ({s.update_hz:.1f} Hz new values), "
                         f"lag {s.lag_s:.3f} s (explains {100 * s.lag_info:.0f} % of the movement), "
                         f"offset {s.offset_s:.2f} s; {s.readings} readings, {len(segs) - len(bad)}/{len(segs)} "
                         f"segments kept, {self.unused.get(ch.sensor, 0)} readings left out by the monitor")
            for g in bad:
                lines.append(f"    rejected {g.log} {g.t0:.1f}–{g.t1:.1f} s: {g.why}")
        return "\n".join(lines)


def _samples(path: str) -> list[Any]:
    from .ingest import Ingester, IngestSettings
    from .ingest.links import open_source
    from .samples import RawMessage

    ingester = Ingester(IngestSettings())
    return [s for s in ingester.samples(open_source(path)) if not isinstance(s, RawMessage)]


def learn_log(path: str, settings: EstimatorSettings | None = None) -> Any:
    """Run one log through the estimator with learners that keep everything; returns its estimator."""
    from .estimator.fleet import Fleet

    es = settings or EstimatorSettings()
    es = replace(es, sensors=replace(es.sensors, keep=KEEP_ALL, every_s=1e12))
    fleet = Fleet(es)
    for s in _samples(path):
        fleet.feed(s)
    ests = list(fleet)
    if not ests:
        raise ValueError(f"{path}: no telemetry")
    return max(ests, key=lambda e: e.counters.samples)


def segments(log: str, t: np.ndarray, dy: np.ndarray, dm: np.ndarray, segment_s: float) -> list[tuple[Segment, np.ndarray]]:
    """The readings cut into ``segment_s`` stretches (at least 50 increments each), with their RMS
    disagreement with the model (``median |Δy − Δm|`` / 0.6745) and their own RMS movement."""
    out = []
    if t.size == 0:
        return out
    edges = np.arange(t[0], t[-1] + segment_s, segment_s)
    idx = np.searchsorted(t, edges)
    for a, b in zip(idx[:-1], idx[1:], strict=True):
        if b - a < 50:
            continue
        sigma = float(np.median(np.abs(dy[a:b] - dm[a:b])) / 0.6744897501960817)
        move = math.sqrt(trimmed_ms(dy[a:b]))
        out.append((Segment(log, float(t[a]), float(t[b - 1]), int(b - a), sigma, move), np.arange(a, b)))
    return out


def _outliers(values: list[float], k: float) -> tuple[np.ndarray, float]:
    """``ln v − median`` per value and the bar beyond which it is an outlier (``k`` robust σ of the
    values, at least a factor 2); ``−inf`` for values of 0."""
    v = np.asarray(values, dtype=float)
    with np.errstate(divide="ignore"):
        lv = np.log(v)
    fin = np.isfinite(lv)
    if fin.sum() < 3:
        return np.zeros(v.size), math.inf
    med = float(np.median(lv[fin]))
    mad = float(np.median(np.abs(lv[fin] - med))) * 1.4826
    return lv - med, max(k * mad, math.log(2.0))


def reject(segs: list[Segment], k: float = 4.0) -> None:
    """Mark the segments that disagree with the model, or move themselves, far more or far less than
    the typical one: ``|ln x − median| > max(k robust σ, ln 2)``."""
    dev, bar = _outliers([g.sigma for g in segs], k)
    mov, mbar = _outliers([g.move for g in segs], k)
    for g, d, m in zip(segs, dev, mov, strict=True):
        if m < -mbar:
            g.why = ("the reading did not move (stuck?)" if not np.isfinite(m)
                     else f"the reading moves {math.exp(-m):.1f}× less than in the typical segment (stuck or frozen?)")
        elif d > bar:
            g.why = f"disagrees with the model {math.exp(d):.1f}× more than the typical segment (a fault?)"
        elif d < -bar:
            g.why = f"disagrees with the model {math.exp(-d):.1f}× less than the typical segment (stuck?)"
        elif m > mbar:
            g.why = f"the reading moves {math.exp(m):.1f}× more than in the typical segment (a fault?)"


def calibrate(logs: list[str], settings: EstimatorSettings | None = None, segment_s: float = 30.0) -> Calibration:
    """Learn every air-data sensor from ``logs`` (module docstring)."""
    if not logs:
        raise ValueError("no logs to calibrate from")
    per: dict[int, list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]] = {0: [], 1: [], 2: []}
    rates: dict[int, list[float]] = {0: [], 1: [], 2: []}
    present: set[int] = set()
    absent: set[int] = set()
    unused: dict[str, int] = {}
    for log in logs:
        est = learn_log(log, settings)
        present.update(est.fault_channels)
        absent.update(est.absent())
        bank = est.sensors
        if bank is None:
            raise ValueError("the method has no sensor learner (use dmae-uav)")
        for c in est.fault_channels:
            ln = bank.learners[c]
            t, dy, dm, h = ln.pairs()
            per[c].append((Path(log).name, t, dy, dm, h))
            span = (t[-1] - t[0]) if t.size > 1 else 0.0
            if span > 0:
                rates[c].append(ln.n_msgs / max(span, 1e-9))
            unused[SENSORS[c]] = unused.get(SENSORS[c], 0) + len(ln.unused)
    absent -= present
    cal = Calibration(VehicleSettings(), {}, unused)
    specs: dict[str, SensorSpec] = {}
    for c in sorted(present):
        ch = CHANNELS[c]
        keep_dy, keep_dm, keep_h, segs = [], [], [], []
        for log, t, dy, dm, h in per[c]:
            cut = segments(log, t, dy, dm, segment_s)
            segs += [g for g, _ in cut]
            keep = cut
            for g, i in keep:
                keep_dy.append((g, dy[i]))
                keep_dm.append(dm[i])
                keep_h.append(h[i])
        reject(segs)
        sel = [k for k, (g, _) in enumerate(keep_dy) if not g.why]
        cal.segments[ch.sensor] = segs
        if not sel:
            continue
        dy = np.concatenate([keep_dy[k][1] for k in sel])
        dm = np.concatenate([keep_dm[k] for k in sel])
        h = np.concatenate([keep_h[k] for k in sel])
        fit, copies = fit_sensor(dy, dm, h)
        mdy, mdm, mh = merge_copies(dy, dm, h) if copies else (dy, dm, h)
        hm = float(np.median(mh)) if mh.size else math.nan
        offset = fit_delay(mdy, mdm, hm) if hm > 0 else 0.0
        k = ch.scale

        def f(x: float, scale: float = 1.0) -> float:
            return float(x * scale) if math.isfinite(x) else 0.0

        specs[ch.sensor] = SensorSpec(unit=ch.unit, noise=f(fit.noise, k), walk=f(fit.walk, k),
                                      resolution=f(fit.resolution, k), own_noise=f(fit.own_noise, k),
                                      rate_hz=f(float(np.median(rates[c])) if rates[c] else math.nan),
                                      update_hz=f(fit.update_hz), lag_s=f(fit.lag_s), lag_info=f(fit.lag_info),
                                      offset_s=f(offset), readings=int(np.count_nonzero(mdy)))
    chans = tuple(SENSORS[c] for c in sorted(present) if SENSORS[c] in specs)
    cal.vehicle = VehicleSettings(channels=chans, absent=tuple(SENSORS[c] for c in sorted(absent)),
                                  source=tuple(Path(p).name for p in logs), **specs)
    return cal


__all__ = ["Calibration", "Segment", "calibrate", "learn_log", "reject", "segments"]
