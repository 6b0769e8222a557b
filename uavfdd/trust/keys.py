"""Ed25519 key files for signed payloads, and the permission check every secret file passes.

A key pair is two files: ``NAME.key``, the private key as unencrypted PKCS#8 PEM, readable by its owner
only (mode 0600), and ``NAME.pub``, the public key as one line of base64 (the 32 raw bytes), which is
what a subscriber is given to trust. A key's id is the first 8 bytes of the SHA-256 of the raw public
key, written as 16 hex digits; every signature names the key that made it by this id.

The signing itself is the ``cryptography`` package's (a well-kept binding of OpenSSL); nothing of
Ed25519 is written here.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import os
import stat
from dataclasses import dataclass
from pathlib import Path

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

KEY_ID_BYTES = 8
"""Bytes of SHA-256 of the raw public key that name a key."""


class KeyFileError(ValueError):
    """A key file is missing, unreadable, malformed, or readable by others than its owner."""


def key_id(raw_public: bytes) -> bytes:
    """The 8-byte id of a raw 32-byte Ed25519 public key."""
    return hashlib.sha256(raw_public).digest()[:KEY_ID_BYTES]


@dataclass(frozen=True)
class PublicKey:
    """A public key a verifier trusts: the raw 32 bytes, its id, and where it came from."""

    raw: bytes
    origin: str = ""

    @property
    def kid(self) -> bytes:
        return key_id(self.raw)

    @property
    def kid_hex(self) -> str:
        return self.kid.hex()

    def verify(self, signature: bytes, message: bytes) -> bool:
        try:
            Ed25519PublicKey.from_public_bytes(self.raw).verify(signature, message)
        except InvalidSignature:
            return False
        return True

    def line(self) -> str:
        """The ``.pub`` file's text (base64 of the raw key)."""
        return base64.b64encode(self.raw).decode("ascii")


@dataclass(frozen=True, eq=False)
class SecretKey:
    """A private key loaded from its file (never printed: ``repr`` shows only the id)."""

    key: Ed25519PrivateKey
    origin: str = ""

    @property
    def public(self) -> PublicKey:
        raw = self.key.public_key().public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
        return PublicKey(raw, self.origin)

    def sign(self, message: bytes) -> bytes:
        return self.key.sign(message)

    def __repr__(self) -> str:
        return f"SecretKey(id={self.public.kid_hex}, origin={self.origin!r})"


def check_private(path: str | os.PathLike[str]) -> None:
    """Raise :class:`KeyFileError` unless ``path`` is a regular file no one but its owner can read or
    write (as ssh demands of its keys). On systems without POSIX modes (Windows) nothing is checked."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise KeyFileError(f"cannot read key file {p}: {exc.strerror or exc}") from exc
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f"key file {p} is not a regular file")
    if os.name == "posix" and st.st_mode & 0o077:
        raise KeyFileError(
            f"key file {p} is accessible by others (mode {stat.S_IMODE(st.st_mode):04o}); "
            f"a secret key must be readable by its owner only: chmod 600 {p}"
        )


def write_private(path: Path, data: bytes) -> None:
    """Create ``path`` with mode 0600 and write ``data``; an existing file is never replaced."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise KeyFileError(f"{path} exists: not overwriting a key (remove it first, or choose another name)") from None
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)


def new_key_pair(directory: str | os.PathLike[str], name: str) -> tuple[Path, Path, PublicKey]:
    """Make a key pair ``DIR/NAME.key`` (0600) and ``DIR/NAME.pub``; returns both paths and the public key.

    The directory is created (0700) if missing; existing files are never overwritten.
    """
    if not name or "/" in name or name.startswith("."):
        raise KeyFileError(f"key name {name!r} must be a plain file name")
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    secret_path, public_path = d / f"{name}.key", d / f"{name}.pub"
    if public_path.exists():
        raise KeyFileError(f"{public_path} exists: not overwriting a key (remove it first, or choose another name)")
    key = Ed25519PrivateKey.generate()
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    write_private(secret_path, pem)
    check_private(secret_path)  # e.g. a file system that ignores the mode
    public = SecretKey(key, str(secret_path)).public
    public_path.write_text(public.line() + "\n")
    return secret_path, public_path, public


def load_secret_key(path: str | os.PathLike[str]) -> SecretKey:
    """Load ``NAME.key`` after :func:`check_private`; a clear :class:`KeyFileError` on any problem."""
    check_private(path)
    try:
        data = Path(path).read_bytes()
        key = serialization.load_pem_private_key(data, password=None)
    except (OSError, ValueError, TypeError) as exc:
        raise KeyFileError(f"{path}: not an unencrypted PEM private key ({exc})") from exc
    if not isinstance(key, Ed25519PrivateKey):
        raise KeyFileError(f"{path}: not an Ed25519 key (make one with 'uavfdd keys new NAME')")
    return SecretKey(key, str(path))


def parse_public_key(text: str, origin: str = "") -> PublicKey:
    """A public key from the text of a ``.pub`` file (base64 of 32 bytes) or an SPKI PEM block."""
    s = text.strip()
    if s.startswith("-----BEGIN"):
        try:
            key = serialization.load_pem_public_key(s.encode("ascii"))
        except ValueError as exc:
            raise KeyFileError(f"{origin or 'public key'}: not a PEM public key ({exc})") from exc
        if not isinstance(key, Ed25519PublicKey):
            raise KeyFileError(f"{origin or 'public key'}: not an Ed25519 public key")
        return PublicKey(key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw), origin)
    try:
        raw = base64.b64decode(s.split()[0] if s else "", validate=True)
    except (binascii.Error, ValueError) as exc:
        raise KeyFileError(f"{origin or 'public key'}: not base64 ({exc})") from exc
    if len(raw) != 32:
        raise KeyFileError(f"{origin or 'public key'}: an Ed25519 public key is 32 bytes, got {len(raw)}")
    return PublicKey(raw, origin)


def load_public_key(spec: str | os.PathLike[str]) -> PublicKey:
    """A public key from a ``.pub`` (or PEM) file, or given inline as its base64 text."""
    p = Path(spec)
    if p.is_file():
        try:
            return parse_public_key(p.read_text(), str(p))
        except (OSError, UnicodeDecodeError) as exc:
            raise KeyFileError(f"cannot read public key {p}: {exc}") from exc
    try:
        return parse_public_key(str(spec), "inline key")
    except KeyFileError:
        raise KeyFileError(f"{spec}: neither a public key file nor a base64 public key") from None
