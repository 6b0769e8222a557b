"""The Foxglove topics of a flight: what the MCAP file and the live Foxglove view both carry.

:class:`Topics` owns the channels of one ``foxglove.Context`` (Foxglove's SDK); whatever sink the
context feeds, an MCAP writer (:class:`~uavfdd.sinks.mcap_sink.McapSink`) or a WebSocket server
(:class:`~uavfdd.sinks.foxglove_live.FoxgloveLiveSink`), gets the same topics (README, "Foxglove"):

- ``/uavfdd/alert`` (``uavfdd.Alert``), ``/uavfdd/estimate`` (``uavfdd.Estimate``), ``/uavfdd/status``
  (``uavfdd.Status``): JSON with a JSON schema, the same bytes as on Zenoh;
- ``/uavfdd/log`` (``foxglove.Log``, the SDK's schema): every alert, and every change of a vehicle's
  status message, at the level of :func:`alert_level` / :func:`status_level`;
- ``/uavfdd/position`` (``foxglove.LocationFix``, the SDK's schema): the vehicle's WGS-84 position,
  ``frame_id`` the vehicle's name, for the Map panel;
- ``/uavfdd/plot`` (``uavfdd.Plot``): each estimate as flat numbers in display units (m/s, degrees):
  ``p_nf``, ``p_af`` and per sensor the estimated true value, ``f̂``, ``f̂ ± σ``, ``f̂_w`` and the
  minimum detectable fault, for Plot panels;
- ``/uavfdd/reading/<sensor>`` (``uavfdd.Reading``): the air-data readings the estimator was given
  (true airspeed in m/s, angles in degrees);
- ``/uavfdd/link`` (``uavfdd.Link``): link health from each status as numbers (link up, telemetry
  gap, IMU rate, queue depth, drops, frames lost on the link);
- ``/mavlink/<NAME>``: each raw MAVLink message's fields plus ``_sysid``, ``_compid`` and
  ``_host_time``; one channel and one generated schema (``mavlink.<NAME>``) per message name.

Times: every message is logged at the vehicle clock ``t_boot`` in nanoseconds (the ``log_time`` of
MCAP), so the file plays back on the flight's own timeline. Messages whose time is not finite are
counted (``bad_time``) and skipped; negative times are clamped to zero; a time going back (a reboot)
is counted (``time_regressions``) and the message kept. NaN values are written as ``null``.
"""

from __future__ import annotations

import json
import math
from typing import Any

import foxglove
from foxglove.channels import LocationFixChannel, LogChannel
from foxglove.messages import LocationFix, Log, LogLevel, Timestamp

from .. import payloads
from ..channels import CHANNELS
from ..samples import Airspeed, AngleOfAttack, Position, RawMessage, Sideslip
from ._common import encode

_num = {"type": ["number", "null"]}

PLOT_SCHEMA: dict[str, Any] = {
    "title": "uavfdd.Plot",
    "description": "An estimate as flat numbers in display units (m/s, deg) for Foxglove Plot panels",
    "type": "object",
    "properties": {
        "vehicle": {"type": "string"},
        "t_boot": {"type": "number", "description": "vehicle clock, s"},
        "p_nf": _num,
        "p_af": _num,
        "fault": {"type": "integer", "description": "1 while the raw fault hypothesis wins"},
        **{ch.sensor: {"type": "object", "properties": {
            "estimate": {**_num, "description": f"estimated true {ch.label}, {ch.unit}"},
            "f": {**_num, "description": f"estimated fault f̂, {ch.unit}"},
            "f_lo": {**_num, "description": f"f̂ − σ, {ch.unit}"},
            "f_hi": {**_num, "description": f"f̂ + σ, {ch.unit}"},
            "f_weighted": {**_num, "description": f"p_af f̂, {ch.unit}"},
            "mdf": {**_num, "description": f"minimum detectable fault, {ch.unit}"},
        }} for ch in CHANNELS},
    },
    "additionalProperties": True,
}

