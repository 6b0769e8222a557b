"""Many vehicles on one live link: N simulated small UAVs, each its own MAVLink system id, streamed in real
time from one sender over loopback UDP to one ``uavfdd monitor``; what arrives, what is lost, and how late.

    python tools/bench_fleet.py --vehicles 10 20 30 40 50 --seconds 60
    python tools/bench_fleet.py --vehicles 50 --seconds 60 --json

Each vehicle flies the simulator's small-UAV profile (SCALED_IMU and ATTITUDE at 50 Hz, AOA_SSA at 20 Hz,
airspeed at 10 Hz, GNSS and the rest: ~157 frames/s), its own seed and light turbulence, numbered
frames. The frames of all vehicles are built before the run, each vehicle shifted by its share of an IMU
period (vehicles are not phase-locked), merged and sent paced at real time from this process, which also
holds the Zenoh subscriber (one clock for both ends).

Reported per fleet size:

- ``lost``: frames the monitor never read, from the MAVLink sequence gaps per sender as its end summary
  counts them (a full socket buffer drops datagrams in the kernel, before any counter of the monitor);
- ``dropped``: telemetry the monitor read but let go (drop-oldest) from a bounded queue: the child
  process's that reads the link, when the monitor falls behind it, or the monitor's own;
- ``estimates``: received at the subscriber against the epochs the vehicles' air data makes
  (20 per second per vehicle);
- ``monitor … cores``: CPU seconds of the monitor and its link process per second of the run;
- ``epoch latency``: from the datagram whose time an estimate carries (the last one sent with that time, for
  that vehicle) to the estimate's arrival, p50 / p99 (the first ``--skip`` seconds left out).
"""

from __future__ import annotations

import argparse
import heapq
import json
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench_latency import await_monitor, free_port  # noqa: E402  (tools/, beside this script)

from uavfdd.ingest import message_time  # noqa: E402
from uavfdd.sim.vehicle import SimSettings, iter_messages  # noqa: E402

EPOCHS_PER_S = 20
"""Air-data epochs per second of one small-UAV vehicle (AoA at 20 Hz, airspeed at 10 Hz on shared ticks)."""

LINK_LINE = re.compile(r"^link (\d+)/(\d+): ([\d,]+) packets, ([\d,]+) lost")
DROPPED = re.compile(r"dropped (\d+)")


IMU_PERIOD_S = 0.02
"""s: the small-UAV profile's IMU period."""


def fleet_frames(n: int, seconds: float) -> list[tuple[float, int, float | None, bytes]]:
    """``(send time, sysid, message time, bytes)`` of ``n`` vehicles merged on the send time. Vehicle
    ``k`` is sent ``(k − 1)/n`` of an IMU period after the first: real vehicles are not phase-locked,
    and copies in step would all ask for a decision in the same millisecond."""
    streams = []
    for sysid in range(1, n + 1):
        sim = SimSettings(profile="uav", duration=seconds, seed=sysid, sysid=sysid, turbulence="light")
        phase = (sysid - 1) / n * IMU_PERIOD_S
        streams.append([(t + phase, sysid, message_time(m), bytes(m.get_msgbuf())) for t, m in iter_messages(sim)])
    return list(heapq.merge(*streams, key=lambda r: r[0]))


def cpu_s(pid: int) -> float:
    """CPU seconds (user + system) of process ``pid`` and its children that still run (0 if it is gone)."""
    total = 0.0
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        total = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split():
            total += cpu_s(int(child))
    except (OSError, ValueError, IndexError):
        pass
    return total


