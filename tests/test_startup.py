"""Starting a monitor as a field crew does: before the aircraft, on a busy port, on a first run.

Every test runs real ``uavfdd`` processes on 127.0.0.1: a monitor waiting for a heartbeat that
comes (or not), a Zenoh port already taken, and the first run of ``uavfdd demo`` with numba's cache
empty against a second one.
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from helpers_process import stop_process
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def _uavfdd(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "uavfdd", *args], cwd=ROOT, env=env or ENV, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _estimates(path: Path) -> list[dict[str, Any]]:
    with path.open("rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary() is not None  # a finished file
        return [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/uavfdd/estimate"])]


def test_a_monitor_started_before_the_aircraft_waits_then_monitors(tmp_path: Path, free_udp_port: int) -> None:
    """The heartbeat timeout of the link (1 s here) is not a reason to quit: the monitor says it waits,
    keeps waiting, monitors the vehicle once it comes, and a stop is a clean exit 0."""
    mcap = tmp_path / "late.mcap"
    mon = _uavfdd("monitor", f"udpin:127.0.0.1:{free_udp_port}", "--no-zenoh", "--mcap", str(mcap),
                  "--no-request-rates", env={**ENV, "UAVFDD_INGEST_HEARTBEAT_TIMEOUT_S": "1"})
    try:
        assert f"waiting for a heartbeat on udpin:127.0.0.1:{free_udp_port}" in mon.stderr.readline()
        time.sleep(3.0)
        assert mon.poll() is None  # still waiting, well past the 1 s heartbeat timeout
        sim = subprocess.run([sys.executable, "-m", "uavfdd", "simulate", "--udp", f"127.0.0.1:{free_udp_port}",
                              "--duration", "20", "--speed", "5", "--turbulence", "light"],
                             cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert sim.returncode == 0, sim.stderr
        time.sleep(1.0)
    finally:
        rc, out, err = stop_process(mon, timeout=60.0)
    assert rc == 0, err
    assert "heartbeat from sys1" in err and "Traceback" not in err
    assert "stopped after" in out
    assert len(_estimates(mcap)) > 100


@pytest.mark.parametrize("connection", ["udpin", "tcp"])
def test_no_heartbeat_within_the_wait_timeout_is_an_error(free_udp_port: int, free_tcp_port: int,
                                                          connection: str) -> None:
    target = f"udpin:127.0.0.1:{free_udp_port}" if connection == "udpin" else f"tcp:127.0.0.1:{free_tcp_port}"
    r = subprocess.run([sys.executable, "-m", "uavfdd", "monitor", target, "--no-zenoh", "--mcap", "none",
                        "--wait-timeout", "1.5"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert f"no heartbeat on {target} within 1.5 s" in r.stderr
    hint = "is the vehicle sending to this port?" if connection == "udpin" else "could not connect"
    assert hint in r.stderr and "Traceback" not in r.stderr


def test_a_busy_zenoh_port_fails_at_once_before_any_vehicle(free_udp_port: int, free_tcp_port: int) -> None:
    """Sinks open at start: a Zenoh port already taken is exit 2 while no vehicle has been seen."""
    holder = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    holder.bind(("127.0.0.1", free_tcp_port))
    holder.listen(1)
    try:
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "uavfdd", "monitor", f"udpin:127.0.0.1:{free_udp_port}",
                            "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port}", "--mcap", "none"],
                           cwd=ROOT, capture_output=True, text=True, timeout=120)
        took = time.monotonic() - t0
    finally:
        holder.close()
    assert r.returncode == 2 and "zenoh" in r.stderr.lower() and "Traceback" not in r.stderr
    assert "waiting for a heartbeat" not in r.stderr and took < 60


def _demo(tmp_path: Path, name: str, cache: Path) -> tuple[subprocess.CompletedProcess, list[dict[str, Any]]]:
    mcap = tmp_path / f"{name}.mcap"
    r = subprocess.run([sys.executable, "-m", "uavfdd", "demo", "--duration", "40", "--speed", "8",
                        "--fault", "airspeed:bias:15:25:6", "--no-zenoh", "--mcap", str(mcap),
                        "--tlog", str(tmp_path / f"{name}-sim.tlog")],
                       cwd=ROOT, capture_output=True, text=True, timeout=1800,
                       env={**ENV, "NUMBA_CACHE_DIR": str(cache)})
    assert r.returncode == 0, r.stderr
    return r, _estimates(mcap)


def test_the_first_run_of_the_demo_is_the_same_as_the_second(tmp_path: Path) -> None:
    """With numba's cache empty the kernels compile (in a child process) while the simulator already
    streams: the monitor says so, queues what arrives, loses nothing, and then estimates exactly what
    a second run, whose kernels load from the cache, estimates."""
    cache = tmp_path / "numba-cache"
    cold, cold_est = _demo(tmp_path, "cold", cache)
    warm, warm_est = _demo(tmp_path, "warm", cache)
    assert "compiling the estimator (first run only" in cold.stderr
    assert "compiling the estimator" not in warm.stderr
    for r in (cold, warm):
        assert re.search(r"airspeed bias \+6\.0 m/s at 45\.0–55\.0 s: detected after 0\.\d\d s", r.stdout), r.stdout
        assert re.search(r"link 1/1: [\d,]+ packets, 0 lost", r.stdout), r.stdout
        assert "dropped 0" in r.stdout
    assert len(cold_est) == len(warm_est) > 300
    assert cold_est == warm_est  # every estimate, to the last bit