READING_SCHEMA: dict[str, Any] = {
    "title": "uavfdd.Reading",
    "description": "An air-data reading as the estimator was given it (true airspeed m/s, angles deg)",
    "type": "object",
    "properties": {
        "vehicle": {"type": "string"},
        "t_boot": {"type": "number"},
        "value": {"type": "number"},
        "unit": {"type": "string"},
        "source": {"type": "string", "description": "the message it came from"},
    },
}

LINK_SCHEMA: dict[str, Any] = {
    "title": "uavfdd.Link",
    "description": "Link health from a status, as numbers",
    "type": "object",
    "properties": {
        "vehicle": {"type": "string"},
        "t_boot": {"type": "number"},
        "up": {"type": "integer", "description": "1 while the link is up and the vehicle's telemetry flows"},
        "rate_hz": {**_num, "description": "IMU samples per second of vehicle time"},
        "queue_depth": _num,
        "dropped": _num,
        "lost_frames": {**_num, "description": "frames lost on the link (MAVLink sequence gaps)"},
        "bad_frames": {**_num, "description": "CRC failures, corrupt and truncated frames"},
    },
    "additionalProperties": True,
}

READING_KINDS: dict[type, tuple[str, str]] = {Airspeed: ("airspeed", "tas"), AngleOfAttack: ("aoa", "alpha"),
                                              Sideslip: ("sideslip", "beta")}
"""Sample type → (sensor, attribute holding the SI value)."""
SAMPLE_TYPES = (Position, *READING_KINDS)
"""The typed samples the topics take (everything else a sink is given is ignored)."""
_READINGS = {kind: (sensor, attr, next(c for c in CHANNELS if c.sensor == sensor))
             for kind, (sensor, attr) in READING_KINDS.items()}
"""Sample type → (sensor, attribute holding the SI value, its channel): looked up once, not per sample."""


def alert_level(payload: dict[str, Any]) -> LogLevel:
    """``foxglove.Log`` level of an alert: a sensor raised as biased, stuck or blocked is reading wrong
    now (ERROR); a slow drift seen by the wind triangle is a warning (WARNING); cleared is INFO."""
    if payload.get("state") != "raised":
        return LogLevel.Info
    return LogLevel.Warning if payload.get("kind") == "drift" else LogLevel.Error


def status_level(payload: dict[str, Any]) -> LogLevel:
    """``foxglove.Log`` level of a status message: losing the link (or an estimator error) is a
    WARNING, everything else (started, grounded, link regained) INFO."""
    text = str(payload.get("message", "")).lower()
    return LogLevel.Warning if text.startswith("link lost") or "error" in text else LogLevel.Info


def time_ns(t_boot: Any) -> int | None:
    """Vehicle time in seconds → nanoseconds (``None`` if not a finite number; negatives → 0)."""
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


def _display(x: Any, scale: float) -> float | None:
    try:
        v = float(x) * scale
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def plot_record(payload: dict[str, Any]) -> dict[str, Any]:
    """The ``uavfdd.Plot`` record of an estimate: its numbers in display units, flat per sensor."""
    x, f, fs, fw, mdf = (payload.get(k) or {} for k in ("x", "f", "f_sigma", "f_weighted", "mdf"))
    out: dict[str, Any] = {"vehicle": payload.get("vehicle"), "t_boot": payload.get("t_boot"),
                           "p_nf": _display(payload.get("p_nf"), 1.0), "p_af": _display(payload.get("p_af"), 1.0),
                           "fault": int(bool(payload.get("fault")))}
    for ch in CHANNELS:
        fv = _display(f.get(ch.key), ch.scale)
        if fv is None:
            continue  # a vehicle without this sensor
        sv = _display(fs.get(ch.key), ch.scale)
        out[ch.sensor] = {
            "estimate": _display(x.get(ch.key), ch.scale),
            "f": fv,
            "f_lo": None if sv is None else fv - sv,
            "f_hi": None if sv is None else fv + sv,
            "f_weighted": _display(fw.get(ch.key), ch.scale),
            "mdf": _display(mdf.get(ch.key), ch.scale),
        }
    return out


