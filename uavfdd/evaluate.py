"""Evaluation harness: every method measured the same way (``uavfdd evaluate``; the README's *UAV-grade telemetry*).

A fixed, seeded scenario set on the small-UAV profile (``uav``: MEMS noise, int16 IMU, EAS airspeed,
50 Hz IMU/attitude, 10 Hz airspeed, 20 Hz AOA_SSA), light / moderate / severe turbulence, manoeuvres on:

- airspeed ±3 m/s, AoA ±2°, sideslip ±2° steps; an airspeed ramp of −0.1 m/s per s (pitot icing); a
  stuck airspeed; a stuck AoA; simultaneous airspeed +3 m/s and AoA +2°; fault flights last 150 s with
  the fault from 60 s (steps 40 s, ramp and stuck 60 s);
- the physical pitot-static failures (:mod:`uavfdd.sim.failures`), from 60 s for 60 s: a SITL-like
  partial blockage (ram port blocked with the drain open, the reading sagging to 81 % within seconds),
  a full one (decaying toward zero), a trapped total pressure and a blocked static port (altimeter-like),
  icing (a scale-factor loss of 0.45 % per s, about −0.1 m/s per s);
- fault-free flights (20-min segments; by default one hour per turbulence level);
- an *airspeed-only* variant (no AOA_SSA, the common ArduPilot/PX4 set-up) with the airspeed faults and
  fault-free flights;
- two *air-data computer* variants (:mod:`uavfdd.sim.sensors`: a 0.3 s first-order lag, low noise,
  0.01-unit resolution, 10 Hz): ``adc`` with both vanes and ``adc-novane`` whose AOA_SSA reports a
  sideslip of exactly 0, each with its fault flights and 20 fault-free minutes per level;
- optionally the same set on an airframe that responds to the gusts (``airframes``: ``linear``,
  :mod:`uavfdd.sim.airframe`: the gusts move the aircraft and the IMU feels them), scenario ids
  prefixed ``linear/`` and seeded apart; the summary then has one group per airframe.

Each flight goes the way a user's telemetry goes: the simulator's MAVLink bytes → :class:`BytesSource`
→ :class:`Ingester` (int16 quantisation, EAS → TAS, mixed rates) → :class:`VehicleEstimator` → alerts,
scored with :func:`uavfdd.scoring.score` (its definitions). Extra metrics defined here:

- **isolation**: an alert raised inside a fault window ``[t_on, t_off]`` for a sensor that has no fault
  active at that time is a *wrong-sensor* alert; a fault is *isolated* when it is detected, the first
  alert raised in its window is for a sensor faulty at that time, and its window holds no wrong-sensor
  alert;
- **ramp accumulation at detection**: ``|rate| · delay`` (m/s), the fault the sensor carried when the
  alert came;
- **stuck threshold time** ``t₂``: the first grid time ``t ≥ t_on`` (before ``t_off``) at which the
  truth differs from the held value by at least 2 m/s or 2°, ``|x_true(t) − x_stuck| ≥ thr``;
  ``delay_vs_threshold_s = t_alert − t₂`` (negative when the alert came before the 2-unit moment);
- **fault-free time**: flight time after the estimator warm-up outside every ``[t_on, t_off + grace]``;
  ``false_alarms_per_h`` = scoring's false alarms / that time.

Targets (pass/fail, small-UAV profile):

- ``step_1s``: step faults (and the simultaneous steps) in light and moderate turbulence: every fault
  detected with ``delay ≤ 1 s`` and isolated;
- ``ramp_3ms``: the ramp detected before it has accumulated 3 m/s;
- ``stuck_3s``: a stuck sensor detected with ``delay_vs_threshold_s ≤ 3 s`` (not applicable when the truth
  never moves 2 units away inside the window);
- ``no_false_alarm``: zero false alarms in every fault-free flight, severe turbulence included;
- ``blockage_4_5s``: a blocked ram port (partial, SITL-like, and full) in light turbulence flagged within
  4.5 s of onset as ``blockage`` (an alert of that class raised for the airspeed by then);
- ``no_end_alert``: no false alarm raised at a fault's end and no alert held past it (every fault flight).

Nothing is cached on disk; the outputs are ``OUT/evaluation.json`` and ``OUT/evaluation.md``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .channels import DEG_TO_RAD, FAULT_KEYS, format_value
from .estimator.alerts import AlertSettings
from .payloads import json_safe
from .scoring import GRACE_S, faults_on_boot_clock, score
from .sim.airframe import AIRFRAMES
from .sim.faults import Fault

TURBULENCE = ("light", "moderate", "severe")
KINDS = ("step", "simultaneous", "ramp", "stuck", "blockage", "icing", "fault-free")
VARIANTS = ("vanes", "airspeed-only", "adc", "adc-novane")
"""MEMS sensors with vanes, MEMS without vanes, an air-data computer (lagged, quantised, 10 Hz)
with vanes, and one without a sideslip vane (:mod:`uavfdd.sim.sensors`)."""
ADC_FAULT_FREE_MIN = 20.0
"""Fault-free minutes per turbulence level of each air-data-computer variant (quick: 10)."""
TARGETS = ("step_1s", "ramp_3ms", "stuck_3s", "no_false_alarm", "blockage_4_5s", "no_end_alert")
TARGET_TEXT = {
    "step_1s": "steps ≥ 3 m/s / ≥ 2° detected and isolated within 1 s (light, moderate)",
    "ramp_3ms": "−0.1 m/s per s ramp detected before 3 m/s accumulated",
    "stuck_3s": "stuck sensor detected within 3 s of the 2 m/s / 2° moment",
    "no_false_alarm": "zero false alarms in the fault-free flights (severe included)",
    "blockage_4_5s": "blocked ram port flagged as a blockage within 4.5 s (light)",
    "no_end_alert": "no alert raised at a fault's end, none held past it",
}
BLOCKAGE_DELAY_MAX_S = 4.5
BLOCKED_IDS = ("airspeed_blocked_sitl", "airspeed_blocked")
"""The scenarios of ``blockage_4_5s``: a ram port blocked with the drain open (partial and full)."""
STEP_DELAY_MAX_S = 1.0
RAMP_ACCUM_MAX = 3.0
STUCK_DELAY_MAX_S = 3.0
STUCK_THRESHOLD = {"airspeed": 2.0, "aoa": 2.0 * DEG_TO_RAD, "sideslip": 2.0 * DEG_TO_RAD}
"""``|x_true − x_stuck|`` (m/s, rad) at which a stuck sensor starts to matter."""

FAULT_T_ON = 60.0
FAULT_FLIGHT_S = 150.0
STEP_LEN_S = 40.0
SLOW_LEN_S = 60.0
SEGMENT_MIN = 20.0
AIRFRAME_SEED_OFFSET = 100_000
"""Seeds of another airframe's flights: the kinematic flight's plus this times the airframe's index in
:data:`~uavfdd.sim.airframe.AIRFRAMES` (the same whichever airframes fly and in what order)."""


class EvaluateError(ValueError):
    """Bad evaluation settings (unknown method, empty scenario set, …)."""


# ---------------------------------------------------------------------------------------------
# scenarios


@dataclass(frozen=True)
class Scenario:
    """One simulated flight of the set. ``faults`` are SI on the flight clock (s from the start)."""

    id: str
    kind: str
    turbulence: str
    duration_s: float
    seed: int
    faults: tuple[Fault, ...] = ()
    airspeed_only: bool = False
    label: str = ""
    sensors: str = "mems"
    """The simulator's air-data sensor model (:mod:`uavfdd.sim.sensors`)."""
    expected_class: str | None = None
    """The alert kind a right classification names (``blockage``, ``icing``), where there is one."""
    airframe: str = "kinematic"
    """How the aircraft responds to the gusts (:data:`uavfdd.sim.airframe.AIRFRAMES`)."""

    def __post_init__(self) -> None:
        if self.airframe not in AIRFRAMES:
            raise EvaluateError(f"scenario {self.id!r}: airframe must be one of {AIRFRAMES}, got {self.airframe!r}")
        if self.kind not in KINDS:
            raise EvaluateError(f"scenario {self.id!r}: kind must be one of {KINDS}, got {self.kind!r}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise EvaluateError(f"scenario {self.id!r}: duration must be positive, got {self.duration_s}")
        if self.airspeed_only and any(f.sensor != "airspeed" for f in self.faults):
            raise EvaluateError(f"scenario {self.id!r}: an airspeed-only flight can only carry airspeed faults")

    @property
    def variant(self) -> str:
        if self.sensors != "mems":
            return self.sensors
        return "airspeed-only" if self.airspeed_only else "vanes"

    def sim_settings(self) -> Any:
        from .sim.vehicle import SimSettings

        rates = (("AOA_SSA", 0.0),) if self.airspeed_only else ()
        return SimSettings(profile="uav", turbulence=self.turbulence, duration=self.duration_s, seed=self.seed,
                           faults=self.faults, manoeuvres=True, rates=rates, sensors=self.sensors,
                           airframe=self.airframe)

    def to_json(self) -> dict[str, Any]:
        return {"id": self.id, "label": self.label, "kind": self.kind, "variant": self.variant,
                "turbulence": self.turbulence, "duration_s": self.duration_s, "seed": self.seed,
                "sensors": self.sensors, "airframe": self.airframe, "expected_class": self.expected_class,
                "faults": [f.to_json() for f in self.faults]}


SITL_BLOCKAGE = Fault("airspeed", "blocked", FAULT_T_ON, FAULT_T_ON + SLOW_LEN_S, 2.0, 0.65)
"""A partial blockage like ArduPlane SITL's: the reading sags to √0.65 ≈ 81 % (about 22 → 17.7 m/s)
with a 2 s time constant, and keeps following the air, scaled."""


def _physical_templates() -> list[tuple[str, str, str, tuple[Fault, ...], str]]:
    """``(id, label, kind, faults, class)`` of the pitot-static failure flights (airspeed only)."""
    t0, t2 = FAULT_T_ON, FAULT_T_ON + SLOW_LEN_S
    return [
        ("airspeed_blocked_sitl", "ram port blocked, drain open, SITL-like (to 81 % in seconds)", "blockage",
         (SITL_BLOCKAGE,), "blockage"),
        ("airspeed_blocked", "ram port blocked, drain open (decays toward zero, τ 2 s)", "blockage",
         (Fault("airspeed", "blocked", t0, t2, 2.0),), "blockage"),
        ("airspeed_trapped", "ram port and drain blocked (altimeter-like)", "blockage",
         (Fault("airspeed", "trapped", t0, t2, 0.0),), "blockage"),
        ("airspeed_static", "static port blocked", "blockage", (Fault("airspeed", "static", t0, t2, 0.0),), "blockage"),
        ("airspeed_icing", "icing, scale-factor loss 0.45 % per s", "icing",
         (Fault("airspeed", "icing", t0, t2, 0.0045),), "icing"),
    ]


def _fault_templates(airspeed_only: bool, sideslip: bool = True) -> list[tuple[str, str, str, tuple[Fault, ...]]]:
    """``(id, label, kind, faults)`` of the fault flights (flight clock, SI)."""
    t0, t1, t2 = FAULT_T_ON, FAULT_T_ON + STEP_LEN_S, FAULT_T_ON + SLOW_LEN_S
    out = [
        ("airspeed_step_+3", "airspeed +3 m/s step", "step", (Fault("airspeed", "bias", t0, t1, 3.0),)),
        ("airspeed_step_-3", "airspeed −3 m/s step", "step", (Fault("airspeed", "bias", t0, t1, -3.0),)),
    ]
    if not airspeed_only:
        out += [
            ("aoa_step_+2", "AoA +2° step", "step", (Fault("aoa", "bias", t0, t1, 2.0 * DEG_TO_RAD),)),
            ("aoa_step_-2", "AoA −2° step", "step", (Fault("aoa", "bias", t0, t1, -2.0 * DEG_TO_RAD),)),
        ]
    if not airspeed_only and sideslip:
        out += [
            ("sideslip_step_+2", "sideslip +2° step", "step", (Fault("sideslip", "bias", t0, t1, 2.0 * DEG_TO_RAD),)),
            ("sideslip_step_-2", "sideslip −2° step", "step", (Fault("sideslip", "bias", t0, t1, -2.0 * DEG_TO_RAD),)),
        ]
    out += [
        ("airspeed_ramp_-0.1", "airspeed ramp −0.1 m/s per s", "ramp", (Fault("airspeed", "ramp", t0, t2, -0.1),)),
        ("airspeed_stuck", "airspeed stuck", "stuck", (Fault("airspeed", "stuck", t0, t2, 0.0),)),
    ]
    if not airspeed_only:
        out += [
            ("aoa_stuck", "AoA stuck", "stuck", (Fault("aoa", "stuck", t0, t2, 0.0),)),
            ("airspeed+aoa_step", "airspeed +3 m/s and AoA +2° together", "simultaneous",
             (Fault("airspeed", "bias", t0, t1, 3.0), Fault("aoa", "bias", t0, t1, 2.0 * DEG_TO_RAD))),
        ]
    return out


def check_airframes(airframes: Sequence[str]) -> tuple[str, ...]:
    """``airframes`` as a tuple if they are distinct names of :data:`~uavfdd.sim.airframe.AIRFRAMES`, at
    least one (:class:`EvaluateError` otherwise)."""
    out = tuple(airframes)
    if not out or len(set(out)) != len(out) or any(a not in AIRFRAMES for a in out):
        raise EvaluateError(f"airframes must be distinct names of {AIRFRAMES}, got {out}")
    return out


def default_scenarios(seed: int = 6, quick: bool = False, fault_free_minutes: float | None = None,
                      fault_free_minutes_airspeed_only: float | None = None,
                      airframes: Sequence[str] = ("kinematic",)) -> tuple[Scenario, ...]:
    """The fixed scenario set (deterministic in ``seed``).

    Full: light, moderate, severe × every fault flight (the physical failures included), both
    variants; fault-free flights of ``fault_free_minutes`` (default 60) per level with vanes and
    ``fault_free_minutes_airspeed_only`` (default 20) per level without, in segments of at most 20 min
    (each its own seed). Quick: moderate turbulence only, 10 min fault-free per variant. Each airframe
    of ``airframes`` flies the whole set: the kinematic one with the ids and seeds it always had, the
    others with ids prefixed by their name and seeds offset by :data:`AIRFRAME_SEED_OFFSET` × their
    index in :data:`~uavfdd.sim.airframe.AIRFRAMES`.
    """
    airframes = check_airframes(airframes)
    levels = ("moderate",) if quick else TURBULENCE
    ff = (10.0 if quick else 60.0) if fault_free_minutes is None else float(fault_free_minutes)
    ffa = (10.0 if quick else 20.0) if fault_free_minutes_airspeed_only is None else float(fault_free_minutes_airspeed_only)
    if ff < 0 or ffa < 0 or not (math.isfinite(ff) and math.isfinite(ffa)):
        raise EvaluateError("fault-free minutes must be finite and >= 0")
    adc = 10.0 if quick else ADC_FAULT_FREE_MIN
    out: list[Scenario] = []
    physical: list[Scenario] = []
    for airspeed_only, minutes, sensors in ((False, ff, "mems"), (True, ffa, "mems"), (False, adc, "adc"),
                                             (False, adc, "adc-novane")):
        tag = "as-only/" if airspeed_only else ("" if sensors == "mems" else f"{sensors}/")
        for level in levels:
            for fid, label, kind, faults in _fault_templates(airspeed_only, sensors != "adc-novane"):
                out.append(Scenario(f"{tag}{level}/{fid}", kind, level, FAULT_FLIGHT_S, 0, faults, airspeed_only, label,
                                    sensors))
            left, k = minutes * 60.0, 1
            while left > 1e-9:
                d = min(SEGMENT_MIN * 60.0, left)
                out.append(Scenario(f"{tag}{level}/fault_free_{k}", "fault-free", level, d, 0, (), airspeed_only,
                                    f"fault-free {d / 60:g} min", sensors))
                left -= d
                k += 1
            if sensors == "mems":  # the physical failures on the MEMS sensors, with and without vanes
                for fid, label, kind, faults, cls in _physical_templates():
                    physical.append(Scenario(f"{tag}{level}/{fid}", kind, level, FAULT_FLIGHT_S, 0, faults, airspeed_only,
                                             label, sensors, expected_class=cls))
    # seeds: one per flight, stable under the order of the list (the air-data-computer flights come
    # after the MEMS ones, and the physical failures, added later still, last, so the flights that
    # were there before keep their seeds)
    base = [replace(s, seed=seed * 1000 + i) for i, s in enumerate(out + physical)]
    result: list[Scenario] = []
    for af in airframes:
        if af == "kinematic":
            result += base
        else:
            offset = AIRFRAME_SEED_OFFSET * AIRFRAMES.index(af)
            result += [replace(s, id=f"{af}/{s.id}", airframe=af, seed=s.seed + offset) for s in base]
    return tuple(result)


# ---------------------------------------------------------------------------------------------
# extra metrics (pure)


def fault_active(sensor: str, t: float, faults: Sequence[Mapping[str, Any]]) -> bool:
    """Whether ``sensor`` has a fault with ``t_on ≤ t ≤ t_off``."""
    return any(f["sensor"] == sensor and f["t_on"] <= t <= f["t_off"] for f in faults)


def isolation(faults: Sequence[Mapping[str, Any]], alerts: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Isolation of every fault (normalised faults ``{sensor, t_on, t_off}``, alerts on the same clock).

    Returns ``{"per_fault": [{"isolated", "first_sensor", "wrong_sensor_alerts"}], "isolated": bool,
    "wrong_sensor_alerts": int}``; ``isolated`` over the flight is True when every fault is isolated
    (False for a flight without faults). See the module docstring for the definitions.
    """
    raised = sorted((a for a in alerts if a.get("state") == "raised" and math.isfinite(float(a.get("t_boot", math.nan)))),
                    key=lambda a: float(a["t_boot"]))
    per = []
    wrong_all: set[int] = set()
    for f in faults:
        inside = [(i, a) for i, a in enumerate(raised) if f["t_on"] <= float(a["t_boot"]) <= f["t_off"]]
        wrong = [i for i, a in inside if not fault_active(str(a.get("sensor")), float(a["t_boot"]), faults)]
        wrong_all.update(wrong)
        detected = any(a.get("sensor") == f["sensor"] for _, a in inside)
        first = inside[0][1].get("sensor") if inside else None
        first_ok = bool(inside) and fault_active(str(first), float(inside[0][1]["t_boot"]), faults)
        per.append({"isolated": bool(detected and first_ok and not wrong), "first_sensor": first,
                    "wrong_sensor_alerts": len(wrong)})
    return {"per_fault": per, "isolated": bool(per) and all(p["isolated"] for p in per),
            "wrong_sensor_alerts": len(wrong_all)}


def ramp_accumulated(rate: float, delay_s: float | None) -> float | None:
    """Fault accumulated by a ramp of ``rate`` (per s) when detected ``delay_s`` after onset: ``|rate| · delay``."""
    if delay_s is None or not math.isfinite(delay_s):
        return None
    return abs(float(rate)) * max(float(delay_s), 0.0)


def stuck_threshold_time(t: np.ndarray, x_true: np.ndarray, stuck_value: float, t_on: float, t_off: float,
                         threshold: float) -> float | None:
    """First ``t[k]`` with ``t_on ≤ t[k] < t_off`` and ``|x_true[k] − stuck_value| ≥ threshold``; None if never."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x_true, dtype=float)
    if t.shape != x.shape:
        raise ValueError(f"t {t.shape} and x_true {x.shape} differ in shape")
    if not (threshold > 0 and math.isfinite(stuck_value)):
        raise ValueError(f"need threshold > 0 and a finite stuck value, got {threshold}, {stuck_value}")
    hit = (t >= t_on) & (t < t_off) & (np.abs(x - stuck_value) >= threshold)
    if not hit.any():
        return None
    return float(t[int(np.argmax(hit))])


def delay_vs_threshold(t_detect: float | None, t_threshold: float | None) -> float | None:
    """``t_detect − t_threshold`` (s), None when either is unknown."""
    if t_detect is None or t_threshold is None:
        return None
    return float(t_detect) - float(t_threshold)


def fault_free_seconds(t_start: float, t_end: float, faults: Sequence[Mapping[str, Any]],
                       grace_s: float = GRACE_S) -> float:
    """Length of ``[t_start, t_end]`` outside every ``[t_on, t_off + grace_s]`` (s)."""
    if not t_end > t_start:
        return 0.0
    spans = sorted((max(f["t_on"], t_start), min(f["t_off"] + grace_s, t_end)) for f in faults)
    covered, cur_a, cur_b = 0.0, None, None
    for a, b in spans:
        if b <= a:
            continue
        if cur_b is None or a > cur_b:
            if cur_b is not None:
                covered += cur_b - cur_a
            cur_a, cur_b = a, b
        else:
            cur_b = max(cur_b, b)
    if cur_b is not None:
        covered += cur_b - cur_a
    return max(t_end - t_start - covered, 0.0)


def row_targets(row: Mapping[str, Any]) -> dict[str, bool | None]:
    """Pass (True), fail (False) or not applicable (None) of each target for one scored row."""
    out: dict[str, bool | None] = dict.fromkeys(TARGETS)
    if row.get("error"):
        applicable = {"step": "step_1s", "simultaneous": "step_1s", "ramp": "ramp_3ms", "stuck": "stuck_3s",
                      "fault-free": "no_false_alarm"}.get(row["kind"])
        if applicable and (applicable != "step_1s" or row["turbulence"] in ("light", "moderate")):
            out[applicable] = False
        if row["kind"] != "fault-free":
            out["no_end_alert"] = False
        return out
    per = row["per_fault"]
    kind = row["kind"]
    if kind in ("step", "simultaneous") and row["turbulence"] in ("light", "moderate"):
        out["step_1s"] = bool(per) and all(
            p["detected"] and p["delay_s"] is not None and p["delay_s"] <= STEP_DELAY_MAX_S and p["isolated"] for p in per)
    elif kind == "ramp":
        out["ramp_3ms"] = all(p["detected"] and p["accumulated_at_detection"] is not None
                              and p["accumulated_at_detection"] < RAMP_ACCUM_MAX for p in per)
    elif kind == "stuck":
        if all(p.get("t_threshold") is not None for p in per):
            out["stuck_3s"] = all(p["detected"] and p["delay_vs_threshold_s"] is not None
                                  and p["delay_vs_threshold_s"] <= STUCK_DELAY_MAX_S for p in per)
    elif kind == "fault-free":
        out["no_false_alarm"] = row["false_alarms"] == 0
    if kind == "blockage" and row["turbulence"] == "light" and row.get("scenario", "").split("/")[-1] in BLOCKED_IDS:
        out["blockage_4_5s"] = bool(per) and all(p.get("class_delay_s") is not None
                                                 and p["class_delay_s"] <= BLOCKAGE_DELAY_MAX_S for p in per)
    if per:
        out["no_end_alert"] = not row.get("false_alarms_at_end") and not row.get("alerts_held")
    return out


# ---------------------------------------------------------------------------------------------
# running one flight


def validate_methods(methods: Sequence[str], profile: str = "uav") -> tuple[str, ...]:
    """The method names, checked the way the monitor checks them (empty → every method in ``METHODS``)."""
    from .estimator.methods import METHODS
    from .estimator.settings import EstimatorSettings

    names = tuple(methods) if methods else tuple(METHODS)
    if len(set(names)) != len(names):
        raise EvaluateError(f"duplicate method in {names}")
    for m in names:
        try:
            s = EstimatorSettings(method=m, profile=profile)
            s.noise()
            s.dmae_params((0, 1, 2))
        except ValueError as exc:
            raise EvaluateError(f"method {m!r}: {exc} (known: {', '.join(METHODS)})") from exc
    return names


def simulate_samples(scenario: Scenario) -> tuple[Any, list[Any], dict[str, Any]]:
    """Fly ``scenario``; MAVLink bytes through the real ingest path → ``(flight, samples, ingest stats)``."""
    from .ingest import BytesSource, Ingester, IngestSettings
    from .samples import RawMessage
    from .sim.vehicle import build_flight, iter_messages

    flight = build_flight(scenario.sim_settings())
    data = b"".join(msg.get_msgbuf() for _, msg in iter_messages(flight))
    ingester = Ingester(IngestSettings())
    samples = [s for s in ingester.samples(BytesSource(data, chunk=65536)) if not isinstance(s, RawMessage)]
    return flight, samples, ingester.stats.as_dict()


@dataclass
class EstimatorRun:
    """What one method produced on one flight (vehicle clock)."""

    alerts: list[dict[str, Any]]
    t: np.ndarray
    fault: np.ndarray
    f_weighted: np.ndarray
    counters: dict[str, Any]
    errors: int = 0
    first_error: str = ""


def run_estimator(samples: Sequence[Any], method: str, profile: str = "uav",
                  alert_settings: AlertSettings | None = None, settings: Any = None,
                  on_estimate: Callable[[dict[str, Any]], None] | None = None) -> EstimatorRun:
    """Feed every sample through a fresh :class:`~uavfdd.estimator.fleet.Fleet` (``settings``: an
    ``EstimatorSettings`` to use instead of the method's defaults; ``on_estimate`` sees every
    estimate payload); an exception on a sample is counted, not raised. The flight is one vehicle's:
    its alerts, estimates and counters are returned."""
    from .estimator.fleet import Fleet
    from .estimator.settings import EstimatorSettings

    es = settings if settings is not None else EstimatorSettings(method=method, profile=profile)
    fleet = Fleet(es, alert_settings or AlertSettings())
    alerts: list[dict[str, Any]] = []
    ts: list[float] = []
    flags: list[bool] = []
    fw: list[tuple[float, float, float]] = []

    def take(outs: list[tuple[str, dict[str, Any]]]) -> None:
        for kind, p in outs:
            if kind == "alert":
                alerts.append(p)
            elif kind == "estimate":
                ts.append(float(p["t_boot"]))
                flags.append(bool(p["fault"]))
                w = p.get("f_weighted") or {}
                fw.append(tuple(math.nan if w.get(k) is None else float(w[k]) for k in FAULT_KEYS))
                if on_estimate is not None:
                    on_estimate(p)

    for s in samples:
        take(fleet.feed(s)[1])
    for _, outs in fleet.flush():
        take(outs)
    counters = next(iter(fleet)).status().get("counters", {}) if len(fleet) else {}
    first = fleet.errors.texts[0].split(": ", 1)[1] if fleet.errors.texts else ""
    return EstimatorRun(alerts, np.asarray(ts), np.asarray(flags, dtype=bool),
                        np.asarray(fw, dtype=float).reshape(-1, 3), dict(counters), fleet.errors.count, first)


def _accumulated(flight: Any, fault: Fault, delay_s: float | None) -> float | None:
    """The error the sensor carried when the alert came: ``|rate| · delay`` for a ramp, the mean
    reading error over the 0.5 s before the alert for the other slow failures (m/s)."""
    if fault.kind == "ramp":
        return ramp_accumulated(fault.magnitude, delay_s)
    if delay_s is None or not math.isfinite(delay_s):
        return None
    t = flight.truth.t
    t_det = fault.t_on + max(delay_s, 0.0)
    m = (t > t_det - 0.5) & (t <= t_det)
    err = flight.tas[m] - flight.truth.x[m, 0]
    return float(abs(np.mean(err))) if err.size else None


def _stuck_reference(flight: Any, fault: Fault) -> tuple[float | None, float | None]:
    """``(t₂ on the flight clock, held value)`` of a stuck fault from the truth and the faulty channel."""
    t = flight.truth.t
    on = (t >= fault.t_on) & (t < fault.t_off)
    if not on.any():
        return None, None
    k = int(np.argmax(on))
    channel = {"airspeed": flight.tas, "aoa": flight.aoa, "sideslip": flight.ssa}[fault.sensor]
    held = float(channel[k])
    t2 = stuck_threshold_time(t, flight.truth.x[:, fault.channel], held, fault.t_on, fault.t_off,
                              STUCK_THRESHOLD[fault.sensor])
    return t2, held


def score_run(scenario: Scenario, method: str, flight: Any, run: EstimatorRun, warmup_s: float = 5.5,
              grace_s: float = GRACE_S) -> dict[str, Any]:
    """One row: scoring's metrics plus isolation, ramp accumulation, stuck threshold delay and targets.

    Row-level ``delay_s`` is the largest delay among the detected faults (details per fault in
    ``per_fault``); times in ``per_fault`` and ``alerts`` are on the vehicle clock (flight time + 30 s).
    """
    from .sim.vehicle import truth_document

    doc = truth_document(flight.settings)
    offset = float(doc["boot_offset_s"])
    faults = faults_on_boot_clock(doc)
    res = score(faults, run.alerts, run.t, run.fault, estimates_f_weighted=run.f_weighted, grace_s=grace_s)
    iso = isolation(faults, run.alerts)
    per = []
    for sim_f, det, iso_f in zip(scenario.faults, res["detected"], iso["per_fault"], strict=True):
        p = {**det, **iso_f, "magnitude": sim_f.magnitude,
             "accumulated_at_detection": None, "t_threshold": None, "stuck_value": None, "delay_vs_threshold_s": None}
        kinds = [(float(a["t_boot"]), a.get("kind", "bias")) for a in run.alerts if a.get("state") == "raised"
                 and a.get("sensor") == det["sensor"] and det["t_on"] <= float(a["t_boot"]) <= det["t_off"]]
        p["alert_kinds"] = sorted({k for _, k in kinds})
        p["expected_class"] = scenario.expected_class
        hit = [ta for ta, k in kinds if k == scenario.expected_class]
        p["class_delay_s"] = hit[0] - det["t_on"] if hit else None
        if sim_f.kind in ("ramp", "icing"):
            p["accumulated_at_detection"] = _accumulated(flight, sim_f, det["delay_s"])
        if sim_f.kind == "stuck":
            t2, held = _stuck_reference(flight, sim_f)
            p["stuck_value"] = held
            p["t_threshold"] = None if t2 is None else t2 + offset
            t_det = None if det["delay_s"] is None else det["t_on"] + det["delay_s"]
            p["delay_vs_threshold_s"] = delay_vs_threshold(t_det, p["t_threshold"])
        per.append(p)
    free_s = fault_free_seconds(offset + warmup_s, offset + scenario.duration_s, faults, grace_s)
    row: dict[str, Any] = {
        "method": method, "scenario": scenario.id, "label": scenario.label, "kind": scenario.kind,
        "variant": scenario.variant, "turbulence": scenario.turbulence, "duration_s": scenario.duration_s,
        "seed": scenario.seed, "n_faults": len(per), "detected": sum(1 for p in per if p["detected"]),
        "isolated": iso["isolated"], "wrong_sensor_alerts": iso["wrong_sensor_alerts"],
        "delay_s": max((p["delay_s"] for p in per if p["delay_s"] is not None), default=None),
        "false_alarms": res["false_alarms"], "end_alerts": res["end_alerts"], "fault_free_s": free_s,
        "false_alarms_at_end": res["false_alarms_at_end"], "false_alarms_wrong_sensor": res["false_alarms_wrong_sensor"],
        "false_alarms_fault_free": res["false_alarms_fault_free"], "alerts_held": res["alerts_held"],
        "false_alert_s": res["false_alert_s"], "airframe": scenario.airframe,
        "false_alarms_per_h": res["false_alarms"] / (free_s / 3600.0) if free_s > 0 else None,
        "false_alarm_fraction": res["false_alarm_fraction"], "rmse_f_weighted": res.get("rmse_f_weighted"),
        "per_fault": per, "alerts_raised": sum(1 for a in run.alerts if a.get("state") == "raised"),
        "alerts": [{k: a.get(k) for k in ("t_boot", "sensor", "state", "bias", "bias_sigma", "p_fault")}
                   for a in run.alerts],
        "estimator_counters": run.counters, "estimator_errors": run.errors, "first_error": run.first_error,
        "epochs": int(run.t.size), "error": None,
    }
    row["targets"] = row_targets(row)
    return row


def error_row(scenario: Scenario, method: str, message: str) -> dict[str, Any]:
    """A row for a flight that could not be evaluated (counted as a failure of its target)."""
    row: dict[str, Any] = {"method": method, "scenario": scenario.id, "label": scenario.label, "kind": scenario.kind,
                           "variant": scenario.variant, "turbulence": scenario.turbulence,
                           "airframe": scenario.airframe,
                           "duration_s": scenario.duration_s, "seed": scenario.seed, "n_faults": len(scenario.faults),
                           "detected": 0, "isolated": False, "per_fault": [], "false_alarms": None,
                           "fault_free_s": 0.0, "error": message}
    row["targets"] = row_targets(row)
    return row


def run_scenario(scenario: Scenario, methods: Sequence[str], profile: str = "uav",
                 alert_settings: AlertSettings | None = None) -> list[dict[str, Any]]:
    """Simulate and ingest one flight once, then run and score every method on the same samples."""
    t0 = time.perf_counter()
    try:
        flight, samples, ingest_stats = simulate_samples(scenario)
    except Exception as exc:  # noqa: BLE001 - one broken flight must not end the evaluation
        return [error_row(scenario, m, f"simulation/ingest: {type(exc).__name__}: {exc}") for m in methods]
    t_sim = time.perf_counter() - t0
    counters = {k: v for k, v in ingest_stats.get("counters", {}).items() if v}
    rows = []
    for m in methods:
        t1 = time.perf_counter()
        try:
            from .estimator.settings import EstimatorSettings

            es = EstimatorSettings(method=m, profile=profile)
            run = run_estimator(samples, m, profile, alert_settings)
            row = score_run(scenario, m, flight, run, warmup_s=es.warmup_s + es.startup_s)
        except Exception as exc:  # noqa: BLE001
            row = error_row(scenario, m, f"{type(exc).__name__}: {exc}")
        row["ingest_counters"] = counters
        row["samples"] = len(samples)
        row["wall_s"] = {"simulate_ingest": t_sim, "estimate_score": time.perf_counter() - t1}
        rows.append(row)
    return rows


# ---------------------------------------------------------------------------------------------
# summary


def _worse(row: Mapping[str, Any], ref: Mapping[str, Any]) -> list[str]:
    """Ways ``row`` is worse than the reference method's row on the same flight."""
    why = []
    if row.get("error") and not ref.get("error"):
        return ["error"]
    if ref.get("error"):
        return []
    if row["detected"] < ref["detected"]:
        why.append("fewer detected")
    if ref["n_faults"] and ref["isolated"] and not row["isolated"]:
        why.append("isolation lost")
    if (row["false_alarms"] or 0) > (ref["false_alarms"] or 0):
        why.append("more false alarms")
    if (row.get("end_alerts") or 0) > (ref.get("end_alerts") or 0):
        why.append("more alerts at a fault's end")
    for k in TARGETS:
        if ref["targets"].get(k) is True and row["targets"].get(k) is False:
            why.append(f"fails {k}")
    return why


def _held(row: Mapping[str, Any]) -> int:
    """Detected faults whose alert was still raised ``GRACE_S`` after the fault ended."""
    return sum(1 for p in row.get("per_fault") or () if p.get("held"))


def _airframe(entry: Mapping[str, Any]) -> str:
    """The airframe a row, summary or class-table entry was flown on (rows written before there was a
    choice were kinematic)."""
    return entry.get("airframe", "kinematic")


def _airframes(rows: Iterable[Mapping[str, Any]]) -> list[str]:
    """The airframes the rows were flown on, in the order of :data:`~uavfdd.sim.airframe.AIRFRAMES`."""
    present = {_airframe(r) for r in rows}
    return [a for a in AIRFRAMES if a in present]


def summarise(rows: Sequence[Mapping[str, Any]], methods: Sequence[str], reference: str = "dmae-ca") -> list[dict[str, Any]]:
    """One summary per method × airframe × variant (and ``"all"`` variants): target pass counts,
    detections, false alarms, and the flights where the method is worse than ``reference`` (missing
    when it was not run)."""
    ref_rows = {r["scenario"]: r for r in rows if r["method"] == reference}
    out = []
    for m in methods:
        for airframe, variant in ((a, v) for a in _airframes(rows) for v in (*VARIANTS, "all")):
            rr = [r for r in rows if r["method"] == m and (variant == "all" or r["variant"] == variant)
                  and _airframe(r) == airframe]
            if not rr:
                continue
            targets = {}
            for k in TARGETS:
                vals = [r["targets"][k] for r in rr if r["targets"].get(k) is not None]
                targets[k] = {"passed": sum(vals), "applicable": len(vals),
                              "pass": (all(vals) if vals else None)}
            faulty = [r for r in rr if r["n_faults"]]
            ff = [r for r in rr if r["kind"] == "fault-free"]
            ff_h = sum(r["fault_free_s"] for r in ff) / 3600.0
            ff_fa = sum(r["false_alarms"] or 0 for r in ff)
            all_h = sum(r["fault_free_s"] for r in rr) / 3600.0
            all_fa = sum(r["false_alarms"] or 0 for r in rr)
            delays = [p["delay_s"] for r in faulty if r["kind"] in ("step", "simultaneous")
                      for p in r["per_fault"] if p["delay_s"] is not None]
            worse = None
            if ref_rows and m != reference:
                worse = [{"scenario": r["scenario"], "why": w} for r in rr
                         if r["scenario"] in ref_rows and (w := _worse(r, ref_rows[r["scenario"]]))]
            classed = [p for r in faulty for p in r["per_fault"] if p.get("expected_class")]
            out.append({
                "method": m, "variant": variant, "airframe": airframe, "flights": len(rr),
                "fault_flight_false_alarms": sum(r.get("false_alarms") or 0 for r in faulty),
                "false_alarms_at_end": sum(r.get("false_alarms_at_end") or 0 for r in faulty),
                "false_alarms_wrong_sensor": sum(r.get("false_alarms_wrong_sensor") or 0 for r in faulty),
                "physical_faults": len(classed), "physical_detected": sum(1 for p in classed if p["detected"]),
                "physical_classified": sum(1 for p in classed if p.get("class_delay_s") is not None),
                "faults": sum(r["n_faults"] for r in faulty), "faults_detected": sum(r["detected"] for r in faulty),
                "fault_flights_isolated": sum(1 for r in faulty if r["isolated"]), "fault_flights": len(faulty),
                "alerts_held": sum(_held(r) for r in faulty),
                "false_alert_s": sum(r.get("false_alert_s") or 0.0 for r in faulty),
                "end_alerts": sum(r.get("end_alerts") or 0 for r in faulty),
                "step_delay_median_s": float(np.median(delays)) if delays else None,
                "fault_free_hours": ff_h, "fault_free_false_alarms": ff_fa,
                "fault_free_false_alarms_per_h": ff_fa / ff_h if ff_h > 0 else None,
                "all_fault_free_hours": all_h, "all_false_alarms": all_fa,
                "errors": sum(1 for r in rr if r.get("error")),
                "targets": targets,
                "all_targets_pass": all(t["pass"] is not False for t in targets.values()),
                "worse_than_reference": worse, "reference": reference,
            })
    return out


# ---------------------------------------------------------------------------------------------
# formatting


def _fmt(v: float | None, spec: str = ".2f") -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _tick(v: bool | None) -> str:
    return "–" if v is None else ("pass" if v else "FAIL")


def format_rows_md(rows: Sequence[Mapping[str, Any]]) -> str:
    """Markdown table, one row per method × scenario."""
    head = ("| scenario | turb. | method | detected | delay (s) | isolated | false alarms (/h) | p_af>p_nf | "
            "estimate error | ramp at detection | stuck Δt vs 2-unit (s) | target |")
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        name = ("" if r["variant"] == "vanes" else f"{r['variant']}: ") + (r.get("label") or r["scenario"])
        if r.get("error"):
            lines.append(f"| {name} | {r['turbulence']} | {r['method']} | error: {r['error'][:60]} |"
                         + " |" * 8 + f" {_targets_cell(r)} |")
            continue
        per = r["per_fault"]
        det = f"{r['detected']}/{r['n_faults']}" if per else "–"
        named = sorted({k for p in per for k in p.get("alert_kinds", []) if k != "bias"})
        if named:
            det += f" ({', '.join(named)})"
        delays = ", ".join(_fmt(p["delay_s"]) for p in per) if per else "–"
        iso = ("yes" if r["isolated"] else "no") if per else "–"
        if per and r["wrong_sensor_alerts"]:
            iso += f" ({r['wrong_sensor_alerts']} wrong)"
        fa = f"{r['false_alarms']} ({_fmt(r['false_alarms_per_h'], '.1f')})"
        if r.get("false_alarms_at_end") or r.get("alerts_held"):
            fa += f", {r.get('false_alarms_at_end', 0)} at an end, {r.get('alerts_held', 0)} held"
        frac = _fmt(None if r["false_alarm_fraction"] is None else 100 * r["false_alarm_fraction"], ".1f") + "%"
        err = ", ".join(format_value(p["sensor"], p.get("bias_error"), sep="", symbol=True, missing="–")
                        for p in per if p.get("bias_true") is not None) or "–"
        ramp = ", ".join(_fmt(p["accumulated_at_detection"]) + " m/s" if p["accumulated_at_detection"] is not None
                         else "miss" for p in per if p["kind"] in ("ramp", "icing")) or "–"
        stuck = ", ".join(_fmt(p["delay_vs_threshold_s"]) if p["delay_vs_threshold_s"] is not None
                          else ("miss" if p["t_threshold"] is not None else "never 2 units")
                          for p in per if p["kind"] == "stuck") or "–"
        lines.append(f"| {name} | {r['turbulence']} | {r['method']} | {det} | {delays} | {iso} | {fa} | {frac} | "
                     f"{err} | {ramp} | {stuck} | {_targets_cell(r)} |")
    return "\n".join(lines)


def _targets_cell(r: Mapping[str, Any]) -> str:
    cells = [f"{k}: {_tick(v)}" for k, v in r["targets"].items() if v is not None]
    return "; ".join(cells) or "–"


def format_summary_md(summary: Sequence[Mapping[str, Any]]) -> str:
    """Compact per-method table with pass/fail per target."""
    head = ("| method | variant | detected | isolated flights | median step delay (s) | "
            "step ≤ 1 s | ramp < 3 m/s | stuck ≤ 3 s | blockage ≤ 4.5 s | fault-free FA (h) | "
            "FA in fault flights: at an end / on a healthy sensor / total | alerts held past an end | "
            "no end alert | physical failures detected / named | worse than dmae-ca |")
    lines = [head, "|" + "---|" * 15]
    for s in summary:
        t = s["targets"]

        def cell(k: str, t: dict = t) -> str:
            v = t[k]
            return "–" if not v["applicable"] else f"{v['passed']}/{v['applicable']} {_tick(v['pass'])}"

        ff = f"{s['fault_free_false_alarms']} in {s['fault_free_hours']:.2f} h {_tick(t['no_false_alarm']['pass'])}"
        worse = "–" if s["worse_than_reference"] is None else str(len(s["worse_than_reference"]))
        variant = s["variant"] + ("" if _airframe(s) == "kinematic" else f", {s['airframe']} airframe")
        fa = (f"{s.get('false_alarms_at_end', s['end_alerts'])} / {s.get('false_alarms_wrong_sensor', 0)} / "
              f"{s.get('fault_flight_false_alarms', 0)}")
        phys = f"{s.get('physical_detected', 0)} / {s.get('physical_classified', 0)} of {s.get('physical_faults', 0)}"
        lines.append(f"| {s['method']} | {variant} | {s['faults_detected']}/{s['faults']} | "
                     f"{s['fault_flights_isolated']}/{s['fault_flights']} | {_fmt(s['step_delay_median_s'])} | "
                     f"{cell('step_1s')} | {cell('ramp_3ms')} | {cell('stuck_3s')} | {cell('blockage_4_5s')} | {ff} | "
                     f"{fa} | {s['alerts_held']} | {cell('no_end_alert')} | {phys} | {worse} |")
    return "\n".join(lines)


def class_tables(rows: Sequence[Mapping[str, Any]], methods: Sequence[str]) -> list[dict[str, Any]]:
    """:func:`uavfdd.benchmark.class_table` per airframe flown, each entry naming its ``airframe``."""
    from .benchmark import class_table

    return [{**e, "airframe": a} for a in _airframes(rows)
            for e in class_table([r for r in rows if _airframe(r) == a], methods)]


def format_classes_md(doc: Mapping[str, Any]) -> str:
    """The per-fault-class comparison of every method (:func:`uavfdd.benchmark.class_table`), one table
    per airframe when more than one flew."""
    from .benchmark import format_class_md

    table = doc.get("classes") or []
    methods = doc["settings"]["methods"]
    airframes = list(dict.fromkeys(_airframe(e) for e in table))
    if len(airframes) <= 1:
        return format_class_md(table, methods)
    return "\n\n".join(f"{a} airframe:\n\n" + format_class_md([e for e in table if _airframe(e) == a],
                                                                 methods) for a in airframes)


def format_markdown(doc: Mapping[str, Any]) -> str:
    s = doc["settings"]
    parts = [
        "# uavfdd evaluation",
        "",
        f"Profile `{s['profile']}`, seed {s['seed']}, {'quick' if s['quick'] else 'full'} set: "
        f"{s['flights']} flights, {s['flight_hours']:.2f} flight hours per method; methods "
        f"{', '.join(f'`{m}`' for m in s['methods'])}; "
        + ("" if s.get("airframes", ["kinematic"]) == ["kinematic"]
           else f"airframes {', '.join(f'`{a}`' for a in s['airframes'])}; ")
        + f"wall time {s['wall_s']:.0f} s on {s['jobs']} process(es).",
        "",
        "Targets: " + "; ".join(f"`{k}`: {v}" for k, v in TARGET_TEXT.items()) + ".",
        "",
        "## Summary",
        "",
        format_summary_md(doc["summary"]),
        "",
        "## Per fault class",
        "",
        "Every method side by side (the autopilot baselines `px4` and `ardupilot` included), both variants "
        "pooled: detected/faults · median delay · smallest fault detected (its size when the alert came); "
        "false alarms over every flight's fault-free time.",
        "",
        format_classes_md(doc),
        "",
        "## Every method × scenario",
        "",
        "Delays from fault onset; *estimate error* is the reported bias minus the true bias (bias faults); "
        "*stuck Δt* is the alert time minus the first time the truth moved 2 m/s or 2° from the held value; "
        "*p_af>p_nf* is the share of fault-free epochs with the raw fault decision.",
        "",
        format_rows_md(doc["rows"]),
        "",
    ]
    return "\n".join(parts)


# ---------------------------------------------------------------------------------------------
# the whole evaluation


@dataclass(frozen=True)
class EvaluateSettings:
    """``uavfdd evaluate`` settings. ``methods`` empty → every method in ``estimator.methods.METHODS`` at run time;
    ``jobs`` 0 → all cores; ``scenarios`` ``None`` → :func:`default_scenarios` (``seed``, ``quick``)."""

    out: str = "evaluation"
    methods: tuple[str, ...] = ()
    quick: bool = False
    jobs: int = 0
    seed: int = 6
    profile: str = "uav"
    """Estimator noise profile (the flights are always the small-UAV profile)."""
    fault_free_minutes: float | None = None
    fault_free_minutes_airspeed_only: float | None = None
    scenarios: tuple[Scenario, ...] | None = None
    alerts: AlertSettings = field(default_factory=AlertSettings)
    reference: str = "dmae-ca"
    airframes: tuple[str, ...] = ("kinematic",)
    """The airframes that fly the default set (:data:`uavfdd.sim.airframe.AIRFRAMES`, :func:`default_scenarios`)."""

    def __post_init__(self) -> None:
        if self.jobs < 0:
            raise EvaluateError(f"jobs must be >= 0, got {self.jobs}")
        check_airframes(self.airframes)

    def default_set(self) -> tuple[Scenario, ...]:
        """:func:`default_scenarios` of these settings (seed, quick, fault-free minutes, airframes)."""
        return default_scenarios(self.seed, self.quick, self.fault_free_minutes, self.fault_free_minutes_airspeed_only,
                                 self.airframes)

    def scenario_set(self) -> tuple[Scenario, ...]:
        sc = self.scenarios if self.scenarios is not None else self.default_set()
        if not sc:
            raise EvaluateError("the scenario set is empty")
        ids = [s.id for s in sc]
        if len(set(ids)) != len(ids):
            raise EvaluateError("scenario ids must be unique")
        return tuple(sc)


Progress = Callable[[int, int, str], None]


def evaluate(settings: EvaluateSettings, progress: Progress | None = None) -> dict[str, Any]:
    """Run every scenario × method (in parallel over scenarios), write ``OUT/evaluation.json`` and
    ``OUT/evaluation.md``, return the document. ``progress(done, total, scenario_id)`` after each flight."""
    methods = validate_methods(settings.methods, settings.profile)
    scenarios = settings.scenario_set()
    jobs = settings.jobs or os.cpu_count() or 1
    jobs = max(1, min(jobs, len(scenarios)))
    out = Path(settings.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results: dict[str, list[dict[str, Any]]] = {}
    order = sorted(scenarios, key=lambda s: -s.duration_s)  # longest first: better load balance
    if jobs == 1:
        for i, sc in enumerate(order):
            results[sc.id] = run_scenario(sc, methods, settings.profile, settings.alerts)
            if progress:
                progress(i + 1, len(order), sc.id)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
            futs = {pool.submit(run_scenario, sc, methods, settings.profile, settings.alerts): sc for sc in order}
            for i, fut in enumerate(as_completed(futs)):
                sc = futs[fut]
                try:
                    results[sc.id] = fut.result()
                except Exception as exc:  # noqa: BLE001 - a dead worker is reported per row
                    results[sc.id] = [error_row(sc, m, f"worker: {type(exc).__name__}: {exc}") for m in methods]
                if progress:
                    progress(i + 1, len(order), sc.id)
    wall = time.perf_counter() - t0
    rows = [r for sc in scenarios for r in results[sc.id]]  # scenario order, methods side by side
    summary = summarise(rows, methods, settings.reference)

    doc = {
        "settings": {
            "profile": "uav", "estimator_profile": settings.profile, "methods": list(methods), "seed": settings.seed,
            "quick": settings.quick, "jobs": jobs, "flights": len(scenarios),
            "flight_hours": sum(s.duration_s for s in scenarios) / 3600.0, "wall_s": wall,
            "alerts": asdict(settings.alerts), "grace_s": GRACE_S, "reference": settings.reference,
            "airframes": [a for a in AIRFRAMES if any(s.airframe == a for s in scenarios)],
            "targets": TARGET_TEXT, "python": platform.python_version(),
            "scenarios": [s.to_json() for s in scenarios],
        },
        "rows": rows,
        "summary": summary,
        "classes": class_tables(rows, methods),
    }
    doc = json_safe(doc)
    (out / "evaluation.json").write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    (out / "evaluation.md").write_text(format_markdown(doc))
    return doc


__all__ = [
    "AIRFRAME_SEED_OFFSET",
    "TARGETS",
    "EvaluateError",
    "EvaluateSettings",
    "EstimatorRun",
    "Scenario",
    "check_airframes",
    "class_tables",
    "default_scenarios",
    "delay_vs_threshold",
    "evaluate",
    "fault_free_seconds",
    "format_classes_md",
    "format_markdown",
    "format_rows_md",
    "format_summary_md",
    "isolation",
    "ramp_accumulated",
    "row_targets",
    "run_estimator",
    "run_scenario",
    "score_run",
    "simulate_samples",
    "stuck_threshold_time",
    "summarise",
    "validate_methods",
]
