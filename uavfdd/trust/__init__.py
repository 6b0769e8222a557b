"""Who may speak for the monitor (README, "Security").

- :mod:`.keys`: Ed25519 key files (``uavfdd keys new``), key ids, the permission check on secret files;
- :mod:`.signed`: the signature every payload the monitor publishes carries as a Zenoh attachment,
  and the verifier ``uavfdd subscribe --trust`` uses;
- :mod:`.certs`: a small certificate authority for Zenoh's TLS and mutual TLS (``uavfdd keys certs``).

MAVLink 2 signing of the link itself is in :mod:`uavfdd.ingest.signing`.
"""

from .keys import KeyFileError, PublicKey, SecretKey, key_id, load_public_key, load_secret_key, new_key_pair
from .signed import ATTACHMENT_SIZE, REJECT_REASONS, Signer, Verdict, Verifier

__all__ = [
    "ATTACHMENT_SIZE",
    "REJECT_REASONS",
    "KeyFileError",
    "PublicKey",
    "SecretKey",
    "Signer",
    "Verdict",
    "Verifier",
    "key_id",
    "load_public_key",
    "load_secret_key",
    "new_key_pair",
]
