"""The airspeed hypothesis: a second DMAE whose fault model biases the airspeed alone.

On vehicles with vanes the all-channel model pays every vane's fault prior at an airspeed step's
onset, and so misses steps a vane-less vehicle catches. This model is fed the IMU, attitude and
airspeed but not the vanes; an airspeed step pays only the airspeed prior. It steps once per
airspeed sample (one time update over the interval, the input linear across it) and decides once
per airspeed sample; the airspeed is its to call (README, "The method").

- A win with a bias of at least ``max(z σ, floor)`` is an airspeed ``bias`` finding, held until its
  next decision;
- a win without such a bias for ``rearm_s`` is a gust it took for a step: without the vanes its
  fault filter can never tell the two apart later and would hold on, so it returns to no-fault
  from the main model's no-fault state;
- with ``heal``, a win that undoes its near miss is the end of a step it missed; so is one that an
  independent reference says returns the reading to where it belongs (``reference``: the wind
  triangle, :meth:`~uavfdd.estimator.drift.DriftCheck.ends_offset`).

When it lets go of a bias it held, or heals one, it says by how much (:attr:`AirspeedVerdict.release`),
so the drift check can let go too.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from .core import Dmae
from .counters import Tally
from .findings import Finding, significant
from .heal import HealMemory
from .mdf import onset_mdf
from .params import DmaeParams
from .settings import AirspeedHypothesisSettings


@dataclass(frozen=True, slots=True)
class AirspeedVerdict:
    """What the airspeed hypothesis says at a decision of the coordinator."""

    x: float
    """Its airspeed (m/s) at its last decision."""
    f: float
    """Its airspeed bias estimate and σ (m/s) at its last decision (NaN before the first)."""
    f_sigma: float
    p_fault: float
    """Its ``p_af`` now."""
    finding: Finding | None
    """Its airspeed finding, held between its decisions."""
    release: float | None
    """The square of a bias it let go of or healed at this decision (m²/s²), else None."""


class AirspeedHypothesis:
    """The airspeed-only DMAE of one vehicle with vanes (made at each estimator start)."""

    def __init__(self, params: DmaeParams, settings: AirspeedHypothesisSettings, z: float,
                 heal: HealMemory | None, tally: Tally) -> None:
        self.dmae = Dmae(params)
        self.settings = settings
        self.z = z
        self.heal = heal
        self.tally = tally
        self._steps: list[tuple[float, np.ndarray, np.ndarray]] = []  # (Δt, u₀, u₁) since its last time update
        self._dt = 0.0
        self._since = math.nan  # since when it wins without a significant bias
        self._won = False
        self._new = False  # an airspeed sample since its last decision
        self._finding: Finding | None = None
        self._y = np.zeros(6)
        self._m = np.zeros(6, dtype=np.bool_)
        self.reference: Callable[[float, float], bool] | None = None
        """``reference(f, σ_f)``: is a new airspeed bias the sensor returning from an offset an
        independent reference holds? (None without one.)"""

    def reset(self, x0: np.ndarray, t: float) -> None:
        self.dmae.reset(x0, t)
        self._steps.clear()
        self._dt = 0.0

    # ---- time and measurement updates ----------------------------------------------------------
    def follow(self, dt: float, u0: np.ndarray, u1: np.ndarray) -> bool:
        """The main model integrated ``dt`` with the input from ``u0`` to ``u1``: note it, and integrate
        on its own past ``max_dt_s`` (a stuck or silent pitot). False on a numerical failure."""
        self._steps.append((dt, u0, u1))
        self._dt += dt
        return self._dt <= self.settings.max_dt_s or self._predict()

    def _predict(self) -> bool:
        """One time update over the steps since its last one, with their mean input (the trapezoid's
        over every step): the integral of the input the main model was given. The line from the first
        step's start to the last step's end missed what the input did in between, which on an
        airframe whose accelerations jump from sample to sample (a real SITL one's) is not small."""
        if not self._steps:
            return True
        dt = self._dt
        u = sum(h * (a + b) for h, a, b in self._steps) * (0.5 / dt) if dt > 0 else self._steps[-1][2]
        self._steps.clear()
        self._dt = 0.0
        return self.dmae.predict(u, dt, u)

    def step(self, t: float, latest: Mapping[int, tuple[float, float]],
             angles: tuple[float, float] | None = None) -> bool:
        """At an airspeed sample: one time update over the interval since its last step (one air-data
        epoch, 0.1 s at 10 Hz), then the airspeed with the latest attitude if it is within
        ``attitude_s``. A fifth of the cost of following every IMU sample; what it leaves out (the
        IMU noise and how the manoeuvre inside one epoch couples with the state; the input's mean it
        takes, :meth:`_predict`) moves V by millimetres per second against
        0.35 m/s of airspeed noise. ``angles``: the main model's no-fault α, β, which this model
        takes over before it predicts (it observes neither, and integrated freely they drift: 0.5° to
        27° in 1 s in a real autopilot's turn). False on a numerical failure."""
        if angles is not None:
            self.dmae.pin_angles(*angles)
        if not self._predict():
            return False
        y, m = self._y, self._m
        m[:] = False
        y[0] = latest[0][1]
        m[0] = True
        att = latest.get(3)
        if att is not None and abs(t - att[0]) <= self.settings.attitude_s:
            for r in (3, 4, 5):
                y[r] = latest[r][1]
                m[r] = True
        self._new = True
        if not self.dmae.update(y, m):
            return False
        if self.heal is not None:
            self.heal.observe(0, t, self.dmae)
        return True

    # ---- decision -------------------------------------------------------------------------------
    def verdict(self, t: float, main_nf: Callable[[], tuple[np.ndarray, np.ndarray, float]],
                idle: Callable[[int], bool]) -> AirspeedVerdict:
        """Its say at the coordinator's decision at ``t``: it decides if an airspeed sample came since
        its last decision, else its last verdict holds. ``main_nf()``: the main model's no-fault
        state, covariance and time (to return to after a gust); ``idle(0)``: no airspeed alert or
        candidacy is running."""
        release = None
        if self._new:
            self._new = False
            release = self._decide(t, main_nf, idle)
        x, f, fs = self.dmae.last_output(0)
        return AirspeedVerdict(x, f, fs, self.dmae.probabilities[1], self._finding, release)

    def _decide(self, t: float, main_nf: Callable[[], tuple[np.ndarray, np.ndarray, float]],
                idle: Callable[[int], bool]) -> float | None:
        dv = self.dmae
        v = dv.decide()
        fv, sv = v.f[0], v.f_sigma[0]
        won = v.log_odds > 0.0
        if won and not self._won:
            self.tally.add("airspeed_onsets")
        self._won = won
        held, self._finding = self._finding, None
        release = None
        if not won:
            self._since = math.nan
            if held is not None:  # it saw the step end: so must the drift check
                release = held.bias ** 2
        elif not significant(fv, sv, self.z, self.settings.floor):
            if math.isnan(self._since):
                self._since = t
            elif t - self._since >= self.settings.rearm_s:
                self.rearm(*main_nf())
                self.tally.add("airspeed_rearms")
        elif idle(0) and self._ends_missed(t, fv, sv):
            self.rearm(*dv.on_measurement({0: (fv, sv)}), None)  # the end of a step it missed
            if self.heal is not None:
                self.heal.forget(0)
            release = fv * fv
        else:
            self._since = math.nan
            self._finding = Finding(0, "bias", fv, sv)
        if self.heal is not None:
            self.heal.commit(won)
        return release

    @property
    def winning(self) -> bool:
        """Its fault hypothesis won its last decision."""
        return self._won

    def _ends_missed(self, t: float, f: float, sf: float) -> bool:
        """The new bias ``f ± sf`` is the end of a fault it missed: it undoes its near miss (counted as
        ``heals``), or the reference says the reading returns (``reference_heals``)."""
        if self.heal is not None and self.heal.undoes(0, f, sf, t):
            self.tally.add("heals")
            return True
        if self.reference is not None and self.reference(f, sf):
            self.tally.add("reference_heals")
            return True
        return False

    def rearm(self, x: np.ndarray, P: np.ndarray, t: float | None) -> None:
        """Back to no-fault from ``(x, P)`` (at time ``t``: the main filter's, whose time it then keeps)."""
        self.dmae.rearm(x, P, t)
        if t is not None:
            self._steps.clear()  # both now at the main filter's time
            self._dt = 0.0
        self._since = math.nan
        self._won = False
        self._finding = None  # what it held is spent: the coordinator must not see it again

    def mdf(self) -> float:
        """Its minimum detectable airspeed fault (m/s; NaN before its first airspeed update)."""
        S = [self.dmae.nf_innovation(0)[1], 0.0, 0.0]
        return onset_mdf(S, self.dmae.params, (0,), [self.settings.floor, 0.0, 0.0])[0]
