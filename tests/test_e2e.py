"""End to end, every part in its own process, all on 127.0.0.1:

``uavfdd simulate`` (faulty flight, UDP) → ``uavfdd monitor udpin:…`` → Zenoh → ``uavfdd subscribe``
in another process; then the MCAP is read back with the mcap reader and must hold the same alerts.
Also: the ``uavfdd/<vehicle>/state`` queryable answers during a run, and SIGTERM mid-run leaves a
finished, readable MCAP (exit 0).

Scenario: uav profile, light turbulence, airspeed bias +6 m/s (the default method detects it at
onset), flight paced at 5× real time so each run takes a few seconds.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh
from helpers_foxglove import decode_sdk
from helpers_process import stop_process
from mcap.reader import make_reader

from uavfdd.sinks.zenoh_sink import ZenohSettings, open_session

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def _uavfdd(*args: str, **kw: Any) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "uavfdd", *args], cwd=ROOT, env=ENV, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


def _session(endpoint: str) -> zenoh.Session:
    """A peer that only connects to ``endpoint``, multicast scouting off (what ``uavfdd subscribe`` opens)."""
    return open_session(ZenohSettings(connect=(endpoint,)), role="subscriber")


def _query_state(session: zenoh.Session, key: str) -> dict[str, Any] | None:
    for reply in session.get(key, timeout=2.0):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_bytes())
    return None


def _read_mcap(path: Path) -> tuple[Any, dict[str, list[Any]]]:
    topics: dict[str, list[Any]] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        for _, channel, message in reader.iter_messages():
            topics.setdefault(channel.topic, []).append(message)
    return summary, topics


def _listening(monitor: subprocess.Popen) -> subprocess.Popen:
    """Wait until the monitor says it waits for a heartbeat: its UDP port is bound, its sinks are open."""
    line = monitor.stderr.readline()
    assert "waiting for a heartbeat" in line, line + monitor.stderr.read()
    return monitor


def _monitor_args(udp_port: int, endpoint: str, mcap: Path) -> list[str]:
    return ["monitor", f"udpin:127.0.0.1:{udp_port}", "--zenoh-listen", endpoint, "--mcap", str(mcap),
            "--no-request-rates"]


def _sim_args(udp_port: int, duration: float, *faults: str) -> list[str]:
    args = ["simulate", "--udp", f"127.0.0.1:{udp_port}", "--speed", "5", "--duration", f"{duration:g}",
            "--profile", "uav", "--turbulence", "light", "--seed", "1"]
    for f in faults:
        args += ["--fault", f]
    return args


def _wait_for_estimate(endpoint: str, timeout: float = 40.0) -> dict[str, Any]:
    """Poll the state queryable until it holds an estimate (the monitor is then mid-run)."""
    session = _session(endpoint)
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            state = _query_state(session, "uavfdd/sys1/state")
            if state and state.get("estimate"):
                return state
            time.sleep(0.2)
    finally:
        session.close()
    pytest.fail("the state queryable never answered with an estimate")


def test_alerts_reach_a_zenoh_subscriber_and_the_mcap(tmp_path: Path, free_udp_port: int, zenoh_endpoint: str) -> None:
    mcap = tmp_path / "e2e.mcap"
    monitor = _listening(_uavfdd(*_monitor_args(free_udp_port, zenoh_endpoint, mcap)))
    sub = sim = None
    try:
        # the subscriber keeps retrying its connect until the monitor's session listens
        sub = _uavfdd("subscribe", "--json", "--count", "2", "--timeout", "90", "--zenoh-connect", zenoh_endpoint)
        sim = _uavfdd(*_sim_args(free_udp_port, 45.0, "airspeed:bias:25:35:6"))
        # the alerts come at t = 25 s and ~36 s of flight, i.e. ~5 s after the sim starts at 5×
        sub_out, sub_err = sub.communicate(timeout=120)
        assert sub.returncode == 0, sub_err
        assert sim.wait(120) == 0
    finally:
        rc, out, err = stop_process(monitor)
        for p in (sub, sim):
            if p is not None and p.poll() is None:
                p.kill()
                p.communicate()
    assert rc == 0, err
    received = [json.loads(line) for line in sub_out.splitlines() if line.strip()]
    assert [(a["sensor"], a["state"]) for a in received] == [("airspeed", "raised"), ("airspeed", "cleared")]
    t_on = 30.0 + 25.0  # boot offset + onset
    assert t_on <= received[0]["t_boot"] <= t_on + 2.0
    assert 4.0 < received[0]["bias"] < 8.0
    summary, topics = _read_mcap(mcap)
    assert summary is not None  # finished file (summary section, footer)
    in_mcap = [json.loads(m.data) for m in topics["/uavfdd/alert"]]
    assert in_mcap == received  # the very same payloads on Zenoh and in MCAP
    assert [m.log_time for m in topics["/uavfdd/alert"]] == [round(a["t_boot"] * 1e9) for a in received]
    logs = [decode_sdk("foxglove.Log", m.data) for m in topics["/uavfdd/log"]]  # alerts and status changes
    said = [a["message"] for a in received]
    assert [(lg.message, lg.level) for lg in logs if lg.message in said] == [(said[0], 4), (said[1], 2)]  # ERROR, INFO
    assert len(topics["/uavfdd/estimate"]) > 100 and "/mavlink/SCALED_IMU" in topics
    assert "raised" in out  # the monitor's own summary lists the alerts


def test_state_queryable_answers_then_sigterm_leaves_a_finished_mcap(
    tmp_path: Path, free_udp_port: int, zenoh_endpoint: str
) -> None:
    mcap = tmp_path / "sigterm.mcap"
    monitor = _listening(_uavfdd(*_monitor_args(free_udp_port, zenoh_endpoint, mcap)))
    sim = _uavfdd(*_sim_args(free_udp_port, 120.0))
    try:
        first = _wait_for_estimate(zenoh_endpoint)
        est = first["estimate"]
        assert est["vehicle"] == "sys1" and est["active"] is True and est["method"] == "dmae-uav"
        assert 15.0 < est["x"]["V"] < 30.0  # the uav profile flies at ~22 m/s
        assert first["active_alerts"] == [] and first["status"]["state"] == "active"
        # the state is the latest one: a later query is further along the vehicle clock
        time.sleep(1.0)
        session = _session(zenoh_endpoint)
        try:
            later = _query_state(session, "uavfdd/sys1/state")
        finally:
            session.close()
        assert later is not None and later["estimate"]["t_boot"] > est["t_boot"]
        assert sim.poll() is None  # still mid-flight
        rc, out, err = stop_process(monitor, signal.SIGTERM)
    finally:
        if monitor.poll() is None:
            monitor.kill()
            monitor.communicate()
        sim.kill()
        sim.communicate()
    assert rc == 0, err
    assert "stopped" in out
    summary, topics = _read_mcap(mcap)
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == sum(len(v) for v in topics.values())
    estimates = [json.loads(m.data) for m in topics["/uavfdd/estimate"]]
    assert estimates and estimates[-1]["t_boot"] >= later["estimate"]["t_boot"]
    assert "/mavlink/ATTITUDE" in topics and "/uavfdd/status" in topics
