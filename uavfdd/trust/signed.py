"""Signed payloads: what lets a subscriber tell the monitor's alerts from anyone else's.

Every payload the monitor publishes on ``uavfdd/<vehicle>/<kind>`` carries an attachment of
:data:`ATTACHMENT_SIZE` bytes::

    b"UFS1" | key id (8 bytes) | t (uint64 big-endian, ns since the Unix epoch) | Ed25519 signature (64)

The signature is over ``b"uavfdd-payload-v1\\0" + key expression + b"\\0" + key id + t + payload``:
the exact payload bytes, bound to the key expression they were put on (a signed ``sys1`` alert
cannot be replayed as ``sys9``'s, nor an estimate as an alert) and to ``t``. ``t`` is the wall clock,
made strictly increasing per key expression by the signer, so it is both a counter and a time:

- a verifier keeps, per (key id, key expression), the latest ``t`` it accepted and rejects any
  ``t`` not above it as ``replayed``;
- the first message of a stream is accepted only if ``t`` is at most ``max_age_s`` old (60 s by
  default) by the verifier's clock, so a recording replayed to a fresh subscriber is ``replayed`` too.

The signature travels with the sample, so it holds through any Zenoh topology — routers, peers,
clients — and whoever relays it cannot change a byte without the verifier noticing.
"""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass

from .keys import KEY_ID_BYTES, PublicKey, SecretKey

MAGIC = b"UFS1"
DOMAIN = b"uavfdd-payload-v1\x00"
SIGNATURE_BYTES = 64
_T = struct.Struct(">Q")
ATTACHMENT_SIZE = len(MAGIC) + KEY_ID_BYTES + _T.size + SIGNATURE_BYTES
"""Bytes of the signature attachment (84)."""
REJECT_REASONS = ("unsigned", "unknown_key", "bad_signature", "replayed")
"""Why a verifier rejects a sample, in the order it checks."""
MAX_AGE_S = 60.0
"""s: how old the first signed message of a stream may be."""


def signed_message(key_expr: str, kid: bytes, t_ns: int, payload: bytes) -> bytes:
    """The bytes the Ed25519 signature covers (see the module docstring)."""
    return b"".join((DOMAIN, key_expr.encode("utf-8"), b"\x00", kid, _T.pack(t_ns), payload))


class Signer:
    """Signs payloads with one secret key; ``clock`` gives ns since the Unix epoch.

    Thread-safe (the state queryable answers on Zenoh's threads while the worker publishes).
    """

    def __init__(self, key: SecretKey, clock=time.time_ns) -> None:
        self.key = key
        self.kid = key.public.kid
        self._clock = clock
        self._last: dict[str, int] = {}
        self._lock = threading.Lock()

    @property
    def kid_hex(self) -> str:
        return self.kid.hex()

    def attachment(self, key_expr: str, payload: bytes) -> bytes:
        """The attachment for ``payload`` put on ``key_expr``."""
        with self._lock:
            t = max(self._clock(), self._last.get(key_expr, 0) + 1)
            self._last[key_expr] = t
        sig = self.key.sign(signed_message(key_expr, self.kid, t, payload))
        return MAGIC + self.kid + _T.pack(t) + sig

    def provenance(self) -> dict[str, str]:
        """What a record says about who signed it: algorithm, key id and public key."""
        return {"algorithm": "ed25519", "key_id": self.kid_hex, "public_key": self.key.public.line()}


@dataclass(frozen=True, slots=True)
class Verdict:
    """One sample's check: ``ok``, else ``reason`` (one of :data:`REJECT_REASONS`); ``kid`` the key id
    it names (hex, "" if unsigned); ``detail`` a short explanation."""

    ok: bool
    reason: str = ""
    kid: str = ""
    detail: str = ""


class Verifier:
    """Checks signed samples against the trusted public keys, and counts what it accepts and rejects.

    ``counts`` has ``verified`` and one entry per reason of :data:`REJECT_REASONS`; ``by_key`` the
    verified samples per key id. ``clock`` gives ns since the Unix epoch.
    """

    def __init__(self, trusted: Iterable[PublicKey], *, max_age_s: float = MAX_AGE_S, clock=time.time_ns) -> None:
        self.keys = {k.kid: k for k in trusted}
        if not self.keys:
            raise ValueError("a verifier needs at least one trusted public key")
        if not max_age_s > 0:
            raise ValueError(f"max_age_s must be > 0, got {max_age_s}")
        self.max_age_ns = int(max_age_s * 1e9)
        self._clock = clock
        self._last: dict[tuple[bytes, str], int] = {}
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {"verified": 0, **dict.fromkeys(REJECT_REASONS, 0)}
        self.by_key: dict[str, int] = {}

    def check(self, key_expr: str, payload: bytes, attachment: bytes | None) -> Verdict:
        """Verify one sample and count the outcome."""
        v = self._check(key_expr, payload, attachment)
        with self._lock:
            if v.ok:
                self.counts["verified"] += 1
                self.by_key[v.kid] = self.by_key.get(v.kid, 0) + 1
            else:
                self.counts[v.reason] += 1
        return v

    def _check(self, key_expr: str, payload: bytes, att: bytes | None) -> Verdict:
        if att is None or len(att) != ATTACHMENT_SIZE or not att.startswith(MAGIC):
            return Verdict(False, "unsigned", "", "no signature attachment")
        o = len(MAGIC)
        kid = att[o : o + KEY_ID_BYTES]
        t = _T.unpack_from(att, o + KEY_ID_BYTES)[0]
        sig = att[o + KEY_ID_BYTES + _T.size :]
        key = self.keys.get(kid)
        if key is None:
            return Verdict(False, "unknown_key", kid.hex(), "signed by a key not trusted here")
        if not key.verify(sig, signed_message(key_expr, kid, t, payload)):
            return Verdict(False, "bad_signature", kid.hex(), "signature does not match the payload")
        stream = (kid, key_expr)
        with self._lock:
            last = self._last.get(stream)
            if last is not None and t <= last:
                return Verdict(False, "replayed", kid.hex(), f"counter {t} not above {last}")
            if last is None and t < self._clock() - self.max_age_ns:
                age = (self._clock() - t) / 1e9
                return Verdict(False, "replayed", kid.hex(), f"first message of the stream is {age:.0f} s old")
            self._last[stream] = t
        return Verdict(True, "", kid.hex())

    def summary(self) -> str:
        """``verified N; rejected M (unsigned a, unknown key b, bad signature c, replayed d)``."""
        c = self.counts
        rejected = sum(c[r] for r in REJECT_REASONS)
        parts = ", ".join(f"{r.replace('_', ' ')} {c[r]}" for r in REJECT_REASONS)
        return f"verified {c['verified']}; rejected {rejected} ({parts})"
