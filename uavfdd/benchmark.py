"""The open benchmark: every method over a folder of logs with truth files, one comparison table
(``uavfdd benchmark DIR``; the README's "Side by side with the autopilots").

A flight is ``NAME.tlog`` (or ``NAME.bin``) with ``NAME.truth.json`` beside it, in the format
``uavfdd simulate`` writes: ``boot_offset_s`` and ``faults[{sensor, kind, t_on, t_off,
magnitude}]`` in SI on the flight clock (``t_boot = boot_offset_s + t``). Each flight is ingested
once and every method runs on the same samples through the same :class:`~uavfdd.estimator.fleet.Fleet`
the monitor uses; the alerts are scored with :func:`uavfdd.scoring.score` (its definitions: a
fault is detected by a ``raised`` alert for its sensor inside ``[t_on, t_off]``; a false alarm is
a ``raised`` alert outside every ``[t_on, t_off + 2 s]``).

Per method and **fault class** (sensor and kind: ``airspeed bias``, ``aoa stuck`` …):

- **detected** and the **median detection delay** (s from onset);
- the **smallest fault detected**: its size when the alert came — a bias's magnitude, a ramp's
  ``|rate| · delay``; a stuck sensor has no size without the true value, so none;

and over all flights the **false alarms per hour** of airborne fault-free time (the shared airborne
rule of :mod:`uavfdd.estimator.gating` on the measured airspeed, less every ``[t_on, t_off + 2 s]``),
the same denominator for every method. :func:`class_table` also serves ``uavfdd evaluate``'s rows.
Outputs: ``OUT/benchmark.md``, ``OUT/benchmark.csv`` (one row per method × class) and
``OUT/benchmark.json``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .channels import SENSORS, channel
from .estimator.alerts import AlertSettings
from .payloads import json_safe
from .scoring import GRACE_S, faults_on_boot_clock, score

LOG_SUFFIXES = (".tlog", ".bin")
"""Log files the benchmark reads."""
ALL_FLIGHTS = "false alarms"
"""The class of the row that holds a method's false alarms over every flight."""


class BenchmarkError(ValueError):
    """Bad benchmark input (no flights, unknown method …)."""


@dataclass(frozen=True)
class BenchmarkSettings:
    """``uavfdd benchmark`` settings. ``methods`` empty → every method in ``estimator.methods.METHODS``;
    ``jobs`` 0 → all cores."""

    folder: str
    out: str = "benchmark"
    methods: tuple[str, ...] = ()
    jobs: int = 1
    profile: str = "uav"
    """The estimator's noise profile (the DMAE methods')."""
    alerts: AlertSettings = field(default_factory=AlertSettings)

    def __post_init__(self) -> None:
        if self.jobs < 0:
            raise BenchmarkError(f"jobs must be >= 0, got {self.jobs}")


# ---------------------------------------------------------------------------------------------
# flights


def find_flights(folder: str | os.PathLike[str]) -> tuple[list[tuple[Path, Path]], list[str]]:
    """``([(log, truth)], notes)``: every log in ``folder`` with a truth file beside it, sorted by
    name; ``notes`` names the logs left out (no truth file)."""
    d = Path(folder)
    if not d.is_dir():
        raise BenchmarkError(f"{d}: not a folder")
    flights, notes = [], []
    for p in sorted(d.iterdir()):
        if p.suffix.lower() not in LOG_SUFFIXES or not p.is_file():
            continue
        truth = p.with_name(p.stem + ".truth.json")
        if truth.is_file():
            flights.append((p, truth))
        else:
            notes.append(f"{p.name}: no {truth.name} beside it, left out")
    return flights, notes


def fault_class(sensor: str, kind: str) -> str:
    """A fault's class: ``"<sensor> <kind>"`` (``airspeed bias``, ``aoa stuck`` …)."""
    return f"{sensor} {kind}"


def size_at_detection(kind: str, magnitude: float | None, delay_s: float | None) -> float | None:
    """The fault's size when it was detected (SI): a bias's ``|magnitude|``, a ramp's ``|rate| · delay``;
    None for other kinds and for missed faults."""
    if delay_s is None or magnitude is None or not math.isfinite(float(magnitude)):
        return None
    if kind == "bias":
        return abs(float(magnitude))
    if kind == "ramp":
        return abs(float(magnitude)) * max(float(delay_s), 0.0)
    return None


@dataclass(frozen=True)
class _Gate:
    airspeed_floor: float
    require_armed: bool


