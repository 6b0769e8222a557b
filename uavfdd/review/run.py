"""Post-flight review: one flight → :class:`~uavfdd.review.results.FlightReview` (and its files); many
flights in parallel.

:func:`review_flight` is the unit of work. It is a plain module-level function of picklable
arguments returning a picklable result, so it runs unchanged in a process pool
(:func:`review_many`) or on a Dask cluster (``dask_address``). It writes its files under
``settings.out_dir/<name>/`` — on a cluster that directory must be on a filesystem the workers share.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from .. import checks
from ..estimator.alerts import AlertSettings
from ..estimator.fleet import build_estimator
from ..estimator.methods import PerVehicle
from ..estimator.settings import EstimatorSettings
from ..ingest import IngestSettings
from ..samples import RawMessage, Reboot
from ..scoring import faults_on_boot_clock, score
from ..sinks.mcap_sink import McapSettings, McapSink
from .collect import (
    Collector,
    Progress,
    ReviewInputError,
    Series,
    flight_kind,
    ingest_log,
    ingest_mcap_raw,
    read_mcap,
)
from .report import alert_rows, summary_lines, write_csv, write_flight_report, write_index
from .results import BatchReview, FlightReview, VehicleReview

ESTIMATE_SOURCES = ("auto", "mcap", "rerun")


@dataclass(frozen=True)
class ReviewSettings:
    """``[review]`` settings plus the estimator, alert and ingest settings the flight is run with."""

    out_dir: str = "review"
    estimates: str = "auto"
    """``auto``: an MCAP's recorded estimates if it has any, else run the estimator; ``mcap``: only the
    recorded ones; ``rerun``: always run the estimator (over the MCAP's raw telemetry for an MCAP)."""
    write_mcap: bool = True
    write_png: bool = True
    use_truth: bool = True
    """Score against ``NAME.truth.json`` beside the log when it exists."""
    grace_s: float = 2.0
    dpi: int = 100
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)
    alerts: AlertSettings = field(default_factory=AlertSettings)
    ingest: IngestSettings = field(default_factory=IngestSettings)

    def __post_init__(self) -> None:
        if self.estimates not in ESTIMATE_SOURCES:
            raise ValueError(f"[review].estimates must be one of {ESTIMATE_SOURCES}, got {self.estimates!r}")
        if not 20 <= self.dpi <= 600:
            raise ValueError(f"[review].dpi must be within 20..600, got {self.dpi!r}")
        checks.finite(self, "review")
        checks.non_negative(self, "review", "grace_s")
        self.estimator.noise()  # validates the profile


PAPER_SPEED_LIMIT = 400.0
"""m/s: plausibility limit for the paper profile (the paper's reference flight reaches about 256 m/s at 5000 m; README: Reproduction of the paper)."""


def with_profile_limits(settings: ReviewSettings) -> ReviewSettings:
    """The paper profile flies at about 256 m/s, above the ingest's default plausibility limits (150 m/s
    airspeed, 200 m/s ground speed), which would drop every airspeed sample as absurd. Raise those
    limits to :data:`PAPER_SPEED_LIMIT` when they are still at their defaults."""
    from dataclasses import replace

    if settings.estimator.profile != "paper":
        return settings
    default = IngestSettings()
    ing = settings.ingest
    changes = {}
    if ing.max_airspeed == default.max_airspeed:
        changes["max_airspeed"] = PAPER_SPEED_LIMIT
    if ing.max_ground_speed == default.max_ground_speed:
        changes["max_ground_speed"] = PAPER_SPEED_LIMIT
    return replace(settings, ingest=replace(ing, **changes)) if changes else settings


def truth_path(path: str | Path) -> Path:
    """``NAME.truth.json`` beside ``NAME.tlog`` (also for ``NAME.bin`` / ``NAME.mcap``)."""
    p = Path(path)
    stem = p.name
    for suffix in (".review.mcap", ".tlog", ".mavlink", ".bin", ".ulg", ".mcap"):
        if stem.lower().endswith(suffix):
            stem = stem[: -len(suffix)]
            break
    return p.with_name(stem + ".truth.json")


