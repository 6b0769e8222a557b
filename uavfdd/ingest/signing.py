"""MAVLink 2 message signing on a link: the key, checking incoming frames, signing outgoing ones.

The key is 32 bytes, from a file (:func:`load_signing_key`) that holds either the key as 64 hex digits
or a passphrase, which is hashed to the key with SHA-256 exactly as MAVProxy's ``signing setup
PASSPHRASE`` does (so a vehicle set up from MAVProxy and this monitor share the key); the file must be
readable by its owner only. pymavlink does the cryptography: outgoing frames are signed by its
``MAVLink`` sender (``signing.sign_outgoing``), incoming signatures and timestamps are checked by its
``MAVLink.check_signature`` (SHA-256 over key, frame and timestamp; per (link id, system,
component) a timestamp must increase, and a new stream may be at most one minute behind).

:class:`LinkSigning` is one link's signing state. With a key, signing is **required**: unsigned frames
and frames whose signature does not verify are counted and not used (RADIO_STATUS and RADIO, which
radios inject unsigned, excepted, as ArduPilot and MAVProxy do); ``allow_unsigned`` uses unsigned frames
too (still counted), never badly signed ones. Without a key nothing is checked, but the signed frames
seen are counted (MAVProxy's ``link`` says "no-signing-secret" then).
"""

from __future__ import annotations

import hashlib
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..trust.keys import KeyFileError, check_private
from .frames import BadData, Event, Frame

SIGNING_EPOCH = 1420070400
"""Unix time of 2015-01-01: MAVLink signing timestamps count 10 µs units from there."""
ALWAYS_UNSIGNED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_RADIO})
"""Message ids accepted without a signature even when signing is required."""
SIGNATURE_LEN = 13
"""Bytes of a MAVLink 2 signature block (link id, 6-byte timestamp, 6-byte signature)."""


