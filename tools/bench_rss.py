"""Resident memory over a long ``uavfdd replay --fast`` (default: a 1-hour simulated flight).

    python tools/bench_rss.py                      # simulate 3600 s once (cached in /tmp), replay with MCAP
    python tools/bench_rss.py --duration 600 --interval 0.2 --json

Runs ``uavfdd replay LOG --fast --no-zenoh --mcap <tmp>`` as a child process and samples its RSS
(``/proc/<pid>/status`` VmRSS) every ``--interval`` seconds. Reports start (first sample after the
log is loaded and the estimator runs), end, max, and the slope of a least-squares line over the second
half of the run in MB per simulated hour (flat ⇒ ≈ 0). The tlog itself is read into memory up front,
so it is part of the (constant) baseline.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError):
        return None
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tlog", type=Path)
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated flight, s (default 3600)")
    ap.add_argument("--interval", type=float, default=0.5)
    ap.add_argument("--no-mcap", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    path = args.tlog
    if path is None:
        path = Path(tempfile.gettempdir()) / f"uavfdd-bench-{args.duration:g}s.tlog"
        if not path.is_file():
            subprocess.run([sys.executable, "-m", "uavfdd", "simulate", "--out", str(path), "--duration",
                            f"{args.duration:g}", "--turbulence", "light", "--seed", "4"], cwd=ROOT, check=True,
                           stdout=subprocess.DEVNULL)
    mcap = "none" if args.no_mcap else str(Path(tempfile.mkdtemp(prefix="uavfdd-rss-")) / "rss.mcap")
    cmd = [sys.executable, "-m", "uavfdd", "replay", str(path), "--fast", "--no-zenoh", "--mcap", mcap, "--quiet"]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    samples: list[tuple[float, float]] = []
    while proc.poll() is None:
        r = rss_mb(proc.pid)
        if r is not None:
            samples.append((time.monotonic() - t0, r))
        time.sleep(args.interval)
    err = proc.stderr.read() if proc.stderr else ""
    if proc.returncode != 0:
        print(err, file=sys.stderr)
        return 1
    t = np.array([s[0] for s in samples])
    m = np.array([s[1] for s in samples])
    # "start": once the process is past its imports and has its working set (≥ 90 % of the final RSS
    # growth reached in the first quarter is typical); use the first sample after 10 % of the run
    k0 = int(np.searchsorted(t, 0.1 * t[-1]))
    half = t >= t[-1] / 2
    slope = float(np.polyfit(t[half], m[half], 1)[0]) if half.sum() >= 3 else float("nan")  # MB per wall s
    wall = float(t[-1])
    res = {
        "tlog": str(path),
        "simulated_s": args.duration,
        "wall_s": wall,
        "samples": len(samples),
        "rss_start_mb": float(m[k0]),
        "rss_end_mb": float(m[-1]),
        "rss_max_mb": float(m.max()),
        "slope_mb_per_wall_s_second_half": slope,
        "slope_mb_per_simulated_hour": slope * wall / args.duration * 3600.0 if np.isfinite(slope) else None,
        "mcap": mcap,
    }
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"{path} ({args.duration:g} s simulated) replayed --fast in {wall:.0f} s, MCAP {'off' if args.no_mcap else 'on'}")
        print(f"  RSS start {res['rss_start_mb']:.1f} MB, end {res['rss_end_mb']:.1f} MB, max {res['rss_max_mb']:.1f} MB")
        print(f"  second-half slope {res['slope_mb_per_simulated_hour']:+.2f} MB per simulated hour")
    return 0


if __name__ == "__main__":
    sys.exit(main())
