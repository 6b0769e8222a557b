"""``replay --fast`` throughput vs merely parsing the same tlog with pymavlink.

    python tools/bench_replay.py                     # simulates a 600 s flight once (cached in /tmp)
    python tools/bench_replay.py --tlog flight.tlog --repeat 3 --stages --json

Measures, on one tlog (best of ``--repeat`` runs each):

- ``parse``: ``mavutil.mavlink_connection(path)`` + ``recv_match()`` loop — the floor;
- ``replay``: :func:`uavfdd.monitor.run_replay` with ``fast``, no Zenoh, no console, MCAP off;
- ``replay_mcap``: the same recording MCAP of estimates, alerts and status (``raw_telemetry = false``);
- ``replay_mcap_raw``: the same recording every raw message too (the default MCAP);
- with ``--threaded``, each of these again with the ingest thread instead of the ingest process;

and reports IMU samples/s and the ratio of each to ``parse`` (target ≤ 1.5×). ``--stages`` times the
pipeline's stages alone, single-threaded (ingest, ingest with raw records, estimator, MCAP raw
writing), to show where the time goes; ``--profile`` prints a cProfile of those stages.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def make_tlog(path: Path, duration: float) -> None:
    subprocess.run([sys.executable, "-m", "uavfdd", "simulate", "--out", str(path), "--duration", f"{duration:g}",
                    "--turbulence", "light", "--seed", "2", "--fault", "airspeed:bias:100:130:6"],
                   cwd=ROOT, check=True, stdout=subprocess.DEVNULL)


def time_parse(path: Path) -> tuple[float, int]:
    from pymavlink import mavutil

    t0 = time.perf_counter()
    m = mavutil.mavlink_connection(str(path))
    n = 0
    while m.recv_match() is not None:
        n += 1
    m.close()
    return time.perf_counter() - t0, n


def time_replay(path: Path, mcap: str, raw: bool = True, process: bool = True) -> tuple[float, Any]:
    from uavfdd.monitor.runner import run_replay
    from uavfdd.settings import load_settings

    s = load_settings(None, {"zenoh": {"enabled": False}, "mcap": {"path": mcap, "raw_telemetry": raw},
                             "monitor": {"console": False, "fast": True, "progress": False,
                                         "ingest_process": process}}, {})
    t0 = time.perf_counter()
    summary = run_replay(path, s, handle_signals=False)
    return time.perf_counter() - t0, summary


def stages(path: Path, tmp: str) -> dict[str, float]:
    from uavfdd.estimator.online import VehicleEstimator
    from uavfdd.ingest import Ingester, IngestSettings, open_source
    from uavfdd.samples import RawMessage
    from uavfdd.sinks.mcap_sink import McapSettings, McapSink

    out: dict[str, float] = {}
    for raw in (False, True):
        s = IngestSettings(keep_raw=raw)
        t0 = time.perf_counter()
        items = list(Ingester(s).samples(open_source(str(path), s)))
        out["ingest_with_raw" if raw else "ingest"] = time.perf_counter() - t0
    samples = [i for i in items if not isinstance(i, RawMessage)]
    raws = [i for i in items if isinstance(i, RawMessage)]
    est = VehicleEstimator(1)
    t0 = time.perf_counter()
    for x in samples:
        est.feed(x)
    out["estimator"] = time.perf_counter() - t0
    sink = McapSink(McapSettings(path=str(Path(tmp) / "stage.mcap")))
    t0 = time.perf_counter()
    for r in raws:
        sink.on_raw(r)
    sink.close()
    out["mcap_raw"] = time.perf_counter() - t0
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tlog", type=Path, help="tlog to use (default: simulate one)")
    ap.add_argument("--duration", type=float, default=600.0, help="simulated flight length, s (default 600)")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--stages", action="store_true", help="time each stage alone")
    ap.add_argument("--threaded", action="store_true", help="also time the ingest thread (no child process)")
    ap.add_argument("--profile", action="store_true", help="cProfile of the stages")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="uavfdd-bench-")
    path = args.tlog
    if path is None:
        path = Path(tempfile.gettempdir()) / f"uavfdd-bench-{args.duration:g}s.tlog"
        if not path.is_file():
            make_tlog(path, args.duration)
    t_parse, n_msgs = min(time_parse(path) for _ in range(args.repeat))
    mcap = str(Path(tmp) / "replay.mcap")
    configs = {"replay": ("none", True), "replay_mcap": (mcap, False), "replay_mcap_raw": (mcap, True)}
    modes = (True, False) if args.threaded else (True,)
    times: dict[str, float] = {}
    summary = None
    for process in modes:
        for name, (out, raw) in configs.items():
            key = name if process else f"{name}_threaded"
            t, summary = min((time_replay(path, out, raw, process) for _ in range(args.repeat)), key=lambda r: r[0])
            times[key] = t
    assert summary is not None
    imu = summary.imu_samples
    res: dict[str, Any] = {
        "tlog": str(path),
        "messages": n_msgs,
        "imu_samples": imu,
        "parse_s": t_parse,
        "parse_imu_per_s": imu / t_parse,
    }
    for key, t in times.items():
        res[f"{key}_s"] = t
        res[f"{key}_imu_per_s"] = imu / t
        res[f"ratio_{key}"] = t / t_parse
    if args.stages or args.profile:
        if args.profile:
            pr = cProfile.Profile()
            pr.enable()
        res["stages_s"] = stages(path, tmp)
        if args.profile:
            pr.disable()
            pstats.Stats(pr, stream=sys.stderr).sort_stats("tottime").print_stats(20)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"{path}: {n_msgs} messages, {imu} IMU samples")
    print(f"  pymavlink parse      {t_parse:6.2f} s  {imu / t_parse:9,.0f} IMU/s")
    labels = {"replay": "replay --fast", "replay_mcap": "  + MCAP (no raw)", "replay_mcap_raw": "  + MCAP (raw)"}
    for key, t in times.items():
        base = key.removesuffix("_threaded")
        label = labels[base] + (" [thread]" if key != base else "")
        print(f"  {label:22s} {t:6.2f} s  {imu / t:9,.0f} IMU/s  {t / t_parse:4.2f}x parse")
    for k, v in res.get("stages_s", {}).items():
        print(f"  stage {k:16s} {v:6.2f} s  ({v / t_parse:4.2f}x parse)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
