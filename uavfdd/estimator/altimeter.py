"""The altimeter check: a blocked pitot-static port turns the airspeed reading into an altimeter.

The sensor reads the difference ``Δp = p_line − p_static`` (:mod:`uavfdd.sim.failures`). When a port
is blocked, the pressure trapped behind it stays what it was at the onset while the outside pressure
changes with height by the hydrostatic ``dp_s = −ρ g dh``, so ``Δp`` errs by ``∓ρ g ΔH`` (``ΔH``:
height climbed since the onset). With ``V² = 2 Δp / ρ`` the reading ``y`` is then

    static port blocked:        y = √(V² − 2 g ΔH)                       (A1)
    ram port and drain blocked: y = √(V₀² + 2 g ΔH)                       (A2)

(the root taken with the sign of its argument, as a reversed pressure reads negative; ``V₀``: the
airspeed at the onset; the density's change over the climb, 0.1 % per 10 m, is left out). With the
line sealed the reading follows the height alone, about 0.45 m/s per metre at 22 m/s, whatever the
airspeed does; a blocked static port takes as much off per metre climbed. Nothing in it is fitted:
only the onset is unknown, and the error is ``e = y − V``.

**The test.** The GNSS wind triangle's single-sample bias ``b_t = V_m − d·(v_g − ŵ₀)`` (the reading
against the airspeed the GNSS says, :mod:`.drift`) stands for ``e``, against the wind ``ŵ₀`` of the
oldest sample looked at (the filter's wind takes in a fault it is not told of), and from the
triangle's home (the bias a healthy reading has here; a pitot and GNSS rarely agree to zero). The
height is ``H = ∫ −v_d dt`` of the GNSS: a blocked static port freezes the barometric altitude, not
this. For a candidate onset ``t_j`` let ``e_t = b_t − home`` and ``p_t`` the error (A1) or (A2)
predicts from ``H_t − H_j``, the triangle's airspeed ``V̂_t = d·(v_g − ŵ₀)`` and its mean ``V̄_j``
over the ``PRE_S`` before ``t_j``. Measured from home, not from the level just before the onset: an
onset inside a fault the check missed would take the faulty level for the healthy one, and the
sensor's return for a blockage (a static port blocked 11 m up reads right after the descent to where
it was healthy, and so does the healed sensor). With the triangle's noise ``ρ²``, correlated over ``τ``
(each sample worth ``w = Δt/(2τ)`` of an independent one, as in the triangle), the log-likelihood
ratio of the class against no fault is

    Λ(j) = w Σ_{t > t_j} [e_t² − (e_t − p_t)²] / (2 ρ²)                  (A3)

and the check's statistic is its largest over the onsets of the last ``WINDOW_S`` and both classes
(a generalised likelihood ratio with an onset search). A finding needs ``Λ ≥ λ``; a predicted
error of at least ``floor`` (in level flight a blocked port reads true: no fault to see yet); the
class to explain the data better than a step or a drift would, (A3) with ``p_t`` the mean of ``e``,
or its least-squares line ``â + r̂ (t − t_j)``, after their own best onsets in the window (a real SITL
loiter's descent of 10 m under a −0.1 m/s per s ramp passed for a sealed line before; so does a
blocked port in a climb at a steady rate, until the rate changes); and the class to
still explain the last ``RECENT_S`` better than no fault, by ``RECENT_NATS`` of (A3) (a port that
cleared reads true). Wind shear cannot pass for it: the class predicts its own size, 0.12 m/s per
metre even at 80 m/s, far more than the wind changes with height.
"""

from __future__ import annotations

import math

import numpy as np

from .columns import Columns
from .findings import Finding
from .model import G0
from .periodic import Periodic
from .settings import AltimeterSettings

WINDOW_S = 60.0
"""s: the onsets searched and the samples the test looks at."""
PRE_S = 3.0
"""s before an onset whose mean is the level before it."""
STEP_S = 2.0
"""s between the onsets searched, and between looks."""
MIN_AFTER_S = 3.0
"""s: an onset needs this much data after it."""
RECENT_S = 2.0
"""s: the blockage must still explain the data of the last this long ..."""
RECENT_NATS = 1.0
"""... better than no fault by this much of (A3): a reading back to the truth is no blockage now
(a port that clears, or the aircraft back at the height where it blocked, where it reads true)."""
CLASSES = ("static", "total")
"""The blocked port: the static port (A1), or the ram port with its drain (A2)."""
MIN_V = 1.0
"""m/s: a sample whose triangle airspeed is below this (a wrong wind, a hover) is not looked at."""
FRESH_S = 2.0 * STEP_S
"""s: a finding older than this is no finding (the looks stopped: no GNSS, no reading, no wind)."""
RETURN_MEMORY_S = 10.0
"""s after its last finding a blockage's end is still its return (the models confirm a step after
the reading shows it, while the last look may already see the port clear)."""


def signed_root(x: np.ndarray) -> np.ndarray:
    """``√|x|`` with the sign of ``x`` (a reversed pressure difference reads a negative airspeed)."""
    return np.sign(x) * np.sqrt(np.abs(x))


