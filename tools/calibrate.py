"""Monte Carlo calibration of dmae-uav's detectors on vane-equipped flights.

``uavfdd evaluate`` flies one seed per scenario: too few to set a threshold that trades detection
against false alarms. This tool flies many seeds per turbulence level — steps on one sensor (±3 m/s
airspeed, or ±2° AoA / sideslip with ``--sensor``), −0.1 m/s per s airspeed ramps, and hours of
fault-free flight — runs the estimator once per candidate setting on the same samples, and prints
per level:

- **steps**: the share alerted and isolated to the right sensor within 1 s, the alerts raised as a
  step ended (a missed onset seen as a new fault when the sensor heals) and held past its end, the
  alerts (any sensor, any detector) in the fault-free hours, and the airspeed hypothesis's onsets
  (its fault model winning) per fault-free hour. Candidates: the airspeed hypothesis off and with
  each ``--floors`` × ``--windows`` setting (airspeed steps), or vane epochs on and off (vane steps);
- **wind-triangle check** (airspeed): for each candidate ``k`` (fixed, or the default that
  follows the turbulence, ``alert_k`` in the estimates), the fault-free flights where
  ``|b̂| ≥ max(k σ_b, floor)`` at any epoch (a false alarm) and the median bias a ramp had
  accumulated when it first held (from the ``wind`` field of the estimates).

    python tools/calibrate.py --seeds 20 --hours 4 --jobs 2
    python tools/calibrate.py --sensor aoa --seeds 20 --hours 0 --jobs 2
    python tools/calibrate.py --seeds 0 --ramps 20 --hours 10 --wind-only --seed 500 --jobs 2
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from uavfdd import evaluate as E  # noqa: E402
from uavfdd.channels import DEG_TO_RAD, channel  # noqa: E402
from uavfdd.estimator.settings import EstimatorSettings  # noqa: E402
from uavfdd.sim.faults import Fault  # noqa: E402

LEVELS = ("light", "moderate", "severe")
WIND_K: tuple[float | str, ...] = (3.5, 4.0, 4.5, 5.0, 5.5, 6.0, "by turbulence")


STEP = {"airspeed": 3.0, "aoa": 2.0 * DEG_TO_RAD, "sideslip": 2.0 * DEG_TO_RAD}
"""Default step size per sensor (SI: m/s, rad)."""


def variants(floors: list[float], windows: list[int], sensor: str = "airspeed") -> dict[str, EstimatorSettings]:
    base = EstimatorSettings(method="dmae-uav")
    if sensor != "airspeed":
        return {"off": replace(base, without=("vane_epochs", "heal")), "vane epochs, no heal": replace(base, without=("heal",)),
                "default": base}
    out = {"off": replace(base, without=("airspeed_hypothesis",)), "default, no heal": replace(base, without=("heal",))}
    for p in floors:
        for w in windows:
            hyp = replace(base.airspeed_hypothesis, p_floor=p, window=w)
            out[f"p_floor={p:g}, window={w}"] = replace(base, airspeed_hypothesis=hyp)
    return out


def run(samples: list[Any], es: EstimatorSettings) -> tuple[E.EstimatorRun, np.ndarray]:
    """The evaluation's run record and the wind trace ``(t, b, σ, alert k)`` from the estimates."""
    wind: list[tuple[float, float, float, float]] = []

    def take_wind(p: dict[str, Any]) -> None:
        w = p.get("wind")
        if w and w["ready"] and w["airspeed_bias"] is not None:
            wind.append((p["t_boot"], w["airspeed_bias"], w["sigma"], w["alert_k"]))

    r = E.run_estimator(samples, es.method, es.profile, settings=es, on_estimate=take_wind)
    return r, np.asarray(wind).reshape(-1, 4)


def wind_first(trace: np.ndarray, k: float | str, floor: float, t_from: float = -math.inf) -> float | None:
    """First time ``|b̂| ≥ max(k σ, floor)`` at or after ``t_from`` (``k`` a string: the estimate's own)."""
    if not len(trace):
        return None
    t, b, s, ke = trace.T
    hit = (np.abs(b) >= np.maximum((ke if isinstance(k, str) else k) * s, floor)) & (t >= t_from)
    return float(t[np.argmax(hit)]) if hit.any() else None