def flight_name(path: str | Path) -> str:
    """Directory name for a flight's report: the file name without its extension."""
    return truth_path(path).name[: -len(".truth.json")] or "flight"


def _load_truth(path: str | Path) -> tuple[dict[str, Any] | None, str | None]:
    tp = truth_path(path)
    if not tp.is_file():
        return None, None
    try:
        doc = json.loads(tp.read_text())
        faults_on_boot_clock(doc)  # validate
    except (OSError, ValueError) as exc:
        return None, f"truth file {tp} ignored: {exc}"
    return doc, None


class _Runner:
    """Feeds samples to one estimator per sysid (its method's kind) and collects everything."""

    def __init__(self, settings: ReviewSettings, collector: Collector, rerun: bool) -> None:
        self.s = settings
        self.c = collector
        self.rerun = rerun
        self.est: dict[int, PerVehicle] = {}

    def __call__(self, item: Any) -> None:
        if isinstance(item, RawMessage):
            self.c.raw(item)
            return
        if not isinstance(item, Reboot):
            self.c.sample(item)
        if not self.rerun:
            return
        e = self.est.get(item.sysid)
        if e is None:
            # every estimate is kept: the review wants the full time series
            e = self.est[item.sysid] = build_estimator(item.sysid, self.s.estimator, self.s.alerts)
        for kind, payload in e.feed(item):
            self.c.output(kind, payload)

    def finish(self) -> None:
        for e in self.est.values():
            for kind, payload in e.flush():
                self.c.output(kind, payload)


def provenance_of(s: Series, ingest: dict[str, Any]) -> dict[str, Any]:
    """The provenance a monitor recorded in its status, else what this review's ingest saw: no payload
    signature, and the log's own MAVLink signing (``recorded`` False)."""
    recorded = (s.last_status or {}).get("provenance")
    if isinstance(recorded, dict):
        return {**recorded, "recorded": True}
    link = (ingest.get("link") or {}).get("signing")
    return {"payloads": None, "link": link, "recorded": False}


def _vehicle_review(s: Series, truth: dict[str, Any] | None, settings: ReviewSettings,
                    ingest: dict[str, Any] | None = None) -> VehicleReview:
    t0, t1 = s.time_range()
    fault = s.col("fault")
    sc = None
    if truth is not None:
        faults = faults_on_boot_clock(truth)
        tv = truth.get("vehicle")
        if tv is None or tv == s.vehicle:
            sc = score(faults, s.alerts, s.col("t"), fault > 0.5, estimates_f_weighted=s.block("w"),
                       grace_s=settings.grace_s)
    rows = alert_rows(s.alerts, t1)
    counters = dict((s.last_status or {}).get("counters") or {})
    vr = VehicleReview(
        vehicle=s.vehicle,
        sysid=s.sysid,
        method=s.method or settings.estimator.method,
        t_start=t0,
        t_end=t1,
        duration_s=(t1 - t0) if math.isfinite(t1 - t0) else 0.0,
        n_estimates=int(s.est.shape[0]) if s.est.size else 0,
        fault_epoch_fraction=float(fault.mean()) if fault.size else None,
        alerts=list(s.alerts),
        alert_rows=rows,
        summary=[],
        score=sc,
        counters=counters,
        figures={},
        provenance=provenance_of(s, ingest or {}),
    )
    vr.summary = summary_lines(vr)
    return vr


