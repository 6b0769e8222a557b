"""Warm-up: have the estimator's compiled kernels loaded before the first real sample is estimated.

The kernels (:mod:`uavfdd.estimator.kernel`) are compiled by numba on first use and kept in its
on-disk cache; loading them from there takes a fraction of a second, compiling them (the first
run after an install or a change) about 20 s. :class:`WarmUp` does this on its own thread while
the link is already open and its telemetry queues (the monitor holds its queue meanwhile, so a live
link loses nothing): with a cold cache the kernels are compiled in a **child process**, which fills
the cache without taking this process's interpreter lock from the ingest thread, then loaded here.
Every run therefore estimates with kernels loaded from the cache, the first one included.
"""

from __future__ import annotations

import dataclasses
import pickle
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np

from ..estimator.alerts import AlertSettings
from ..estimator.fleet import build_estimator
from ..estimator.sensors import fit_lag, lagged
from ..estimator.settings import EstimatorSettings
from ..samples import Airspeed, AngleOfAttack, Attitude, Heartbeat, Imu
from .notices import ERROR, Notice, NoticeBoard

ONLINE_KERNELS = ("init_state", "make_work", "predict1", "update1", "decide_step", "_reinit_af")
"""The kernels the online estimator calls (their callees are compiled, and cached, with them)."""
SENSOR_KERNELS = ("lag_windows", "lag_filter")
"""The kernels of :mod:`uavfdd.estimator.sensors`, which a sensor refit calls (minutes into a flight:
compiled there, they would stall the estimates for a second)."""
COMPILE_TIMEOUT_S = 1800.0
"""Host seconds the child compiling the kernels may take before it is given up (then they compile here)."""


def warm_up_estimator(settings: EstimatorSettings, alerts: AlertSettings | None = None, seconds: float = 1.5) -> int:
    """Run a throw-away estimator on ``seconds`` (s) of synthetic level flight (50 Hz), so that its
    compiled kernels are loaded (compiled first if the cache does not hold them).

    Returns the number of decisions taken (> 0 once the filters ran).
    """
    est = build_estimator(255, dataclasses.replace(settings, warmup_s=0.0), alerts)
    est.feed(Heartbeat(0.0, 255, 1, 3, True))
    v = max(20.0, settings.airspeed_floor * 2.0)
    n = int(seconds * 50)
    for k in range(1, n + 1):
        t = k / 50.0
        est.feed(Imu(t, 255, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0))
        est.feed(Attitude(t, 255, 0.0, 0.0, 0.0))
        if k % 5 == 0:
            est.feed(Airspeed(t, 255, v))
            est.feed(AngleOfAttack(t, 255, 0.0))
    est.flush()
    fit_lag(np.zeros(64), np.zeros(64), 0.1)  # the sensor refits' kernels (no refit comes in 1.5 s)
    lagged(np.zeros(4), 0.1, 0.3)
    return est.counters.epochs


def kernels_cached() -> bool | None:
    """True if numba's cache holds the online estimator's compiled kernels (:data:`ONLINE_KERNELS`) for
    this source, False if they must be compiled, None if that cannot be told (numba's cache internals
    changed)."""
    try:
        from ..estimator import kernel, sensors

        return all(bool(getattr(mod, name)._cache._cache_file._load_index())
                   for mod, names in ((kernel, ONLINE_KERNELS), (sensors, SENSOR_KERNELS)) for name in names)
    except Exception:  # noqa: BLE001 - private numba API: unknown is an answer
        return None


