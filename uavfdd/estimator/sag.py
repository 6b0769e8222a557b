"""The sag check: an airspeed that falls away from the kinematic model within seconds (README,
"Physical failures").

A pitot whose ram port blocks with the drain open bleeds toward static pressure: the reading sags
by metres per second over a few seconds (the time constant of the line), too slowly for the DMAE's
step onset and too fast for the wind triangle (:mod:`.drift`), which needs tens of seconds. The
check watches the airspeed's residual against the model's open-loop prediction lagged like the
sensor, ``r = y − ℓ`` (:mod:`uavfdd.estimator.sensors`), smoothed over ``smooth`` readings. Its drop
over a window of ``W`` seconds, ``D_W = r̄_now − r̄_{now−W}``, is what the IMU cannot explain.

**The bar is measured on the vehicle, not assumed.** The turbulence the IMU does not see and the
model's own errors move ``r`` in ways no white-noise or random-walk model describes (on a real
Citation II and in simulated light turbulence the learner's short-lag random walk predicts a 4 s
drop σ of 0.11 and 0.32 m/s where the drops have 0.18 and 0.52 m/s): so the spread of ``D_W`` is
measured from the flight itself over every ``W``-second drop of the readings that could teach (no
alert on the airspeed, not frozen) over the last ``history_s``: the larger of their robust σ
(:func:`drop_scale`) and the σ that puts their 99th percentile where a normal distribution has it
(:func:`tail_scale`). The drops of a real SITL loiter have heavier tails than a normal
distribution's (the largest healthy drop 5–7 robust σ), and against the robust σ alone a −2.7 m/s
healthy drop came within 0.13 m/s of the bar; the tails of the simulator's drops are normal. A sag
is a drop ``D_W ≤ −max(k σ_W, floor)`` in any window, once ``min_history_s`` of readings are in,
**of the reading itself as well**: a blocked pitot reads low while the aircraft flies on; where the
reading holds and only the model moves (a manoeuvre the model gets wrong: 3.4 m/s in 3 s on a
simulated vehicle without vanes, against a measured σ of 0.44 m/s), the fault, if any, is the model's.

**Named by its shape.** A drop whose 10–90 % rise is no longer than a step's through the smoothing
and the sensor's lag (``step_rise_s + 2.2 τ``) is a step (``bias``); one spread over longer is a
``blockage``.

**Held while the reading stays down.** From the detection on, the finding is the displacement
since the level before the drop, held while it is nearer the drop than none (as an onset,
:func:`~uavfdd.estimator.onset.persists`), for at most ``hold_s``: the model's open-loop prediction
drifts over tens of seconds (metres per second in 40 s on a simulated vehicle without vanes);
past that only while the wind triangle holds an offset of the same sign (``confirms``), and the
finding is then the drop as found, not the drifted displacement. When the reading comes back, a new
airspeed bias that undoes the sag it held (:meth:`SagCheck.ends_offset`) is the sensor returning, not
a new fault.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterator

import numpy as np

from .columns import Columns
from .findings import Finding
from .onset import persists
from .periodic import Periodic
from .sensors import MAD_TO_SIGMA
from .settings import SagSettings


def _drops(t: np.ndarray, r: np.ndarray, lag: int, window_s: float) -> np.ndarray | None:
    """The drops ``D_k = r_k − r_{k−lag}`` of a smoothed residual ``r`` at times ``t`` (s), over the pairs
    no more than ``1.5 window_s`` apart (a gap in the readings is no drop); None with fewer than 20."""
    if r.size <= lag:
        return None
    d = r[lag:] - r[:-lag]
    ok = (t[lag:] - t[:-lag]) <= 1.5 * window_s
    d = d[ok & np.isfinite(d)]
    return d if d.size >= 20 else None


def drop_scale(t: np.ndarray, r: np.ndarray, lag: int, window_s: float) -> float:
    """Robust σ (``median|D| / 0.6745``) of the drops of :func:`_drops`; NaN with fewer than 20 pairs."""
    return _robust_sigma(_drops(t, r, lag, window_s))


def _robust_sigma(d: np.ndarray | None) -> float:
    return math.nan if d is None else float(np.median(np.abs(d)) * MAD_TO_SIGMA)


def _lag(window_s: float, dt: float) -> int:
    """Readings a window spans at the median spacing ``dt`` (s), at least 1."""
    return max(int(round(window_s / dt)), 1)


TAIL_Q = 0.99
"""The drops' quantile :func:`tail_scale` matches; a normal distribution puts it at ``TAIL_Z σ``."""
TAIL_Z = 2.5758293035489
"""The standard normal's two-sided 99 % point."""


