"""Checks that settings dataclasses run in ``__post_init__``, with messages that name ``[table].field``.

Settings are validated where they are built, so a value from the environment, a file or the command
line meets the same checks (README, "Settings"): every number finite, each in its range.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any


def _numbers(value: Any) -> tuple[Any, ...]:
    return value if isinstance(value, (tuple, list)) else (value,)


def finite(obj: Any, table: str) -> None:
    """Every number of the dataclass ``obj`` (tuples included) is finite."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        for x in _numbers(v):
            if isinstance(x, (int, float)) and not isinstance(x, bool) and not math.isfinite(x):
                raise ValueError(f"[{table}].{f.name} must be finite, got {v!r}")


def positive(obj: Any, table: str, *names: str) -> None:
    """Each named field is > 0 (and not NaN)."""
    for name in names:
        v = getattr(obj, name)
        if not v > 0:
            raise ValueError(f"[{table}].{name} must be > 0, got {v!r}")


def non_negative(obj: Any, table: str, *names: str) -> None:
    """Each named field is >= 0 (and not NaN)."""
    for name in names:
        v = getattr(obj, name)
        if not v >= 0:
            raise ValueError(f"[{table}].{name} must be >= 0, got {v!r}")


def within(obj: Any, table: str, name: str, lo: float, hi: float) -> None:
    """The named field (None allowed if the field may be None) is in ``[lo, hi]``."""
    v = getattr(obj, name)
    if v is not None and not lo <= v <= hi:
        raise ValueError(f"[{table}].{name} must be within {lo:g}..{hi:g}, got {v!r}")
