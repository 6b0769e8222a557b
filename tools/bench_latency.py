"""End-to-end latency: MAVLink datagram leaving the sender → matching estimate at a Zenoh subscriber.

Processes: this script (sender + Zenoh subscriber, one clock) and ``uavfdd monitor`` (a child process)
in between, everything on 127.0.0.1::

    python tools/bench_latency.py                       # 50 Hz and 100 Hz for 60 s, then 400 Hz IMU for 10 min
    python tools/bench_latency.py --only 50 --seconds 60  # the small-UAV stream: target epoch p99 <= 5 ms
    python tools/bench_latency.py --seconds 30 --minutes 1
    python tools/bench_latency.py --only 400 --minutes 10 --json

Traffic: for the 50 Hz case the simulated vehicle's small-UAV profile (SCALED_IMU and ATTITUDE at 50 Hz,
AOA_SSA at 20 Hz, airspeed at 10 Hz: 20 decisions per second); for the 100 Hz case its paper profile
(HIGHRES_IMU, ATTITUDE and air data at 100 Hz); for the 400 Hz case the paper profile with HIGHRES_IMU at
400 Hz. Frames are sent paced at real time on the vehicle clock.

Matching: estimates carry ``t_boot``, the vehicle time of their air-data epoch. Two latencies are
reported per estimate (in ms):

- ``epoch``: from the datagram whose time the estimate carries (the last one sent with that time) to
  the estimate's arrival at the subscriber. The estimator decides as soon as every input due at that
  time is in, so this is the monitor's processing + Zenoh (target p99 <= 5 ms at 50 Hz);
- ``trigger``: from the first datagram with a later time to the estimate's arrival (negative when the
  estimate arrived before it was sent). Before decisions were taken as soon as the epoch was complete,
  that datagram was what let the monitor decide.

Drops: the monitor's queue ``dropped`` and the ingest's sequence-gap ``lost_frames`` (from the last
status, via the state queryable), plus estimates expected (epochs sent) vs received.
"""

from __future__ import annotations

import argparse
import json
import os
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

from uavfdd.ingest import message_time  # noqa: E402
from uavfdd.sim.vehicle import SimSettings, iter_messages  # noqa: E402
from uavfdd.sinks.zenoh_sink import ZenohSettings, open_session  # noqa: E402


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def zenoh_session(endpoint: str) -> zenoh.Session:
    """A peer that only connects to ``endpoint``, multicast scouting off (what ``uavfdd subscribe`` opens)."""
    return open_session(ZenohSettings(connect=(endpoint,)), role="subscriber")


CASES: dict[str, dict[str, Any]] = {
    # name: simulated profile, message rate overrides, decisions per second
    "50": {"profile": "uav", "rates": (), "epochs_per_s": 20},
    "100": {"profile": "paper", "rates": (), "epochs_per_s": 100},
    "400": {"profile": "paper", "rates": (("HIGHRES_IMU", 400.0),), "epochs_per_s": 100},
}
"""The streams measured, by their IMU rate (Hz)."""


