"""The main model: the all-channel DMAE and the rules of its decision.

Its fault hypothesis biases every air-data channel the vehicle has (Section III). Once per
air-data epoch it decides (eq. 26, Fig. 2), and then, where the method has the parts:

- ``heal``: a new fault that undoes the near misses of a missed onset is that fault's end: the
  model returns to no-fault from the fault filter's state moved onto the measurements;
- ``main_vanes_only`` (with an airspeed hypothesis beside it): a fault the airspeed alone explains
  is the airspeed hypothesis's to call, so the model returns to no-fault with the bias absorbed,
  keeping its fault priors fresh for the vanes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .core import Dmae, Verdict
from .counters import Tally
from .findings import significant
from .heal import HealMemory
from .mdf import onset_mdf
from .params import DmaeParams


@dataclass(frozen=True, slots=True)
class MainVerdict:
    """The main model's decision after its rules: ``fault`` is the hypothesis it holds now."""

    verdict: Verdict
    """What the DMAE decided (before the rules)."""
    fault: bool
    """The fault hypothesis holds (it won, and was neither healed nor absorbed)."""
    healed: bool
    p_nf: float
    p_af: float
    x: list[float]
    """The state the model holds now (the winner's; the no-fault filter's after a heal or absorb)."""


class MainModel:
    """The all-channel DMAE of one vehicle, with its heal memory and the airspeed-absorb rule."""

    def __init__(self, params: DmaeParams, z: float, floors: Sequence[float], heal: HealMemory | None,
                 calls_airspeed: bool, absorb_airspeed: bool, tally: Tally) -> None:
        """``calls_airspeed``: no airspeed hypothesis runs beside it, so its airspeed estimate is the
        one alerted on; ``absorb_airspeed``: the ``main_vanes_only`` rule."""
        self.dmae = Dmae(params)
        self.channels = params.fault_channels
        self.z = z
        self.floors = list(floors)
        self.heal = heal
        self.calls_airspeed = calls_airspeed
        self.absorb_airspeed = absorb_airspeed
        self.tally = tally
        self._y = np.zeros(6)
        self._m = np.zeros(6, dtype=np.bool_)
        self.reference: Callable[[float, float], bool] | None = None
        """Where it calls the airspeed: ``reference(f, σ_f)`` says whether a new airspeed bias is the
        sensor returning from an offset an independent reference holds (the wind triangle)."""

    def update(self, rows: Sequence[int], values: Sequence[float]) -> bool:
        """Measurement update with ``values`` of state rows ``rows`` (False on a numerical failure)."""
        y, m = self._y, self._m
        m.fill(False)
        for r, v in zip(rows, values, strict=True):
            y[r] = v
            m[r] = True
        return self.dmae.update(y, m)

    def fused(self, c: int, t: float) -> None:
        """Air-data channel ``c`` was just fused at ``t`` (for the heal memory)."""
        if self.heal is not None:
            self.heal.observe(c, t, self.dmae)

    def decide(self, t: float, idle: Callable[[int], bool]) -> MainVerdict:
        """Decide the epoch at ``t``; ``idle(c)``: channel ``c`` has no alert or candidacy running."""
        dm = self.dmae
        v = dm.decide()
        f, fs = v.f, v.f_sigma
        won = v.won
        healed = won and self.heal is not None and self._heal(t, f, fs, idle)
        absorbed = won and not healed and self.absorb_airspeed and self._airspeed_alone(f, fs, idle)
        if absorbed:
            dm.rearm(*dm.on_measurement({0: (f[0], fs[0])}))
            self.tally.add("airspeed_absorbed")
        if self.heal is not None:
            self.heal.commit(won)
        if healed or absorbed:  # the model is back at no-fault
            p_nf, p_af = dm.probabilities
            return MainVerdict(v, False, healed, p_nf, p_af, dm.nf_state()[0].tolist())
        return MainVerdict(v, won, False, v.p_nf, v.p_af, list(v.x))

    def _heal(self, t: float, f: list[float], fs: list[float], idle: Callable[[int], bool]) -> bool:
        """The new fault is the end of one the model missed: every channel it would make a candidate
        undoes that channel's near miss, and none of its channels is alerting. Then it returns to
        no-fault from the fault filter's state moved onto the measurements."""
        heal = self.heal
        assert heal is not None
        chans = [c for c in self.channels if c > 0 or self.calls_airspeed]
        sig = [c for c in chans if significant(f[c], fs[c], self.z, self.floors[c])]
        if not sig or not all(idle(c) for c in chans) or not all(self._undoes(c, f[c], fs[c], t) for c in sig):
            return False
        self.dmae.rearm(*self.dmae.on_measurement({c: (f[c], fs[c]) for c in sig}))
        for c in sig:
            heal.forget(c)
        self.tally.add("heals")
        return True

    def _undoes(self, c: int, f: float, fs: float, t: float) -> bool:
        """Channel ``c``'s new fault undoes its near miss, or (the airspeed, where it calls it) the
        reference says the reading returns."""
        assert self.heal is not None
        if self.heal.undoes(c, f, fs, t):
            return True
        return c == 0 and self.calls_airspeed and self.reference is not None and self.reference(f, fs)

    def _airspeed_alone(self, f: list[float], fs: list[float], idle: Callable[[int], bool]) -> bool:
        """The fault is an airspeed bias alone: significant on the airspeed, on no vane, and no vane alerting."""
        z, fl = self.z, self.floors
        return significant(f[0], fs[0], z, fl[0]) and all(
            not significant(f[c], fs[c], z, fl[c]) and idle(c) for c in self.channels if c > 0)

    def mdf(self, innovation_var: Sequence[float]) -> list[float]:
        """Its minimum detectable fault per channel (:func:`~uavfdd.estimator.mdf.onset_mdf`)."""
        return onset_mdf(innovation_var, self.dmae.params, self.channels, self.floors)

    def nf_state(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Its no-fault filter's state, covariance (views) and time: where another model returns to."""
        x, P = self.dmae.nf_state()
        return x, P, self.dmae.t
