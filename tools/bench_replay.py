"""``replay --fast`` throughput vs merely parsing the same tlog with pymavlink.

    python tools/bench_replay.py                     # simulates a 600 s flight once (cached in /tmp)
    python tools/bench_replay.py --tlog flight.tlog --repeat 3 --stages --json

Measures, on one tlog (best of ``--repeat`` runs each):

- ``parse``: ``mavutil.mavlink_connection(path)`` + ``recv_match()`` loop — the floor;
- ``replay``: :func:`uavfdd.monitor.run_replay` with ``fast``, no Zenoh, no console, MCAP off;
- ``replay_mcap``: the same recording MCAP of estimates, alerts and status (``raw_telemetry = false``);
- ``replay_mcap_raw``: the same recording every raw message too (the default MCAP);
- with ``--threaded``, each of these again with the ingest thread instead of the ingest process;

and reports IMU samples/s and the ratio of each to ``parse`` (target ≤ 1.5×). It also reports the CPU
seconds of the estimator process and of the ingest child: on a shared, loaded machine wall time
says little, but the larger of the two CPU times against the parse's CPU time is what the replay
would take, relative to the parse, on two otherwise idle cores (the two processes overlap). ``--stages`` times the
pipeline's stages alone, single-threaded (ingest, ingest with raw records, estimator, MCAP raw
writing, the pipe's pickling), and the moves made to write the raw telemetry at parse speed, each
against what it replaced, on the same records in the same run: the raw record encoded with orjson
where it is decoded (``encode_raw``) against ``json.dumps(json_safe(...))`` (``encode_raw_json``),
the SDK's MCAP writer (``mcap_raw``) against the ``mcap`` package's (``mcap_raw_py_writer``), and
records pickled as bytes (``pickle_raw``) against field dicts (``pickle_raw_dicts``). ``--profile``
prints a cProfile of the stages. ``--estimator-profile paper`` replays with the paper's noise profile
(for a paper-profile log: ``uavfdd simulate --profile paper``).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import resource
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


def _cpu() -> tuple[float, float]:
    """CPU seconds (user + system) of this process (all its threads) and of its reaped children."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime


def time_parse(path: Path) -> tuple[float, int, float]:
    """Wall seconds, messages and CPU seconds of a bare pymavlink parse."""
    from pymavlink import mavutil

    c0 = _cpu()[0]
    t0 = time.perf_counter()
    m = mavutil.mavlink_connection(str(path))
    n = 0
    while m.recv_match() is not None:
        n += 1
    m.close()
    return time.perf_counter() - t0, n, _cpu()[0] - c0


def time_replay(path: Path, mcap: str, raw: bool = True, process: bool = True,
                profile: str | None = None) -> tuple[float, Any]:
    from uavfdd.monitor.runner import run_replay
    from uavfdd.settings import load_settings

    s = load_settings(None, {"zenoh": {"enabled": False}, "mcap": {"path": mcap, "raw_telemetry": raw},
                             "estimator": {"profile": profile},
                             "ingest": {"max_airspeed": 400.0 if profile == "paper" else None},
                             "monitor": {"console": False, "fast": True, "progress": False,
                                         "ingest_process": process}}, {})
    c0 = _cpu()
    t0 = time.perf_counter()
    summary = run_replay(path, s, handle_signals=False)
    wall = time.perf_counter() - t0
    c1 = _cpu()
    summary.cpu = (c1[0] - c0[0], c1[1] - c0[1])  # (this process, the ingest child) CPU seconds
    return wall, summary