def run_case(imu_hz: float, seconds: float, mcap: bool, extra_args: list[str], skip_s: float = 5.0) -> dict[str, Any]:
    """One stream through a ``uavfdd monitor``; estimates of the first ``skip_s`` seconds of flight are
    left out of the latencies (the monitor may still be loading its kernels then)."""
    case = CASES[f"{imu_hz:g}"]
    udp = free_port(socket.SOCK_DGRAM)
    endpoint = f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"
    tmp = tempfile.mkdtemp(prefix="uavfdd-bench-")
    mcap_path = os.path.join(tmp, "bench.mcap") if mcap else "none"
    config = os.path.join(tmp, "bench.toml")
    with open(config, "w") as fh:  # the paper's jet flies at ~256 m/s: above the ingest's default plausibility limits
        fh.write("[ingest]\nmax_airspeed = 400.0\nmax_ground_speed = 400.0\n")
    cmd = [sys.executable, "-m", "uavfdd", "monitor", f"udpin:127.0.0.1:{udp}", "--zenoh-listen", endpoint,
           "--mcap", mcap_path, "--config", config, "--no-request-rates", "--profile", case["profile"], "--no-console",
           "--quiet", *extra_args]
    monitor = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    arrivals: dict[int, float] = {}
    n_received = [0]

    def on_estimate(sample: zenoh.Sample) -> None:
        now = time.perf_counter()
        try:
            t = json.loads(sample.payload.to_bytes())["t_boot"]
        except (ValueError, KeyError):
            return
        arrivals.setdefault(round(t * 1000), now)
        n_received[0] += 1

    sim = SimSettings(profile=case["profile"], duration=seconds, rates=case["rates"], seed=5)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    first_send: dict[int, float] = {}
    last_send: dict[int, float] = {}
    next_key: dict[int, int] = {}
    session = None
    try:
        # the vehicle heartbeat lets the monitor start; then its Zenoh session listens
        messages = iter_messages(sim)
        t0, hb = next(messages)
        deadline = time.monotonic() + 30
        session = None
        while session is None and time.monotonic() < deadline:
            tx.sendto(bytes(hb.get_msgbuf()), ("127.0.0.1", udp))
            try:
                with socket.create_connection(("127.0.0.1", int(endpoint.rsplit(":", 1)[1])), timeout=0.2):
                    pass
                session = zenoh_session(endpoint)
            except OSError:
                time.sleep(0.2)
        if session is None:
            raise RuntimeError("monitor did not come up: " + (monitor.stderr.read() if monitor.poll() is not None else ""))
        sub = session.declare_subscriber("uavfdd/*/estimate", on_estimate)
        time.sleep(0.5)
        wall0 = time.perf_counter()
        latest = None
        prev_key = None
        n_sent = 0
        for t, msg in messages:
            mt = message_time(msg)
            if mt is not None:
                latest = mt
            key = round(latest * 1000) if latest is not None else -1
            target = wall0 + (t - t0)
            delay = target - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            data = bytes(msg.get_msgbuf())
            now = time.perf_counter()
            tx.sendto(data, ("127.0.0.1", udp))
            n_sent += 1
            if key != prev_key:
                first_send[key] = now
                if prev_key is not None:
                    next_key[prev_key] = key
                prev_key = key
            last_send[key] = now
        time.sleep(1.0)
        state = None
        for reply in session.get("uavfdd/sys1/state", timeout=3.0):
            if reply.ok is not None:
                state = json.loads(reply.ok.payload.to_bytes())
        sub.undeclare()
    finally:
        if session is not None:
            session.close()
        tx.close()
        monitor.terminate()
        try:
            monitor.wait(30)
        except subprocess.TimeoutExpired:
            monitor.kill()
    trig, epoch, series = [], [], []
    first = min((k for k in first_send if k >= 0), default=0)
    for k, arr in sorted(arrivals.items()):
        if k < first + skip_s * 1000:
            continue
        nk = next_key.get(k)
        if nk is not None and nk in first_send:
            trig.append((arr - first_send[nk]) * 1e3)
            series.append((k / 1000.0, trig[-1]))
        if k in last_send:
            epoch.append((arr - last_send[k]) * 1e3)
    status = (state or {}).get("status") or {}
    counters = status.get("counters") or {}
    ingest = ((status.get("ingest") or {}).get("counters")) or {}
    expected_epochs = int(round(seconds * case["epochs_per_s"]))

    def pct(v: list[float]) -> dict[str, float]:
        if not v:
            return {}
        a = np.asarray(v)
        return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max()),
                "n": int(a.size)}

    return {
        "imu_hz": imu_hz,
        "seconds": seconds,
        "mcap": mcap,
        "datagrams_sent": n_sent,
        "estimates_received": n_received[0],
        "epochs_expected_approx": expected_epochs,
        "latency_trigger_ms": pct(trig),
        "latency_epoch_ms": pct(epoch),
        "queue_dropped": counters.get("dropped"),
        "queue_max_depth": (status.get("pipeline") or {}).get("queue_max_depth"),
        "ingest_lost_frames": ingest.get("lost_frames"),
        "ingest_samples": ingest.get("samples"),
        "monitor_returncode": monitor.returncode,
        "series": series,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="50 Hz and 100 Hz case duration (default 60 s)")
    ap.add_argument("--minutes", type=float, default=10.0, help="400 Hz case duration (default 10 min)")
    ap.add_argument("--only", choices=tuple(CASES), help="run one case")
    ap.add_argument("--no-mcap", action="store_true", help="monitor without MCAP recording")
    ap.add_argument("--skip", type=float, default=5.0, metavar="S",
                    help="leave the estimates of the first S seconds of flight out (default 5)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--dump", metavar="FILE", help="write every (t_boot, trigger latency ms) pair as JSON")
    args = ap.parse_args()
    cases = []
    if args.only in (None, "50"):
        cases.append((50.0, args.seconds))
    if args.only in (None, "100"):
        cases.append((100.0, args.seconds))
    if args.only in (None, "400"):
        cases.append((400.0, args.minutes * 60.0))
    results = [run_case(hz, s, not args.no_mcap, [], args.skip) for hz, s in cases]
    if args.dump:
        Path(args.dump).write_text(json.dumps([{"imu_hz": r["imu_hz"], "series": r["series"]} for r in results]))
    for r in results:
        del r["series"]
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        for r in results:
            tr, ep = r["latency_trigger_ms"], r["latency_epoch_ms"]
            print(f"IMU {r['imu_hz']:.0f} Hz, {r['seconds']:.0f} s, MCAP {'on' if r['mcap'] else 'off'}: "
                  f"{r['datagrams_sent']} datagrams, {r['estimates_received']} estimates "
                  f"(~{r['epochs_expected_approx']} epochs)")
            if ep:
                print(f"  epoch datagram   → estimate: p50 {ep['p50']:.2f} ms, p99 {ep['p99']:.2f} ms, max {ep['max']:.2f} ms")
            if tr:
                print(f"  trigger datagram → estimate: p50 {tr['p50']:.2f} ms, p99 {tr['p99']:.2f} ms, max {tr['max']:.2f} ms")
            print(f"  queue dropped {r['queue_dropped']}, max depth {r['queue_max_depth']}, "
                  f"ingest lost frames {r['ingest_lost_frames']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
