"""The per-flight review runs unchanged on Dask: a two-worker LocalCluster on loopback."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from uavfdd.review.report import csv_rows
from uavfdd.review.run import ReviewSettings, review_flight, review_many
from uavfdd.sim.faults import parse_fault
from uavfdd.sim.vehicle import SimSettings, simulate

distributed = pytest.importorskip(
    "dask.distributed", reason="dask[distributed] not installed (optional extra: pip install 'uavfdd[dask]')"
)


def test_review_many_on_a_local_dask_cluster(tmp_path):
    d = tmp_path / "flights"
    d.mkdir()
    simulate(SimSettings(turbulence="light", duration=35.0, seed=21, out=str(d / "a.tlog"),
                         faults=(parse_fault("airspeed:bias:12:22:6"),)))
    simulate(SimSettings(turbulence="light", duration=25.0, seed=22, out=str(d / "b.tlog")))
    paths = [str(d / "a.tlog"), str(d / "b.tlog")]
    settings = ReviewSettings(out_dir=str(tmp_path / "out"), dpi=50)
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None,
                                  host="127.0.0.1", scheduler_port=0, silence_logs=40) as cluster:
        batch = review_many(paths, settings, dask_address=cluster.scheduler_address)
    assert [f.name for f in batch.flights] == ["a", "b"] and all(f.ok for f in batch.flights)
    with open(batch.csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2
    local = csv_rows([review_flight(p, ReviewSettings(out_dir=str(tmp_path / "local"), dpi=50)) for p in paths])
    for row, want in zip(rows, local, strict=True):
        for key in ("alerts", "alerts_airspeed", "estimates", "detected", "false_alarms"):
            assert row[key] == ("" if want.get(key) is None else str(want[key])), key
    assert rows[0]["detected"] == "1"
    assert Path(batch.index_html).is_file() and (tmp_path / "out" / "a" / "report.html").is_file()