def stages(path: Path, tmp: str, profile: str | None = None) -> dict[str, float]:
    import pickle

    import orjson
    from mcap.writer import CompressionType, Writer

    from uavfdd.estimator.online import VehicleEstimator
    from uavfdd.estimator.settings import EstimatorSettings
    from uavfdd.ingest import Ingester, IngestSettings, open_source
    from uavfdd.payloads import json_safe
    from uavfdd.samples import RawMessage
    from uavfdd.sinks.mcap_sink import McapSettings, McapSink

    out: dict[str, float] = {}
    for raw in (False, True):
        s = IngestSettings(keep_raw=raw, max_airspeed=400.0)
        t0 = time.perf_counter()
        items = list(Ingester(s).samples(open_source(str(path), s)))
        out["ingest_with_raw" if raw else "ingest"] = time.perf_counter() - t0
    samples = [i for i in items if not isinstance(i, RawMessage)]
    raws = [i for i in items if isinstance(i, RawMessage)]
    est = VehicleEstimator(1, EstimatorSettings(profile=profile or "uav"))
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
    # the moves, each against what it replaced, on the same records
    dicts = [orjson.loads(r.data) for r in raws]
    t0 = time.perf_counter()
    for d in dicts:
        orjson.dumps(d)
    out["encode_raw"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    for d in dicts:
        json.dumps(json_safe(d), separators=(",", ":"), allow_nan=False).encode()
    out["encode_raw_json"] = time.perf_counter() - t0
    with open(Path(tmp) / "py.mcap", "wb") as fh:
        t0 = time.perf_counter()
        w = Writer(fh, chunk_size=512 * 1024, compression=CompressionType.ZSTD)
        w.start()
        ids: dict[str, int] = {}
        for r in raws:
            cid = ids.get(r.name)
            if cid is None:
                cid = ids[r.name] = w.register_channel(f"/mavlink/{r.name}", "json",
                                                       w.register_schema(r.name, "jsonschema", b"{}"))
            t_ns = round(r.t * 1e9) if r.t == r.t else 0
            w.add_message(channel_id=cid, log_time=t_ns, publish_time=t_ns, data=r.data)
        w.finish()
        out["mcap_raw_py_writer"] = time.perf_counter() - t0
    as_dicts = [RawMessage(r.t, r.sysid, r.name, d, r.host_time, r.compid) for r, d in zip(raws, dicts, strict=True)]
    for key, batch in (("pickle_raw", raws), ("pickle_raw_dicts", as_dicts)):
        t0 = time.perf_counter()
        for k in range(0, len(batch), 2048):
            pickle.loads(pickle.dumps(batch[k : k + 2048], protocol=pickle.HIGHEST_PROTOCOL))
        out[key] = time.perf_counter() - t0
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tlog", type=Path, help="tlog to use (default: simulate one)")
    ap.add_argument("--duration", type=float, default=600.0, help="simulated flight length, s (default 600)")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--stages", action="store_true", help="time each stage alone")
    ap.add_argument("--threaded", action="store_true", help="also time the ingest thread (no child process)")
    ap.add_argument("--profile", action="store_true", help="cProfile of the stages")
    ap.add_argument("--estimator-profile", choices=("uav", "paper"), help="noise profile of the replay")
    ap.add_argument("--only-raw", action="store_true", help="time only the default replay (MCAP with raw telemetry)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="uavfdd-bench-")
    path = args.tlog
    if path is None:
        path = Path(tempfile.gettempdir()) / f"uavfdd-bench-{args.duration:g}s.tlog"
        if not path.is_file():
            make_tlog(path, args.duration)
    t_parse, n_msgs, cpu_parse = min(time_parse(path) for _ in range(args.repeat))
    mcap = str(Path(tmp) / "replay.mcap")
    configs = {"replay": ("none", True), "replay_mcap": (mcap, False), "replay_mcap_raw": (mcap, True)}
    if args.only_raw:
        configs = {"replay_mcap_raw": (mcap, True)}
    modes = (True, False) if args.threaded else (True,)
    times: dict[str, float] = {}
    cpus: dict[str, tuple[float, float]] = {}
    summary = None
    for process in modes:
        for name, (out, raw) in configs.items():
            key = name if process else f"{name}_threaded"
            t, summary = min((time_replay(path, out, raw, process, args.estimator_profile)
                              for _ in range(args.repeat)), key=lambda r: r[0])
            times[key] = t
            cpus[key] = summary.cpu
    assert summary is not None
    imu = summary.imu_samples
    res: dict[str, Any] = {
        "tlog": str(path),
        "messages": n_msgs,
        "imu_samples": imu,
        "parse_s": t_parse,
        "parse_imu_per_s": imu / t_parse,
        "parse_cpu_s": cpu_parse,
    }
    for key, t in times.items():
        res[f"{key}_s"] = t
        res[f"{key}_imu_per_s"] = imu / t
        res[f"ratio_{key}"] = t / t_parse
        res[f"{key}_cpu_s"] = {"estimator_process": cpus[key][0], "ingest_child": cpus[key][1]}
        res[f"cpu_ratio_{key}"] = max(cpus[key]) / cpu_parse
    if args.stages or args.profile:
        if args.profile:
            pr = cProfile.Profile()
            pr.enable()
        res["stages_s"] = stages(path, tmp, args.estimator_profile)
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
        cp, cc = cpus[key]
        print(f"  {label:22s} {t:6.2f} s  {imu / t:9,.0f} IMU/s  {t / t_parse:4.2f}x parse   "
              f"CPU: estimator process {cp:5.2f} s, ingest child {cc:5.2f} s, the larger {max(cp, cc) / cpu_parse:4.2f}x "
              f"the parse's {cpu_parse:4.2f} s")
    for k, v in res.get("stages_s", {}).items():
        print(f"  stage {k:16s} {v:6.2f} s  ({v / t_parse:4.2f}x parse)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
