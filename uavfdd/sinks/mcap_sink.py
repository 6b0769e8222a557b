"""MCAP flight record (the README's *Live monitor* and *Foxglove*): estimates, alerts, status, the
Foxglove topics and raw MAVLink on the vehicle timeline.

The topics are those of :class:`~uavfdd.sinks.topics.Topics` (one ``foxglove.Context`` per file); the
file is written by the MCAP writer of Foxglove's SDK (``foxglove-sdk``, Rust), ~8x faster per message
than the pure-Python ``mcap`` writer, which is what lets a replay record the raw telemetry at parse
speed (README, "Speed").

Times: ``log_time`` (and the SDK's ``publish_time``) are the vehicle clock ``t_boot`` in nanoseconds;
see :mod:`~uavfdd.sinks.topics` for bad and regressing times, counted in :attr:`McapSink.stats` and
recorded in the closing metadata record.

Durability: chunks are zstd-compressed and at most ``chunk_size`` bytes; in addition the current chunk
is closed and written to the OS every ``flush_interval_s`` seconds (host time), so after a crash at
most that much data is lost. The writer writes through this sink's own file object
(:class:`_File`), which records the first write error: from then on the sink writes nothing more
and counts ``write_errors``. :meth:`McapSink.close` writes the summary and footer; it is idempotent
and safe to call from a signal handler (a close that interrupts a write is deferred until the write
returns).

A write that fails (a full disk, an I/O error) raises :class:`McapWriteError` once, so the pipeline
reports it, and recording stops. On close the file is cut back to the last whole record (by a
CRC-checked read of it) that leaves room for the end in the bytes the file already has, and ended
there (data end and footer, no summary), so it opens as a finished MCAP holding everything up to that
point; if that does not read back, it is replaced by the copy :func:`recover` writes; should even that
fail, the cut file is a clean prefix for :func:`recover`. A file that cannot be written at all
(``/dev/full``) fails at once.

Recovering a file after SIGKILL or power loss (no summary/footer)::

    python tools/recover_mcap.py flight.mcap flight-recovered.mcap

or from Python ``uavfdd.sinks.mcap_sink.recover("flight.mcap", "flight-recovered.mcap")``. Recovery
reads the file sequentially with the MCAP stream reader, keeps every complete chunk up to the first
truncated or corrupt record, and writes a finished, indexed copy. The recovered messages are a
prefix, in order, of what was written.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from mcap.data_stream import RecordBuilder
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer

from .. import __version__, checks
from ..samples import RawMessage
from ._common import CloseGuard
from .base import BaseSink
from .topics import Topics, mavlink_schema, time_ns

__all__ = ["McapSettings", "McapSink", "McapWriteError", "mavlink_schema", "recover", "time_ns"]

LIBRARY = f"uavfdd {__version__}"

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
_SDK_COMPRESSION = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, "none": None}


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


class _File(io.RawIOBase):
    """The file the SDK's writer writes through: a plain binary file that keeps the first write error
    (``error``) instead of letting the writer swallow it."""

    def __init__(self, path: str) -> None:
        super().__init__()
        self.fh = open(path, "wb")  # noqa: SIM115 - closed in close()
        self.error: OSError | None = None

    def write(self, b: Any) -> int:
        try:
            return self.fh.write(b)
        except OSError as exc:
            self.error = self.error or exc
            raise

    def seek(self, offset: int, whence: int = 0) -> int:
        try:
            return self.fh.seek(offset, whence)  # a buffered file writes its buffer first
        except OSError as exc:
            self.error = self.error or exc
            raise

    def tell(self) -> int:
        return self.fh.tell()

    def flush(self) -> None:
        try:
            self.fh.flush()
        except OSError as exc:
            self.error = self.error or exc
            raise

    def fileno(self) -> int:
        return self.fh.fileno()

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def close(self) -> None:
        try:
            super().close()  # flushes first
        except OSError:
            pass  # kept in ``error``
        finally:
            try:
                self.fh.close()  # closes the file even when its last flush fails
            except OSError as exc:
                self.error = self.error or exc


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
            self._fh = _File(settings.path)
        except OSError as exc:
            raise McapWriteError(f"cannot write the MCAP file {settings.path}: {exc}") from exc
        self._context = foxglove.Context()
        options = MCAPWriteOptions(compression=_SDK_COMPRESSION[settings.compression], profile="",
                                   chunk_size=settings.chunk_size, compression_threads=0)
        self._writer = foxglove.open_mcap(self._fh, context=self._context, writer_options=options)
        self.topics = Topics(self._context)
        self._last_flush = clock()
        self._write_errors = 0
        self.failure: str | None = None
        """Why writing failed (None while it works)."""
        self._guard = CloseGuard(self._close_now)
        with contextlib.suppress(OSError, RuntimeError):  # kept in ``_fh.error``
            self._writer.write_metadata(
                "uavfdd", {"version": __version__, "library": LIBRARY, "time_base": "vehicle boot clock (t_boot), ns"})
            self._writer.flush()  # the header on disk now: a file that cannot be written fails here
        if self._fh.error is not None:
            exc = self._fh.error
            with contextlib.suppress(Exception):
                self._writer.close()
            self._fh.close()
            raise McapWriteError(f"cannot write the MCAP file {settings.path}: {exc}") from exc

    @property
    def stats(self) -> dict[str, int]:
        """Messages written, ``bad_time``, ``time_regressions``, ``encode_errors``, ``write_errors``."""
        return {**self.topics.stats, "write_errors": self._write_errors}

    # -- Sink protocol ---------------------------------------------------------------------------
    def on_estimate(self, payload: dict[str, Any]) -> None:
        self._guard.run(self._write, self.topics.estimate, payload)

    def on_status(self, payload: dict[str, Any]) -> None:
        self._guard.run(self._write, self.topics.status, payload)

    def on_alert(self, payload: dict[str, Any]) -> None:
        self._guard.run(self._write, self.topics.alert, payload)

    def on_sample(self, sample: Any) -> None:
        self._guard.run(self._write, self.topics.sample, sample)

    def on_raw(self, message: RawMessage) -> None:
        if self.settings.raw_telemetry:
            self._guard.run(self._write, self.topics.raw, message)

    def on_raw_batch(self, messages: list[RawMessage]) -> None:
        """Many raw records at once (what the worker hands over in a fast replay): one guarded
        call, one error and flush check."""
        if self.settings.raw_telemetry:
            self._guard.run(self._write, self._raw_all, messages)

    def _raw_all(self, messages: list[RawMessage]) -> None:
        raw = self.topics.raw
        for m in messages:
            raw(m)

    def flush(self) -> None:
        self._guard.run(self._flush_now)

    def close(self) -> None:
        self._guard.close()

    @property
    def closed(self) -> bool:
        return self._guard.closed

    # -- internals -------------------------------------------------------------------------------
    def _write(self, log: Callable[[Any], None], item: Any) -> None:
        if self._fh.error is not None:  # the writer is broken from its first failed write on
            self._write_errors += 1
            return
        try:
            log(item)
        except (OSError, RuntimeError):
            pass  # the writer's error from a failed write: kept in ``_fh.error``
        if self._fh.error is not None:
            self._failed()
        elif self._clock() - self._last_flush >= self.settings.flush_interval_s:
            self._flush_now()

    def _failed(self) -> None:
        """A write failed: recording stops; raised once, so the pipeline reports it."""
        self._write_errors += 1
        if self.failure is None:
            exc = self._fh.error
            self.failure = f"{type(exc).__name__}: {exc}"
            raise McapWriteError(f"writing {self.path} failed ({exc}): recording stopped, the file keeps "
                                 "what was written before") from exc

    def _flush_now(self) -> None:
        self._last_flush = self._clock()
        if self._fh.error is not None:
            return
        try:
            self._writer.flush()
            if self.settings.fsync:
                os.fsync(self._fh.fileno())
        except (OSError, RuntimeError):
            if self._fh.error is None:
                self._write_errors += 1
        if self._fh.error is not None:
            self._failed()

    def _close_now(self) -> None:
        try:
            if self._fh.error is None:
                with contextlib.suppress(OSError, RuntimeError):  # kept in ``_fh.error``
                    self._writer.write_metadata("uavfdd.stats", {k: str(v) for k, v in self.stats.items()})
                    self._writer.close()
                    self._fh.flush()
                    if self.settings.fsync:
                        os.fsync(self._fh.fileno())
            else:
                with contextlib.suppress(OSError, RuntimeError):
                    self._writer.close()
        finally:
            self.topics.close()
            self._fh.close()
        if self._fh.error is not None:
            self._write_errors += 1
            if self.failure is None:
                self.failure = f"{type(self._fh.error).__name__}: {self._fh.error}"
            # Cut where a CRC-checked read of the file itself says its whole records end (the offset
            # of the last flush is not proven to be a record boundary), early enough for the end to
            # fit on the full disk (:func:`_cut_and_end`).
            if (_cut_and_end(self.path) and _readable(self.path)) or _rewrite(self.path):
                raise McapWriteError(f"{self.path} ended early ({self.failure}): it holds what was flushed "
                                     "before the failure")
            raise McapWriteError(f"{self.path} ended early ({self.failure}) and could not be finished: "
                                 "python tools/recover_mcap.py reads what it holds")


def _whole_records(path: str, limit: float = math.inf) -> int:
    """Bytes at the start of the MCAP file ``path`` that are whole records (CRCs checked), at most
    ``limit``: where a file whose writing failed can be cut (0 if not even its magic is whole)."""
    good = 0
    try:
        with open(path, "rb") as fh:
            reader = StreamReader(fh, validate_crcs=True)
            for record in reader.records:
                if isinstance(record, (DataEnd, Footer)) or reader._stream.count > limit:
                    break
                good = reader._stream.count  # past the last record read (a chunk: all of it)
    except Exception:  # noqa: BLE001 - a truncated or damaged record (zstd errors too): stop there
        pass
    return good


def _rewrite(path: str) -> bool:
    """Replace the MCAP file ``path`` by the copy :func:`recover` writes (a cut that did not read back);
    True if the copy reads."""
    tmp = path + ".recovered"
    try:
        recover(path, tmp)
        if not _readable(tmp):
            return False
        os.replace(tmp, path)
        return True
    except Exception:  # noqa: BLE001 - a full disk again, or worse: the caller says it could not finish
        with contextlib.suppress(OSError):
            os.remove(tmp)
        return False


def _readable(path: str) -> bool:
    """The MCAP file ``path`` reads to its end with the standard reader (every message, CRCs checked)."""
    try:
        with open(path, "rb") as fh:
            for _ in make_reader(fh, validate_crcs=True).iter_messages():
                pass
    except Exception:  # noqa: BLE001 - any reader error: not readable
        return False
    return True


def _end_tail() -> bytes:
    """Data end, a footer without a summary, and the closing magic: what ends a cut file."""
    end = RecordBuilder()
    DataEnd(0).write(end)
    Footer(0, 0, 0).write(end)
    return end.end() + MCAP0_MAGIC


def _cut_and_end(path: str) -> bool:
    """Cut the file at ``path`` back to its last whole record and end it there (:func:`_end_at`). The
    end must fit in the bytes the file already has: on a full disk nothing more can be written (a
    cut at the last record, 27 bytes short of the file's end, left no room for the 50-byte end and
    the file without one). True if the end was written."""
    try:
        size = os.path.getsize(path)
    except OSError:
        return False
    return _end_at(path, _whole_records(path, size - len(_end_tail())))


def _end_at(path: str, size: int) -> bool:
    """Cut the file at ``path`` back to ``size`` bytes (a record boundary) and end it there: data end and
    a footer without a summary, which a reader reads in order. True if the end was written."""
    try:
        with open(path, "r+b", buffering=0) as fh:
            fh.truncate(size)
            fh.seek(size)
            tail = _end_tail()
            return fh.write(tail) == len(tail)
    except OSError:
        return False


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
