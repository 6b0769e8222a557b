"""Live monitor: the pipeline behind ``uavfdd monitor``, ``uavfdd replay`` and ``uavfdd demo``.

See :mod:`uavfdd.monitor.pipeline` for the design and :mod:`uavfdd.monitor.demo` for the demo.
"""

from .feed import DropOldestQueue
from .pipeline import (
    Monitor,
    MonitorOptions,
    MonitorSettings,
    default_mcap_path,
    load_settings,
    mcap_enabled,
    run_monitor,
    run_pipeline,
    run_replay,
)
from .summary import Summary, print_summary

__all__ = [
    "DropOldestQueue",
    "Monitor",
    "MonitorOptions",
    "MonitorSettings",
    "Summary",
    "default_mcap_path",
    "load_settings",
    "mcap_enabled",
    "print_summary",
    "run_monitor",
    "run_pipeline",
    "run_replay",
]
