"""Recent rows of a few float columns in flat buffers, which a refit reads as arrays without a copy.

The checks that refit from a history (a sensor's readings, the sag check's residuals, the altimeter
check's GNSS samples) append one row per sample and read whole columns now and then. A deque of
Python floats or tuples costs most at the read: 3,000 floats scattered in memory took 0.2–0.7 ms to
become an array, three of them per sensor refit, where a view of a flat buffer costs nothing.
"""

from __future__ import annotations

from array import array

import numpy as np


class Columns:
    """Rows of ``width`` floats, oldest first; ``keep``: at most this many rows are kept (None: all
    until :meth:`forget`).

    A :meth:`view` shares the buffer's memory. A buffer that a view still holds cannot grow in
    place, so the rows then go on in a copy and the view keeps what it saw: a view is a snapshot,
    never an error, and the columns never part (every change is to all of them or to none)."""

    def __init__(self, width: int, keep: int | None = None) -> None:
        self.keep = keep
        self._cols = [array("d") for _ in range(width)]
        self._k = 0  # the first row kept

    def __len__(self) -> int:
        return len(self._cols[0]) - self._k

    def append(self, *row: float) -> None:
        """One row (``width`` values); the oldest goes where more than ``keep`` would be kept."""
        cols = self._cols
        if len(row) != len(cols):
            raise ValueError(f"a row of {len(cols)} values expected, got {len(row)}")
        values = [float(v) for v in row]  # a value that is no number fails here, before any column grows
        for i, v in enumerate(values):
            try:
                cols[i].append(v)
            except BufferError:  # a view holds this buffer: the rows go on in a copy
                cols[i] = array("d", cols[i])
                cols[i].append(v)
        if self.keep is not None and len(self) > self.keep:
            self.forget(len(self) - self.keep)

    def forget(self, n: int) -> None:
        """Forget the ``n`` oldest rows (their memory is given back now and then, not at each call)."""
        self._k += min(max(n, 0), len(self))
        if self._k > len(self._cols[0]) // 2:  # new buffers of the rows kept: a view keeps the old ones
            self._cols = [c[self._k:] for c in self._cols]
            self._k = 0

    def forget_older(self, t: float, span: float) -> None:
        """Forget the oldest rows while column 0 (a time) is more than ``span`` before ``t``."""
        c0, k = self._cols[0], self._k
        n = len(c0)
        while k < n and t - c0[k] > span:
            k += 1
        self.forget(k - self._k)

    def clear(self) -> None:
        self._cols = [array("d") for _ in self._cols]
        self._k = 0

    def view(self, i: int) -> np.ndarray:
        """Column ``i``'s rows, oldest first, sharing the buffer's memory (see the class docstring)."""
        return np.frombuffer(self._cols[i], dtype=float)[self._k:]

    def first(self, i: int) -> float:
        """Column ``i`` of the oldest row (the rows must not be empty)."""
        return self._cols[i][self._k]

    def last(self, i: int) -> float:
        """Column ``i`` of the newest row (the rows must not be empty)."""
        return self._cols[i][-1]
