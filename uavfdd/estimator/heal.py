"""Heal memory: the end of a fault a model missed is no new fault.

A model that missed a fault's onset absorbed the bias into its state, so when the sensor heals it
sees a step of the opposite sign — a new fault, which nothing later tells apart from a real one.
Each model keeps, per channel, its latest *near miss*: a no-fault innovation of at least ``k`` σ
while the no-fault hypothesis held after the warm-up. A new fault estimate that undoes it
(opposite sign, within 3σ of its size, within ``memory_s``) is the end of that fault: the model
returns to no-fault instead of raising (README, "The method": healing).

Pure functions below (tuples in, tuples out); :class:`HealMemory` holds one model's near misses.
"""

from __future__ import annotations

import math

from .core import Dmae
from .settings import HealSettings

NearMiss = tuple[float, float, float]
"""``(t, γ, S)``: time (s), no-fault innovation and its variance of one channel."""


def near_miss(t: float, gamma: float, S: float, watching: bool, k: float, prev: NearMiss | None) -> NearMiss | None:
    """``(t, γ, S)`` if the innovation is at least ``k`` σ while the model watches for onsets (no-fault
    hypothesis holding, warm-up over: :attr:`Dmae.watching`), else ``prev``."""
    if watching and S > 0.0 and gamma * gamma >= k * k * S:
        return (t, gamma, S)
    return prev


def undoes(near: NearMiss | None, f: float, sf: float, t: float, memory_s: float) -> bool:
    """A new fault estimate ``f ± sf`` at ``t`` undoes the near miss: opposite sign, within 3σ of its size."""
    if near is None or t - near[0] > memory_s:
        return False
    g, S = near[1], near[2]
    return g * f < 0.0 and abs(g + f) <= 3.0 * math.sqrt(S + sf * sf)


def kept_near(near: NearMiss | None, new: NearMiss | None, won: bool) -> NearMiss | None:
    """The near miss to remember after a decision: the epoch's own, if the decision missed it (a caught
    onset is none), else the one before."""
    return new if new is not None and not won else near


class HealMemory:
    """One model's near misses, per channel: the one remembered, and the one of the epoch being decided."""

    def __init__(self, settings: HealSettings, n_channels: int = 3) -> None:
        self.settings = settings
        self.near: list[NearMiss | None] = [None] * n_channels
        self._new: list[NearMiss | None] = [None] * n_channels

    def observe(self, c: int, t: float, model: Dmae, row: int | None = None) -> None:
        """After ``model`` fused channel ``c`` (its row ``row``, default ``c``) at ``t``: note a near miss."""
        g, S = model.nf_innovation(c if row is None else row)
        self._new[c] = near_miss(t, g, S, model.watching, self.settings.k, self._new[c])

    def undoes(self, c: int, f: float, sf: float, t: float) -> bool:
        """Is the fault estimate ``f ± sf`` of channel ``c`` the end of the fault its near miss began?"""
        return undoes(self.near[c], f, sf, t, self.settings.memory_s)

    def forget(self, c: int) -> None:
        """Channel ``c``'s fault has ended (healed): its near miss is spent."""
        self.near[c] = None

    def commit(self, won: bool) -> None:
        """The epoch is decided (``won``: the fault hypothesis won it): keep what :func:`kept_near` keeps."""
        self.near = [kept_near(n, new, won) for n, new in zip(self.near, self._new, strict=True)]
        self._new = [None] * len(self._new)
