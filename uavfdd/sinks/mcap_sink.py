"""MCAP flight record (the README's *Live monitor*): estimates, alerts, status and raw MAVLink on the vehicle timeline.

Channels (all ``message_encoding="json"``, ``schema_encoding="jsonschema"``, one schema per channel so
Foxglove can decode every topic):

- ``/uavfdd/alert`` (``uavfdd.Alert``), ``/uavfdd/estimate`` (``uavfdd.Estimate``),
  ``/uavfdd/status`` (``uavfdd.Status``): the same JSON bytes as on Zenoh;
- ``/uavfdd/log`` (``foxglove.Log``): every alert again as a log line (raised → WARNING, cleared → INFO);
- ``/mavlink/<NAME>``: each raw MAVLink message's fields (``RawMessage.fields``) plus ``_sysid``,
  ``_compid`` and ``_host_time``; one channel and one generated schema (``mavlink.<NAME>``) per message name.

Times: ``log_time`` and ``publish_time`` are the vehicle clock ``t_boot`` in nanoseconds, so the file
plays back on the flight's own timeline. If ``t_boot`` goes backwards (the vehicle rebooted) the
messages are still written (MCAP allows non-monotonic log times); the number of such regressions is
counted in :attr:`McapSink.stats` and recorded in the closing metadata record. Messages whose time is
not finite are counted and skipped; negative times are clamped to zero. NaN values are written as
``null``.

Durability: chunks are zstd-compressed and at most ``chunk_size`` bytes; in addition the current chunk
is closed and written to the OS every ``flush_interval_s`` seconds (host time), so after a crash at
most that much data is lost. :meth:`McapSink.close` writes the summary and footer; it is idempotent
and safe to call from a signal handler (a close that interrupts a write is deferred until the write
returns).

A write that fails (a full disk, an I/O error) raises :class:`McapWriteError` once, and recording
stops: later messages are counted as ``lost_after_failure``. On close the file is cut back to the end
of the last chunk written whole and ended there (data end and footer, no summary), so it opens as a
finished MCAP holding everything up to that chunk; should even that fail, the cut file is a clean
prefix for :func:`recover`.

Recovering a file after SIGKILL or power loss (no summary/footer)::

    python tools/recover_mcap.py flight.mcap flight-recovered.mcap

or from Python ``uavfdd.sinks.mcap_sink.recover("flight.mcap", "flight-recovered.mcap")``. Recovery
reads the file sequentially with the MCAP stream reader, keeps every complete chunk up to the first
truncated or corrupt record, and writes a finished, indexed copy. The recovered messages are a
prefix, in order, of what was written.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mcap.data_stream import RecordBuilder
from mcap.exceptions import McapError
from mcap.records import Channel, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer

from .. import __version__, checks, payloads
from ..payloads import json_safe
from ..samples import RawMessage
from ._common import CloseGuard, encode
from .base import BaseSink

LIBRARY = f"uavfdd {__version__}"

FOXGLOVE_LOG_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
        },
        "level": {
            "title": "foxglove.LogLevel",
            "description": "0 unknown, 1 debug, 2 info, 3 warning, 4 error, 5 fatal",
            "oneOf": [
                {"title": "UNKNOWN", "const": 0},
                {"title": "DEBUG", "const": 1},
                {"title": "INFO", "const": 2},
                {"title": "WARNING", "const": 3},
                {"title": "ERROR", "const": 4},
                {"title": "FATAL", "const": 5},
            ],
        },
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
}
LOG_INFO = 2
LOG_WARNING = 3

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


@dataclass(frozen=True)
class McapSettings:
    """``[mcap]`` settings. ``path`` empty means "no MCAP recording"."""

    path: str = ""
    chunk_size: int = 512 * 1024
    compression: str = "zstd"
    raw_telemetry: bool = True
    flush_interval_s: float = 2.0
    fsync: bool = False

    def __post_init__(self) -> None:
        if self.compression not in _COMPRESSION:
            raise ValueError(f"[mcap].compression must be one of {sorted(_COMPRESSION)}, got {self.compression!r}")
        checks.within(self, "mcap", "chunk_size", 1024, 1 << 30)
        checks.finite(self, "mcap")
        checks.positive(self, "mcap", "flush_interval_s")


class McapWriteError(OSError):
    """Writing the MCAP file failed (e.g. no space left on the device); recording has stopped."""


class _RecordFile:
    """The file under the MCAP writer: each write lands whole (or raises), nothing is buffered, and the
    offset after the last writer call that completed is kept (:meth:`mark`), so that the file can be cut
    back to a record boundary (:meth:`cut`) after a failed write."""

    def __init__(self, path: str) -> None:
        self._fh = open(path, "wb", buffering=0)  # noqa: SIM115 - closed in close()
        self._pos = 0
        self.good = 0
        """Bytes from the start up to the end of the last complete writer call."""

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        total = len(view)
        while view:
            n = self._fh.write(view)
            if not n:
                raise OSError(f"write to {self._fh.name} made no progress")
            self._pos += n
            view = view[n:]
        return total

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass  # unbuffered

    def fileno(self) -> int:
        return self._fh.fileno()

    def mark(self) -> None:
        self.good = self._pos

    def cut(self) -> None:
        """Drop what follows the last mark (a partly written record)."""
        with contextlib.suppress(OSError):
            os.ftruncate(self._fh.fileno(), self.good)
        self._fh.seek(self.good)
        self._pos = self.good

    def close(self) -> None:
        self._fh.close()


def time_ns(t_boot: Any) -> int | None:
    """Vehicle time in seconds → MCAP nanoseconds (``None`` if not a finite number; negatives → 0)."""
    try:
        t = float(t_boot)
    except (TypeError, ValueError):
        return None
    if not math.isfinite(t):
        return None
    return max(0, round(t * 1e9))


def _json_type(value: Any) -> dict[str, Any]:
    if isinstance(value, bool):
        return {"type": "boolean"}
    if isinstance(value, int):
        return {"type": "integer"}
    if isinstance(value, float) or value is None:
        return {"type": ["number", "null"]}
    if isinstance(value, str):
        return {"type": "string"}
    if isinstance(value, list):
        items = {"type": ["number", "null"]} if all(isinstance(v, (int, float)) or v is None for v in value) else {}
        return {"type": "array", "items": items}
    if isinstance(value, dict):
        return {"type": "object"}
    return {}


def mavlink_schema(name: str, fields: dict[str, Any]) -> dict[str, Any]:
    """JSON schema for ``/mavlink/<name>`` generated from one (JSON-safe) field dict.

    Extra properties are allowed, so a later message with more fields (MAVLink 2 extensions) still
    validates.
    """
    props = {k: _json_type(v) for k, v in fields.items()}
    props.setdefault("_sysid", {"type": "integer"})
    props.setdefault("_compid", {"type": "integer", "description": "MAVLink source component (0: none)"})
    props.setdefault("_host_time", {"type": ["number", "null"], "description": "host time, s"})
    return {"title": f"mavlink.{name}", "type": "object", "properties": props, "additionalProperties": True}


def alert_log(payload: dict[str, Any], log_time_ns: int) -> dict[str, Any]:
    """``foxglove.Log`` record for an alert (raised → WARNING, cleared → INFO)."""
    level = LOG_WARNING if payload.get("state") == "raised" else LOG_INFO
    message = payload.get("message") or (
        f"{payload.get('sensor', '?')} {payload.get('state', '?')} bias={payload.get('bias')}"
    )
    return {
        "timestamp": {"sec": log_time_ns // 1_000_000_000, "nsec": log_time_ns % 1_000_000_000},
        "level": level,
        "message": str(message),
        "name": f"uavfdd/{payload.get('vehicle', '?')}",
        "file": "",
        "line": 0,
    }


class McapSink(BaseSink):
    """Write the monitor's outputs to an MCAP file (see the module docstring).

    ``clock`` (host monotonic seconds) only drives the periodic flush.
    """

    def __init__(self, settings: McapSettings, *, clock: Callable[[], float] = time.monotonic) -> None:
        if not settings.path:
            raise ValueError("McapSink needs settings.path (the MCAP file to write)")
        self.settings = settings
        self.path = settings.path
        self._clock = clock
        try:
            self._fh = _RecordFile(settings.path)
            self._writer = Writer(
                self._fh, chunk_size=settings.chunk_size, compression=_COMPRESSION[settings.compression]
            )
            self._writer.start(profile="", library=LIBRARY)
            self._writer.add_metadata(
                "uavfdd", {"version": __version__, "time_base": "vehicle boot clock (t_boot), ns"}
            )
        except OSError as exc:
            with contextlib.suppress(Exception):
                self._fh.close()
            raise McapWriteError(f"cannot write the MCAP file {settings.path}: {exc}") from exc
        self._fh.mark()
        self.failure: str | None = None
        """Why writing failed (None while it works)."""
        self._channels: dict[str, int] = {}
        self._last_t: int | None = None
        self._last_flush = clock()
        self.stats: dict[str, int] = {
            "messages": 0,
            "bad_time": 0,
            "time_regressions": 0,
            "encode_errors": 0,
            "write_errors": 0,
            "lost_after_failure": 0,
        }
        self._guard = CloseGuard(self._close_now)
        for kind, schema in payloads.SCHEMAS.items():
            self._channel(f"/uavfdd/{kind}", schema)
        self._channel("/uavfdd/log", FOXGLOVE_LOG_SCHEMA)

    # -- Sink protocol ---------------------------------------------------------------------------
    def on_estimate(self, payload: dict[str, Any]) -> None:
        self._guard.run(self._write_payload, "estimate", payload)

    def on_status(self, payload: dict[str, Any]) -> None:
        self._guard.run(self._write_payload, "status", payload)

    def on_alert(self, payload: dict[str, Any]) -> None:
        self._guard.run(self._write_alert, payload)

    def on_raw(self, message: RawMessage) -> None:
        if self.settings.raw_telemetry:
            self._guard.run(self._write_raw, message)

    def flush(self) -> None:
        self._guard.run(self._flush_now)

    def close(self) -> None:
        self._guard.close()

    @property
    def closed(self) -> bool:
        return self._guard.closed

    # -- internals -------------------------------------------------------------------------------
    def _channel(self, topic: str, schema: dict[str, Any]) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._writer.register_schema(
                name=schema.get("title", topic), encoding="jsonschema", data=json.dumps(schema).encode()
            )
            cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self._channels[topic] = cid
        return cid

    def _failed(self, exc: BaseException) -> None:
        """A write failed: recording stops; raised once, so the pipeline reports it."""
        self.stats["write_errors"] += 1
        if self.failure is None:
            self.failure = f"{type(exc).__name__}: {exc}"
            raise McapWriteError(f"writing {self.path} failed ({exc}): recording stopped, the file keeps "
                                 "what was written before") from exc

    def _add(self, channel_id: int, t_ns: int, data: bytes) -> None:
        if self.failure is not None:
            self.stats["lost_after_failure"] += 1
            return
        if self._last_t is not None and t_ns < self._last_t:
            self.stats["time_regressions"] += 1
        self._last_t = t_ns
        try:
            self._writer.add_message(channel_id=channel_id, log_time=t_ns, publish_time=t_ns, data=data)
        except OSError as exc:
            self._failed(exc)
            return
        self._fh.mark()
        self.stats["messages"] += 1
        now = self._clock()
        if now - self._last_flush >= self.settings.flush_interval_s:
            self._flush_now()

    def _write_payload(self, kind: str, payload: dict[str, Any]) -> None:
        t_ns = time_ns(payload.get("t_boot"))
        if t_ns is None:
            self.stats["bad_time"] += 1
            return
        try:
            data = encode(payload)
        except (ValueError, TypeError):
            self.stats["encode_errors"] += 1
            return
        self._add(self._channels[f"/uavfdd/{kind}"], t_ns, data)

    def _write_alert(self, payload: dict[str, Any]) -> None:
        self._write_payload("alert", payload)
        t_ns = time_ns(payload.get("t_boot"))
        if t_ns is not None:
            self._add(self._channels["/uavfdd/log"], t_ns, encode(alert_log(payload, t_ns)))

    def _write_raw(self, message: RawMessage) -> None:
        t_ns = time_ns(message.t)
        if t_ns is None:
            self.stats["bad_time"] += 1
            return
        try:
            fields = json_safe(dict(message.fields))
            fields["_sysid"] = int(message.sysid)
            fields["_compid"] = int(message.compid)
            fields["_host_time"] = json_safe(message.host_time)
            data = encode(fields)
        except (ValueError, TypeError):
            self.stats["encode_errors"] += 1
            return
        name = str(message.name) or "UNKNOWN"
        topic = f"/mavlink/{name}"
        cid = self._channels.get(topic)
        if cid is None:
            if self.failure is not None:
                self.stats["lost_after_failure"] += 1
                return
            try:
                cid = self._channel(topic, mavlink_schema(name, fields))
            except OSError as exc:
                self._failed(exc)
                return
        self._add(cid, t_ns, data)

    def _flush_now(self) -> None:
        self._last_flush = self._clock()
        if self.failure is not None:
            return
        try:
            self._writer.flush()
            self._fh.mark()
            if self.settings.fsync:
                os.fsync(self._fh.fileno())
        except OSError as exc:
            self._failed(exc)

    def _close_now(self) -> None:
        try:
            if self.failure is None:
                try:
                    self._writer.add_metadata("uavfdd.stats", {k: str(v) for k, v in self.stats.items()})
                    self._writer.finish()
                    if self.settings.fsync:
                        os.fsync(self._fh.fileno())
                    return
                except OSError as exc:
                    self.stats["write_errors"] += 1
                    self.failure = f"{type(exc).__name__}: {exc}"
            self._end_after_failure()
            raise McapWriteError(f"{self.path} ended early ({self.failure}): it holds the chunks written "
                                 "before the failure")
        finally:
            self._fh.close()

    def _end_after_failure(self) -> None:
        """Cut the file back to its last whole record and end it there: data end and a footer without a
        summary (a reader then reads the chunks in order). If that cannot be written either, the cut
        file is a clean prefix for :func:`recover`."""
        self._fh.cut()
        end = RecordBuilder()
        DataEnd(0).write(end)
        Footer(0, 0, 0).write(end)
        try:
            self._fh.write(end.end() + MCAP0_MAGIC)
            self.stats["ended_after_failure"] = 1
        except OSError:
            self._fh.cut()
            self.stats["ended_after_failure"] = 0


def recover(in_path: str | os.PathLike[str], out_path: str | os.PathLike[str], *, compression: str = "zstd") -> int:
    """Rewrite a possibly unfinished MCAP file (no summary/footer, truncated tail) as a finished one.

    Reads ``in_path`` sequentially with the stream reader, validating chunk CRCs, and stops at the first
    truncated or corrupt record. Schemas, channels, metadata and messages read up to there are written
    to ``out_path`` in their original order. Returns the number of messages recovered.
    Raises ``ValueError`` if ``in_path`` is not an MCAP file at all, and refuses ``out_path == in_path``.
    """
    if os.path.abspath(in_path) == os.path.abspath(out_path):
        raise ValueError("recover: output must be a different file from the input")
    if compression not in _COMPRESSION:
        raise ValueError(f"recover: compression must be one of {sorted(_COMPRESSION)}")
    count = 0
    with open(in_path, "rb") as src, open(out_path, "wb") as dst:
        writer = Writer(dst, compression=_COMPRESSION[compression])
        writer.start(profile="", library=f"{LIBRARY} (recovered)")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        reader = StreamReader(src, validate_crcs=True)
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except (McapError, EOFError, struct.error, ValueError, OSError) as exc:
                if count == 0 and not schema_ids and "magic" in str(exc).lower():
                    raise ValueError(f"{in_path}: not an MCAP file ({exc})") from exc
                break  # truncated or corrupt tail: keep what came before
            except Exception:  # zstandard.ZstdError and friends from a damaged chunk
                break
            if isinstance(record, Schema):
                if record.id not in schema_ids:
                    schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel):
                if record.id not in channel_ids:
                    channel_ids[record.id] = writer.register_channel(
                        topic=record.topic,
                        message_encoding=record.message_encoding,
                        schema_id=schema_ids.get(record.schema_id, 0),
                        metadata=dict(record.metadata),
                    )
            elif isinstance(record, Message):
                cid = channel_ids.get(record.channel_id)
                if cid is None:
                    continue
                writer.add_message(
                    channel_id=cid,
                    log_time=record.log_time,
                    publish_time=record.publish_time,
                    data=record.data,
                    sequence=record.sequence,
                )
                count += 1
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, dict(record.metadata))
        writer.add_metadata("uavfdd.recovered", {"from": os.fspath(in_path), "messages": str(count)})
        writer.finish()
    return count
