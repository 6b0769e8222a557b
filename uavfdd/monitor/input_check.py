"""Whether a replayed log held anything the monitor could use, and if not, what to tell the user.

A log that is not MAVLink (an empty file, random bytes named ``.tlog``, text named ``.bin``) decodes
to nothing; the replay then fails (exit code 2) with a message that says so, instead of reporting
"0 samples" as a success.
"""

from __future__ import annotations

import os
from typing import Any

from .summary import damage_line

JUNK_FRACTION = 0.9
"""A log whose bytes are at least this fraction junk, with fewer than :data:`FEW_FRAMES` frames, is
not MAVLink (random bytes decode to a stray frame now and then)."""
FEW_FRAMES = 10


def unusable_input(path: str, ingest: dict[str, Any], samples: int) -> str:
    """Why the log at ``path`` gave the monitor nothing to work on ("" if it did), from its ingest
    statistics (``ingest``: :meth:`~uavfdd.ingest.IngestStats.as_dict`) and the samples taken."""
    counters = ingest.get("counters") or {}
    frames = int(counters.get("frames") or 0)
    try:
        size = os.path.getsize(path)
    except OSError:
        size = -1
    damage = damage_line(counters)
    detail = f" ({damage})" if damage else ""
    if size == 0:
        return f"{path} is empty: nothing to replay"
    junk = int(counters.get("junk_bytes") or 0)
    if frames == 0 or (size > 0 and junk >= JUNK_FRACTION * size and frames < FEW_FRAMES):
        return (f"{path} is not a MAVLink log: {frames} MAVLink frame(s) or DataFlash record(s) in its "
                f"{max(size, 0):,} bytes{detail}")
    if samples == 0:
        names = ", ".join(sorted(ingest.get("per_message") or {})[:8])
        return (f"{path} holds no telemetry the monitor uses: {frames:,} frames ({names}), but no heartbeat, "
                f"IMU, attitude or air data{detail}")
    return ""
