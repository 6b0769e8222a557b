"""Monitor pipeline in-process: queue policy, overload, sink shutdown, settings, link loss, STATUSTEXT.

Real parts only: real tlogs, real UDP on 127.0.0.1 with pymavlink-encoded frames from the simulated
vehicle, the real estimator and real sinks (the test sinks below are plain Sink implementations).
"""

from __future__ import annotations

import dataclasses
import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from helpers_mavlink import send_paced
from helpers_sinks import Recorder
from mcap.reader import make_reader

from uavfdd.config import ConfigError
from uavfdd.ingest import TlogSource
from uavfdd.monitor.feed import DropOldestQueue
from uavfdd.monitor.monitor import Monitor
from uavfdd.monitor.runner import run_pipeline
from uavfdd.settings import MonitorSettings, load_settings
from uavfdd.sim.faults import parse_fault
from uavfdd.sim.vehicle import SimSettings, iter_messages
from uavfdd.sinks.base import BaseSink

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "logs" / "sample.tlog"


class Broken(BaseSink):
    """Raises from everything, including flush and close."""

    closed_called = 0

    def on_estimate(self, payload: dict[str, Any]) -> None:
        raise RuntimeError("estimate sink is broken")

    def on_status(self, payload: dict[str, Any]) -> None:
        raise RuntimeError("status sink is broken")

    def flush(self) -> None:
        raise OSError("disk full")

    def close(self) -> None:
        self.closed_called += 1
        raise OSError("cannot close")


class Slow(BaseSink):
    def on_estimate(self, payload: dict[str, Any]) -> None:
        time.sleep(0.002)


def quiet_settings(**monitor: Any) -> MonitorSettings:
    s = load_settings(None, {"zenoh": {"enabled": False}, "monitor": {"console": False, "fast": True, **monitor}}, {})
    return s


# ------------------------------------------------------------------------------------------ queue
def test_queue_drops_oldest_and_counts() -> None:
    q = DropOldestQueue(3, drop=True)
    for i in range(10):
        assert q.put(i)
    assert q.dropped == 7 and q.depth == 3 and q.max_depth == 3
    assert q.get_batch(10, 0.0) == [7, 8, 9]
    q.close()
    assert q.finished and q.get_batch(10, 0.0) == []


def test_queue_block_mode_is_lossless_and_ordered() -> None:
    q = DropOldestQueue(4, drop=False)
    n = 2000

    def produce() -> None:
        for i in range(n):
            q.put(i)
        q.close()

    th = threading.Thread(target=produce)
    th.start()
    got: list[int] = []
    while not q.finished or q.depth:
        got += q.get_batch(3, 0.05)
    th.join()
    assert got == list(range(n)) and q.dropped == 0 and q.max_depth <= 4


def test_queue_abort_releases_blocked_producer() -> None:
    q = DropOldestQueue(1, drop=False)
    q.put(0)
    result: list[bool] = []
    th = threading.Thread(target=lambda: result.append(q.put(1)))
    th.start()
    q.abort()
    th.join(5.0)
    assert result == [False]