def fly(job: tuple[E.Scenario, list[float], list[int], str, bool]) -> list[dict]:
    sc, floors, windows, sensor, wind_only = job
    flight, samples, _ = E.simulate_samples(sc)
    rows = []
    for name, es in variants(floors, windows, sensor).items():
        if (sc.kind == "ramp" or wind_only) and name != "off":
            continue  # the wind check does not depend on the airspeed hypothesis
        r, trace = run(samples, es)
        row = E.score_run(sc, "dmae-uav", flight, r, warmup_s=es.warmup_s + es.startup_s)
        out: dict[str, Any] = {"variant": name, "scenario": sc.id, "level": sc.turbulence, "kind": sc.kind,
                               "false_alarms": row["false_alarms"], "fault_free_s": row["fault_free_s"],
                               "onsets": r.counters.get("airspeed_onsets", 0)}
        if sc.kind == "step":
            p = row["per_fault"][0]
            out["step_ok"] = bool(p["detected"] and p["delay_s"] is not None
                                  and p["delay_s"] <= E.STEP_DELAY_MAX_S and row["isolated"])
            out["end_alerts"] = row["end_alerts"]
            out["held"] = bool(p.get("held"))
        if name == "off" and sensor == "airspeed":
            t_on = row["per_fault"][0]["t_on"] if sc.faults else None
            wf = {}
            for k in WIND_K:
                t1 = wind_first(trace, k, es.wind_floor, t_on if t_on is not None else -math.inf)
                wf[str(k)] = None if t1 is None else (0.1 * (t1 - t_on) if t_on is not None else t1)
            out["wind"] = wf
        rows.append(out)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sensor", choices=tuple(STEP), default="airspeed", help="the stepped sensor")
    ap.add_argument("--size", type=float, help="step size (m/s or degrees; default 3 m/s, 2°)")
    ap.add_argument("--offset", type=float, default=0.0,
                    help="s added to the onset (0: on an airspeed sample's time stamp; 0.05: between two)")
    ap.add_argument("--seeds", type=int, default=20, help="step flights per sign and level")
    ap.add_argument("--ramps", type=int, help="airspeed ramp flights per level (default: --seeds)")
    ap.add_argument("--hours", type=float, default=4.0, help="fault-free hours per level (20-min flights)")
    ap.add_argument("--floors", type=float, nargs="*", default=[1e-3, 3e-4], help="airspeed-hypothesis p floors")
    ap.add_argument("--windows", type=int, nargs="+", default=[100], help="airspeed-hypothesis adaptation windows")
    ap.add_argument("--wind-only", action="store_true",
                    help="fault-free flights with the airspeed hypothesis off only (the drift check's table)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    size = STEP[a.sensor] if a.size is None else (a.size if a.sensor == "airspeed" else a.size * DEG_TO_RAD)
    jobs: list[E.Scenario] = []
    k = a.seed * 10000
    t0, t1 = E.FAULT_T_ON + a.offset, E.FAULT_T_ON + a.offset + E.STEP_LEN_S
    for level in LEVELS:
        for sign in (+1, -1):
            for i in range(a.seeds):
                f = Fault(a.sensor, "bias", t0, t1, size * sign)
                jobs.append(E.Scenario(f"{level}/step{sign:+d}/{i}", "step", level, E.FAULT_FLIGHT_S, k, (f,)))
                k += 1
        for i in range(int(round(a.hours * 3))):
            jobs.append(E.Scenario(f"{level}/ff/{i}", "fault-free", level, 1200.0, k))
            k += 1
        for i in range((a.seeds if a.ramps is None else a.ramps) if a.sensor == "airspeed" else 0):
            f = Fault("airspeed", "ramp", t0, t0 + 90.0, -0.1)
            jobs.append(E.Scenario(f"{level}/ramp/{i}", "ramp", level, 180.0, k, (f,)))
            k += 1
    jobs.sort(key=lambda s: -s.duration_s)  # long flights first
    with ProcessPoolExecutor(a.jobs) as pool:
        rows = [r for rs in pool.map(fly, [(s, a.floors, a.windows, a.sensor, a.wind_only) for s in jobs]) for r in rs]
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    names = list(variants(a.floors, a.windows, a.sensor))
    ch = channel(a.sensor)
    unit = ch.with_symbol(f"{ch.to_display(size):g}")
    print(f"{a.seeds} seeds per step sign and ramp, {a.hours:g} fault-free h per level (seed {a.seed})\n")
    print(f"| level | variant | ±{unit} {a.sensor} steps within 1 s | alerts at a step's end / held past it | "
          "fault-free alerts (all detectors) | airspeed onsets /h |")
    print("|---|---|---|---|---|---|")
    for level in LEVELS:
        for n in names:
            rr = [r for r in rows if r["level"] == level and r["variant"] == n]
            st = [r for r in rr if r["kind"] == "step"]
            ff = [r for r in rr if r["kind"] == "fault-free"]
            h = sum(r["fault_free_s"] for r in ff) / 3600.0
            fa = sum(r["false_alarms"] or 0 for r in ff)
            on = sum(r["onsets"] for r in ff)
            ends = sum(r["end_alerts"] for r in st)
            held = sum(1 for r in st if r["held"])
            print(f"| {level} | {n} | {sum(1 for r in st if r['step_ok'])}/{len(st)} | {ends} / {held} | "
                  f"{fa} in {h:.1f} h | {on / h if h else 0:.1f} |")
    if a.sensor != "airspeed":
        return 0
    print("\n| level | wind k | fault-free flights over the bar | ramps caught (90 s) | median accumulated at detection (m/s) |")
    print("|---|---|---|---|---|")
    for level in LEVELS:
        rr = [r for r in rows if r["level"] == level and r["variant"] == "off"]
        ff = [r for r in rr if r["kind"] == "fault-free"]
        rp = [r for r in rr if r["kind"] == "ramp"]
        for kk in WIND_K:
            nfa = sum(1 for r in ff if r["wind"][str(kk)] is not None)
            acc = [r["wind"][str(kk)] for r in rp if r["wind"][str(kk)] is not None]
            med = f"{np.median(acc):.2f}" if acc else "–"
            print(f"| {level} | {kk} | {nfa}/{len(ff)} | {len(acc)}/{len(rp)} | {med} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