def passphrase_key(passphrase: str) -> bytes:
    """The 32-byte key of a passphrase: SHA-256 of its UTF-8 bytes (MAVProxy's ``passphrase_to_key``)."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_signing_key(path: str) -> bytes:
    """The key in ``path``: its first line as 64 hex digits, else that line as a passphrase (see the
    module docstring). The file must be readable by its owner only."""
    check_private(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise KeyFileError(f"cannot read MAVLink signing key {path}: {exc}") from exc
    line = text.splitlines()[0].strip() if text.strip() else ""
    if not line:
        raise KeyFileError(f"MAVLink signing key file {path} is empty")
    if len(line) == 64:
        try:
            return bytes.fromhex(line)
        except ValueError:
            pass
    return passphrase_key(line)


def signing_timestamp(now: float | None = None) -> int:
    """The MAVLink signing timestamp of Unix time ``now`` (10 µs units since 2015-01-01)."""
    t = time.time() if now is None else now
    return int((max(t, SIGNING_EPOCH) - SIGNING_EPOCH) * 1e5)


def is_signed(msg: Any) -> bool:
    """True if the decoded frame carries a MAVLink 2 signature block."""
    buf = getattr(msg, "_msgbuf", None)
    return bool(buf) and buf[0] == 0xFD and bool(buf[2] & mavlink.MAVLINK_IFLAG_SIGNED)


@dataclass
class SigningCounts:
    """Frames by what their signature said: ``signed`` (verified), ``unsigned``, ``bad_signature``,
    ``replayed`` (old timestamp), ``unchecked`` (signed, but no key here), ``rejected`` (not used), and
    ``sent`` (outgoing frames signed)."""

    signed: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0
    unchecked: int = 0
    rejected: int = 0
    sent: int = 0
    by_source: dict[str, int] = field(default_factory=dict)


class LinkSigning:
    """One link's MAVLink 2 signing: checks incoming frames (:meth:`accept`), signs outgoing ones
    (:meth:`setup_sender`, :meth:`stamp`), and reports its state (:meth:`as_dict`, :meth:`describe`).

    ``key`` None: nothing checked or signed. ``live``: a new stream's timestamp must be within a
    minute of the wall clock (a log replayed later is checked for order and signature only).
    """

    def __init__(self, key: bytes | None, *, allow_unsigned: bool = False, live: bool = True, link_id: int = 0) -> None:
        if key is not None and len(key) != 32:
            raise ValueError(f"a MAVLink signing key is 32 bytes, got {len(key)}")
        self.key = key
        self.allow_unsigned = allow_unsigned
        self.link_id = link_id
        self.counts = SigningCounts()
        self._lock = threading.Lock()
        self._checker = mavlink.MAVLink(None)
        if key is not None:
            self._checker.signing.secret_key = key
            self._checker.signing.timestamp = signing_timestamp() if live else 0

    @property
    def state(self) -> str:
        """``off`` (no key), ``required`` or ``optional`` (key, unsigned frames allowed)."""
        if self.key is None:
            return "off"
        return "optional" if self.allow_unsigned else "required"

    # -- incoming -----------------------------------------------------------------------------
    def accept(self, msg: Any) -> str | None:
        """Check one decoded frame; None if it may be used, else why not (``unsigned``,
        ``bad_signature``, ``replayed``), counted."""
        c = self.counts
        signed = is_signed(msg)
        if self.key is None:
            if signed:
                c.unchecked += 1
            return None
        if not signed:
            c.unsigned += 1
            if self.allow_unsigned or msg.get_msgId() in ALWAYS_UNSIGNED:
                return None
            c.rejected += 1
            return "unsigned"
        verdict = self._verify(msg)
        if verdict is None:
            c.signed += 1
            src = f"{msg.get_srcSystem()}/{msg.get_srcComponent()}"
            c.by_source[src] = c.by_source.get(src, 0) + 1
            return None
        setattr(c, verdict, getattr(c, verdict) + 1)
        c.rejected += 1
        return verdict

    def screen(self, ev: Event) -> Event:
        """``ev`` itself, or for a MAVLink frame that :meth:`accept` turns down, a :class:`BadData` of
        that kind (so the ingester counts it with the other bad input)."""
        if not isinstance(ev, Frame) or ev.kind != "mavlink":
            return ev
        why = self.accept(ev.msg)
        if why is None:
            return ev
        return BadData(why, len(getattr(ev.msg, "_msgbuf", b"")), ev.msg.get_type())

    def _verify(self, msg: Any) -> str | None:
        buf = bytearray(msg._msgbuf)
        stream = (buf[-SIGNATURE_LEN], msg.get_srcSystem(), msg.get_srcComponent())
        ts = int.from_bytes(buf[-12:-6], "little")
        s = self._checker.signing
        before = s.stream_timestamps.get(stream)
        if self._checker.check_signature(buf, *stream[1:]):
            return None
        # pymavlink records the stream's timestamp before it compares the signature: undo that, so a
        # forged frame with a far-future timestamp cannot shut the real stream out
        if before is None:
            s.stream_timestamps.pop(stream, None)
        else:
            s.stream_timestamps[stream] = before
        old = (before is not None and ts <= before) or (before is None and ts + 6000 * 1000 < s.timestamp)
        return "replayed" if old else "bad_signature"

    # -- outgoing -----------------------------------------------------------------------------
    def setup_sender(self, mav: Any) -> None:
        """Make pymavlink ``MAVLink`` object ``mav`` sign what it packs (nothing without a key)."""
        if self.key is None:
            return
        mav.signing.secret_key = self.key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = self.link_id
        mav.signing.timestamp = signing_timestamp()

    def stamp(self, mav: Any) -> None:
        """Before packing on ``mav``: bring its signing timestamp up to the clock (it only counts up by
        one per frame otherwise), and count the frame as signed."""
        if self.key is None:
            return
        mav.signing.timestamp = max(mav.signing.timestamp, signing_timestamp())
        self.counts.sent += 1

    # -- reporting ----------------------------------------------------------------------------
    def as_dict(self) -> dict[str, Any]:
        """The ``signing`` table of the link statistics."""
        c = self.counts
        return {"state": self.state, "signed": c.signed, "unsigned": c.unsigned, "bad_signature": c.bad_signature,
                "replayed": c.replayed, "rejected": c.rejected, "unchecked": c.unchecked, "sent_signed": c.sent,
                "sources": dict(c.by_source)}

    def describe(self) -> str:
        """One line as MAVProxy's ``link`` shows signing: ``signing required, 120 signed, unsigned 3 reject 3``."""
        c = self.counts
        if self.key is None:
            return f"signing off ({c.unchecked} signed frames, no-signing-secret)" if c.unchecked else "signing off"
        bad = f", bad signature {c.bad_signature}" if c.bad_signature else ""
        old = f", replayed {c.replayed}" if c.replayed else ""
        return f"signing {self.state}, {c.signed} signed, unsigned {c.unsigned} reject {c.rejected}{bad}{old}"


def signing_for(settings: Any, *, live: bool) -> LinkSigning:
    """The :class:`LinkSigning` that ``IngestSettings`` ask for (``signing_key`` file or
    ``signing_passphrase``)."""
    key = None
    if settings.signing_key:
        key = load_signing_key(settings.signing_key)
    elif settings.signing_passphrase:
        key = passphrase_key(settings.signing_passphrase)
    return LinkSigning(key, allow_unsigned=settings.allow_unsigned, live=live)
