"""The run's sinks: which ones the settings open, and handing every payload to each of them.

A sink that raises is counted (``sink_errors`` in the summary and in status payloads) and never
stops the worker; the first failure of each (sink, operation) is kept as text and reported at once
(``on_failure``: the run then fails, README "Exit codes"). Closing flushes and closes **every** sink,
even if one raises. Notices (:mod:`uavfdd.monitor.notices`) go only to sinks that have an ``on_notice``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from ..ingest import Source
from ..settings import MonitorSettings
from ..sinks.base import Sink
from ..sinks.mcap_sink import McapSettings
from .threaded_sink import ThreadedSink

KINDS = ("estimate", "alert", "status", "raw", "sample")
"""What a sink receives: ``kind`` is handed to its ``on_<kind>``."""
OPTIONAL_KINDS = ("notice",)
"""What a sink receives only if it has an ``on_<kind>``."""


def mcap_enabled(settings: McapSettings) -> bool:
    """An empty path or ``none`` means no recording."""
    return bool(settings.path) and settings.path.strip().lower() != "none"


@dataclass
class SinkEntry:
    """A sink and the name its errors are counted under."""

    name: str
    sink: Sink


class SinkSet:
    """The sinks of a run, each under a unique name; payloads go to every one, failures are counted.

    ``errors``: the run's list of error texts, to which the first failure of each (sink, operation)
    is added; ``on_failure(name, operation, exception)`` is called then too. Add the sinks, then
    :meth:`seal` the set before the first payload.
    """

    def __init__(self, errors: list[str],
                 on_failure: Callable[[str, str, BaseException], None] | None = None) -> None:
        self.entries: list[SinkEntry] = []
        self.error_counts: dict[str, int] = {}
        """Failures per sink name."""
        self._errors = errors
        self._on_failure = on_failure
        self._reported: set[tuple[str, str]] = set()
        self._dispatch: dict[str, list[tuple[str, Callable[[Any], None]]]] = {}
        self._raw_dispatch: list[tuple[str, Callable[[Any], None], bool]] = []

    def add(self, name: str, sink: Sink) -> None:
        self.entries.append(SinkEntry(name, sink))

    def seal(self) -> None:
        """Make the names unique (a second ``Recorder`` is ``Recorder2``), zero their error counts and
        look up each sink's ``on_<kind>`` once."""
        seen: dict[str, int] = {}
        for e in self.entries:
            n = seen.get(e.name, 0)
            seen[e.name] = n + 1
            if n:
                e.name = f"{e.name}{n + 1}"
        self.error_counts = {e.name: 0 for e in self.entries}
        self._dispatch = {  # a sink written before a kind existed (no ``on_sample``) does not get it
            kind: [(e.name, fn) for e in self.entries if (fn := getattr(e.sink, f"on_{kind}", None)) is not None]
            for kind in KINDS
        }
        for kind in OPTIONAL_KINDS:
            self._dispatch[kind] = [(e.name, getattr(e.sink, f"on_{kind}")) for e in self.entries
                                    if callable(getattr(e.sink, f"on_{kind}", None))]
        self._raw_dispatch = [(e.name, *((e.sink.on_raw_batch, True) if hasattr(e.sink, "on_raw_batch")
                                         else (e.sink.on_raw, False)))
                              for e in self.entries if hasattr(e.sink, "on_raw")]

    def wants(self, kind: str) -> bool:
        """True if some sink receives ``kind`` (the worker skips raw records nobody takes)."""
        return bool(self._dispatch.get(kind))

    def emit_raw(self, messages: list[Any]) -> None:
        """Hand a run of raw records to every sink: as one list to a sink that has ``on_raw_batch``,
        one by one to the others."""
        for name, fn, batch in self._raw_dispatch:
            try:
                if batch:
                    fn(messages)
                else:
                    for m in messages:
                        fn(m)
            except Exception as exc:  # noqa: BLE001 - a sink must never stop the worker
                self._failed(name, "raw", exc)

    def emit(self, kind: str, payload: Any) -> None:
        """Hand ``payload`` to every sink's ``on_<kind>``."""
        for name, fn in self._dispatch.get(kind, ()):
            try:
                fn(payload)
            except Exception as exc:  # noqa: BLE001 - a sink must never stop the worker
                self._failed(name, kind, exc)

    def close(self) -> dict[str, dict[str, Any]]:
        """Flush and close every sink; returns the final ``stats`` of those that keep some, by name."""
        for e in self.entries:
            for op in ("flush", "close"):
                try:
                    getattr(e.sink, op)()
                except Exception as exc:  # noqa: BLE001 - every sink must get its close
                    self._failed(e.name, op, exc)
        stats = {e.name: getattr(e.sink, "stats", None) for e in self.entries}
        return {name: dict(s) for name, s in stats.items() if isinstance(s, dict)}

    def _failed(self, name: str, op: str, exc: BaseException) -> None:
        """Count a sink failure; the first one of each (sink, operation) is kept as text."""
        self.error_counts[name] = self.error_counts.get(name, 0) + 1
        key = (name, op)
        if key not in self._reported:
            self._reported.add(key)
            self._errors.append(f"sink {name} {op}: {type(exc).__name__}: {exc}")
            if self._on_failure is not None and not any(n == name for n, _ in self._reported - {key}):
                self._on_failure(name, op, exc)


