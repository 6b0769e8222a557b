"""``uavfdd demo``: a simulated faulty flight over loopback UDP, monitored live, scored against the truth.

The simulated vehicle (``uavfdd simulate`` in a child process) streams ArduPilot-like MAVLink to a free
UDP port on 127.0.0.1, paced at ``speed`` × real time, and writes its own ``.tlog`` and
``.truth.json`` under ``logs/`` for a later ``uavfdd replay``. The monitor pipeline listens on that
port (``udpin``), publishes on Zenoh (default ``tcp/127.0.0.1:7447``, so ``uavfdd subscribe`` in
another terminal sees the alerts), records MCAP, prints alerts as they are raised, and at the end
scores the alerts against the injected faults with :func:`uavfdd.scoring.score`.

Default scenario (uav profile, light turbulence, 80 s at 4×, so about 20 s of wall time):

- airspeed bias +6 m/s for 20–35 s — detected by the default method within a fraction of a second;
- AoA bias +4° for 50–65 s — near the limit of what air data and IMU can separate from gusts on
  MEMS-grade telemetry (README, "UAV-grade telemetry: what the method can and cannot see"): the
  default ``dmae-uav`` catches it at onset, estimates it within half a degree and clears it when it
  ends; ``--method dmae-ca`` misses it. The summary says which.

Faults that start after the end of the flight are left out (with a note), so a short
``--duration`` does not report them as missed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import scoring
from ..channels import FAULT_KEYS, format_value
from ..settings import MonitorSettings
from ..sinks.base import BaseSink
from .runner import run_pipeline
from .sinkset import mcap_enabled
from .summary import Summary

DEFAULT_FAULTS = ("airspeed:bias:20:35:6", "aoa:bias:50:65:4")
BOOT_OFFSET_S = 30.0


@dataclass(frozen=True)
class DemoSettings:
    """The simulated flight (``--fault`` specs as for ``uavfdd simulate``) and the monitor's settings."""

    monitor: MonitorSettings = field(default_factory=MonitorSettings)
    profile: str = "uav"
    turbulence: str = "light"
    duration: float = 80.0
    speed: float = 4.0
    seed: int = 1
    faults: tuple[str, ...] = DEFAULT_FAULTS
    tlog: str = ""
    """Where the simulator writes its log ('' → beside the MCAP, or ``logs/``)."""
    sim_start_timeout_s: float = 30.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"demo duration must be > 0 s, got {self.duration}")
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"demo speed must be > 0, got {self.speed}")
        if self.profile not in ("uav", "paper"):
            raise ValueError(f"demo profile must be 'uav' or 'paper', got {self.profile!r}")


