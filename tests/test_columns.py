"""The flat-buffer history the refits read (:class:`uavfdd.estimator.columns.Columns`), against a
deque doing the same by hand."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from uavfdd.estimator.columns import Columns


def test_keep_holds_the_newest_rows_oldest_first() -> None:
    c = Columns(2, keep=4)
    for k in range(11):  # past two compactions of the buffers
        c.append(float(k), -float(k))
    assert len(c) == 4
    assert c.view(0).tolist() == [7.0, 8.0, 9.0, 10.0]
    assert c.view(1).tolist() == [-7.0, -8.0, -9.0, -10.0]
    assert c.first(0) == 7.0 and c.last(1) == -10.0


def test_random_appends_and_forgets_match_a_deque() -> None:
    """2,000 random operations (seed fixed): every view equals the deque's rows."""
    rng = np.random.default_rng(3)
    c, ref = Columns(3, keep=50), deque(maxlen=50)
    for step in range(2000):
        if rng.random() < 0.8:
            row = tuple(rng.standard_normal(3))
            c.append(*row)
            ref.append(row)
        else:
            n = int(rng.integers(0, 8))
            c.forget(n)
            for _ in range(min(n, len(ref))):
                ref.popleft()
        assert len(c) == len(ref)
        if step % 50 == 0 or not ref:
            for i in range(3):
                assert c.view(i).tolist() == [r[i] for r in ref]
    c.clear()
    assert len(c) == 0 and c.view(0).size == 0


def test_a_view_shares_the_buffer_and_stays_a_snapshot_across_appends() -> None:
    """A refit reads the rows without a copy (the view is the buffer's memory); a view held while rows
    come (or go) keeps what it saw, and the columns go on together, never raising."""
    c = Columns(2, keep=60)
    for k in range(50):
        c.append(float(k), 2.0 * k)
    v = c.view(0)
    assert np.shares_memory(v, np.frombuffer(c._cols[0], dtype=float))
    for k in range(50, 200):  # grows past keep: forgets and gives memory back while v is held
        c.append(float(k), 2.0 * k)
    assert v.tolist() == [float(k) for k in range(50)]
    assert c.view(0).tolist() == [float(k) for k in range(140, 200)]
    assert c.view(1).tolist() == [2.0 * k for k in range(140, 200)]
    c.clear()
    assert v[-1] == 49.0 and len(c) == 0


def test_forget_older_keeps_the_span_before_a_time() -> None:
    """Rows whose time (column 0) is more than ``span`` before ``t`` go; one exactly ``span`` before stays."""
    c = Columns(2)
    for k in range(100):
        c.append(float(k), -float(k))
    c.forget_older(99.0, 10.0)
    assert c.view(0).tolist() == [float(k) for k in range(89, 100)]
    assert c.view(1).tolist() == [-float(k) for k in range(89, 100)]
    c.forget_older(500.0, 10.0)  # all of them older: none left, and no error
    assert len(c) == 0


def test_a_bad_row_changes_nothing() -> None:
    c = Columns(3)
    c.append(1.0, 2.0, 3.0)
    with pytest.raises(ValueError):
        c.append(1.0, 2.0)
    with pytest.raises(TypeError):
        c.append(4.0, None, 6.0)  # type: ignore[arg-type]
    assert len(c) == 1 and [c.view(i).tolist() for i in range(3)] == [[1.0], [2.0], [3.0]]