def compile_in_child(settings: EstimatorSettings, alerts: AlertSettings | None, stop: threading.Event,
                     timeout_s: float = COMPILE_TIMEOUT_S) -> str:
    """Compile the kernels into numba's cache in a child process (``python -m uavfdd.monitor.warm_up``).

    Returns "" when the child finished, else why not (stopped, timed out, failed)."""
    from ..ingest.process import child_env

    try:
        proc = subprocess.Popen([sys.executable, "-m", "uavfdd.monitor.warm_up"], stdin=subprocess.PIPE,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=child_env())
    except OSError as exc:
        return f"cannot start the compiling process: {exc}"
    assert proc.stdin is not None and proc.stderr is not None
    try:
        pickle.dump((settings, alerts), proc.stdin)
        proc.stdin.close()
    except OSError:
        pass  # it died already: its exit code says so below
    deadline = time.monotonic() + timeout_s
    while proc.poll() is None:
        if stop.is_set() or time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            return "stopped" if stop.is_set() else f"the compiling process took over {timeout_s:g} s"
        stop.wait(0.1)
    err = proc.stderr.read().decode("utf-8", errors="replace").strip()
    proc.stderr.close()
    if proc.returncode != 0:
        last = err.splitlines()[-1] if err else ""
        return f"the compiling process failed (exit code {proc.returncode}){': ' + last if last else ''}"
    return ""


class WarmUp:
    """Loads the estimator's kernels on its own thread (compiling them first in a child process when
    the cache is cold), saying so on ``notices``; :attr:`ready` is set when done (or stopped).

    ``stop``: the run's stop event (ends a compile in progress). ``queued()``: how many items wait in
    the monitor's queue, for the notices.
    """

    def __init__(self, settings: EstimatorSettings, alerts: AlertSettings | None, notices: NoticeBoard,
                 stop: threading.Event, queued: Any = None) -> None:
        self.settings = settings
        self.alerts = alerts
        self.notices = notices
        self.stop = stop
        self.queued = queued or (lambda: 0)
        self.ready = threading.Event()
        self.cold: bool | None = None
        """Whether the kernels had to be compiled (None: unknown)."""
        self.seconds = 0.0
        """Host seconds the warm-up took."""
        self.completed = False
        """The kernels were loaded (False if stopped first, or if the warm-up failed)."""
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="uavfdd-warm-up", daemon=True)
        self._thread.start()

    def join(self, timeout: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout)

    def _run(self) -> None:
        t0 = time.monotonic()
        try:
            cached = kernels_cached()
            self.cold = None if cached is None else not cached
            if cached is False:
                self._compile(t0)
            if not self.stop.is_set():
                warm_up_estimator(self.settings, self.alerts)
                self.completed = True
        except Exception as exc:  # noqa: BLE001 - the estimator then compiles on its first sample
            self.notices.post(Notice("compiling", f"estimator warm-up failed ({type(exc).__name__}: {exc}); "
                                     "the first estimates will be late", ERROR))
        finally:
            self.seconds = time.monotonic() - t0
            if self.cold and not self.stop.is_set():
                self.notices.post(Notice("compiling", f"estimator ready after {self.seconds:.1f} s; "
                                         f"estimating the {self.queued():,} queued items"))
            self.ready.set()

    def _compile(self, t0: float) -> None:
        self.notices.post(Notice("compiling", "compiling the estimator (first run only, ~20 s); "
                                 "telemetry is queued meanwhile, nothing is lost"))
        done = threading.Event()
        result: list[str] = []

        def child() -> None:
            result.append(compile_in_child(self.settings, self.alerts, self.stop))
            done.set()

        threading.Thread(target=child, name="uavfdd-compile", daemon=True).start()
        while not done.wait(1.0):
            self.notices.post(Notice("compiling", f"compiling the estimator, {time.monotonic() - t0:.0f} s "
                                     f"({self.queued():,} items queued)", ongoing=True))
        why = result[0] if result else ""
        if why and why != "stopped":
            self.notices.post(Notice("compiling", f"{why}; compiling in this process instead"))
        elif not why and kernels_cached() is False:
            self.notices.post(Notice("compiling", "numba could not cache the kernels (is its cache directory "
                                     "writable? NUMBA_CACHE_DIR sets it): compiling in this process too"))


def _child_main() -> None:
    """``python -m uavfdd.monitor.warm_up``: compile the kernels for the settings pickled on stdin."""
    settings, alerts = pickle.load(sys.stdin.buffer)
    warm_up_estimator(settings, alerts)


if __name__ == "__main__":
    _child_main()