@dataclass(frozen=True)
class SinkChoice:
    """Which sinks a run gets: ``given`` instead of those the settings ask for (None: the settings'),
    and ``extra`` beside them. ``console_stream``: where the console sink writes (None: standard error)."""

    given: Sequence[Sink] | None = None
    extra: Sequence[Sink] = ()
    console_stream: IO[str] | None = None

    def open(self, settings: MonitorSettings, source: Source | None, into: SinkSet) -> str | None:
        """Open the sinks into ``into`` and seal it; returns the MCAP file recorded to, if any."""
        mcap_path = None
        if self.given is not None:
            for sink in self.given:
                into.add(type(sink).__name__, sink)
        else:
            open_sinks(settings, source, self.console_stream, into)
            mcap_path = settings.mcap.path if mcap_enabled(settings.mcap) else None
        for sink in self.extra:
            into.add(type(sink).__name__, sink)
        into.seal()
        return mcap_path


def open_sinks(settings: MonitorSettings, source: Source | None, console_stream: IO[str] | None,
               into: SinkSet) -> None:
    """Open the sinks ``settings`` ask for, in this order: console, MCAP, Zenoh, the live Foxglove view,
    STATUSTEXT.

    Each is added to ``into`` as soon as it is open, so that closing ``into`` closes what was opened
    if a later one fails. On a live link MCAP and the Foxglove view are written on their own threads
    (``mcap_thread``: their JSON encoding never delays an estimate) and STATUSTEXT (``statustext``)
    goes back on the link. The Foxglove view's address is printed (unless ``quiet``). Without
    ``console`` (or ``quiet``) the console still prints the warnings and errors the monitor notices.
    """
    s = settings
    live = bool(getattr(source, "live", False))
    from ..sinks.console import ConsoleSink

    into.add("console", ConsoleSink(console_stream, errors_only=not s.monitor.console or s.monitor.quiet))
    if mcap_enabled(s.mcap):
        from ..sinks.mcap_sink import McapSink

        Path(s.mcap.path).parent.mkdir(parents=True, exist_ok=True)
        mcap: Sink = McapSink(s.mcap)
        if live and s.monitor.mcap_thread:
            mcap = ThreadedSink(mcap, name="mcap")
        into.add("mcap", mcap)
    if s.zenoh.enabled:
        from ..sinks.zenoh_sink import ZenohSink

        into.add("zenoh", ZenohSink(s.zenoh))
    if s.foxglove.listen:
        from ..sinks.foxglove_live import FoxgloveLiveSink

        live_view = FoxgloveLiveSink(s.foxglove)
        if not s.monitor.quiet:
            print(f"uavfdd: Foxglove live view on {live_view.url} (Foxglove: Open connection → Foxglove WebSocket)",
                  file=console_stream or sys.stderr, flush=True)
        into.add("foxglove", ThreadedSink(live_view, name="foxglove") if live and s.monitor.mcap_thread else live_view)
    if s.monitor.statustext and live:
        from ..sinks.statustext import StatustextSink

        assert source is not None
        into.add("statustext", StatustextSink(source.send_statustext))
