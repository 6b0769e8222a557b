"""JSON payloads shared by Zenoh and MCAP (the README's *Live monitor*), with their JSON schemas.

Payloads are plain ``dict``s of JSON types: SI units (m/s, rad), times in seconds, ``t_boot`` on the
vehicle clock. The same dict is published on ``uavfdd/<vehicle>/<kind>`` and written to
``/uavfdd/<kind>`` in MCAP. Schemas allow extra properties so payloads can grow compatibly.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import orjson

from .channels import FAULT_KEYS, SENSORS, STATE_KEYS

_num = {"type": ["number", "null"]}
_fault_obj = {"type": "object", "properties": {k: _num for k in FAULT_KEYS}}

ALERT_SCHEMA: dict[str, Any] = {
    "title": "uavfdd.Alert",
    "type": "object",
    "properties": {
        "vehicle": {"type": "string"},
        "t_boot": {"type": "number", "description": "vehicle clock, s"},
        "sensor": {"type": "string", "enum": list(SENSORS)},
        "state": {"type": "string", "enum": ["raised", "cleared"]},
        "bias": {"type": "number", "description": "estimated fault, m/s or rad"},
        "bias_sigma": {"type": "number"},
        "p_fault": {"type": "number"},
        "method": {"type": "string"},
        "message": {"type": "string"},
    },
    "required": ["vehicle", "t_boot", "sensor", "state", "bias", "bias_sigma", "p_fault", "method", "message"],
}

ESTIMATE_SCHEMA: dict[str, Any] = {
    "title": "uavfdd.Estimate",
    "type": "object",
    "properties": {
        "vehicle": {"type": "string"},
        "t_boot": {"type": "number"},
        "active": {"type": "boolean", "description": "estimator running (airborne and initialised)"},
        "p_nf": {"type": ["number", "null"], "description": "null for a method without hypotheses (the autopilot baselines)"},
        "p_af": {"type": ["number", "null"]},
        "fault": {"type": "boolean", "description": "raw p_af > p_nf"},
        "x": {"type": "object", "properties": {k: _num for k in STATE_KEYS}},
        "f": _fault_obj,
        "f_sigma": _fault_obj,
        "f_weighted": _fault_obj,
        "qd0": {"type": "array", "items": _num, "minItems": 3, "maxItems": 3},
        "method": {"type": "string"},
    },
    "required": ["vehicle", "t_boot", "active", "p_nf", "p_af", "fault", "x", "f", "f_sigma", "f_weighted", "qd0", "method"],
}

STATUS_SCHEMA: dict[str, Any] = {
    "title": "uavfdd.Status",
    "type": "object",
    "properties": {
        "vehicle": {"type": "string"},
        "t_boot": {"type": "number"},
        "state": {"type": "string"},
        "message": {"type": "string"},
        "method": {"type": "string"},
        "counters": {"type": "object"},
        "sources": {"type": "object"},
        "active_alerts": {"type": "array", "items": {"type": "string"}},
    },
    "required": ["vehicle", "t_boot", "state"],
}

SCHEMAS = {"alert": ALERT_SCHEMA, "estimate": ESTIMATE_SCHEMA, "status": STATUS_SCHEMA}


def vehicle_name(sysid: int) -> str:
    """Default vehicle name, the ``<vehicle>`` of the Zenoh keys: ``sys<MAVLink system id>``."""
    return f"sys{int(sysid)}"


def json_safe(value: Any) -> Any:
    """Recursively convert ``value`` to plain JSON types; non-finite floats become ``None`` (sink
    payloads, MCAP raw records, the evaluation and reproduction documents).

    Handles numpy scalars/arrays (anything with ``tolist``/``item``), ``array.array`` (DataFlash
    array fields), tuples and sets, and bytes: decoded as Latin-1 text with trailing NULs stripped.
    pymavlink hands MAVLink char arrays over as text already; bytes are what a char array is when
    it is not decoded (DataFlash ``FILE`` records, older pymavlink), NUL-padded, and Latin-1 maps
    each byte to one character, so the text in the MCAP encodes back to the same bytes.
    """
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        return [json_safe(v) for v in value]
    if isinstance(value, (bytes, bytearray, memoryview)):
        return bytes(value).rstrip(b"\x00").decode("latin-1")
    tolist = getattr(value, "tolist", None)
    if callable(tolist):
        return json_safe(tolist())
    try:
        return json_safe(float(value))
    except (TypeError, ValueError):
        return str(value)


def _record_default(value: Any) -> Any:
    """orjson's hook for what it does not encode itself: what :func:`json_safe` makes of it."""
    if isinstance(value, (bytes, bytearray, memoryview, set, frozenset)) or hasattr(value, "tolist"):
        return json_safe(value)
    raise TypeError(f"not JSON: {type(value).__name__}")


def encode_record(fields: dict[str, Any]) -> bytes:
    """A raw telemetry record's fields as JSON bytes, with :func:`json_safe`'s conversions (bytes as
    Latin-1 text, arrays as lists, NaN as ``null``) but done by orjson, which converts only what it
    cannot encode itself (about 10x faster than ``dumps(json_safe(fields))``, the same bytes)."""
    try:
        return orjson.dumps(fields, default=_record_default, option=orjson.OPT_SERIALIZE_NUMPY)
    except TypeError:  # a non-string key, an unknown object: the slow, total path
        return orjson.dumps(json_safe(fields))


def finite(v: float) -> float | None:
    """JSON has no NaN: non-finite numbers become ``null``."""
    v = float(v)
    return v if math.isfinite(v) else None


def dumps(payload: dict[str, Any]) -> bytes:
    """Canonical encoding used on every transport: compact UTF-8 JSON (orjson: ~10x faster than the
    standard library's, which matters for the raw telemetry), NaN and inf written as ``null``.

    Raises ``TypeError`` for what is not JSON (a non-string key, an unknown object): callers that
    take any payload sanitise it with :func:`json_safe` first (``uavfdd.sinks._common.encode``).
    """
    return orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY)


def validate(kind: str, payload: dict[str, Any]) -> None:
    """Minimal structural check of a payload against its schema (required keys and enums).

    Raises ``ValueError`` naming the first problem. The estimator's tests check every payload it
    emits with it; it is not a full JSON-schema validator.
    """
    schema = SCHEMAS[kind]
    for key in schema["required"]:
        if key not in payload:
            raise ValueError(f"{schema['title']}: missing {key!r}")
    for key, spec in schema["properties"].items():
        if key in payload and "enum" in spec and payload[key] not in spec["enum"]:
            raise ValueError(f"{schema['title']}.{key}: {payload[key]!r} not in {spec['enum']}")
