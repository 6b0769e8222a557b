"""End-to-end latency: MAVLink datagram leaving the sender → matching estimate at a Zenoh subscriber.

Processes: this script (sender + Zenoh subscriber, one clock) and ``uavfdd monitor`` (a child process)
in between, everything on 127.0.0.1::

    python tools/bench_latency.py                       # 50 Hz and 100 Hz for 60 s, then 400 Hz IMU for 10 min
    python tools/bench_latency.py --only 50 --seconds 60  # the small-UAV stream: target epoch p99 <= 5 ms
    python tools/bench_latency.py --seconds 30 --minutes 1
    python tools/bench_latency.py --only 400 --minutes 10 --json
    python tools/bench_latency.py --signing --only 100 --seconds 60   # signing off, then on; per-message cost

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

Signing (``--signing``): each case runs twice, without and with signing end to end — the sender signs
every MAVLink frame and the monitor requires it (``--signing-key``), the monitor signs every payload
(``--zenoh-signing-key``) and this subscriber verifies each estimate as ``subscribe --trust`` does —
and the cost per message of each signing operation alone is measured (µs, p50 / p99 over many calls).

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


def await_monitor(monitor: subprocess.Popen, tx: socket.socket, heartbeat: bytes, udp: int, endpoint: str,
                  timeout_s: float) -> zenoh.Session:
    """Send the vehicle's ``heartbeat`` to the monitor's UDP port until its Zenoh ``endpoint`` listens
    (the heartbeat lets it start), then open a subscriber session there; RuntimeError after ``timeout_s``."""
    port = int(endpoint.rsplit(":", 1)[1])
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        tx.sendto(heartbeat, ("127.0.0.1", udp))
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                pass
            return zenoh_session(endpoint)
        except OSError:
            time.sleep(0.2)
    raise RuntimeError("monitor did not come up: " + (monitor.stderr.read() if monitor.poll() is not None else ""))


CASES: dict[str, dict[str, Any]] = {
    # name: simulated profile, message rate overrides, decisions per second
    "50": {"profile": "uav", "rates": (), "epochs_per_s": 20},
    "100": {"profile": "paper", "rates": (), "epochs_per_s": 100},
    "400": {"profile": "paper", "rates": (("HIGHRES_IMU", 400.0),), "epochs_per_s": 100},
}
"""The streams measured, by their IMU rate (Hz)."""


def run_case(imu_hz: float, seconds: float, mcap: bool, extra_args: list[str], skip_s: float = 5.0,
             signing: Signing | None = None) -> dict[str, Any]:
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
           "--quiet", *extra_args, *(signing.monitor_args if signing else [])]
    monitor = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    arrivals: dict[int, float] = {}
    n_received = [0]

    def on_estimate(sample: zenoh.Sample) -> None:
        now = time.perf_counter()
        if signing is not None and not signing.verify(sample):
            return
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
        messages = iter_messages(sim)
        t0, hb = next(messages)
        session = await_monitor(monitor, tx, signing.frame(hb) if signing else bytes(hb.get_msgbuf()), udp, endpoint, 30.0)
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
            data = signing.frame(msg) if signing else bytes(msg.get_msgbuf())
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


class Signing:
    """Signing end to end for one case: a MAVLink signing key the sender signs every frame with and the
    monitor requires, an Ed25519 key the monitor signs payloads with, and the verifier of this subscriber."""

    def __init__(self, tmp: str) -> None:
        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        from uavfdd.ingest.signing import LinkSigning
        from uavfdd.trust import Verifier, load_public_key, new_key_pair

        key = os.urandom(32)
        link_key = os.path.join(tmp, "link.key")
        fd = os.open(link_key, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        os.write(fd, key.hex().encode())
        os.close(fd)
        secret, public, _ = new_key_pair(tmp, "monitor")
        self.monitor_args = ["--signing-key", link_key, "--zenoh-signing-key", str(secret)]
        self.verifier = Verifier([load_public_key(str(public))])
        self._link = LinkSigning(key)
        self._mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self._link.setup_sender(self._mav)

    def frame(self, msg: Any) -> bytes:
        """``msg`` packed again, signed (same system/component ids as the simulator's)."""
        self._mav.srcSystem, self._mav.srcComponent = msg.get_srcSystem(), msg.get_srcComponent()
        self._link.stamp(self._mav)
        buf = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256  # numbered as the simulator numbers them
        return buf

    def verify(self, sample: zenoh.Sample) -> bool:
        att = sample.attachment
        return self.verifier.check(str(sample.key_expr), sample.payload.to_bytes(),
                                   None if att is None else att.to_bytes()).ok


def signing_cost(n: int = 20000) -> dict[str, dict[str, float]]:
    """µs per message of each signing operation alone, p50 / p99 over ``n`` calls: Ed25519-sign and verify an
    estimate payload (as the monitor and ``subscribe --trust`` do), pack a MAVLink frame unsigned and signed,
    check a signed frame (pymavlink's check plus the stream bookkeeping)."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from uavfdd.ingest.signing import LinkSigning
    from uavfdd.trust import Signer, Verifier, load_public_key, load_secret_key, new_key_pair

    tmp = tempfile.mkdtemp(prefix="uavfdd-sigcost-")
    secret, public, _ = new_key_pair(tmp, "k")
    signer, verifier = Signer(load_secret_key(secret)), Verifier([load_public_key(str(public))])
    payload = json.dumps({"vehicle": "sys1", "t_boot": 12.5, "active": True, "p_nf": 0.999, "p_af": 0.001,
                          "fault": False, "x": dict.fromkeys("V alpha beta phi theta psi".split(), 0.1),
                          "f": {"V": 0.0, "alpha": 0.0, "beta": 0.0}, "qd0": [0.0, 0.0, 0.0],
                          "method": "dmae-uav"}).encode()

    def timed(fn) -> dict[str, float]:
        ns = np.empty(n)
        for i in range(n):
            t = time.perf_counter_ns()
            fn(i)
            ns[i] = time.perf_counter_ns() - t
        return {"p50": float(np.percentile(ns, 50)) / 1e3, "p99": float(np.percentile(ns, 99)) / 1e3}

    key_expr = "uavfdd/sys1/estimate"
    atts = [signer.attachment(key_expr, payload) for _ in range(n)]
    out = {"payload_sign": timed(lambda i: signer.attachment(key_expr, payload)),
           "payload_verify": timed(lambda i: verifier.check(key_expr, payload, atts[i]))}
    plain = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    signed_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    link = LinkSigning(os.urandom(32))
    link.setup_sender(signed_mav)
    msg = plain.highres_imu_encode(1, *[0.1] * 13, 0x1E3F, 0)
    out["frame_pack_unsigned"] = timed(lambda i: msg.pack(plain))

    def pack_signed(i: int) -> None:
        link.stamp(signed_mav)
        msg.pack(signed_mav)

    out["frame_pack_signed"] = timed(pack_signed)
    dec = mavlink.MAVLink(None)
    frames = []
    for _ in range(n):
        link.stamp(signed_mav)
        frames.append(dec.decode(bytearray(msg.pack(signed_mav))))
    check = LinkSigning(link.key)
    out["frame_verify"] = timed(lambda i: check.accept(frames[i]))
    return out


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
    ap.add_argument("--signing", action="store_true",
                    help="each case without and with MAVLink and payload signing, and the per-message signing cost")
    args = ap.parse_args()
    cases = []
    if args.only in (None, "50"):
        cases.append((50.0, args.seconds))
    if args.only in (None, "100"):
        cases.append((100.0, args.seconds))
    if args.only in (None, "400"):
        cases.append((400.0, args.minutes * 60.0))
    results = []
    for hz, s in cases:
        results.append(dict(run_case(hz, s, not args.no_mcap, [], args.skip), signing=False))
        if args.signing:
            results.append(dict(run_case(hz, s, not args.no_mcap, [], args.skip,
                                         Signing(tempfile.mkdtemp(prefix="uavfdd-sig-"))), signing=True))
    cost = signing_cost() if args.signing else None
    if args.dump:
        Path(args.dump).write_text(json.dumps([{"imu_hz": r["imu_hz"], "series": r["series"]} for r in results]))
    for r in results:
        del r["series"]
    if args.json:
        print(json.dumps({"cases": results, "signing_cost_us": cost} if cost else results, indent=2))
    else:
        for r in results:
            tr, ep = r["latency_trigger_ms"], r["latency_epoch_ms"]
            print(f"IMU {r['imu_hz']:.0f} Hz, {r['seconds']:.0f} s, MCAP {'on' if r['mcap'] else 'off'}, "
                  f"signing {'on' if r['signing'] else 'off'}: "
                  f"{r['datagrams_sent']} datagrams, {r['estimates_received']} estimates "
                  f"(~{r['epochs_expected_approx']} epochs)")
            if ep:
                print(f"  epoch datagram   → estimate: p50 {ep['p50']:.2f} ms, p99 {ep['p99']:.2f} ms, max {ep['max']:.2f} ms")
            if tr:
                print(f"  trigger datagram → estimate: p50 {tr['p50']:.2f} ms, p99 {tr['p99']:.2f} ms, max {tr['max']:.2f} ms")
            print(f"  queue dropped {r['queue_dropped']}, max depth {r['queue_max_depth']}, "
                  f"ingest lost frames {r['ingest_lost_frames']}")
        if cost:
            print("signing cost per message (µs, p50 / p99):")
            for name, c in cost.items():
                print(f"  {name:<20} {c['p50']:8.1f} / {c['p99']:8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
