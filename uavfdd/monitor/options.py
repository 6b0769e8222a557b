"""The ``[monitor]`` settings table: how the pipeline itself runs (queue, pacing, console, threads)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class MonitorOptions:
    """``[monitor]`` table: the pipeline itself.

    ``queue_size``: items the queue between the ingest thread and the worker holds at most.
    ``drop_when_full``: ``None`` drops the oldest item on live links and waits (lossless) for logs.
    ``link_gap_s``: host seconds without telemetry from a vehicle before status says "link lost".
    ``statustext``: send raised and cleared alerts back on a live link as STATUSTEXT.
    ``console``, ``quiet``, ``progress``: alert and status lines, nothing but errors, a replay's progress bar.
    ``speed``: replay pace, vehicle seconds per wall second; ``fast`` ignores it (as fast as possible).
    ``batch``: items the worker takes from the queue at a time. ``join_timeout_s``: host seconds
    :meth:`~uavfdd.monitor.monitor.Monitor.stop` waits for each thread (and the ingest process).
    """

    queue_size: int = 4096
    drop_when_full: bool | None = None
    link_gap_s: float = 3.0
    statustext: bool = False
    console: bool = True
    quiet: bool = False
    progress: bool = True
    speed: float = 1.0
    fast: bool = False
    batch: int = 256
    join_timeout_s: float = 10.0
    mcap_thread: bool = True
    """On live links, write MCAP on its own thread so recording never delays an estimate."""
    warm_up: bool = True
    """On live links (and fast replays in a child process), run the estimator once on synthetic samples
    before the first real one, so loading its compiled kernels (a few hundred ms) does not delay the
    first real estimates (and overlaps the ingest process's start-up)."""
    ingest_process: bool = True
    """``fast`` replays of a log file decode it in a child process (:class:`~uavfdd.ingest.process.ProcessFeed`),
    so decoding and estimation overlap on two cores; False keeps the ingest thread."""

    def __post_init__(self) -> None:
        if not 1 <= self.queue_size <= 10_000_000:
            raise ValueError(f"[monitor].queue_size must be in 1..10000000, got {self.queue_size}")
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"[monitor].speed must be > 0, got {self.speed}")
        if not self.link_gap_s > 0:
            raise ValueError(f"[monitor].link_gap_s must be > 0, got {self.link_gap_s}")
        if self.batch < 1:
            raise ValueError(f"[monitor].batch must be >= 1, got {self.batch}")
