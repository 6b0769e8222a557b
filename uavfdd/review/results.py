"""The results of a post-flight review: plain data, shared by the review run and its reports.

:class:`FlightReview` is what one flight's review returns (it crosses process and Dask boundaries,
so it holds JSON-ready fields only); :class:`VehicleReview` is one vehicle of it; :class:`BatchReview`
is a batch of flights with its index page and CSV.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from ..channels import SENSORS


@dataclass
class VehicleReview:
    """The review of one vehicle in a flight: JSON-ready fields only."""

    vehicle: str
    sysid: int | None
    method: str
    t_start: float
    t_end: float
    duration_s: float
    n_estimates: int
    fault_epoch_fraction: float | None
    alerts: list[dict[str, Any]]
    alert_rows: list[dict[str, Any]]
    summary: list[str]
    score: dict[str, Any] | None
    counters: dict[str, Any]
    figures: dict[str, str]
    """figure key → PNG file name (relative to the flight's directory)."""
    provenance: dict[str, Any] = field(default_factory=dict)
    """Who signed the payloads (``payloads``) and whether the MAVLink link was signed (``link``), as the
    monitor recorded them in its status (README, "Security"), else as this review's ingest saw the log."""

    def alerts_per_sensor(self) -> dict[str, int]:
        """Raised alerts per sensor name (every name in :data:`~uavfdd.channels.SENSORS`, zeros included)."""
        out = dict.fromkeys(SENSORS, 0)
        for a in self.alerts:
            if a.get("state") == "raised" and a.get("sensor") in out:
                out[a["sensor"]] += 1
        return out


@dataclass
class FlightReview:
    """The review of one flight log, as :func:`~uavfdd.review.run.review_flight` returns it (picklable,
    JSON-ready via :meth:`as_dict`). Times are the vehicle clock (s); paths are strings."""

    path: str
    name: str
    kind: str
    estimates_from: str
    ok: bool
    error: str | None = None
    vehicles: list[VehicleReview] = field(default_factory=list)
    truth_file: str | None = None
    boot_offset_s: float | None = None
    html: str | None = None
    mcap: str | None = None
    out_dir: str | None = None
    ingest: dict[str, Any] = field(default_factory=dict)
    elapsed_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class BatchReview:
    """What :func:`~uavfdd.review.run.review_many` returns: the flights in input order, the paths of
    ``index.html`` and ``flights.csv``, and the wall time (s)."""

    flights: list[FlightReview]
    index_html: str | None
    csv: str | None
    elapsed_s: float