def tail_scale(t: np.ndarray, r: np.ndarray, lag: int, window_s: float) -> float:
    """The σ of a normal distribution with the same 99th percentile of ``|D|`` as the drops of
    :func:`_drops`: ``q₉₉(|D|) / 2.576``. Where the drops are normal it is the robust σ; where their
    tails are heavier it is larger (on a real SITL loiter 1.3–2.2 times the robust σ, the largest
    healthy drop 5–7 robust σ). NaN with fewer than 20 pairs."""
    return tail_sigma(_drops(t, r, lag, window_s))


def tail_sigma(d: np.ndarray | None) -> float:
    """The σ of a normal distribution with the 99th percentile of ``|d|`` (NaN for None)."""
    return math.nan if d is None else float(np.quantile(np.abs(d), TAIL_Q)) / TAIL_Z


STALE_S = 1.0
"""s: a sag is let go of when its latest reading is older than this (the reading stopped coming)."""
RETURNING_S = 5.0
"""s: a sag let go of because its reading came back: a new bias that undoes it this soon is that return
(the models see the step a few decisions after the smoothed reading does)."""


class SagCheck:
    """One vehicle's airspeed residual history, the drop scales measured from it, and a sag it holds."""

    def __init__(self, settings: SagSettings, phase: float = 0.0) -> None:
        """``phase``: the vehicle's share of a refit period (:func:`.periodic.phase_of`)."""
        self.settings = settings
        s = settings
        self._raw: deque[tuple[float, float]] = deque(maxlen=s.smooth)
        self._recent: deque[tuple[float, float, float]] = deque()
        """(t, r̄, ȳ) of every reading of the last windows, for the test (ȳ: the reading smoothed alike)."""
        self._hist = Columns(2)
        """(t, r̄) of the readings that may teach, over ``history_s``, for the scales (flat buffers: a
        refit reads them without a copy: 0.46 → 0.19 ms per refit of 3,000 readings)."""
        self.scales: dict[float, tuple[int, float]] = {}
        """Per window (s): the readings it spans and the scale of its drops (m/s), the larger of their
        robust σ and their tail-matched σ (:func:`tail_scale`)."""
        self._robust: dict[float, float] = {}
        """Per window (s): the robust σ of its drops alone (m/s), for the moves that let an alert go."""
        self._early = math.nan
        """m/s: the shortest window's provisional scale (robust σ) while the history is under ``min_history_s``."""
        self._span = 0.0
        """s: the span of the history at the last refit."""
        self._refits = Periodic(s.refit_s, phase)
        self.due: float | None = None
        """Since when a refit of the scales is due (None: none is)."""
        self._payload: dict[str, object] | None = None
        self._t_busy = -math.inf
        """When the airspeed last had an alert or candidacy the sag check did not make."""
        self._held: tuple[float, float, float, str, float] | None = None
        """(t of the level before, the level, the deepest drop in the longest window after it was found,
        kind, its 10–90 % rise in s) of the sag held, from its detection at ``_t_found``."""
        self._t_found = math.nan
        self._released: tuple[float, float, float, float] | None = None
        """(when, the drop, its σ, how long it is remembered) of the sag last let go of."""
        self.came_back: float | None = None
        """m/s: the drop of a sag let go of at the last :meth:`finding` because the reading came back
        up (None: none did): the fault it stood for has ended, for every check that held it too."""
        self._left: tuple[float, float, float] | None = None
        """(when, the move, the offset it left) of the reading leaving another part's alert (:meth:`left`)."""

    def restart(self) -> None:
        """The estimator restarted: the model's prediction starts anew (the scales stay)."""
        self._raw.clear()
        self._recent.clear()
        self._held = None
        self._released = None
        self.came_back = None
        self._left = None
        self._t_busy = -math.inf

    def note(self, t: float, r: float, use: bool, y: float | None = None) -> None:
        """A new airspeed reading ``y`` (m/s; ``r`` where not given) and its residual ``r`` (m/s) at
        ``t``; ``use``: it may teach the scales."""
        s = self.settings
        hist = self._hist
        if len(hist) and t < hist.last(0):  # time went back (a reboot): a new history, refit anew
            hist.clear()
            self._recent.clear()
            self._refits.reset()
        self._raw.append((r, r if y is None else y))
        if len(self._raw) < s.smooth:
            return
        rb = sum(v[0] for v in self._raw) / s.smooth
        yb = sum(v[1] for v in self._raw) / s.smooth
        rec = self._recent
        rec.append((t, rb, yb))
        horizon = max(s.windows_s) * 1.5
        while t - rec[0][0] > horizon:
            rec.popleft()
        if use:
            hist.append(t, rb)
            hist.forget_older(t, s.history_s)
        if self._refits.tick(t):
            self.due = t

    def refit(self) -> None:
        """Measure the drop scales from the history now (0.2 ms for 5 minutes of 10 Hz readings: the
        coordinator calls it between epochs once :attr:`due`)."""
        self.due = None
        self._payload = None
        t, r = self._hist.view(0), self._hist.view(1)
        span = float(t[-1] - t[0]) if t.size >= 2 else 0.0
        self._early = math.nan
        self._span = span
        steps = np.diff(t)
        steps = steps[steps > 0.0]  # readings may share a time; none positive only where the span is 0
        dt = float(np.median(steps)) if steps.size else math.nan
        if span < self.settings.min_history_s:
            self.scales = {}
            self._robust = {}
            if span >= self.settings.early_history_s:  # provisional, for the gust bar
                w = min(self.settings.windows_s)
                # the robust σ alone: a fault in the first seconds, barred as a gust and so taught, is one
                # drop among a hundred or two, and would set a tail-matched bar at its own size
                self._early = _robust_sigma(_drops(t, r, _lag(w, dt), w))
            return
        out: dict[float, tuple[int, float]] = {}
        robust: dict[float, float] = {}
        for w in self.settings.windows_s:
            lag = _lag(w, dt)
            d = _drops(t, r, lag, w)  # once per window, for both scales
            mad = _robust_sigma(d)
            sc = max(mad, tail_sigma(d))  # both NaN below 20 pairs
            if math.isfinite(sc):
                out[w] = (lag, sc)
                robust[w] = mad
        self.scales = out
        self._robust = robust

    @property
    def history_n(self) -> int:
        """Readings in the history the scales are measured from."""
        return len(self._hist)

    @property
    def ready(self) -> bool:
        """Enough history to judge by."""
        return bool(self.scales)

    def _drop(self, lag: int, window_s: float) -> tuple[float, float, float] | None:
        """(the residual's drop over ``lag`` readings, its level before it, the reading's own drop), if
        those readings span the window."""
        rec = self._recent
        if len(rec) <= lag:
            return None
        (t0, r0, y0), (t1, r1, y1) = rec[-1 - lag], rec[-1]
        if t1 - t0 > 1.5 * window_s:
            return None
        return r1 - r0, r0, y1 - y0

    def finding(self, t: float, lag_s: float = 0.0, idle: bool = True,
                confirms: Callable[[float], bool] | None = None) -> Finding | None:
        """A sag finding on the airspeed now, or None (``lag_s``: the sensor's lag used, s; ``idle``: no
        other alert or candidacy on the airspeed; ``confirms(f)``: an independent reference holds an
        offset like ``f``, which keeps a sag past ``hold_s``). Only drops that begin after the
        airspeed was last busy are judged: the end of a fault read high is a drop, and it is that
        fault's end."""
        self.came_back = None
        if self._held is not None:
            return self._holding(t, confirms)
        if not idle:
            self._t_busy = t
            return None
        if not self.ready or not self._recent:
            return None
        s = self.settings
        best: tuple[float, float, float, float, float] | None = None  # (margin, drop, level, σ, window)
        for margin, d, level, sc, w in self._beyond_bar(-1.0, self._t_busy):
            if best is None or margin > best[0]:
                best = (margin, d, level, sc, w)
        if best is None:
            return None
        _, d, level, sc, w = best
        rise = self.rise_s(self._recent[-1][0] - w, level, d)
        kind = "bias" if rise <= s.step_rise_s + 2.2 * lag_s else "blockage"
        self._held = (self._recent[-1][0] - w, level, d, kind, rise)
        self._t_found = t
        return self._finding(d, sc, rise, kind)

    def moved(self, sign: float) -> float | None:
        """The reading's move now, with its residual, in the direction of ``sign`` (−1 down, +1 up)
        beyond a sag's bar (``max(k σ_W, floor)``, ``σ_W`` the robust σ) in some window: the residual's
        move (m/s, signed), or None. While another part's alert holds the airspeed (when
        :meth:`finding` judges nothing), a move against that alert's offset is the reading leaving it."""
        if not self.ready or not self._recent:
            return None
        best: float | None = None
        for _, d, _, _, _ in self._beyond_bar(sign, -math.inf, robust=True):
            if best is None or abs(d) > abs(best):
                best = d
        return best

    def _beyond_bar(self, sign: float, since: float,
                    robust: bool = False) -> Iterator[tuple[float, float, float, float, float]]:
        """Per window (in the order of :attr:`scales`) whose readings begin at or after ``since`` (s), the
        residual's move and the reading's both at least the bar ``max(k σ_W, floor)`` in the direction of
        ``sign``: ``(move / bar in that direction, the move, its level before, σ_W, the window in s)``.
        ``robust``: σ_W is the drops' robust σ alone (a move that lets an alert go, which raises
        nothing, is judged against the bulk of the drops, not their tails)."""
        s = self.settings
        for w, (lag, sc) in self.scales.items():
            if robust:
                sc = self._robust.get(w, sc)
            got = self._drop(lag, w)
            if got is None or self._recent[-1 - lag][0] < since:
                continue
            d, level, dy = got
            bar = max(s.k * sc, s.floor)
            if sign * d >= bar and sign * dy >= bar:
                yield sign * d / bar, d, level, sc, w

    def rise_s(self, t0: float, level: float, d: float) -> float:
        """s from the last reading (since ``t0``) within 10 % of a drop ``d`` below ``level`` to the first
        reading past 90 % of it."""
        pts = [(tk, rk - level) for tk, rk, _ in self._recent if tk >= t0]
        t90 = next((tk for tk, x in pts if x <= 0.9 * d), pts[-1][0])
        t10 = max((tk for tk, x in pts if tk <= t90 and x > 0.1 * d), default=t0)
        return t90 - t10

    def _holding(self, t: float, confirms: Callable[[float], bool] | None) -> Finding | None:
        assert self._held is not None
        _, level, d0, kind, rise = self._held
        t_last, r_last, _ = self._recent[-1]
        d = r_last - level
        if d * d0 > 0.0 and abs(d) > abs(d0) and t - self._t_found <= max(self.settings.windows_s):
            # deeper soon after it was found (a decay going on, a smoothed step); later the open-loop
            # model's drift would move it
            d0 = d
            self._held = (self._held[0], level, d0, kind, rise)
        sc = self._long_scale()
        down = persists(d, d0) and t - t_last <= STALE_S
        if down and t - self._t_found <= self.settings.hold_s:
            return self._finding(d, sc, rise, kind)
        if down and confirms is not None and confirms(d0):  # the drop as found: the model has drifted since
            return self._finding(d0, sc, rise, kind)
        # let go: still down (held too long) — its return may come any time; back up — it comes now
        self._held = None
        self._released = (t, d0, sc, self.settings.return_memory_s if down else RETURNING_S)
        self.came_back = None if down else d0
        self._t_busy = t_last  # the drop it held is spent
        return None

    def _long_scale(self) -> float:
        """The robust σ of the longest window's drops (m/s; NaN before the scales are measured)."""
        return self.scales[max(self.scales)][1] if self.scales else math.nan

    def scale(self) -> float:
        """The robust σ of the longest window's drops (m/s; 0 before the scales are measured)."""
        sc = self._long_scale()
        return sc if math.isfinite(sc) else 0.0

    def change_scale(self) -> float:
        """The scale of the shortest window's drops (m/s; 1 s by default; tail-matched as the bar's, so
        that 2.576 of it is at least the 99th percentile of the healthy drops; NaN while that window's
        scale is not measured): how far the turbulence the IMU does not see moves the reading against
        the model in that window. Before ``min_history_s`` of history it is a provisional one (their
        robust σ) from ``early_history_s`` on, NaN before that (and wherever the window holds too few
        pairs: readings slower than its 1.5 windows)."""
        sc = self.scales.get(min(self.settings.windows_s))
        return sc[1] if sc is not None else self._early

    @property
    def early(self) -> bool:
        """The history spans less than ``early_history_s`` (or no refit has measured it since): the
        vehicle's air has not been seen for long enough to measure even a provisional scale."""
        return self._span < self.settings.early_history_s

    def _finding(self, d: float, sc: float, rise_s: float, kind: str) -> Finding:
        return Finding(0, kind, d, sc, {"drop": round(d, 3), "over_s": round(rise_s, 2),
                                        "drop_sigma": round(sc, 3), "k": self.settings.k})

    @property
    def holding(self) -> bool:
        return self._held is not None

    def left(self, t: float, move: float, offset: float) -> None:
        """The reading left the offset another part's alert stands for (``offset``, m/s), by ``move`` (m/s,
        signed; :meth:`moved`) at ``t`` (s): the models' new bias in that direction, up to the size that
        takes the reading past home by no more than the offset, is that return (:meth:`ends_offset`)."""
        self._left = (t, move, offset)

    def ends_offset(self, t: float, f: float, sf: float) -> bool:
        """Is a new airspeed bias ``f ± sf`` (m/s) the reading returning from the sag held (its deepest
        drop), or let go of (within ``return_memory_s`` of letting go of one still down; within :data:`RETURNING_S` of one
        whose reading came back)? Opposite in sign to its drop and within ``2 √(sf² + σ²)`` of undoing it.
        Or, within :data:`RETURNING_S` of the reading leaving another alert's offset ``o`` (:meth:`left`), of
        the sign of that move and ``|f| < 2 |o| + 2 √(sf² + σ²)`` (it passes home by no more than ``o``)."""
        lf = self._left
        if lf is not None and t - lf[0] <= RETURNING_S and math.isfinite(f) and math.isfinite(sf) and f * lf[1] > 0.0:
            sc = self.scale()
            if abs(f) < 2.0 * abs(lf[2]) + 2.0 * math.sqrt(sf * sf + sc * sc):
                return True
        if self._held is not None:
            off, sc = self._held[2], self._long_scale()
        elif self._released is not None and t - self._released[0] <= self._released[3]:
            _, off, sc, _ = self._released
        else:
            return False
        if not (math.isfinite(f) and math.isfinite(sf)):
            return False
        sc = sc if math.isfinite(sc) else 0.0
        return f * off < 0.0 and abs(f + off) <= 2.0 * math.sqrt(sf * sf + sc * sc)

    def forget_return(self) -> None:
        """The return (or a missed fault's end) was seen: it is no sag, and a later bias is judged on
        its own; only drops that begin after now are judged."""
        self._released = None
        self._held = None
        self._left = None
        if self._recent:
            self._t_busy = self._recent[-1][0]

    def payload(self) -> dict[str, object]:
        """The ``sag`` entry of an estimate: the scales (m/s per window) and whether a sag is held."""
        if self._payload is None:
            self._payload = {"drop_sigma": {f"{w:g}s": round(sc, 4) for w, (_, sc) in sorted(self.scales.items())}}
        return {"ready": self.ready, "holding": self.holding, **self._payload}

