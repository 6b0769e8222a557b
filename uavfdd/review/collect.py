"""Collecting a flight for review: telemetry, estimates, alerts and status as per-vehicle arrays.

Sources: a ``.tlog`` / DataFlash ``.bin`` (through :mod:`uavfdd.ingest`), or an MCAP written by the
monitor, whose ``/mavlink/<NAME>`` field dicts are rebuilt into pymavlink messages and ingested the
same way, and whose ``/uavfdd/estimate|alert|status`` payloads can be taken as they are. Every payload
produced or read is also handed to an optional sink (the review's own MCAP).
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..channels import FAULT_KEYS, SENSORS, STATE_KEYS
from ..ingest import FrameParser, Ingester, IngestSettings, open_source
from ..ingest.links import DataFlashSource, TlogSource
from ..payloads import vehicle_name
from ..samples import Airspeed, AngleOfAttack, Attitude, Imu, RawMessage, Sideslip
from ..sinks.base import BaseSink, Sink

Progress = Callable[[float, int], None]
"""``progress(fraction_done, samples_so_far)``."""

TELEMETRY_KEYS = (*SENSORS, "attitude", "imu")
"""Keys of :attr:`Series.tel`: the air-data channels, attitude and IMU."""


class ReviewInputError(ValueError):
    """The flight file cannot be reviewed (unknown type, unreadable, empty)."""


def flight_kind(path: str | Path) -> str:
    """``"tlog"``, ``"bin"`` or ``"mcap"`` from the file name; raises :class:`ReviewInputError`."""
    low = str(path).lower()
    if low.endswith((".tlog", ".mavlink")):
        return "tlog"
    if low.endswith(".bin"):
        return "bin"
    if low.endswith(".ulg"):
        return "ulg"
    if low.endswith(".mcap"):
        return "mcap"
    raise ReviewInputError(f"{path}: unknown flight file type (expected .tlog, .bin, .ulg or .mcap)")


def _nan(v: Any) -> float:
    try:
        return float(v) if v is not None else math.nan
    except (TypeError, ValueError):
        return math.nan


@dataclass
class VehicleData:
    """Everything recorded for one vehicle, appended in time order of arrival."""

    vehicle: str
    sysid: int | None = None
    tel: dict[str, list[tuple[float, ...]]] = field(default_factory=lambda: {k: [] for k in TELEMETRY_KEYS})
    est: list[tuple[float, ...]] = field(default_factory=list)
    alerts: list[dict[str, Any]] = field(default_factory=list)
    last_status: dict[str, Any] | None = None
    method: str = ""

    def add_sample(self, s: Any) -> None:
        if isinstance(s, Airspeed):
            self.tel["airspeed"].append((s.t, s.tas))
        elif isinstance(s, AngleOfAttack):
            self.tel["aoa"].append((s.t, s.alpha))
        elif isinstance(s, Sideslip):
            self.tel["sideslip"].append((s.t, s.beta))
        elif isinstance(s, Attitude):
            self.tel["attitude"].append((s.t, s.roll, s.pitch, s.yaw))
        elif isinstance(s, Imu):
            self.tel["imu"].append((s.t, s.ax, s.ay, s.az, s.p, s.q, s.r))

    def add_estimate(self, p: dict[str, Any]) -> None:
        x, f, fs, fw = (p.get(k) or {} for k in ("x", "f", "f_sigma", "f_weighted"))
        qd0 = list(p.get("qd0") or []) + [None] * 3
        self.method = str(p.get("method", self.method))
        self.est.append((
            _nan(p.get("t_boot")), _nan(p.get("p_nf")), _nan(p.get("p_af")), float(bool(p.get("fault"))),
            float(bool(p.get("active", True))),
            *(_nan(x.get(k)) for k in STATE_KEYS), *(_nan(f.get(k)) for k in FAULT_KEYS),
            *(_nan(fs.get(k)) for k in FAULT_KEYS), *(_nan(fw.get(k)) for k in FAULT_KEYS),
            *(_nan(q) for q in qd0[:3]),
        ))

    def add_alert(self, p: dict[str, Any]) -> None:
        self.method = str(p.get("method", self.method))
        self.alerts.append(dict(p))

    def add_status(self, p: dict[str, Any]) -> None:
        self.last_status = dict(p)

    def series(self) -> Series:
        tel = {}
        widths = {**dict.fromkeys(SENSORS, 2), "attitude": 4, "imu": 7}
        for k, rows in self.tel.items():
            a = np.array(rows, dtype=float).reshape(-1, widths[k])
            tel[k] = a[np.argsort(a[:, 0], kind="stable")] if a.size else a
        est = np.array(self.est, dtype=float).reshape(-1, len(Series.COLUMNS))
        if est.size:
            est = est[np.argsort(est[:, 0], kind="stable")]
        alerts = sorted(self.alerts, key=lambda a: _nan(a.get("t_boot")))
        return Series(self.vehicle, self.sysid, tel, est, alerts, self.last_status, self.method)


@dataclass
class Series:
    """Arrays for one vehicle (times on the vehicle clock, SI units).

    ``tel[k]``: rows ``(t, value…)`` — airspeed ``(t, tas)``, aoa ``(t, α)``, sideslip ``(t, β)``,
    attitude ``(t, φ, θ, ψ)``, imu ``(t, ax, ay, az, p, q, r)``. ``est`` columns: see :attr:`COLUMNS`.
    """

    vehicle: str
    sysid: int | None
    tel: dict[str, np.ndarray]
    est: np.ndarray
    alerts: list[dict[str, Any]]
    last_status: dict[str, Any] | None
    method: str

    COLUMNS = ("t", "p_nf", "p_af", "fault", "active", *(f"x_{k}" for k in STATE_KEYS),
               *(f"f_{k}" for k in FAULT_KEYS), *(f"s_{k}" for k in FAULT_KEYS), *(f"w_{k}" for k in FAULT_KEYS),
               "qd0_V", "qd0_alpha", "qd0_beta")

    def col(self, name: str) -> np.ndarray:
        return self.est[:, self.COLUMNS.index(name)] if self.est.size else np.zeros(0)

    def block(self, prefix: str) -> np.ndarray:
        """N×3 block, e.g. ``block("f")`` → f̂ for V, α, β."""
        i = self.COLUMNS.index(f"{prefix}_V")
        return self.est[:, i : i + 3] if self.est.size else np.zeros((0, 3))

    def time_range(self) -> tuple[float, float]:
        ts = [a[:, 0] for a in self.tel.values() if a.size] + ([self.est[:, 0]] if self.est.size else [])
        ts = [t[np.isfinite(t)] for t in ts]
        ts = [t for t in ts if t.size]
        if not ts:
            return (math.nan, math.nan)
        return (float(min(t.min() for t in ts)), float(max(t.max() for t in ts)))


class Collector:
    """Routes samples and payloads into per-vehicle :class:`VehicleData` (and to ``sink``)."""

    def __init__(self, sink: Sink | None = None) -> None:
        self.sink: Sink = sink or BaseSink()
        self.vehicles: dict[str, VehicleData] = {}

    def _v(self, name: str, sysid: int | None = None) -> VehicleData:
        v = self.vehicles.get(name)
        if v is None:
            v = self.vehicles[name] = VehicleData(name, sysid)
        if v.sysid is None and sysid is not None:
            v.sysid = sysid
        return v

    def sample(self, s: Any) -> None:
        self._v(vehicle_name(s.sysid), s.sysid).add_sample(s)
        self.sink.on_sample(s)

    def raw(self, m: RawMessage) -> None:
        self.sink.on_raw(m)

    def output(self, kind: str, payload: dict[str, Any]) -> None:
        name = str(payload.get("vehicle") or "sys?")
        v = self._v(name)
        if kind == "estimate":
            v.add_estimate(payload)
            self.sink.on_estimate(payload)
        elif kind == "alert":
            v.add_alert(payload)
            self.sink.on_alert(payload)
        elif kind == "status":
            v.add_status(payload)
            self.sink.on_status(payload)

    def series(self) -> list[Series]:
        """One :class:`Series` per vehicle that has telemetry or estimates.

        Estimates recorded under a custom vehicle name with the telemetry under ``sys<id>`` are paired
        when there is exactly one of each.
        """
        vs = {k: v for k, v in self.vehicles.items() if v.est or v.alerts or any(v.tel.values())}
        tel_only = [k for k, v in vs.items() if not v.est and not v.alerts]
        est_only = [k for k, v in vs.items() if (v.est or v.alerts) and not any(v.tel.values())]
        if len(tel_only) == 1 and len(est_only) == 1:
            a, b = vs[est_only[0]], vs.pop(tel_only[0])
            a.tel, a.sysid = b.tel, b.sysid
        return [v.series() for _, v in sorted(vs.items())]


# ------------------------------------------------------------------------------------ readers
class _ProgressTlog(TlogSource):
    """A tlog source that knows how far through the file it is (``fraction``)."""

    fraction = 0.0

    def events(self) -> Iterator[Any]:
        p = FrameParser(self.prefix)
        n = max(len(self.data), 1)
        for k in range(0, len(self.data), self.chunk):
            if self._stop.is_set():
                return
            yield from p.feed(self.data[k : k + self.chunk])
            self.fraction = min(1.0, (k + self.chunk) / n)
        yield from p.finish()


def _open_log(path: str, settings: IngestSettings) -> Any:
    if flight_kind(path) == "tlog":
        return _ProgressTlog(path)
    return open_source(path, settings)


def _fraction(source: Any) -> float:
    if isinstance(source, _ProgressTlog):
        return source.fraction
    r = getattr(source, "_reader", None) if isinstance(source, DataFlashSource) else source
    if hasattr(r, "data_len"):  # DFReader, or the ULog source itself
        try:
            return float(r.offset) / max(float(r.data_len), 1.0)
        except (AttributeError, TypeError, ValueError):
            return 0.0
    return 0.0


def ingest_log(path: str, settings: IngestSettings, on_item: Callable[[Any], None],
               progress: Progress | None = None) -> Ingester:
    """Feed every sample / raw record of a ``.tlog``, ``.bin`` or ``.ulg`` to ``on_item``; returns the ingester."""
    ingester = Ingester(settings)
    src = _open_log(path, settings)
    n = 0
    with src:
        for item in ingester.samples(src):
            on_item(item)
            n += 1
            if progress is not None and n % 2000 == 0:
                progress(_fraction(src), n)
    if progress is not None:
        progress(1.0, n)
    return ingester


_MAVLINK_CLASSES: dict[str, Any] = {c.msgname: c for c in mavlink.mavlink_map.values()}
"""pymavlink message class by MAVLink message name (``ardupilotmega``, a superset of ``common``)."""


def rebuild_mavlink(name: str, fields: dict[str, Any]) -> Any | None:
    """A pymavlink message object from an MCAP ``/mavlink/<NAME>`` field dict (``None`` if unknown).

    The component id is not recorded; 1 (the autopilot) is assumed. Null (non-finite) values become NaN.
    """
    cls = _MAVLINK_CLASSES.get(name)
    if cls is None:
        return None
    try:
        kwargs = {}
        for fn in cls.fieldnames:
            v = fields[fn]
            kwargs[fn] = math.nan if v is None else v
        msg = cls(**kwargs)
        sysid = int(fields.get("_sysid", 1))
        compid = int(fields.get("_compid") or 1)  # files before _compid: the autopilot's 1
        msg._header = mavlink.MAVLink_header(cls.id, seq=0, srcSystem=sysid, srcComponent=compid)
    except (KeyError, TypeError, ValueError):
        return None
    return msg


@dataclass
class McapContents:
    """What an MCAP flight record holds, read once."""

    payloads: list[tuple[str, dict[str, Any]]]
    raw: list[tuple[str, dict[str, Any]]]
    undecodable: int = 0
    truncated: bool = False
    """The file had no usable index (e.g. the monitor was killed): read sequentially up to the damage."""


def _iter_indexed(fh: Any, progress: Progress | None) -> Iterator[tuple[str, int, bytes]]:
    reader = make_reader(fh)
    t0 = t1 = None
    summary = reader.get_summary()
    if summary is not None and summary.statistics is not None:
        t0, t1 = summary.statistics.message_start_time, summary.statistics.message_end_time
    for n, (_schema, channel, message) in enumerate(reader.iter_messages(log_time_order=True)):
        if progress is not None and n % 5000 == 0 and t0 is not None and t1 and t1 > t0:
            progress((message.log_time - t0) / (t1 - t0), n)
        yield channel.topic, message.log_time, message.data


def _iter_sequential(fh: Any) -> Iterator[tuple[str, int, bytes]]:
    """Every complete message up to the first truncated or corrupt record, in file order."""
    topics: dict[int, str] = {}
    records = StreamReader(fh, validate_crcs=True).records
    while True:
        try:
            rec = next(records)
        except StopIteration:
            return
        except Exception:  # truncated / corrupt tail (McapError, EOFError, struct.error, zstd errors …)
            return
        if isinstance(rec, Channel):
            topics[rec.id] = rec.topic
        elif isinstance(rec, Message) and rec.channel_id in topics:
            yield topics[rec.channel_id], rec.log_time, rec.data


def read_mcap(path: str, progress: Progress | None = None) -> McapContents:
    """Read ``/uavfdd/estimate|alert|status`` payloads and ``/mavlink/*`` field dicts in log-time order.

    An unfinished file (no summary, truncated tail) is read sequentially up to the first damaged record.
    """
    out = McapContents([], [])

    def take(messages: Iterator[tuple[str, int, bytes]]) -> None:
        for topic, _t, data in messages:
            if not (topic.startswith("/uavfdd/") or topic.startswith("/mavlink/")):
                continue
            try:
                d = json.loads(data)
            except ValueError:
                out.undecodable += 1
                continue
            if not isinstance(d, dict):
                out.undecodable += 1
            elif topic.startswith("/mavlink/"):
                out.raw.append((topic[len("/mavlink/"):], d))
            elif topic in ("/uavfdd/estimate", "/uavfdd/alert", "/uavfdd/status"):
                out.payloads.append((topic.rsplit("/", 1)[1], d))

    try:
        with open(path, "rb") as fh:
            magic = fh.read(8)
            if magic != b"\x89MCAP0\r\n":
                raise ReviewInputError(f"{path}: not an MCAP file")
            fh.seek(0)
            try:
                take(_iter_indexed(fh, progress))
                return out
            except (McapError, ValueError, EOFError, OSError, struct.error):
                pass
            out = McapContents([], [], truncated=True)
            fh.seek(0)
            msgs = sorted(_iter_sequential(fh), key=lambda m: m[1])
            take(iter(msgs))
    except OSError as exc:
        raise ReviewInputError(f"cannot read MCAP {path}: {exc}") from exc
    return out


class DataFlashRecord:
    """A DataFlash record rebuilt from an MCAP field dict, shaped like a pymavlink DFReader message."""

    def __init__(self, name: str, fields: dict[str, Any]) -> None:
        self._name = name
        self._fields = {k: (math.nan if v is None else v) for k, v in fields.items() if not k.startswith("_")}

    def get_type(self) -> str:
        return self._name

    def to_dict(self) -> dict[str, Any]:
        return {"mavpackettype": self._name, **self._fields}

    def __getattr__(self, key: str) -> Any:
        try:
            return self.__dict__["_fields"][key]
        except KeyError:
            raise AttributeError(key) from None


def ingest_mcap_raw(contents: McapContents, settings: IngestSettings, on_item: Callable[[Any], None]) -> Ingester:
    """Re-ingest an MCAP's raw telemetry through :class:`Ingester`: MAVLink messages rebuilt from their
    field dicts, DataFlash records (a replayed ``.bin``: ``TimeUS`` and no MAVLink name) as records."""
    ingester = Ingester(settings)
    for name, fields in contents.raw:
        msg = rebuild_mavlink(name, fields)
        if msg is not None:
            items = ingester.feed(msg, _nan(fields.get("_host_time")))
        elif name not in _MAVLINK_CLASSES and "TimeUS" in fields:
            items = ingester.feed_dataflash(DataFlashRecord(name, fields))
        else:
            ingester.stats.count("mcap_unrebuildable")
            continue
        for item in items:
            on_item(item)
    return ingester