def review_flight(path: str | os.PathLike[str], settings: ReviewSettings | None = None, *,
                  name: str | None = None, progress: Progress | None = None) -> FlightReview:
    """Review one flight log (``.tlog``, DataFlash ``.bin`` or monitor ``.mcap``).

    Writes ``report.html`` (self-contained), the figures as PNG and ``<name>.review.mcap`` under
    ``settings.out_dir/<name>/``. Never raises for bad data: an unreadable flight gives
    ``ok=False`` and ``error``. ``progress(fraction, samples)`` is called while reading.
    """
    settings = settings or ReviewSettings()
    started = time.perf_counter()
    path = os.fspath(path)
    name = name or flight_name(path)
    result = FlightReview(path=path, name=name, kind="?", estimates_from="?", ok=False)
    sink = None
    try:
        result.kind = flight_kind(path)
        if not Path(path).is_file():
            raise ReviewInputError(f"{path}: no such file")
        out = Path(settings.out_dir) / name
        out.mkdir(parents=True, exist_ok=True)
        result.out_dir = str(out)
        truth, truth_warning = _load_truth(path) if settings.use_truth else (None, None)
        if truth is not None:
            result.truth_file = str(truth_path(path))
            result.boot_offset_s = float(truth.get("boot_offset_s", 0.0) or 0.0)
        if settings.write_mcap:
            result.mcap = str(out / f"{name}.review.mcap")
            sink = McapSink(McapSettings(path=result.mcap))
        collector = Collector(sink)
        ingest_settings = settings.ingest
        if settings.write_mcap and not ingest_settings.keep_raw:
            ingest_settings = replace(ingest_settings, keep_raw=True)
        if result.kind == "mcap":
            contents = read_mcap(path, progress)
            has_est = any(k == "estimate" for k, _ in contents.payloads)
            if settings.estimates == "mcap" and not has_est:
                raise ReviewInputError(f"{path}: no /uavfdd/estimate messages to review (use --rerun)")
            rerun = settings.estimates == "rerun" or (settings.estimates == "auto" and not has_est)
            result.estimates_from = "rerun" if rerun else "mcap"
            runner = _Runner(settings, collector, rerun)
            if not rerun:
                for kind, payload in contents.payloads:
                    collector.output(kind, payload)
            ingester = ingest_mcap_raw(contents, ingest_settings, runner)
            runner.finish()
            if contents.undecodable:
                ingester.stats.count("mcap_undecodable", contents.undecodable)
            if contents.truncated:
                ingester.stats.count("mcap_truncated")
        else:
            if settings.estimates == "mcap":
                raise ReviewInputError(f"{path}: recorded estimates exist only in an MCAP (drop --from-mcap-estimates)")
            result.estimates_from = "rerun"
            runner = _Runner(settings, collector, True)
            ingester = ingest_log(path, ingest_settings, runner, progress)
            runner.finish()
        result.ingest = ingester.stats.as_dict()
        if truth_warning:
            result.ingest["truth_warning"] = truth_warning
        series = collector.series()
        if not series:
            raise ReviewInputError(f"{path}: no telemetry from any vehicle")
        result.vehicles = [_vehicle_review(s, truth, settings, result.ingest) for s in series]
        result.html = write_flight_report(result, series, truth, dpi=settings.dpi, write_png=settings.write_png)
        result.ok = True
    except (ReviewInputError, OSError, ValueError) as exc:
        result.error = str(exc)
    except Exception as exc:  # one bad flight must not end a batch of thousands: report it
        result.error = f"internal error: {type(exc).__name__}: {exc}"
    finally:
        if sink is not None:
            sink.close()
        result.elapsed_s = time.perf_counter() - started
    return result


# --------------------------------------------------------------------------------------- batch
LOG_SUFFIXES = (".tlog", ".bin", ".ulg", ".mcap")