def airborne_spans(samples: Iterable[Any], floor: float, require_armed: bool, max_gap_s: float = 1.0
                   ) -> list[tuple[float, float]]:
    """Vehicle-time spans (s) in which the shared airborne rule holds on the measured airspeed:
    consecutive airspeed samples at most ``max_gap_s`` apart, both airborne."""
    from .estimator.gating import airborne
    from .samples import Airspeed, Heartbeat

    rule = _Gate(floor, require_armed)
    spans: list[tuple[float, float]] = []
    armed: bool | None = None
    prev: float | None = None
    for s in samples:
        if isinstance(s, Heartbeat):
            armed = bool(s.armed)
        elif isinstance(s, Airspeed) and math.isfinite(s.t):
            up = airborne(s.tas, armed, rule)
            if up and prev is not None and 0 < s.t - prev <= max_gap_s:
                if spans and spans[-1][1] == prev:
                    spans[-1] = (spans[-1][0], s.t)
                else:
                    spans.append((prev, s.t))
            prev = s.t if up else None
    return spans


def fault_free_hours(spans: Sequence[tuple[float, float]], faults: Sequence[Mapping[str, Any]],
                     grace_s: float = GRACE_S) -> float:
    """Airborne time outside every ``[t_on, t_off + grace_s]`` (h)."""
    from .evaluate import fault_free_seconds

    return sum(fault_free_seconds(a, b, faults, grace_s) for a, b in spans) / 3600.0


def read_samples(path: Path) -> tuple[list[Any], dict[str, Any]]:
    """The typed samples of a log (no raw records) and the ingest statistics."""
    from .ingest import Ingester, IngestSettings, open_source
    from .samples import RawMessage

    settings = IngestSettings()
    ingester = Ingester(settings)
    with open_source(str(path), settings) as src:
        samples = [s for s in ingester.samples(src) if not isinstance(s, RawMessage)]
    return samples, ingester.stats.as_dict()


def run_flight(log: Path, truth_path: Path, methods: Sequence[str], profile: str = "uav",
               alerts: AlertSettings | None = None) -> list[dict[str, Any]]:
    """One row per method for one flight (an ``error`` row for each if the flight cannot be read)."""
    from .estimator.settings import EstimatorSettings
    from .evaluate import run_estimator

    name = log.stem
    try:
        truth = json.loads(truth_path.read_text())
        faults = faults_on_boot_clock(truth)
        raw = list(truth.get("faults") or [])
        samples, stats = read_samples(log)
    except (OSError, ValueError) as exc:
        return [{"flight": name, "method": m, "error": f"{type(exc).__name__}: {exc}", "per_fault": []} for m in methods]
    ingest = {k: v for k, v in (stats.get("counters") or {}).items() if v}
    gate = EstimatorSettings(profile=profile)  # the airborne rule's settings, the same for every method
    ff_h = fault_free_hours(spans := airborne_spans(samples, gate.airspeed_floor, gate.require_armed), faults)
    rows = []
    for m in methods:
        t0 = time.perf_counter()
        run = run_estimator(samples, m, profile, alerts)
        res = score(faults, run.alerts, run.t, run.fault)
        per = []
        for f, det, src in zip(faults, res["detected"], raw, strict=True):
            mag = src.get("magnitude")
            per.append({"sensor": f["sensor"], "kind": f["kind"], "t_on": f["t_on"], "t_off": f["t_off"],
                        "magnitude": mag, "detected": det["detected"], "delay_s": det["delay_s"],
                        "size_at_detection": size_at_detection(f["kind"], mag, det["delay_s"])})
        rows.append({
            "flight": name, "method": m, "n_faults": len(per), "per_fault": per,
            "false_alarms": res["false_alarms"], "end_alerts": res["end_alerts"], "fault_free_h": ff_h,
            "airborne_h": sum(b - a for a, b in spans) / 3600.0,
            "alerts_raised": sum(1 for a in run.alerts if a.get("state") == "raised"),
            "alerts": [{k: a.get(k) for k in ("t_boot", "sensor", "state", "kind", "bias")} for a in run.alerts],
            "estimator_errors": run.errors, "first_error": run.first_error, "ingest_counters": ingest,
            "wall_s": time.perf_counter() - t0, "error": None,
        })
    return rows


# ---------------------------------------------------------------------------------------------
# the comparison table (also for uavfdd evaluate's rows)


def _fault_free_h(row: Mapping[str, Any]) -> float:
    if "fault_free_h" in row:
        return float(row["fault_free_h"] or 0.0)
    return float(row.get("fault_free_s") or 0.0) / 3600.0  # an evaluate row


