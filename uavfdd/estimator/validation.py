"""Checks every settings dataclass of the estimator runs in ``__post_init__``: each message names
``[table].field`` and the value, so a bad config file or environment variable says what to fix."""

from __future__ import annotations

import math
from dataclasses import fields


def check_finite(obj: object, table: str) -> None:
    """Every number of a settings dataclass (and of its tuples) finite."""
    for f in fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        values = v if isinstance(v, tuple) else (v,)
        for x in values:
            if isinstance(x, (int, float)) and not isinstance(x, bool) and not math.isfinite(x):
                raise ValueError(f"[{table}].{f.name} must be finite, got {v!r}")


def check_positive(obj: object, table: str, *names: str) -> None:
    """The named settings > 0."""
    for name in names:
        if not getattr(obj, name) > 0:
            raise ValueError(f"[{table}].{name} must be > 0, got {getattr(obj, name)!r}")


def check_nonnegative(obj: object, table: str, *names: str) -> None:
    """The named settings >= 0."""
    for name in names:
        if not getattr(obj, name) >= 0:
            raise ValueError(f"[{table}].{name} must be >= 0, got {getattr(obj, name)!r}")