def expand_inputs(inputs: Sequence[str | os.PathLike[str]], out_dir: str | None = None) -> list[str]:
    """Files and directories → flight files (directories searched recursively, sorted).

    The review's own ``*.review.mcap`` files (and anything under ``out_dir``) are skipped.
    Raises :class:`ReviewInputError` for a missing path or when nothing is found.
    """
    out: list[str] = []
    skip = Path(out_dir).resolve() if out_dir else None
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            for f in sorted(p.rglob("*")):
                if not f.is_file() or not f.name.lower().endswith(LOG_SUFFIXES):
                    continue
                if f.name.lower().endswith(".review.mcap"):
                    continue
                if skip is not None and skip in f.resolve().parents:
                    continue
                out.append(str(f))
        elif p.is_file():
            out.append(str(p))
        else:
            raise ReviewInputError(f"{p}: no such file or directory")
    if not out:
        raise ReviewInputError("no flight logs (.tlog, .bin, .ulg, .mcap) found in " + ", ".join(map(str, inputs)))
    return list(dict.fromkeys(out))


def unique_names(paths: Sequence[str]) -> list[str]:
    """One report directory name per flight; repeated file names get ``-2``, ``-3`` …"""
    seen: dict[str, int] = {}
    out = []
    for p in paths:
        base = flight_name(p)
        n = seen.get(base, 0) + 1
        seen[base] = n
        out.append(base if n == 1 else f"{base}-{n}")
    return out


def _dask_client(address: str) -> Any:
    try:
        from dask.distributed import Client
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise RuntimeError(
            "--dask needs dask.distributed: pip install 'uavfdd[dask]' (or 'dask[distributed]')"
        ) from exc
    return Client(address)


def _failed(path: str, name: str, exc: BaseException) -> FlightReview:
    return FlightReview(path=str(path), name=name, kind="?", estimates_from="?", ok=False,
                        error=f"worker failed: {type(exc).__name__}: {exc}")


def review_many(
    paths: Sequence[str],
    settings: ReviewSettings,
    *,
    jobs: int | None = None,
    dask_address: str | None = None,
    on_done: Callable[[FlightReview, int, int], None] | None = None,
) -> BatchReview:
    """Review ``paths`` in parallel (process pool of ``jobs`` workers, default: every core; or a Dask
    cluster at ``dask_address``), then write ``index.html`` and ``flights.csv`` in ``settings.out_dir``.

    Results are returned in the order of ``paths``; ``on_done(review, n_done, n_total)`` is called as
    each finishes.
    """
    started = time.perf_counter()
    names = unique_names(paths)
    n = len(paths)
    results: list[FlightReview | None] = [None] * n
    done = 0

    def finished(i: int, r: FlightReview) -> None:
        nonlocal done
        results[i] = r
        done += 1
        if on_done is not None:
            on_done(r, done, n)

    if dask_address:
        client = _dask_client(dask_address)
        try:
            from dask.distributed import as_completed

            futures = [client.submit(review_flight, p, settings, name=nm, pure=False)
                       for p, nm in zip(paths, names, strict=True)]
            index = {f.key: i for i, f in enumerate(futures)}
            for fut in as_completed(futures):
                i = index[fut.key]
                try:
                    r = fut.result()
                except Exception as exc:  # worker lost, result not transferable …
                    r = _failed(paths[i], names[i], exc)
                finished(i, r)
        finally:
            client.close()
    elif (jobs or 0) == 1 or n == 1:
        for i, (p, nm) in enumerate(zip(paths, names, strict=True)):
            finished(i, review_flight(p, settings, name=nm))
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        workers = min(n, jobs or os.cpu_count() or 1)
        # spawn: workers start clean (no inherited threads or locks), numba loads its on-disk cache
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futs = {pool.submit(review_flight, p, settings, name=nm): i
                    for i, (p, nm) in enumerate(zip(paths, names, strict=True))}
            for fut in as_completed(futs):
                i = futs[fut]
                try:
                    r = fut.result()
                except Exception as exc:  # e.g. a worker killed by the OOM killer
                    r = _failed(paths[i], names[i], exc)
                finished(i, r)
    flights = [r for r in results if r is not None]
    out = Path(settings.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = write_csv(flights, out / "flights.csv")
    index = write_index(flights, out / "index.html", out)
    return BatchReview(flights, index, csv_path, time.perf_counter() - started)
