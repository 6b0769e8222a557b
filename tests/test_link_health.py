"""Link health as MAVProxy shows it: sequence numbers counted per sender, the simulator numbering its
frames and losing a given fraction of them, and the loss reaching a live monitor's summary.

Real parts: pymavlink-encoded frames, real tlogs, a real ``uavfdd simulate`` streaming over loopback
UDP to a real ``uavfdd monitor`` process.
"""

from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from helpers_mavlink import Encoder, send_paced, write_tlog
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uavfdd.ingest import Ingester, LiveSource, open_link, open_source
from uavfdd.ingest.ingester import NON_VEHICLE_TYPES
from uavfdd.ingest.link_stats import LinkStats, SenderStats
from uavfdd.sim.vehicle import SimSettings, simulate

ROOT = Path(__file__).resolve().parents[1]


def test_sequence_gaps_count_lost_frames_per_sender() -> None:
    s = SenderStats()
    for seq in (250, 251, 252, 255, 0, 1, 1, 0, 5):  # 253, 254 lost; 255→0 wraps; a repeat and a step back
        s.note(seq, math.nan)
    # 250..255: 2 lost; 1 → 1 (repeat) and 1 → 0 (a step back) are no loss; 0 → 5: 4 lost
    assert (s.received, s.lost) == (9, 6)
    assert s.as_dict()["loss_pct"] == round(100 * 6 / 15, 3)
    stats = LinkStats()
    for k in range(100):  # two senders of one vehicle, one of another; every third frame of (1, 1) lost
        if k % 3:
            stats.note(1, 1, k % 256, k * 0.02)
        stats.note(1, 2, k % 256, k * 0.02)
        stats.note(2, 1, (2 * k) % 256, k * 0.02)  # every other sequence number: half lost
    d = stats.as_dict()
    assert d["senders"]["1/2"]["lost"] == 0 and d["senders"]["2/1"]["lost"] == 99
    # (1, 1) receives k = 1, 2, 4, 5, 7, …: one lost before each multiple of 3 after the first frame
    assert d["senders"]["1/1"]["received"] == 66 and d["senders"]["1/1"]["lost"] == 32
    assert stats.total(1)["received"] == 166 and stats.total(1)["lost"] == 32
    assert d["senders"]["1/2"]["rate_hz"] == 50.0  # a frame every 0.02 s of host time


def test_simulator_numbers_its_frames_and_loses_the_fraction_asked(tmp_path: Path) -> None:
    clean = simulate(SimSettings(duration=20.0, seed=4, out=str(tmp_path / "clean.tlog")))
    lossy = simulate(SimSettings(duration=20.0, seed=4, loss=0.1, out=str(tmp_path / "lossy.tlog")))
    assert clean.dropped == 0 and clean.messages == lossy.messages + lossy.dropped
    # binomial: n ≈ 3,100 frames at p = 0.1 has σ ≈ 17 frames; 5σ either side
    n = clean.messages
    assert abs(lossy.dropped - 0.1 * n) < 5 * math.sqrt(n * 0.1 * 0.9)
    seqs = [ev.msg.get_seq() for ev in open_source(str(tmp_path / "clean.tlog")).events()]
    assert seqs[:300] == [k % 256 for k in range(300)]  # one sequence number per frame, wrapping at 256
    for name, lost in (("clean", 0), ("lossy", lossy.dropped)):
        ing = Ingester()
        for _ in ing.samples(open_source(str(tmp_path / f"{name}.tlog"))):
            pass
        total = ing.stats.as_dict()["link_stats"]["total"]
        assert total["lost"] == lost and ing.stats.counters["lost_frames"] == lost
        assert total["received"] == n - lost


