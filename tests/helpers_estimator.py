"""Estimator settings for tests: a part's name given as False leaves that part of the method out."""

from __future__ import annotations

from typing import Any

from uavfdd.estimator.methods import PARTS
from uavfdd.estimator.settings import EstimatorSettings


def estimator_settings(**kw: Any) -> EstimatorSettings:
    """``EstimatorSettings(**kw)``, where ``heal=False`` (any part's name) becomes ``without=("heal",)``
    and ``heal=True`` keeps the method's part."""
    switches = {p: kw.pop(p) for p in PARTS if isinstance(kw.get(p), bool)}
    return EstimatorSettings(without=tuple(p for p, on in switches.items() if not on), **kw)