def run_fleet(n: int, seconds: float, skip_s: float, mcap: bool) -> dict[str, Any]:
    frames = fleet_frames(n, seconds)
    udp = free_port(socket.SOCK_DGRAM)
    endpoint = f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"
    tmp = tempfile.mkdtemp(prefix="uavfdd-fleet-")
    cmd = [sys.executable, "-m", "uavfdd", "monitor", f"udpin:127.0.0.1:{udp}", "--zenoh-listen", endpoint,
           "--mcap", os.path.join(tmp, "fleet.mcap") if mcap else "none", "--no-request-rates", "--no-console"]
    monitor = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    arrivals: dict[tuple[str, int], float] = {}
    received: dict[str, int] = {}

    def on_estimate(sample: zenoh.Sample) -> None:
        now = time.perf_counter()
        try:
            est = json.loads(sample.payload.to_bytes())
            key = (est["vehicle"], round(est["t_boot"] * 1000))
        except (ValueError, KeyError, TypeError):
            return
        arrivals.setdefault(key, now)
        received[key[0]] = received.get(key[0], 0) + 1

    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    last_send: dict[tuple[str, int], float] = {}
    session = None
    try:
        heartbeats = {}
        for _, sysid, _, data in frames:  # the first frame of each vehicle is its heartbeat
            heartbeats.setdefault(sysid, data)
        session = await_monitor(monitor, tx, heartbeats[1], udp, endpoint, 300.0)  # a cold numba cache compiles first
        sub = session.declare_subscriber("uavfdd/*/estimate", on_estimate)
        time.sleep(0.5)
        latest: dict[int, float] = {}
        t0 = frames[0][0]
        cpu0 = cpu_s(monitor.pid)
        wall0 = time.perf_counter()
        for t, sysid, mt, data in frames:
            if mt is not None:
                latest[sysid] = mt
            delay = wall0 + (t - t0) - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            tx.sendto(data, ("127.0.0.1", udp))
            if sysid in latest:
                last_send[(f"sys{sysid}", round(latest[sysid] * 1000))] = time.perf_counter()
        lag_s = time.perf_counter() - wall0 - (frames[-1][0] - t0)
        monitor_cores = (cpu_s(monitor.pid) - cpu0) / (time.perf_counter() - wall0)
        time.sleep(2.0)
        sub.undeclare()
    finally:
        if session is not None:
            session.close()
        tx.close()
        monitor.terminate()
        try:
            out, err = monitor.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            monitor.kill()
            out, err = monitor.communicate()
    packets = lost = 0
    for line in out.splitlines():
        m = LINK_LINE.match(line.strip())
        if m and 1 <= int(m.group(1)) <= n:
            packets += int(m.group(3).replace(",", ""))
            lost += int(m.group(4).replace(",", ""))
    dropped = next((int(m.group(1)) for line in out.splitlines() if (m := DROPPED.search(line))), None)
    first: dict[str, int] = {}
    for v, k in last_send:
        first[v] = min(k, first.get(v, k))
    epoch = [(arr - last_send[key]) * 1e3 for key, arr in arrivals.items()
             if key in last_send and key[1] >= first[key[0]] + skip_s * 1000]
    a = np.asarray(epoch) if epoch else np.asarray([np.nan])
    return {
        "vehicles": n,
        "seconds": seconds,
        "mcap": mcap,
        "frames_sent": len(frames),
        "frames_per_s": len(frames) / seconds,
        "sender_behind_s": lag_s,
        "monitor_cores": monitor_cores,
        "packets_read": packets,
        "lost": lost,
        "lost_pct": 100.0 * lost / max(1, packets + lost),
        "dropped": dropped,
        "estimates": sum(received.values()),
        "epochs_expected": int(n * seconds * EPOCHS_PER_S),
        "vehicles_estimated": len(received),
        "epoch_latency_ms": {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
                             "max": float(a.max()), "n": len(epoch)},
        "monitor_returncode": monitor.returncode,
        "monitor_stderr_tail": err.strip().splitlines()[-3:],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, nargs="+", default=[10, 20, 30, 40, 50])
    ap.add_argument("--seconds", type=float, default=60.0, help="flight length per fleet size (default 60 s)")
    ap.add_argument("--skip", type=float, default=5.0, metavar="S", help="latencies of the first S s left out")
    ap.add_argument("--mcap", action="store_true", help="the monitor also records an MCAP (default: none)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    results = []
    for n in args.vehicles:
        r = run_fleet(n, args.seconds, args.skip, args.mcap)
        results.append(r)
        if not args.json:
            lat = r["epoch_latency_ms"]
            print(f"{n} vehicles, {r['frames_per_s']:,.0f} frames/s for {r['seconds']:.0f} s: "
                  f"lost {r['lost']:,} ({r['lost_pct']:.1f} %), dropped {r['dropped']}, "
                  f"estimates {r['estimates']:,} of ~{r['epochs_expected']:,} ({r['vehicles_estimated']} vehicles), "
                  f"epoch latency p50 {lat['p50']:.1f} ms, p99 {lat['p99']:.1f} ms; "
                  f"monitor and its link process {r['monitor_cores']:.2f} cores; "
                  f"sender {r['sender_behind_s']:.2f} s behind at the end", flush=True)
    if args.json:
        print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
