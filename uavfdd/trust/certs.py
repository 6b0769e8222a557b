"""A small certificate authority for Zenoh's TLS and mutual TLS (``uavfdd keys certs DIR``).

Writes ``DIR/ca.pem`` (the CA certificate every side trusts) with its key ``DIR/ca.key``, and for each
name a certificate ``DIR/NAME.pem`` and key ``DIR/NAME.key`` signed by that CA, whose common name is
the name: that is the identity Zenoh's access control matches (``cert_common_names``). Every leaf
is valid for server and client authentication and for the hosts given (``localhost`` and
``127.0.0.1`` by default), so one certificate serves a listening monitor and a connecting subscriber
alike. Keys are ECDSA P-256, written 0600; the ``cryptography`` package does the work.

Keep ``ca.key`` off the machines that only run a monitor or a subscriber: whoever holds it can mint
identities.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
from collections.abc import Sequence
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from .keys import KeyFileError, write_private

DEFAULT_HOSTS = ("localhost", "127.0.0.1")


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())


def _san(hosts: Sequence[str]) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = []
    for h in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    return x509.SubjectAlternativeName(names)


def make_certificates(directory: str | os.PathLike[str], names: Sequence[str], *,
                      hosts: Sequence[str] = DEFAULT_HOSTS, days: int = 365,
                      ca_name: str = "uavfdd CA") -> dict[str, Path]:
    """Make a CA and one certificate per name in ``directory`` (see the module docstring); returns the
    paths written by role (``ca``, ``ca_key``, ``NAME``, ``NAME_key``). Existing files are never replaced."""
    if not names:
        raise ValueError("at least one certificate name is needed (e.g. monitor, subscriber)")
    for n in names:
        if not n or "/" in n or n.startswith(".") or n == "ca":
            raise ValueError(f"certificate name {n!r} must be a plain file name other than 'ca'")
    if days < 1:
        raise ValueError(f"days must be >= 1, got {days}")
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    targets = [d / "ca.pem", d / "ca.key"] + [d / f"{n}{s}" for n in names for s in (".pem", ".key")]
    for t in targets:
        if t.exists():
            raise KeyFileError(f"{t} exists: not overwriting (use another directory)")
    now = datetime.datetime.now(datetime.timezone.utc)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=days)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, ca_name)])
    ca = (
        x509.CertificateBuilder().subject_name(ca_subject).issuer_name(ca_subject)
        .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
        .not_valid_before(start).not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                     data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                     crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    out = {"ca": d / "ca.pem", "ca_key": d / "ca.key"}
    write_private(out["ca_key"], _key_pem(ca_key))
    out["ca"].write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    for n in names:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (
            x509.CertificateBuilder().subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, n)]))
            .issuer_name(ca_subject).public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(start).not_valid_after(end)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(_san(hosts), critical=False)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256())
        )
        out[f"{n}_key"] = d / f"{n}.key"
        out[n] = d / f"{n}.pem"
        write_private(out[f"{n}_key"], _key_pem(key))
        out[n].write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return out
