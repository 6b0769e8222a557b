"""What ``uavfdd review`` does on a terminal: one flight with a progress bar, or a batch with a
per-flight line; prints the summaries and where the reports are."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import IO

from ..sinks.console import ProgressBar
from .results import FlightReview
from .run import ReviewSettings, expand_inputs, review_flight, review_many


def _print_flight(fr: FlightReview, out: IO[str], err: IO[str]) -> None:
    truth_warning = (fr.ingest or {}).get("truth_warning")
    if truth_warning:
        print(f"warning: {truth_warning}", file=err)
    if not fr.ok:
        print(f"{fr.path}: FAILED: {fr.error}", file=out)
        return
    for v in fr.vehicles:
        for line in v.summary:
            print(f"  {line}", file=out)
    print(f"  report: {fr.html}" + (f"  mcap: {fr.mcap}" if fr.mcap else ""), file=out)


def run_review(inputs: Sequence[str], settings: ReviewSettings, *, jobs: int | None = None,
               dask_address: str | None = None, stdout: IO[str] | None = None,
               stderr: IO[str] | None = None) -> int:
    """Review ``inputs`` (files and/or directories); 0 if every flight was reviewed, 1 otherwise."""
    out = stdout or sys.stdout
    err = stderr or sys.stderr
    paths = expand_inputs(inputs, settings.out_dir)
    single = len(paths) == 1 and not any(Path(p).is_dir() for p in inputs) and not dask_address
    if single:
        bar = ProgressBar(1.0, err, label=f"review {Path(paths[0]).name}")
        try:
            fr = review_flight(paths[0], settings, progress=bar.update)
        finally:
            bar.close()
        print(f"{fr.path} ({fr.elapsed_s:.1f} s)", file=out)
        _print_flight(fr, out, err)
        return 0 if fr.ok else 1
    print(f"reviewing {len(paths)} flight(s)" + (f" on Dask at {dask_address}" if dask_address else ""), file=err)

    def done(fr: FlightReview, n: int, total: int) -> None:
        state = "ok" if fr.ok else f"FAILED: {fr.error}"
        n_alerts = sum(sum(v.alerts_per_sensor().values()) for v in fr.vehicles)
        print(f"[{n}/{total}] {fr.name}: {state}, {n_alerts} alert(s), {fr.elapsed_s:.1f} s", file=err, flush=True)

    batch = review_many(paths, settings, jobs=jobs, dask_address=dask_address, on_done=done)
    for fr in batch.flights:
        print(f"{fr.path}", file=out)
        _print_flight(fr, out, err)
    n_bad = sum(1 for f in batch.flights if not f.ok)
    print(f"{len(batch.flights)} flight(s) in {batch.elapsed_s:.1f} s, {n_bad} failed; "
          f"index: {batch.index_html}  csv: {batch.csv}", file=out)
    return 0 if n_bad == 0 else 1