def link_record(payload: dict[str, Any]) -> dict[str, Any]:
    """The ``uavfdd.Link`` record of a status (fields it lacks are ``null``)."""
    link = payload.get("link") or {}
    counters = payload.get("counters") or {}
    ingest = (payload.get("ingest") or {}).get("counters") or {}
    up = link.get("state", "up") == "up" and not link.get("telemetry_gap", False)
    bad = [ingest.get(k) for k in ("bad_crc", "corrupt", "truncated") if ingest.get(k) is not None]
    return {
        "vehicle": payload.get("vehicle"),
        "t_boot": payload.get("t_boot"),
        "up": int(up),
        "rate_hz": _display(counters.get("rate_hz"), 1.0),
        "queue_depth": _display(counters.get("queue_depth"), 1.0),
        "dropped": _display(counters.get("dropped"), 1.0),
        "lost_frames": _display(ingest.get("lost_frames"), 1.0),
        "bad_frames": float(sum(bad)) if bad else None,
    }


def _timestamp(t_ns: int) -> Timestamp:
    return Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


class Topics:
    """The channels of one ``foxglove.Context`` and how each payload or sample is logged on them.

    ``stats``: messages logged, ``bad_time``, ``time_regressions``, ``encode_errors``.
    """

    def __init__(self, context: foxglove.Context) -> None:
        self._ctx = context
        self._json = {kind: self._json_channel(f"/uavfdd/{kind}", schema) for kind, schema in payloads.SCHEMAS.items()}
        self._plot = self._json_channel("/uavfdd/plot", PLOT_SCHEMA)
        self._link = self._json_channel("/uavfdd/link", LINK_SCHEMA)
        self._readings = {ch.sensor: self._json_channel(f"/uavfdd/reading/{ch.sensor}", READING_SCHEMA)
                          for ch in CHANNELS}
        self._log = LogChannel("/uavfdd/log", context=context)
        self._position = LocationFixChannel("/uavfdd/position", context=context)
        self._raw: dict[str, foxglove.Channel] = {}
        self._raw_log: dict[str, Any] = {}  # message name → its channel's (SDK) log method
        self._last_t: int | None = None
        self._status_seen: dict[str, tuple[Any, Any]] = {}  # vehicle → (state, message) last logged
        self.stats: dict[str, int] = {"messages": 0, "bad_time": 0, "time_regressions": 0, "encode_errors": 0}

    def _json_channel(self, topic: str, schema: dict[str, Any]) -> foxglove.Channel:
        return foxglove.Channel(
            topic, message_encoding="json", context=self._ctx,
            schema=foxglove.Schema(name=schema.get("title", topic), encoding="jsonschema",
                                   data=json.dumps(schema).encode()),
        )

    def _time(self, t: Any) -> int | None:
        t_ns = time_ns(t)
        if t_ns is None:
            self.stats["bad_time"] += 1
            return None
        if self._last_t is not None and t_ns < self._last_t:
            self.stats["time_regressions"] += 1
        self._last_t = t_ns
        return t_ns

    def _put(self, channel: Any, message: Any, t_ns: int) -> None:
        channel.log(message, log_time=t_ns)
        self.stats["messages"] += 1

    def _put_json(self, channel: foxglove.Channel, payload: dict[str, Any], t_ns: int) -> None:
        try:
            data = encode(payload)
        except (ValueError, TypeError):
            self.stats["encode_errors"] += 1
            return
        # the bytes straight to the SDK's channel, as :meth:`raw` does: its Python ``log`` only asks the
        # channel's encoding (a call into the SDK) and the message's type before doing the same
        channel.base.log(data, t_ns)
        self.stats["messages"] += 1

    # -- what the sinks are given -------------------------------------------------------------
    def estimate(self, payload: dict[str, Any]) -> None:
        t_ns = self._time(payload.get("t_boot"))
        if t_ns is not None:
            self._put_json(self._json["estimate"], payload, t_ns)
            self._put_json(self._plot, plot_record(payload), t_ns)

    def alert(self, payload: dict[str, Any]) -> None:
        t_ns = self._time(payload.get("t_boot"))
        if t_ns is None:
            return
        self._put_json(self._json["alert"], payload, t_ns)
        message = payload.get("message") or (
            f"{payload.get('sensor', '?')} {payload.get('state', '?')} bias={payload.get('bias')}")
        self._put(self._log, Log(timestamp=_timestamp(t_ns), level=alert_level(payload), message=str(message),
                                 name=f"uavfdd/{payload.get('vehicle', '?')}"), t_ns)

    def status(self, payload: dict[str, Any]) -> None:
        t_ns = self._time(payload.get("t_boot"))
        if t_ns is None:
            return
        self._put_json(self._json["status"], payload, t_ns)
        self._put_json(self._link, link_record(payload), t_ns)
        vehicle = str(payload.get("vehicle", "?"))
        said = (payload.get("state"), payload.get("message"))
        if said != self._status_seen.get(vehicle):
            self._status_seen[vehicle] = said
            self._put(self._log, Log(timestamp=_timestamp(t_ns), level=status_level(payload),
                                     message=f"{said[0]}: {said[1]}", name=f"uavfdd/{vehicle}"), t_ns)

    def sample(self, sample: Any) -> None:
        """A typed sample: a :class:`~uavfdd.samples.Position` goes to the map, an air-data reading
        to its reading topic; other samples are ignored."""
        kind = type(sample)
        if kind is Position:
            t_ns = self._time(sample.t)
            if t_ns is not None:
                vehicle = payloads.vehicle_name(sample.sysid)
                alt = sample.alt if math.isfinite(sample.alt) else 0.0
                self._put(self._position, LocationFix(timestamp=_timestamp(t_ns), frame_id=vehicle,
                                                      latitude=sample.lat, longitude=sample.lon, altitude=alt), t_ns)
            return
        reading = _READINGS.get(kind)
        if reading is None:
            return
        sensor, attr, ch = reading
        t_ns = self._time(sample.t)
        if t_ns is None:
            return
        value = _display(getattr(sample, attr), ch.scale)
        if value is None:
            return
        self._put_json(self._readings[sensor], {"vehicle": payloads.vehicle_name(sample.sysid), "t_boot": sample.t,
                                                "value": value, "unit": ch.unit, "source": sample.source}, t_ns)

    def raw(self, message: RawMessage) -> None:
        """A raw record: its bytes as they are (:attr:`~uavfdd.samples.RawMessage.data`), or its
        fields encoded here. This runs for every telemetry message of a replay, so the common case
        (a time in range, bytes given, a known name) takes the shortest path."""
        t = message.t
        if 0.0 <= t < 1e9:  # NaN fails both comparisons
            t_ns = round(t * 1e9)
            if self._last_t is not None and t_ns < self._last_t:
                self.stats["time_regressions"] += 1
            self._last_t = t_ns
        else:
            t_ns = self._time(t)
            if t_ns is None:
                return
        data = message.data or self._raw_fields(message)
        if data is None:
            return
        log = self._raw_log.get(message.name)
        if log is None:
            name = str(message.name) or "UNKNOWN"
            channel = self._raw[name] = self._json_channel(f"/mavlink/{name}", mavlink_schema(name, json.loads(data)))
            log = self._raw_log[message.name] = channel.base.log
        log(data, t_ns)
        self.stats["messages"] += 1

    def _raw_fields(self, message: RawMessage) -> bytes | None:
        fields = dict(message.fields)
        fields.pop("mavpackettype", None)
        fields["_sysid"] = int(message.sysid)
        fields["_compid"] = int(message.compid)
        fields["_host_time"] = message.host_time
        try:
            return payloads.encode_record(fields)
        except (ValueError, TypeError):
            self.stats["encode_errors"] += 1
            return None

    def close(self) -> None:
        """Close every channel (after the context's sinks are finished)."""
        for ch in (*self._json.values(), self._plot, self._link, *self._readings.values(), self._log,
                   self._position, *self._raw.values()):
            ch.close()
