"""Running the pipeline: :func:`run_pipeline` until the source ends or a signal stops it, and the
``uavfdd monitor`` / ``uavfdd replay`` entry points.

Signal handlers only set an event; :func:`run_pipeline` does the stop on the main thread.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from ..ingest import IngestError, Source
from ..settings import MonitorSettings
from ..sinks.base import Sink
from .monitor import Monitor
from .summary import Summary


@contextlib.contextmanager
def _signals_set(event: threading.Event) -> Iterator[None]:
    """SIGINT/SIGTERM only set ``event`` while inside (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}

    def handler(signum: int, frame: Any) -> None:
        event.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            previous[sig] = signal.signal(sig, handler)
        except (ValueError, OSError):
            pass
    try:
        yield
    finally:
        for sig, h in previous.items():
            with contextlib.suppress(ValueError, OSError):
                signal.signal(sig, h)


def run_pipeline(
    source: str | Source,
    settings: MonitorSettings,
    *,
    stop_event: threading.Event | None = None,
    extra_sinks: Sequence[Sink] = (),
    progress: bool = False,
    handle_signals: bool = True,
    on_start: Callable[[Monitor], None] | None = None,
) -> Summary:
    """Run the pipeline until the source ends or ``stop_event`` is set (SIGINT/SIGTERM set it).

    Raises :class:`~uavfdd.ingest.IngestError` if the source cannot be opened (a port in use, a
    missing log), and the sinks' errors if they cannot be opened (a Zenoh port in use). What goes
    wrong once running (no heartbeat within ``wait_timeout_s``, a log that is not MAVLink, a full
    disk) is in the summary's ``failures`` and ``exit_code``. ``on_start(monitor)`` is called once the
    link listens and the sinks are open.
    """
    stop = stop_event or threading.Event()
    cm = _signals_set(stop) if handle_signals else contextlib.nullcontext()
    with cm:
        mon = Monitor(source, settings, extra_sinks=extra_sinks, stop_event=stop)
        try:
            mon.start()
        except IngestError:
            if stop.is_set():
                s = mon.summary()
                s.reason = "stopped before a vehicle was seen"
                return s
            raise
        bar = None
        try:
            if on_start is not None:
                on_start(mon)
            if progress and settings.monitor.progress and not settings.monitor.quiet:
                from ..sinks.console import ProgressBar

                bar = ProgressBar(1.0, label="replay")
            while not stop.is_set():
                if mon.finished.wait(0.2):
                    break
                if bar is not None and math.isfinite(mon.progress):
                    bar.update(mon.progress, mon.summary_data.samples)
            if bar is not None:
                bar.update(1.0 if mon.finished.is_set() else mon.progress, mon.summary_data.samples)
        finally:
            if bar is not None:
                bar.close()
            mon.stop()
            summary = mon.finish_summary()
    return summary


def run_monitor(connection: str, settings: MonitorSettings, **kw: Any) -> Summary:
    """``uavfdd monitor CONNECTION``: monitor a live link (or any source) until SIGINT/SIGTERM."""
    return run_pipeline(connection, settings, **kw)


def run_replay(path: str | os.PathLike[str], settings: MonitorSettings, **kw: Any) -> Summary:
    """``uavfdd replay LOG``: the same pipeline over a ``.tlog`` / ``.bin``, paced or ``fast``."""
    p = Path(path)
    if not p.is_file():
        raise IngestError(f"no such log file: {p}")
    kw.setdefault("progress", settings.monitor.fast)
    return run_pipeline(str(p), settings, **kw)

