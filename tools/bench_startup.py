"""Start-up of a live monitor: time from launching ``uavfdd monitor`` to its link listening and to its
first estimate at a Zenoh subscriber, with numba's cache cold (first run after an install) and warm.

The simulated vehicle is already flying and streaming (uav profile, real time) to a UDP port on
127.0.0.1 when the monitor is launched, as a ground station started in the field would find it::

    python tools/bench_startup.py                 # one cold run, then 3 warm runs
    python tools/bench_startup.py --warm 5 --json

Reported per run (host seconds from the launch): ``listening`` (the monitor says it waits for a
heartbeat: its port is bound, its sinks open), ``first_estimate`` (the first estimate arrives at the
subscriber), and from the monitor's summary the frames it lost (MAVLink sequence gaps) and its queue
drops, which must be 0: telemetry that arrives while the kernels compile is queued, not lost.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from uavfdd.sinks.zenoh_sink import ZenohSettings, open_session  # noqa: E402


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def one_run(cache: str, label: str, timeout_s: float) -> dict[str, Any]:
    udp = free_port(socket.SOCK_DGRAM)
    endpoint = f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"
    env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONUNBUFFERED": "1"}
    sim = subprocess.Popen([sys.executable, "-m", "uavfdd", "simulate", "--udp", f"127.0.0.1:{udp}", "--duration",
                            f"{timeout_s + 60:g}", "--turbulence", "light"], cwd=ROOT, env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(2.0)  # the vehicle is flying before the ground station starts
    first: list[float] = []
    t0 = time.monotonic()
    mon = subprocess.Popen([sys.executable, "-m", "uavfdd", "monitor", f"udpin:127.0.0.1:{udp}", "--zenoh-listen",
                            endpoint, "--mcap", "none", "--no-request-rates"], cwd=ROOT, env=env, text=True,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    listening: list[float] = []
    err_lines: list[str] = []

    def read_err() -> None:
        assert mon.stderr is not None
        for line in mon.stderr:
            if not listening and "waiting for a heartbeat" in line:
                listening.append(time.monotonic() - t0)
            err_lines.append(line)

    reader = threading.Thread(target=read_err, daemon=True)
    reader.start()
    session = open_session(ZenohSettings(connect=(endpoint,)), role="subscriber")
    sub = session.declare_subscriber("uavfdd/*/estimate",
                                     lambda _s: first.append(time.monotonic() - t0) if not first else None)
    deadline = t0 + timeout_s
    while not first and time.monotonic() < deadline and mon.poll() is None:
        time.sleep(0.05)
    time.sleep(5.0)  # a few seconds of steady monitoring after the first estimate
    sub.undeclare()
    session.close()
    mon.send_signal(signal.SIGTERM)
    out, _ = mon.communicate(timeout=120)
    reader.join(10)
    sim.kill()
    sim.wait()
    lost = re.search(r"link 1/1: ([\d,]+) packets, ([\d,]+) lost", out)
    dropped = re.search(r"dropped (\d+)", out)
    return {
        "run": label,
        "listening_s": round(listening[0], 2) if listening else None,
        "first_estimate_s": round(first[0], 2) if first else None,
        "compiled": any("compiling the estimator (first run" in x for x in err_lines),
        "lost_frames": int(lost.group(2).replace(",", "")) if lost else None,
        "queue_dropped": int(dropped.group(1)) if dropped else None,
        "returncode": mon.returncode,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warm", type=int, default=3, help="warm runs after the cold one (default 3)")
    ap.add_argument("--timeout", type=float, default=900.0, help="longest wait for a first estimate, s")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cache = tempfile.mkdtemp(prefix="uavfdd-numba-cache-")  # empty: the first run compiles
    runs = [one_run(cache, "cold", args.timeout)]
    runs += [one_run(cache, f"warm {k + 1}", args.timeout) for k in range(args.warm)]
    if args.json:
        print(json.dumps(runs, indent=2))
    else:
        for r in runs:
            print(f"{r['run']:7s}: listening after {r['listening_s']} s, first estimate after {r['first_estimate_s']} s"
                  f"{' (kernels compiled)' if r['compiled'] else ''}; lost frames {r['lost_frames']}, "
                  f"queue dropped {r['queue_dropped']}, exit {r['returncode']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
