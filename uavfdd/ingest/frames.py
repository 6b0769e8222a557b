"""Robust MAVLink framing: bytes → decoded messages and counted bad data.

pymavlink's own stream parser, on a failed frame, drops the whole length the (possibly corrupted)
header announced, so one flipped length byte can swallow the next good frame. This parser resyncs
one byte at a time after any failure, so every intact frame in a damaged stream is still decoded.
It decodes MAVLink 1 and 2 (signed frames included: their signatures are checked after framing, by
:mod:`uavfdd.ingest.signing`, when a key is given) with the
``ardupilotmega`` dialect (a superset of ``common``), and reads tlogs (each frame preceded by an
8-byte big-endian µs host timestamp) with the same resync.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
_MAGIC_RE = re.compile(b"[\xfd\xfe]")
_TS = struct.Struct(">Q")


@dataclass(frozen=True, slots=True)
class Frame:
    """One decoded record. ``kind`` is ``"mavlink"`` or ``"dataflash"``; ``host_time`` in seconds (Unix)."""

    msg: Any
    host_time: float = float("nan")
    kind: str = "mavlink"


@dataclass(frozen=True, slots=True)
class BadData:
    """Bytes that did not decode. ``kind``: ``bad_crc``, ``corrupt``, ``junk``, ``truncated``, ``unknown_id``."""

    kind: str
    size: int
    detail: str = ""


@dataclass(frozen=True, slots=True)
class LinkEvent:
    """Live-link state change: ``connected``, ``lost``, ``regained``."""

    kind: str
    detail: str = ""


Event = Frame | BadData | LinkEvent


def frame_length(buf: bytes | bytearray, i: int) -> int | None:
    """Total frame length for the frame starting at ``buf[i]`` (a magic byte), or None if the header is short."""
    if len(buf) - i < 3:
        return None
    if buf[i] == MAGIC_V1:
        return 6 + buf[i + 1] + 2
    n = 10 + buf[i + 1] + 2
    if buf[i + 2] & 0x01:
        n += 13
    return n


class FrameParser:
    """Incremental MAVLink stream parser with byte-wise resync.

    ``feed(data)`` returns the events completed so far; ``finish()`` reports a trailing partial frame.
    With ``prefix=8`` it parses tlog records (timestamp + frame) and sets ``Frame.host_time``.
    """

    def __init__(self, prefix: int = 0) -> None:
        if prefix not in (0, 8):
            raise ValueError("prefix must be 0 (raw stream) or 8 (tlog timestamp)")
        self.prefix = prefix
        self._mav = mavlink.MAVLink(None)
        self._mav.robust_parsing = True
        self._buf = bytearray()
        self._pos = 0
        self._junk = 0

    def reset(self) -> None:
        """Forget buffered bytes (after a reconnect)."""
        self._buf = bytearray()
        self._pos = 0
        self._junk = 0

    def _flush_junk(self, out: list[Event]) -> None:
        if self._junk:
            out.append(BadData("junk", self._junk))
            self._junk = 0

    def _valid_frame_within(self, buf: bytearray, lo: int, hi: int) -> bool:
        """Does a CRC-checked known frame start in ``buf[lo:hi]``? (then a span claimed as unknown is junk)"""
        n = len(buf)
        for m in _MAGIC_RE.finditer(buf, lo, hi):
            k = m.start()
            length = frame_length(buf, k)
            if length is None or k + length > n:
                continue
            try:
                msg = self._mav.decode(bytearray(buf[k : k + length]))
            except Exception:
                continue
            if not isinstance(msg, mavlink.MAVLink_unknown):
                return True
        return False

    def feed(self, data: bytes | bytearray, final: bool = False) -> list[Event]:
        out: list[Event] = []
        if data:
            self._buf += data
        buf = self._buf
        pre = self.prefix
        i = self._pos
        n = len(buf)
        trunc_start: int | None = None
        while True:
            m = _MAGIC_RE.search(buf, i + pre)
            if m is None:
                # keep the last `pre` bytes: they may be the timestamp of a frame still to come
                keep_from = max(i, n - pre) if not final else n
                self._junk += keep_from - i
                i = keep_from
                break
            j = m.start()  # magic position
            start = j - pre  # record start (timestamp) position
            if start > i:
                self._junk += start - i
                i = start
            length = frame_length(buf, j)
            if length is None or j + length > n:
                if not final:
                    break
                # end of input: a partial frame, or a false magic byte in junk before more frames
                if trunc_start is None:
                    trunc_start = start
                self._junk += 1
                i += 1
                continue
            end = j + length
            frame = buf[j:end]
            if frame[0] == MAGIC_V2 and frame[2] & ~0x01:
                self._junk += 1
                i += 1
                continue
            try:
                msg = self._mav.decode(frame)  # a fresh slice of the bytearray: no copy needed
            except mavlink.MAVError as exc:
                self._flush_junk(out)
                out.append(BadData("bad_crc" if "CRC" in exc.message else "corrupt", length, exc.message))
                i += 1
                continue
            except Exception as exc:  # pymavlink can raise other errors on garbage
                self._flush_junk(out)
                out.append(BadData("corrupt", length, f"{type(exc).__name__}: {exc}"))
                i += 1
                continue
            if isinstance(msg, mavlink.MAVLink_unknown):
                # no CRC_EXTRA to check: accept only if it is followed by another record or the end
                nxt = end + pre
                if nxt >= n and not final:
                    break  # decide when the next bytes arrive
                followed = (nxt < n and buf[nxt] in (MAGIC_V1, MAGIC_V2)) or end == n
                if followed and not self._valid_frame_within(buf, j + 1, end):
                    self._flush_junk(out)
                    out.append(BadData("unknown_id", length, msg.get_type()))
                    i = end
                else:
                    self._junk += 1
                    i += 1
                continue
            self._flush_junk(out)
            trunc_start = None
            host = _TS.unpack_from(buf, start)[0] * 1e-6 if pre else float("nan")
            out.append(Frame(msg, host))
            i = end
        if final:
            if trunc_start is not None:
                tail = n - trunc_start
                self._junk = max(0, self._junk - tail)
                self._flush_junk(out)
                out.append(BadData("truncated", tail))
            self._flush_junk(out)
        # compact
        if i > 65536 or i == len(buf):
            del buf[:i]
            i = 0
        self._pos = i
        return out

    def finish(self) -> list[Event]:
        """End of input: report any buffered partial frame as ``truncated`` and junk."""
        return self.feed(b"", final=True)