def predicted_error(cls: str, H: np.ndarray, H_j: float | np.ndarray, V: np.ndarray,
                    V_j: float | np.ndarray) -> np.ndarray:
    """The reading's error ``y − V`` (m/s) that a port blocked at height ``H_j`` predicts at heights ``H``
    (m climbed) and airspeeds ``V`` (m/s): (A1) for ``static``; for ``total`` the part of (A2) the
    height makes, ``√(V_j² + 2 g ΔH) − V_j`` (``V_j``: the airspeed at the onset). A sealed line does
    not follow the airspeed either, ``−(V − V_j)``, but that part is a stuck reading's (the stuck test
    judges it) and, measured by the triangle, it carries the triangle's wind errors: in a real SITL
    loiter in a 6 m/s wind it alone made a healthy reading look sealed. Arrays broadcast."""
    dH = H - H_j
    if cls == "static":
        return signed_root(V * V - 2.0 * G0 * dH) - V
    return signed_root(V_j * V_j + 2.0 * G0 * dH) - V_j


def glr(t: np.ndarray, b: np.ndarray, H: np.ndarray, V: np.ndarray, rho2: float, tau_s: float,
        onsets: np.ndarray, home: float = 0.0) -> tuple[float, int, str, np.ndarray, np.ndarray, float]:
    """The largest (A3) over the candidate ``onsets`` (indices into the samples) and both classes:
    ``(Λ, onset index, class, e − p and p after it, V̄_j)``; ``Λ = −inf`` where no class beats the best
    step or drift (see the module docstring). ``t`` (s), ``H`` (m), and the triangle's bias ``b`` and
    airspeed ``V`` (m/s): the samples, oldest first; ``rho2``: the triangle's noise variance (m²/s²);
    ``tau_s``: its correlation time (s); ``home``: its healthy bias (m/s). All onsets at once, as rows
    of a mask over the samples."""
    best: tuple[float, int, str, np.ndarray, np.ndarray, float] = (-math.inf, -1, "", np.zeros(0), np.zeros(0),
                                                                  math.nan)
    onsets = np.asarray(onsets, dtype=int)
    if t.size < 2 or onsets.size == 0:
        return best
    wt = float(np.median(np.diff(t))) / (2.0 * tau_s)  # each sample's worth of an independent one
    idx = np.arange(t.size)
    after = idx[None, :] > onsets[:, None]  # (onsets, samples)
    pre = (t[None, :] >= t[onsets, None] - PRE_S) & (idx[None, :] <= onsets[:, None])
    Vj = (pre * V[None, :]).sum(axis=1) / pre.sum(axis=1)
    n = after.sum(axis=1)
    ok = n >= 2
    E = np.where(after, b[None, :] - home, 0.0)
    see = (E * E).sum(axis=1)
    scale = wt / (2.0 * rho2)
    nn = np.maximum(n, 1)
    se = E.sum(axis=1)
    step = float(np.max(np.where(ok, scale * se * se / nn, -math.inf)))  # (A3) with p = ē
    # a drift: p = â + r̂ (t − t_j), least squares after the onset; what it explains of Σ e²
    T = np.where(after, t[None, :] - t[onsets, None], 0.0)
    st = T.sum(axis=1)
    stt = (T * T).sum(axis=1) - st * st / nn
    ste = (E * T).sum(axis=1) - st * se / nn
    drift = float(np.max(np.where(ok, scale * (se * se / nn + ste * ste / np.maximum(stt, 1e-9)), -math.inf)))
    rival = max(step, drift)
    recent = t >= t[-1] - RECENT_S
    for cls in CLASSES:
        P = np.where(after, predicted_error(cls, H[None, :], H[onsets, None], V[None, :], Vj[:, None]), 0.0)
        R = E - P
        gain = E * E - R * R
        now = scale * gain[:, recent].sum(axis=1)
        lam = np.where(ok & (now >= RECENT_NATS), scale * (see - (R * R).sum(axis=1)), -math.inf)
        k = int(np.argmax(lam))
        if lam[k] > best[0] and lam[k] > rival:
            best = (float(lam[k]), int(onsets[k]), cls, R[k, after[k]], P[k, after[k]], float(Vj[k]))
    return best