# ------------------------------------------------------------------------------------------ replay
def test_replay_sample_in_process_routes_everything_and_closes_sinks() -> None:
    rec = Recorder()
    s = quiet_settings()
    with Monitor(TlogSource(SAMPLE), s, sinks=[rec]) as mon:
        assert mon.finished.wait(60)
    summary = mon.stop()  # idempotent: a second stop is a no-op
    assert summary.reason == "end of log"
    assert rec.closed == 1 and rec.flushed == 1
    assert summary.dropped == 0 and summary.imu_samples == 6001
    assert len(rec.estimates) == summary.estimates > 1000
    assert rec.raw == 0  # no MCAP: raw records were not even kept
    st = rec.statuses[-1]
    for key in ("queue_depth", "dropped", "rate_hz"):
        assert key in st["counters"]
    assert st["pipeline"]["drop_policy"] == "block"
    assert st["sources"]["imu"] == "SCALED_IMU"
    # telemetry rate on the vehicle clock: SCALED_IMU at 50 Hz
    rates = [x["counters"]["rate_hz"] for x in rec.statuses if x["counters"]["rate_hz"]]
    assert abs(sorted(rates)[len(rates) // 2] - 50.0) < 1.0


def test_every_sink_is_closed_even_if_one_raises() -> None:
    rec, broken = Recorder(), Broken()
    s = quiet_settings()
    mon = Monitor(TlogSource(SAMPLE), s, sinks=[broken, rec])
    with mon:
        mon.finished.wait(60)
    summary = mon.summary()
    assert rec.closed == 1 and broken.closed_called == 1
    assert len(rec.estimates) == summary.estimates > 0
    assert summary.sink_errors["Broken"] >= summary.estimates
    assert summary.sink_errors["Recorder"] == 0
    assert any("disk full" in e for e in summary.errors)


def test_overload_drops_oldest_counted_memory_bounded() -> None:
    """The steady-state bound. Without the warm-up: while the kernels load, the queue holds up to
    ``warm_up_queue_size`` by design (a live link loses nothing then), and how much a log source puts
    in that time depends on the machine (3,155 items in one CI run, fewer than 8 in others)."""
    rec = Recorder()
    s = quiet_settings(queue_size=8, drop_when_full=True, batch=4, warm_up=False)
    with Monitor(TlogSource(SAMPLE), s, sinks=[Slow(), rec]) as mon:
        assert mon.finished.wait(120)
    summary = mon.summary()
    assert summary.dropped > 0
    assert summary.queue_max_depth <= 8  # memory never grows past the bound
    assert summary.samples + summary.raw_messages + summary.dropped == mon.intake.queue.put_count
    assert rec.statuses and rec.statuses[-1]["counters"]["dropped"] > 0
    assert rec.closed == 1


# ------------------------------------------------------------------------------------------ settings
def test_settings_cli_over_env_over_file(tmp_path: Path) -> None:
    cfg = tmp_path / "uavfdd.toml"
    cfg.write_text(
        '[monitor]\nqueue_size = 100\nlink_gap_s = 7.5\n[estimator]\nmethod = "dmae"\nprofile = "paper"\n'
        '[zenoh]\nlisten = ["tcp/127.0.0.1:17001"]\n[mcap]\npath = "x.mcap"\n[ingest]\nrequest_rates = false\n'
    )
    env = {"UAVFDD_MONITOR_QUEUE_SIZE": "200"}
    s = load_settings(cfg, {}, env)
    assert s.monitor.queue_size == 200 and s.monitor.link_gap_s == 7.5
    assert s.estimator.method == "dmae" and s.estimator.profile == "paper"
    assert s.zenoh.listen == ("tcp/127.0.0.1:17001",) and s.mcap.path == "x.mcap" and not s.ingest.request_rates
    s = load_settings(cfg, {"monitor": {"queue_size": 300, "speed": None}}, env)
    assert s.monitor.queue_size == 300
    bad = tmp_path / "bad.toml"
    bad.write_text("[monitr]\nqueue_size = 1\n")
    with pytest.raises(ConfigError, match="monitr"):
        load_settings(bad, {}, {})
    bad.write_text("[monitor]\nqueue_size = 0\n")
    with pytest.raises(ConfigError, match="queue_size"):
        load_settings(bad, {}, {})


def test_cli_bad_config_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[estimator]\nmethod = 'nope'\n")
    r = subprocess.run([sys.executable, "-m", "uavfdd", "replay", str(SAMPLE), "--fast", "--config", str(bad),
                        "--no-zenoh", "--mcap", "none"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "nope" in r.stderr and "Traceback" not in r.stderr


# ------------------------------------------------------------------------------------------ live links
def _frames(duration: float, faults: tuple[str, ...] = ()) -> tuple[list[tuple[float, bytes]], bytes]:
    """The simulated vehicle's frames ``(t, bytes)`` and one HEARTBEAT frame."""
    sim = SimSettings(profile="uav", turbulence="light", duration=duration, seed=3,
                      faults=tuple(parse_fault(f) for f in faults))
    out, hb = [], b""
    for t, m in iter_messages(sim):
        out.append((t, bytes(m.get_msgbuf())))
        if not hb and m.get_type() == "HEARTBEAT":
            hb = out[-1][1]
    return out, hb


def _live_settings(**monitor: Any) -> MonitorSettings:
    s = quiet_settings(**monitor)
    return dataclasses.replace(s, ingest=dataclasses.replace(s.ingest, request_rates=False, heartbeat_timeout_s=10.0))


def test_link_gap_reports_lost_and_regained(free_udp_port: int) -> None:
    """One gap in the telemetry, held until the monitor says the link is lost: one gap counted, lost then
    regained. ``link_gap_s`` is 1 s, not less: the sender shares the process with the monitor, and on a
    loaded machine a 0.4 s bar saw a second, real, gap while the sender thread waited (2 counted)."""
    frames, hb = _frames(16.0)
    half = len(frames) // 2
    rec = Recorder()
    s = _live_settings(link_gap_s=1.0, drop_when_full=False)
    stop = threading.Event()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    result: dict[str, Any] = {}

    def monitor() -> None:
        result["summary"] = run_pipeline(f"udpin:127.0.0.1:{free_udp_port}", s, stop_event=stop,
                                         extra_sinks=[rec], handle_signals=False)

    th = threading.Thread(target=monitor)
    th.start()
    try:
        # heartbeats until the monitor has bound its port and seen the vehicle
        deadline = time.monotonic() + 300  # the kernels load (or compile, on a cold cache) before the link opens
        while not rec.statuses and time.monotonic() < deadline:
            tx.sendto(hb, ("127.0.0.1", free_udp_port))
            send_paced(tx, free_udp_port, frames[:50], 20.0)
        send_paced(tx, free_udp_port, frames[50:half], 20.0)
        t_wait = time.monotonic() + 10
        while not any("link lost" in x.get("message", "") for x in rec.statuses) and time.monotonic() < t_wait:
            time.sleep(0.05)
        send_paced(tx, free_udp_port, frames[half:], 20.0)
        time.sleep(0.3)
    finally:
        stop.set()
        th.join(20)
        tx.close()
    msgs = [x.get("message", "") for x in rec.statuses]
    lost = [i for i, m in enumerate(msgs) if m.startswith("link lost")]
    regained = [i for i, m in enumerate(msgs) if m.startswith("link regained")]
    assert lost and regained and lost[0] < regained[0]
    assert rec.statuses[lost[0]]["link"]["telemetry_gap"] is True
    assert result["summary"].link.get("telemetry_gaps") == 1
    assert rec.closed == 1


def test_statustext_alerts_go_back_on_the_link(free_udp_port: int) -> None:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    frames, hb = _frames(30.0, ("airspeed:bias:12:22:8",))
    rec = Recorder()
    s = _live_settings(statustext=True, drop_when_full=False)
    stop = threading.Event()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    tx.settimeout(0.0)
    texts: list[str] = []
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True

    def monitor() -> None:
        run_pipeline(f"udpin:127.0.0.1:{free_udp_port}", s, stop_event=stop, extra_sinks=[rec], handle_signals=False)

    def drain() -> None:
        while True:
            try:
                data = tx.recv(65535)
            except (BlockingIOError, OSError):
                return
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "STATUSTEXT":
                    texts.append(m.text)

    th = threading.Thread(target=monitor)
    th.start()
    try:
        deadline = time.monotonic() + 300  # the kernels load (or compile, on a cold cache) before the link opens
        while not rec.statuses and time.monotonic() < deadline:
            tx.sendto(hb, ("127.0.0.1", free_udp_port))
            send_paced(tx, free_udp_port, frames[:50], 10.0)
        for k in range(50, len(frames), 200):  # 10x real time: a loaded 2-core machine keeps up
            send_paced(tx, free_udp_port, frames[k : k + 200], 10.0)
            drain()
        deadline = time.monotonic() + 60  # a safety net, not a timing assertion
        while len(texts) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
            drain()
    finally:
        stop.set()
        th.join(20)
        drain()
        tx.close()
    raised = [a for a in rec.alerts if a["state"] == "raised"]
    assert raised and raised[0]["sensor"] == "airspeed"
    assert any("AIRSPEED FAULT" in t for t in texts), texts
    assert any("airspeed ok" in t for t in texts), texts


# ------------------------------------------------------------------------------------------ CLI replay
def test_cli_replay_fast_writes_mcap_with_estimates_and_mavlink(tmp_path: Path) -> None:
    out = tmp_path / "replay.mcap"
    r = subprocess.run([sys.executable, "-m", "uavfdd", "replay", str(SAMPLE), "--fast", "--mcap", str(out),
                        "--no-zenoh"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "end of log" in r.stdout
    topics: dict[str, int] = {}
    first_estimate = None
    with out.open("rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary() is not None
        for _, channel, message in reader.iter_messages():
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
            if channel.topic == "/uavfdd/estimate" and first_estimate is None:
                first_estimate = json.loads(message.data)
                assert message.log_time == round(first_estimate["t_boot"] * 1e9)
    assert topics["/uavfdd/estimate"] > 1000 and topics["/uavfdd/status"] > 100
    assert topics["/mavlink/SCALED_IMU"] == 6001 and topics["/mavlink/ATTITUDE"] == 6001
    assert {"/mavlink/AIRSPEED", "/mavlink/AOA_SSA", "/mavlink/HEARTBEAT"} <= set(topics)
    assert first_estimate["method"] == "dmae-uav"


# ------------------------------------------------------------------------------------------ failures, bounds
def test_a_threaded_sink_hands_its_sinks_failure_to_the_caller() -> None:
    from uavfdd.monitor.threaded_sink import ThreadedSink

    class Full(BaseSink):
        def on_estimate(self, payload: dict[str, Any]) -> None:
            raise OSError(28, "No space left on device")

    ts = ThreadedSink(Full(), idle_flush_s=0.05)
    ts.on_estimate({"t_boot": 1.0})
    deadline = time.monotonic() + 10
    while ts.errors == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    with pytest.raises(OSError, match="No space left"):
        ts.on_status({"t_boot": 1.0})  # raised on the worker's next call, as the sink would have
    ts.on_status({"t_boot": 2.0})  # once
    ts.close()
    assert ts.stats["errors"] >= 1


def test_a_fast_replay_keeps_to_the_queue_size() -> None:
    rec = Recorder()
    s = quiet_settings(queue_size=64)
    summary = run_pipeline(str(SAMPLE), s, extra_sinks=[rec], handle_signals=False)
    pipeline = rec.statuses[-1]["pipeline"]
    assert pipeline["queue_size"] == 64 and 0 < pipeline["queue_max_depth"] <= 64
    assert summary.reason == "end of log" and summary.exit_code == 0 and summary.estimates > 1000
