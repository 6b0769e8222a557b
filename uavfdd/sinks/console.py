"""Human-readable output on a terminal: alert lines, a live status line, and a progress bar.

On a TTY, :class:`ConsoleSink` keeps one ``\\r``-updated status line (vehicle, t_boot, estimate rate,
queue depth, link health, p_af, active alerts or LINK LOST, and what the monitor is waiting for) and
prints every alert and every notice (:mod:`uavfdd.monitor.notices`: a heartbeat awaited, the
estimator compiling, the link lost and regained, a sink failing) as a full line above it. When the
stream is not a terminal (a pipe, a log file, a test's ``StringIO``) it prints the alert lines and the
notices, an ongoing one (the seconds spent waiting) at most every :data:`PIPED_ONGOING_S`.
``errors_only`` prints nothing but the warning and error notices. :class:`ProgressBar` (for
``replay --fast``) is silent when not on a TTY.

The formatting functions are shared with ``uavfdd subscribe``.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import IO, Any

from ..channels import CHANNELS, SENSORS, Channel, channel
from .base import BaseSink

PIPED_ONGOING_S = 10.0
"""Host seconds between two lines of the same ongoing notice when the stream is not a terminal."""


def _num(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _fmt(v: Any, spec: str) -> str:
    x = _num(v)
    return format(x, spec) if math.isfinite(x) else "?"


def _shown(ch: Channel, v: Any, spec: str) -> str:
    """An SI value of ``ch`` in its display unit with its symbol (``22.0 m/s``, ``+2.00°``; ``?`` if unknown)."""
    return ch.with_symbol(_fmt(ch.to_display(_num(v)), spec))


def format_alert(payload: dict[str, Any]) -> str:
    """One readable line, e.g. ``12.34 s sys1 RAISED airspeed bias +4.8 ± 0.3 m/s (p=0.99)``.

    Angle biases (aoa, sideslip) are shown in degrees. Missing or non-numeric values show as ``?``;
    a sensor name outside :data:`~uavfdd.channels.SENSORS` shows its value as it is, without a unit.
    An alert of another kind than a bias (``stuck``, ``drift``) shows its kind and its message instead:
    its bias is an offset off the estimate, and no fault probability stands behind it.
    """
    sensor = str(payload.get("sensor", "?"))
    kind = str(payload.get("kind") or "bias")
    head = f"{_fmt(payload.get('t_boot'), '.2f')} s {payload.get('vehicle', '?')} {str(payload.get('state', '?')).upper()}"
    if kind != "bias":  # its message names the sensor and the kind: "aoa stuck: reading frozen, …"
        return " ".join(f"{head} {payload.get('message') or f'{sensor} {kind}'}".split())
    ch = channel(sensor) if sensor in SENSORS else None
    unit, scale = (ch.unit, ch.scale) if ch is not None else ("", 1.0)
    bias = _num(payload.get("bias")) * scale
    sigma = _num(payload.get("bias_sigma")) * scale
    line = (
        f"{head} {sensor} bias {_fmt(bias, '+.1f')} ± {_fmt(sigma, '.1f')} "
        f"{unit} (p={_fmt(payload.get('p_fault'), '.2f')})"
    )
    return " ".join(line.split())


def format_link(stats: dict[str, Any] | None) -> str:
    """``link 1,650 pkts, 13 lost (0.8 %), 157/s`` from a link-statistics table ("" without one)."""
    if not stats or not stats.get("received"):
        return ""
    pct = stats.get("loss_pct")
    rate = stats.get("rate_hz")
    text = f"link {int(stats['received']):,} pkts, {int(stats.get('lost') or 0):,} lost"
    text += f" ({pct:.1f} %)" if pct is not None else ""
    return text + (f", {rate:.0f}/s" if rate is not None else "")


def format_estimate(payload: dict[str, Any]) -> str:
    """One readable line for an estimate: state, probabilities and fault estimate (angles in degrees)."""
    x = payload.get("x") or {}
    f = payload.get("f") or {}
    state = " ".join(f"{name}={_shown(ch, x.get(ch.key), '.1f')}" for name, ch in zip("Vαβ", CHANNELS, strict=True))
    faults = ", ".join(_shown(ch, f.get(ch.key), "+.2f") for ch in CHANNELS)
    return (
        f"{_fmt(payload.get('t_boot'), '.2f')} s {payload.get('vehicle', '?')} estimate "
        f"{'active' if payload.get('active') else 'idle'} {state} "
        f"p_af={_fmt(payload.get('p_af'), '.2f')}{' FAULT' if payload.get('fault') else ''} "
        f"f=[{faults}]"
    )


def format_status(payload: dict[str, Any]) -> str:
    """One readable line for a status payload (missing counters are simply left out)."""
    counters = payload.get("counters") or {}
    parts = [f"{_fmt(payload.get('t_boot'), '.2f')} s", str(payload.get("vehicle", "?")), "status"]
    parts.append(str(payload.get("state", "?")))
    if "rate_hz" in counters:
        parts.append(f"{_fmt(counters['rate_hz'], '.1f')} Hz")
    if "queue_depth" in counters:
        parts.append(f"queue {counters['queue_depth']}")
    if counters.get("dropped"):
        parts.append(f"dropped {counters['dropped']}")
    link = payload.get("link") or {}
    if link.get("telemetry_gap"):
        parts.append("LINK LOST")
    if format_link(link.get("stats")):
        parts.append(format_link(link.get("stats")))
    alerts = payload.get("active_alerts") or []
    if alerts:
        parts.append("ALERTS " + ",".join(map(str, alerts)))
    if payload.get("message"):
        parts.append(f"– {payload['message']}")
    return " ".join(parts)


def _isatty(stream: IO[str]) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class ConsoleSink(BaseSink):
    """Alerts and notices as lines, plus a live status line when ``stream`` is a terminal.

    ``interval_s`` limits how often the status line is redrawn (host time from ``clock``).
    ``errors_only``: print only the warning and error notices (``--quiet``, ``--no-console``).
    """

    def __init__(
        self,
        stream: IO[str] | None = None,
        interval_s: float = 0.5,
        *,
        errors_only: bool = False,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.interval_s = float(interval_s)
        self.errors_only = errors_only
        self.tty = _isatty(self.stream) and not errors_only
        self._clock = clock
        self._last_draw = -math.inf
        self._line_len = 0
        self._closed = False
        self._vehicles: dict[str, dict[str, Any]] = {}
        self._rate: dict[str, tuple[float, int]] = {}
        self._ongoing: dict[str, str] = {}  # notice kind → its text, while it lasts
        self._ongoing_printed: dict[str, float] = {}  # notice kind → host time it was last printed (piped)

    # -- Sink protocol ---------------------------------------------------------------------------
    def on_notice(self, notice: Any) -> None:
        """A notice of the monitor (:class:`~uavfdd.monitor.notices.Notice`): a line, or on a terminal an
        ongoing state in the status line (a later notice of the same kind ends it)."""
        if self._closed:
            return
        level = getattr(notice, "level", "info")
        if self.errors_only and level == "info":
            return
        kind, text = str(getattr(notice, "kind", "")), str(getattr(notice, "text", notice))
        line = text if level == "info" else f"{level}: {text}"
        if getattr(notice, "ongoing", False):
            self._ongoing[kind] = line
            if self.tty:
                self._draw(force=True)
                return
            now = self._clock()
            if now - self._ongoing_printed.get(kind, -math.inf) < PIPED_ONGOING_S:
                return
            self._ongoing_printed[kind] = now
        else:
            self._ongoing.pop(kind, None)
            self._ongoing_printed.pop(kind, None)
        self._clear_line()
        self._write(line + "\n")
        self._draw(force=True)

    def on_alert(self, payload: dict[str, Any]) -> None:
        if self._closed or self.errors_only:
            return
        v = self._vehicle(payload)
        active: set[str] = v.setdefault("alerts", set())
        sensor = str(payload.get("sensor", "?"))
        if payload.get("state") == "raised":
            active.add(sensor)
        else:
            active.discard(sensor)
        self._clear_line()
        self._write(format_alert(payload) + "\n")
        self._draw(force=True)

    def on_estimate(self, payload: dict[str, Any]) -> None:
        if self._closed or self.errors_only:
            return
        v = self._vehicle(payload)
        v["t_boot"] = payload.get("t_boot")
        v["p_af"] = payload.get("p_af")
        v["n_est"] = v.get("n_est", 0) + 1
        self._draw()

    def on_status(self, payload: dict[str, Any]) -> None:
        if self._closed or self.errors_only:
            return
        v = self._vehicle(payload)
        v["status"] = payload
        if "t_boot" in payload and v.get("t_boot") is None:
            v["t_boot"] = payload.get("t_boot")
        self._draw(force=str(payload.get("message") or "").startswith("link "))

    def flush(self) -> None:
        try:
            self.stream.flush()
        except (AttributeError, ValueError, OSError):
            pass

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.tty and self._line_len:
            self._write("\n")
        self.flush()

    # -- internals -------------------------------------------------------------------------------
    def _vehicle(self, payload: dict[str, Any]) -> dict[str, Any]:
        return self._vehicles.setdefault(str(payload.get("vehicle", "?")), {})

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (ValueError, OSError):  # closed stream, broken pipe: never crash the worker
            self._closed = True

    def _clear_line(self) -> None:
        if self.tty and self._line_len:
            self._write("\r" + " " * self._line_len + "\r")
            self._line_len = 0

    def status_line(self) -> str:
        """The text of the live status line (one segment per vehicle, then the ongoing notices)."""
        now = self._clock()
        segs = []
        for name, v in sorted(self._vehicles.items()):
            status = v.get("status") or {}
            counters = status.get("counters") or {}
            rate = counters.get("rate_hz")
            if rate is None:
                t0, n0 = self._rate.get(name, (now, v.get("n_est", 0)))
                if name not in self._rate:
                    self._rate[name] = (t0, n0)
                dt = now - t0
                rate = (v.get("n_est", 0) - n0) / dt if dt > 0 else math.nan
            seg = f"{name} t={_fmt(v.get('t_boot'), '.1f')}s {_fmt(rate, '.1f')}Hz"
            if "queue_depth" in counters:
                seg += f" q={counters['queue_depth']}"
            if counters.get("dropped"):
                seg += f" drop={counters['dropped']}"
            link = status.get("link") or {}
            if format_link(link.get("stats")):
                seg += " " + format_link(link.get("stats"))
            seg += f" p_af={_fmt(v.get('p_af'), '.2f')}"
            alerts = sorted(v.get("alerts") or ())
            if alerts:
                seg += f" ALERT {','.join(alerts)}"
            seg += " LINK LOST" if link.get("telemetry_gap") else ("" if alerts else " ok")
            segs.append(seg)
        segs.extend(self._ongoing.values())
        return " | ".join(segs)

    def _draw(self, force: bool = False) -> None:
        if not self.tty:
            return
        now = self._clock()
        if not force and now - self._last_draw < self.interval_s:
            return
        self._last_draw = now
        text = self.status_line()
        pad = max(0, self._line_len - len(text))
        self._write("\r" + text + " " * pad)
        self._line_len = len(text)


class ProgressBar:
    """``replay --fast`` progress on a terminal: fraction done, samples/s, ETA. Silent when not a TTY.

    Call :meth:`update` with the amount done so far (same unit as ``total``) and the number of samples
    processed; :meth:`close` ends the line.
    """

    def __init__(
        self,
        total: float,
        stream: IO[str] | None = None,
        *,
        label: str = "replay",
        interval_s: float = 0.2,
        width: int = 30,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not total > 0:
            raise ValueError(f"ProgressBar total must be > 0, got {total!r}")
        self.total = float(total)
        self.stream = sys.stderr if stream is None else stream
        self.tty = _isatty(self.stream)
        self.label = label
        self.interval_s = interval_s
        self.width = width
        self._clock = clock
        self._t0 = clock()
        self._last = -math.inf
        self._closed = False

    def render(self, done: float, samples: int = 0) -> str:
        """The progress text for ``done`` of ``total`` after ``samples`` samples."""
        frac = min(max(done / self.total, 0.0), 1.0) if math.isfinite(done) else 0.0
        elapsed = max(self._clock() - self._t0, 1e-9)
        rate = samples / elapsed
        eta = elapsed * (1.0 - frac) / frac if frac > 0 else math.nan
        filled = int(round(frac * self.width))
        bar = "#" * filled + "-" * (self.width - filled)
        eta_s = f"{eta:.0f}s" if math.isfinite(eta) else "?"
        return f"{self.label} [{bar}] {frac * 100:5.1f}% {rate:,.0f} samples/s ETA {eta_s}"

    def update(self, done: float, samples: int = 0) -> None:
        if not self.tty or self._closed:
            return
        now = self._clock()
        if now - self._last < self.interval_s and done < self.total:
            return
        self._last = now
        try:
            self.stream.write("\r" + self.render(done, samples))
            self.stream.flush()
        except (ValueError, OSError):
            self._closed = True

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.tty:
            try:
                self.stream.write("\n")
                self.stream.flush()
            except (ValueError, OSError):
                pass

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