def _class_order(c: str) -> tuple[int, str]:
    sensor = c.split(" ", 1)[0]
    return (SENSORS.index(sensor) if sensor in SENSORS else len(SENSORS), c)


def class_table(rows: Sequence[Mapping[str, Any]], methods: Sequence[str]) -> list[dict[str, Any]]:
    """One entry per method × fault class, and per method one :data:`ALL_FLIGHTS` entry with its
    false alarms and airborne fault-free hours over every flight.

    ``rows``: per flight × method, each with ``method``, ``per_fault`` (``sensor``, ``kind``,
    ``detected``, ``delay_s``, ``magnitude`` SI, and ``size_at_detection`` or a ramp's
    ``accumulated_at_detection``), ``false_alarms``, and ``fault_free_h`` (or evaluate's
    ``fault_free_s``). Sizes are in the class's display unit (m/s, deg)."""
    classes = sorted({fault_class(p["sensor"], p["kind"]) for r in rows for p in r.get("per_fault") or ()},
                     key=_class_order)
    out = []
    for m in methods:
        rr = [r for r in rows if r["method"] == m]
        for c in classes:
            per = [p for r in rr for p in r.get("per_fault") or () if fault_class(p["sensor"], p["kind"]) == c]
            if not per:
                continue
            ch = channel(per[0]["sensor"])
            det = [p for p in per if p["detected"]]
            delays = [p["delay_s"] for p in det if p.get("delay_s") is not None]
            sizes = [s for p in det if (s := _size(p)) is not None]
            out.append({"method": m, "class": c, "faults": len(per), "detected": len(det),
                        "median_delay_s": float(np.median(delays)) if delays else None,
                        "min_size_detected": ch.to_display(min(sizes)) if sizes else None,
                        "unit": ch.unit, "false_alarms": None, "fault_free_h": None, "false_alarms_per_h": None})
        errors = sum(1 for r in rr if r.get("error"))
        fa = sum(int(r.get("false_alarms") or 0) for r in rr if not r.get("error"))
        h = sum(_fault_free_h(r) for r in rr if not r.get("error"))
        out.append({"method": m, "class": ALL_FLIGHTS, "faults": None, "detected": None, "median_delay_s": None,
                    "min_size_detected": None, "unit": None, "false_alarms": fa, "fault_free_h": h,
                    "false_alarms_per_h": fa / h if h > 0 else None, "errors": errors})
    return out


def _size(p: Mapping[str, Any]) -> float | None:
    s = p.get("size_at_detection")
    if s is None and p.get("kind") == "ramp":
        s = p.get("accumulated_at_detection")
    if s is None:
        s = size_at_detection(str(p.get("kind")), p.get("magnitude"), p.get("delay_s"))
    return None if s is None else float(s)


def _num(v: float | None, spec: str) -> str:
    return "–" if v is None or not math.isfinite(v) else format(v, spec)


def format_class_md(table: Sequence[Mapping[str, Any]], methods: Sequence[str]) -> str:
    """The comparison as Markdown: one row per fault class, one column per method; a cell is
    ``detected/faults · median delay · smallest detected``; the last row the false alarms per hour."""
    classes = list(dict.fromkeys(e["class"] for e in table if e["class"] != ALL_FLIGHTS))
    by = {(e["method"], e["class"]): e for e in table}
    lines = ["| fault class | " + " | ".join(f"`{m}`" for m in methods) + " |", "|---|" + "---|" * len(methods)]
    for c in classes:
        cells = []
        for m in methods:
            e = by.get((m, c))
            if e is None:
                cells.append("–")
                continue
            cell = f"{e['detected']}/{e['faults']}"
            if e["detected"]:
                cell += f" · {_num(e['median_delay_s'], '.1f')} s"
                if e["min_size_detected"] is not None:
                    cell += f" · ≥ {e['min_size_detected']:.1f} {e['unit']}"
            cells.append(cell)
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    cells = []
    for m in methods:
        e = by.get((m, ALL_FLIGHTS))
        cells.append("–" if e is None else f"{e['false_alarms']} in {e['fault_free_h']:.2f} h "
                     f"({_num(e['false_alarms_per_h'], '.1f')}/h)")
    lines.append("| false alarms in fault-free time | " + " | ".join(cells) + " |")
    return "\n".join(lines)