class AltimeterCheck:
    """One vehicle's recent triangle biases and heights, and the blocked port they show (a finding)."""

    def __init__(self, settings: AltimeterSettings, phase: float = 0.0) -> None:
        """``phase``: the vehicle's share of the period between looks (:func:`.periodic.phase_of`)."""
        self.settings = settings
        self._looks = Periodic(STEP_S, phase)
        self._hist = Columns(10)
        """(t, H, V_m, V_m − d·v_g, d, ŵ) of every GNSS sample of the last ``WINDOW_S + PRE_S``."""
        self.restart()

    def restart(self) -> None:
        """The estimator (re)started: no history, no height, nothing found."""
        self._hist.clear()
        self._H = 0.0  # m climbed since the first sample (∫ −v_d dt)
        self._last: tuple[float, float] | None = None  # (t, v_d) of the previous sample the height used
        self._t_newest = -math.inf
        self._reseeds = 0
        self._looks.reset()
        self._t_looked = -math.inf  # the time of the newest sample at the last look
        self._found: Finding | None = None
        self._memory: tuple[str, float, float, float] | None = None
        """(port, onset height H_j, airspeed V̄_j, when last found) of the last blockage found, for its return."""
        self.due: float | None = None
        """Since when a look is due (None: none is): every ``STEP_S`` of GNSS samples."""

    def note(self, t: float, V_m: float, d: np.ndarray, v_g: np.ndarray, w: np.ndarray, v_down: float,
             reseeds: int = 0) -> None:
        """A GNSS sample at ``t``: the airspeed reading ``V_m`` (m/s), the air direction ``d`` (NED unit
        vector), the ground velocity ``v_g`` and the triangle's wind ``w`` (NED, m/s; NaN: not ready),
        and the vertical velocity ``v_down`` (m/s, down; NaN: the height cannot be followed, and the
        history starts anew); ``reseeds``: the triangle's re-seeds so far (a re-seed says its wind was
        wrong: the samples before it are forgotten)."""
        if not t > self._t_newest:  # time going back (or a repeat): ignored
            return
        self._t_newest = t
        if reseeds != self._reseeds:
            self._reseeds = reseeds
            self._hist.clear()
        if not math.isfinite(v_down):
            self._hist.clear()
            self._last = None
            return
        if self._last is not None:
            t0, vd0 = self._last
            self._H -= 0.5 * (vd0 + v_down) * (t - t0)
        self._last = (t, v_down)
        c = V_m - float(d @ v_g)
        if not (math.isfinite(c) and np.all(np.isfinite(w)) and V_m - c - float(d @ w) >= MIN_V):
            return
        h = self._hist
        h.append(t, self._H, V_m, c, float(d[0]), float(d[1]), float(d[2]), float(w[0]), float(w[1]), float(w[2]))
        h.forget_older(t, WINDOW_S + PRE_S)
        if self._looks.tick(t):
            self.due = t

    def finding(self, t: float) -> Finding | None:
        """The ``blockage`` finding on the airspeed of the last look, or None (also once it is older than
        ``FRESH_S`` at ``t``, s: the looks stopped)."""
        return self._found if t - self._t_looked <= FRESH_S else None

    def look(self, rho: float, tau_s: float, home: float = 0.0) -> None:
        """Look for a blocked port now (0.6–0.7 ms: the coordinator calls it between epochs once
        :attr:`due`); ``rho``: the triangle's noise RMS (m/s; not finite: nothing found), ``tau_s`` its
        correlation time (s), ``home`` its healthy bias (m/s)."""
        self.due = None
        if len(self._hist):
            self._t_looked = self._hist.last(0)
        self._found = self._look(rho, tau_s, home)

    def _look(self, rho: float, tau_s: float, home: float) -> Finding | None:
        h = self._hist
        if not (math.isfinite(rho) and rho > 0) or len(h) < 10:
            return None
        arr = np.column_stack([h.view(i) for i in range(10)])
        t, H, V_m, c, d, w = arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4:7], arr[:, 7:10]
        if t[-1] - t[0] < PRE_S + MIN_AFTER_S:
            return None
        s = self.settings
        cand = np.arange(t[0] + PRE_S, t[-1] - MIN_AFTER_S, STEP_S)
        onsets = np.unique(np.searchsorted(t, cand))
        b = c + d @ w[0]  # V_m − d·(v_g − ŵ₀): against the window's first wind
        lam, j, cls, r, p, V_j = glr(t, b, H, V_m - b, rho * rho, tau_s, onsets, home)
        if j < 0 or lam < s.lam or float(np.max(np.abs(p))) < s.floor:
            return None  # (below the floor: not yet an altimeter, a port blocked in level flight reads true)
        self._memory = (cls, float(H[j]), V_j, float(t[-1]))
        return Finding(0, "blockage", float(p[-1]), float(np.sqrt(np.mean(r * r))), {
            "port": cls, "since_s": round(float(t[-1] - t[j]), 1), "climbed_m": round(float(H[-1] - H[j]), 1),
            "llr": round(lam, 1)})

    def ends_offset(self, t: float, f: float, sf: float) -> bool:
        """Is a new airspeed bias ``f ± sf`` (m/s) at ``t`` the reading returning from the blockage last
        found (within ``RETURN_MEMORY_S`` of it): opposite in sign to the error that port predicts at
        the height now, and within ``2 sf`` or half of it of undoing it."""
        m = self._memory
        if m is None or t - m[3] > RETURN_MEMORY_S or not (math.isfinite(f) and math.isfinite(sf)):
            return False
        cls, H_j, V_j, _ = m
        p = float(predicted_error(cls, np.array([self._H]), H_j, np.array([V_j]), V_j)[0])
        return f * p < 0.0 and abs(f + p) <= max(2.0 * sf, 0.5 * abs(p))

    def forget_return(self) -> None:
        """The blockage's return was seen: it is over, and a later bias is judged on its own."""
        self._memory = None
        self._found = None