def test_which_heartbeats_are_a_vehicle(tmp_path: Path) -> None:
    # pymavlink's MAV_TYPE: 43 is a generic multirotor (a vehicle); 32 FLARM, 33 servo, 34 Open Drone ID are not
    assert mavlink.MAV_TYPE_GENERIC_MULTIROTOR not in NON_VEHICLE_TYPES
    assert {mavlink.MAV_TYPE_FLARM, mavlink.MAV_TYPE_SERVO, mavlink.MAV_TYPE_ODID} <= NON_VEHICLE_TYPES
    assert {mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_TYPE_GENERIC} & NON_VEHICLE_TYPES == set()
    camera, plane, multirotor = Encoder(1, 100), Encoder(1, 1), Encoder(3, 1)
    recs = [(1.0, camera.heartbeat(mav_type=mavlink.MAV_TYPE_CAMERA)), (1.1, plane.heartbeat(mav_type=1)),
            (1.2, multirotor.heartbeat(mav_type=mavlink.MAV_TYPE_GENERIC_MULTIROTOR))]
    ing = Ingester()
    for _ in ing.samples(open_source(str(write_tlog(tmp_path / "hb.tlog", recs)))):
        pass
    assert ing.stats.counters["gcs_heartbeat"] == 1
    assert set(ing.stats.vehicles) == {1, 3} and ing.stats.vehicles[1]["compid"] == 1


def test_a_live_link_does_not_take_a_camera_for_the_vehicle(free_udp_port: int) -> None:
    import socket

    src = open_link(f"udpin:127.0.0.1:{free_udp_port}")
    assert isinstance(src, LiveSource)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    camera, plane = Encoder(1, 100), Encoder(1, 1)
    try:
        for _ in range(3):
            tx.sendto(camera.heartbeat(mav_type=mavlink.MAV_TYPE_CAMERA), ("127.0.0.1", free_udp_port))
        tx.sendto(plane.heartbeat(mav_type=1), ("127.0.0.1", free_udp_port))
        src.wait_heartbeat(5.0)
        assert src.target == (1, 1)
    finally:
        src.close()
        tx.close()