class _Collector(BaseSink):
    """Keeps what scoring needs: every epoch's time, raw fault flag and f̂_w, and every alert."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.flag: list[bool] = []
        self.fw: list[tuple[float, float, float]] = []
        self.alerts: list[dict[str, Any]] = []

    def on_estimate(self, payload: dict[str, Any]) -> None:
        fw = payload.get("f_weighted") or {}
        self.t.append(float(payload.get("t_boot", math.nan)))
        self.flag.append(bool(payload.get("fault")))
        self.fw.append(tuple(math.nan if fw.get(k) is None else float(fw[k]) for k in FAULT_KEYS))

    def on_alert(self, payload: dict[str, Any]) -> None:
        self.alerts.append(payload)


@dataclass
class DemoSummary:
    pipeline: Summary
    score: dict[str, Any] | None
    tlog: str
    truth_file: str
    sim_returncode: int | None
    sim_stderr: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {
            "pipeline": self.pipeline.as_dict(),
            "score": self.score,
            "tlog": self.tlog,
            "truth_file": self.truth_file,
            "sim_returncode": self.sim_returncode,
        }

    def format(self) -> str:
        lines = [self.pipeline.format(), "", "Against the truth:"]
        if self.score is None:
            lines.append("  no truth file (the simulator did not finish): nothing to score")
            if self.sim_stderr:
                lines.append("  simulator said: " + self.sim_stderr.strip().splitlines()[-1])
            return "\n".join(lines)
        for d in self.score["detected"]:
            sensor = d["sensor"]
            inj = next((f for f in self.score["injected"] if f["sensor"] == sensor and f["t_on"] == d["t_on"]), {})
            mag = inj.get("bias")
            what = f"{sensor} {d['kind']}" + (f" {format_value(sensor, mag, digits=1)}" if mag is not None else "")
            when = f"{d['t_on']:.1f}–{d['t_off']:.1f} s"
            if d["detected"]:
                est = d.get("bias_est")
                tail = f", estimated {format_value(sensor, est, digits=1)}" if est is not None and math.isfinite(est) else ""
                lines.append(f"  {what} at {when}: detected after {d['delay_s']:.2f} s{tail}")
            else:
                lines.append(f"  {what} at {when}: missed")
        lines.append("  " + scoring.false_alarm_text(self.score))
        for fa in self.score.get("false_alarm_list", []):
            lines.append(f"    false alarm: {fa['sensor']} at {fa['t_boot']:.1f} s ({fa['why'].replace('_', ' ')})")
        fa = self.score.get("false_alarm_fraction")
        if fa is not None:
            lines.append(f"  raw p_af > p_nf in fault-free epochs: {fa * 100:.1f} %")
        lines.append(f"Replay it: uavfdd replay {self.tlog} --fast   (truth: {self.truth_file})")
        return "\n".join(lines)


def free_udp_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def sim_command(settings: DemoSettings, port: int, tlog: str) -> list[str]:
    """The ``uavfdd simulate`` child process command line."""
    cmd = [
        sys.executable, "-m", "uavfdd", "simulate",
        "--udp", f"127.0.0.1:{port}",
        "--speed", f"{settings.speed:g}",
        "--duration", f"{settings.duration:g}",
        "--profile", settings.profile,
        "--turbulence", settings.turbulence,
        "--seed", str(settings.seed),
        "--boot-offset", f"{BOOT_OFFSET_S:g}",
        "--out", tlog,
    ]
    for f in in_flight_faults(settings):
        cmd += ["--fault", f]
    ingest = settings.monitor.ingest  # a signed demo: the vehicle signs with the monitor's key
    if ingest.signing_key:
        cmd += ["--signing-key", ingest.signing_key]
    elif ingest.signing_passphrase:
        cmd += ["--signing-passphrase", ingest.signing_passphrase]
    return cmd


def in_flight_faults(settings: DemoSettings) -> list[str]:
    """The fault specs whose onset falls inside the simulated flight."""
    from ..sim.faults import parse_fault

    return [f for f in settings.faults if parse_fault(f).t_on < settings.duration]


def _tlog_path(settings: DemoSettings) -> str:
    if settings.tlog:
        return settings.tlog
    m = settings.monitor.mcap
    if mcap_enabled(m):
        p = Path(m.path)
        return str(p.with_name(p.stem + "-sim.tlog"))
    return str(Path("logs") / f"uavfdd-demo-{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}Z-sim.tlog")


def run_demo(settings: DemoSettings, *, stop_event: threading.Event | None = None) -> DemoSummary:
    """Start the simulated vehicle, monitor it until its flight ends (or SIGINT/SIGTERM), score it."""
    from ..sim.faults import parse_fault
    from ..sim.vehicle import truth_file_path

    for spec in settings.faults:
        parse_fault(spec)  # FaultSpecError (a ValueError) before anything starts
    skipped = [f for f in settings.faults if f not in in_flight_faults(settings)]
    if skipped and not settings.monitor.monitor.quiet:
        print(f"demo: leaving out faults after the end of the {settings.duration:g} s flight: {', '.join(skipped)}",
              file=sys.stderr)
    mon = settings.monitor
    mon = dataclasses.replace(
        mon,
        ingest=dataclasses.replace(mon.ingest, request_rates=False),
        estimator=dataclasses.replace(mon.estimator, profile=settings.profile),
        monitor=dataclasses.replace(mon.monitor, wait_timeout_s=mon.monitor.wait_timeout_s or settings.sim_start_timeout_s),
    )
    if settings.profile == "paper":  # the paper's jet flies at ~256 m/s, above the ingest's default limits
        mon = dataclasses.replace(mon, ingest=dataclasses.replace(
            mon.ingest, max_airspeed=max(mon.ingest.max_airspeed, 400.0),
            max_ground_speed=max(mon.ingest.max_ground_speed, 400.0)))
    tlog = _tlog_path(settings)
    Path(tlog).parent.mkdir(parents=True, exist_ok=True)
    truth = str(truth_file_path(tlog))
    with contextlib.suppress(FileNotFoundError):
        os.remove(truth)
    port = free_udp_port()
    stop = stop_event or threading.Event()
    collector = _Collector()
    sim = _Simulator(sim_command(settings, port, tlog), stop)
    try:
        # the simulator starts once the monitor listens: every datagram it sends is received (and queued
        # while the estimator's kernels load or compile), so a first run sees the same flight as any other
        summary = run_pipeline(f"udpin:127.0.0.1:{port}", mon, stop_event=stop, extra_sinks=[collector],
                               on_start=sim.start)
    finally:
        sim.end()
    proc = sim.proc
    returncode = None if proc is None else proc.returncode
    if returncode == 0 and summary.reason == "stopped":
        summary.reason = "simulated flight ended"
    result = None
    if Path(truth).is_file():
        try:
            doc = json.loads(Path(truth).read_text())
            result = scoring.score(scoring.faults_on_boot_clock(doc), collector.alerts, collector.t, collector.flag,
                                   estimates_f_weighted=None)
        except (OSError, ValueError) as exc:
            sim.stderr_lines.append(f"truth file {truth} unreadable: {exc}\n")
    return DemoSummary(summary, result, tlog, truth, returncode, "".join(sim.stderr_lines))


class _Simulator:
    """The ``uavfdd simulate`` child process of a demo: started once the monitor listens; when its
    flight has ended and the monitor has estimated everything it sent, ``stop`` is set."""

    def __init__(self, cmd: list[str], stop: threading.Event) -> None:
        self.cmd = cmd
        self.stop = stop
        self.proc: subprocess.Popen[str] | None = None
        self.stderr_lines: list[str] = []
        self._watcher: threading.Thread | None = None

    def start(self, monitor: Any) -> None:
        self.proc = subprocess.Popen(self.cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self._watcher = threading.Thread(target=self._watch, args=(monitor,), name="uavfdd-demo-sim", daemon=True)
        self._watcher.start()

    def _watch(self, monitor: Any) -> None:
        proc = self.proc
        assert proc is not None and proc.stderr is not None
        for line in proc.stderr:
            self.stderr_lines.append(line)
        proc.wait()
        time.sleep(1.0)  # the last datagrams reach the queue
        while not monitor.caught_up and not self.stop.is_set():
            time.sleep(0.1)
        self.stop.set()

    def end(self) -> None:
        proc = self.proc
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if self._watcher is not None:
            self._watcher.join(2.0)

