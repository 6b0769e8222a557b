"""The ``[monitor]`` settings table: how the pipeline itself runs (queue, pacing, console, threads)."""

from __future__ import annotations

from dataclasses import dataclass

from .. import checks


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
    ``wait_timeout_s``: host seconds a live link waits for the vehicle's first heartbeat before the run
    fails (None: until stopped). ``warm_up_queue_size``: items the queue may hold while the estimator's
    kernels load or compile (at least ``queue_size``), so that a live link loses nothing meanwhile.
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
    link_process: bool = True
    """A live link named by its connection string is read and decoded in a child process
    (:class:`~uavfdd.monitor.link_process.LinkProcess`), so decoding and estimating run on two cores;
    False reads it on the ingest thread."""
    wait_timeout_s: float | None = None
    warm_up_queue_size: int = 1_000_000

    def __post_init__(self) -> None:
        t = "monitor"
        checks.finite(self, t)
        checks.within(self, t, "queue_size", 1, 10_000_000)
        checks.within(self, t, "warm_up_queue_size", 1, 100_000_000)
        checks.positive(self, t, "speed", "link_gap_s", "batch", "join_timeout_s")
        if self.wait_timeout_s is not None:
            checks.positive(self, t, "wait_timeout_s")