def test_loss_on_a_live_link_reaches_the_monitor_summary(tmp_path: Path, free_udp_port: int) -> None:
    """``uavfdd simulate --loss 0.1`` over UDP to ``uavfdd monitor``: the summary's link line counts
    exactly the frames the simulator dropped, and status payloads carry the same table."""
    mcap = tmp_path / "loss.mcap"
    mon = subprocess.Popen([sys.executable, "-m", "uavfdd", "monitor", f"udpin:127.0.0.1:{free_udp_port}", "--no-zenoh",
                            "--mcap", str(mcap), "--no-request-rates"],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # the monitor says it waits for a heartbeat once its port is bound: from then on nothing is lost
        assert "waiting for a heartbeat" in mon.stderr.readline()
        sim = subprocess.run([sys.executable, "-m", "uavfdd", "simulate", "--udp", f"127.0.0.1:{free_udp_port}",
                              "--duration", "30", "--speed", "4", "--loss", "0.1", "--seed", "2"],
                             cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert sim.returncode == 0, sim.stderr
        dropped = int(re.search(r"\((\d+) dropped by --loss\)", sim.stdout).group(1))
        time.sleep(2.0)
    finally:
        mon.send_signal(signal.SIGTERM)
        out, err = mon.communicate(timeout=120)
    assert mon.returncode == 0, err
    m = re.search(r"link 1/1: ([\d,]+) packets, ([\d,]+) lost \(([\d.]+) %\)", out)
    assert m, out
    received, lost = (int(m.group(k).replace(",", "")) for k in (1, 2))
    assert lost == dropped and 7.0 < float(m.group(3)) < 13.0
    from mcap.reader import make_reader

    with mcap.open("rb") as fh:
        statuses = [json.loads(msg.data) for _, ch, msg in make_reader(fh).iter_messages(topics=["/uavfdd/status"])]
    stats = statuses[-1]["link"]["stats"]
    assert stats["lost"] <= lost and stats["received"] <= received and stats["lost"] > 0


def test_a_telemetry_gap_is_told_once_whichever_side_sees_its_end_first() -> None:
    from uavfdd.monitor.link import LinkWatch

    # the worker keeps up: it sees the gap open; the sample after it arrives and its item comes after
    w = LinkWatch(gap_s=1.0)
    assert w.arrived(1, 10.0) is None
    assert w.watch(10.5) == ([], []) and w.watch(11.2) == ([1], [])
    gap = w.arrived(1, 14.0)
    assert gap is not None and (gap.since, gap.until) == (10.0, 14.0)
    assert w.ended(gap) is True and w.gaps(14.0) == {}
    # the worker looks between the sample's arrival and its gap item: the end is told by watch, not twice
    assert w.watch(15.5) == ([1], [])
    gap = w.arrived(1, 17.0)
    assert gap is not None and w.watch(17.0) == ([], [(1, 3.0)])
    assert w.ended(gap) is None
    # the worker was behind (a backlog): it never saw the gap open, its item says lost then regained
    gap = w.arrived(1, 19.0)
    assert gap is not None and w.ended(gap) is False


def _frames(duration: float) -> list[tuple[float, bytes]]:
    from uavfdd.sim.vehicle import iter_messages

    return [(t, bytes(m.get_msgbuf())) for t, m in iter_messages(SimSettings(duration=duration, seed=5))]


def _send(port: int, frames: list[tuple[float, bytes]], speed: float) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        send_paced(tx, port, frames, speed)


def _outage(port: int, pause_s: float) -> None:
    """12 s of flight at 4× real time with a ``pause_s`` silence after the first half."""
    frames = _frames(12.0)
    half = len(frames) // 2
    _send(port, frames[:half], 4.0)
    time.sleep(pause_s)
    _send(port, frames[half:], 4.0)
    time.sleep(1.0)


def test_link_loss_is_printed_on_a_pipe(free_udp_port: int) -> None:
    mon = subprocess.Popen([sys.executable, "-m", "uavfdd", "monitor", f"udpin:127.0.0.1:{free_udp_port}", "--no-zenoh",
                            "--mcap", "none", "--no-request-rates", "--link-gap", "1"],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert "waiting for a heartbeat" in mon.stderr.readline()
        _outage(free_udp_port, 4.0)
    finally:
        mon.send_signal(signal.SIGTERM)
        out, err = mon.communicate(timeout=120)
    assert mon.returncode == 0, err
    assert "warning: link lost: no telemetry from sys1 for 1 s" in err
    assert re.search(r"link regained: telemetry from sys1 again after [3-9]\.\d s", err), err
    # the outage, and perhaps the end of the stream a second before the stop
    assert re.search(r"link lost [12] time\(s\), regained 1", out), out


def test_link_loss_shows_in_the_status_line_on_a_terminal(free_udp_port: int) -> None:
    import os
    import pty
    import select

    master, slave = pty.openpty()
    mon = subprocess.Popen([sys.executable, "-m", "uavfdd", "monitor", f"udpin:127.0.0.1:{free_udp_port}", "--no-zenoh",
                            "--mcap", "none", "--no-request-rates", "--link-gap", "1"],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=slave, text=True)
    os.close(slave)
    seen = bytearray()

    def drain(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if select.select([master], [], [], 0.1)[0]:
                try:
                    seen.extend(os.read(master, 65536))
                except OSError:
                    return

    try:
        deadline = time.monotonic() + 120
        while b"waiting for a heartbeat" not in seen and time.monotonic() < deadline:
            drain(0.2)
        frames = _frames(12.0)
        half = len(frames) // 2
        _send(free_udp_port, frames[:half], 4.0)
        drain(4.0)  # the outage, read as it happens
        during = bytes(seen)
        _send(free_udp_port, frames[half:], 4.0)
        drain(1.5)
    finally:
        mon.send_signal(signal.SIGTERM)
        mon.communicate(timeout=120)
        drain(0.5)
        os.close(master)
    assert mon.returncode == 0
    text = during.decode(errors="replace")
    redraws = text.split("\r")
    assert any(" LINK LOST" in r and "no telemetry from sys1 for " in r for r in redraws), text[-2000:]
    assert b"link regained: telemetry from sys1 again after" in seen