CSV_COLUMNS = ("method", "class", "faults", "detected", "median_delay_s", "min_size_detected", "unit",
               "false_alarms", "fault_free_h", "false_alarms_per_h")


def format_class_csv(table: Sequence[Mapping[str, Any]]) -> str:
    """The comparison as CSV, one row per method × class (:data:`CSV_COLUMNS`; empty where none)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for e in table:
        w.writerow(["" if e.get(k) is None else (f"{e[k]:.6g}" if isinstance(e[k], float) else e[k]) for k in CSV_COLUMNS])
    return buf.getvalue()


def format_flights_md(rows: Sequence[Mapping[str, Any]]) -> str:
    """Every flight × method: detections with delays, false alarms."""
    lines = ["| flight | method | detected (delay s) | false alarms | fault-free airborne h |", "|---|---|---|---|---|"]
    for r in rows:
        if r.get("error"):
            lines.append(f"| {r['flight']} | {r['method']} | error: {str(r['error'])[:80]} | – | – |")
            continue
        det = ", ".join(f"{fault_class(p['sensor'], p['kind'])}: "
                        + (f"{p['delay_s']:.1f}" if p["detected"] else "missed") for p in r["per_fault"]) or "–"
        lines.append(f"| {r['flight']} | {r['method']} | {det} | {r['false_alarms']} | {r['fault_free_h']:.3f} |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# the whole benchmark

Progress = Callable[[int, int, str], None]


def benchmark(settings: BenchmarkSettings, progress: Progress | None = None) -> dict[str, Any]:
    """Run every method on every flight of ``settings.folder``; write ``OUT/benchmark.md``, ``.csv``
    and ``.json``; return the document."""
    from .evaluate import EvaluateError, validate_methods

    try:
        methods = validate_methods(settings.methods, settings.profile)
    except EvaluateError as exc:
        raise BenchmarkError(str(exc)) from exc
    flights, notes = find_flights(settings.folder)
    if not flights:
        raise BenchmarkError(f"{settings.folder}: no log (.tlog, .bin) with a NAME.truth.json beside it")
    jobs = max(1, min(settings.jobs or os.cpu_count() or 1, len(flights)))
    t0 = time.perf_counter()
    results: dict[str, list[dict[str, Any]]] = {}
    if jobs == 1:
        for i, (log, truth) in enumerate(flights):
            results[log.name] = run_flight(log, truth, methods, settings.profile, settings.alerts)
            if progress:
                progress(i + 1, len(flights), log.name)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
            futs = {pool.submit(run_flight, log, truth, methods, settings.profile, settings.alerts): log
                    for log, truth in flights}
            for i, fut in enumerate(as_completed(futs)):
                log = futs[fut]
                try:
                    results[log.name] = fut.result()
                except Exception as exc:  # noqa: BLE001 - a dead worker is reported per row
                    results[log.name] = [{"flight": log.stem, "method": m, "error": f"worker: {exc}", "per_fault": []}
                                         for m in methods]
                if progress:
                    progress(i + 1, len(flights), log.name)
    rows = [r for log, _ in flights for r in results[log.name]]
    table = class_table(rows, methods)
    doc = json_safe({
        "settings": {"folder": str(settings.folder), "methods": list(methods), "profile": settings.profile,
                     "flights": [log.name for log, _ in flights], "notes": notes, "jobs": jobs,
                     "wall_s": time.perf_counter() - t0, "grace_s": GRACE_S},
        "table": table, "rows": rows,
    })
    out = Path(settings.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "benchmark.json").write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    (out / "benchmark.csv").write_text(format_class_csv(table))
    (out / "benchmark.md").write_text(format_markdown(doc))
    return doc


def format_markdown(doc: Mapping[str, Any]) -> str:
    s = doc["settings"]
    parts = [
        "# uavfdd benchmark", "",
        f"{len(s['flights'])} flights from `{s['folder']}`; methods {', '.join(f'`{m}`' for m in s['methods'])}; "
        f"wall time {s['wall_s']:.0f} s on {s['jobs']} process(es).", "",
        "A cell is detected/faults · median detection delay · smallest fault detected (its size when the "
        "alert came). False alarms: `raised` alerts outside every fault window and its 2 s grace, per hour "
        "of airborne fault-free time.", "",
        format_class_md(doc["table"], s["methods"]), "",
        "## Every flight", "",
        format_flights_md(doc["rows"]), "",
    ]
    if s.get("notes"):
        parts += ["Left out: " + "; ".join(s["notes"]) + ".", ""]
    return "\n".join(parts)
