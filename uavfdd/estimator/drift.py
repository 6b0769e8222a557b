"""The drift check: the GNSS wind triangle (:mod:`.wind`) as a detector of slow airspeed faults.

Slow faults (a drifting, icing pitot) have no onset for DMAE to see. The wind triangle estimates
the airspeed bias against GNSS ground velocity; a ``drift`` finding needs ``|b̂| ≥ max(k σ_b, floor)``
with the level ``k`` following the turbulence the check sees (:meth:`WindCheckSettings.level`).

When the model that calls the airspeed lets go of a bias it held, or heals one, the check is told
(:meth:`DriftCheck.release`): its bias variance is widened by the bias squared, so a converged
bias does not keep a healed pitot's alert up as a "drift".

It is also the independent reference that tells which side of a step is healthy: a fault whose
onset the DMAE missed has moved the triangle's bias by then, so a new airspeed bias that undoes it
is the sensor returning (:meth:`DriftCheck.ends_offset`), not a new fault. The offset is measured
from the triangle's own **home**, the median of its bias over the last ``HOME_S`` without an airspeed alert: a real pitot and
GNSS rarely agree to zero (on a real Citation II the healthy triangle holds +1.7 m/s), and a missed
fault of a minute or two barely moves a median of ten.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from ..payloads import finite
from .epochs import median
from .findings import Finding, significant
from .settings import WindCheckSettings
from .wind import WindTriangle, air_direction_ned, body_y_ned, path_alpha

HOME_S = 600.0
"""s of the triangle's bias history whose median is its home (:attr:`DriftCheck.home`)."""
HOME_MIN_S = 300.0
"""s of alert-free history (counted in samples, not as a span) before the home is the median (before:
0): a fault can hold a good part of a short history (a 40 s step in the first 100 s of a flight
moved the median by 2.5 m/s)."""
HOME_EARLY_S = 20.0
"""s of the first alert-free history whose median is a second home for the return test
(:meth:`DriftCheck.ends_offset`) until ``HOME_MIN_S`` are in: a fault that comes after them does not
move it, and in turbulence the early triangle sits off 0 (−0.9 to +4.5 m/s on the 12 evaluation
flights whose airspeed end was raised before it was used). Set once, from the first entries."""
HOME_REFIT_N = 10
"""The home is recomputed every this many history samples (a 600-sample median each second cost 3 %
of the estimator's time on a 28-minute flight)."""
HOME_EVERY_S = 1.0
"""s between the bias samples of the history."""
HOME_EARLY_N = int(HOME_EARLY_S / HOME_EVERY_S)
"""History entries of the early home."""
NOW_S = 5.0
"""s of instantaneous triangle biases whose median is the offset now (:meth:`DriftCheck.offset_now`)."""


def _homes(entries) -> tuple[float, float]:
    """The medians of the bias and of the instantaneous bias of history entries ``(t, b̂, b_now)``."""
    return median([e[1] for e in entries]), median([e[2] for e in entries])


class DriftCheck:
    """One vehicle's wind triangle and its drift finding (made at each estimator start)."""

    def __init__(self, settings: WindCheckSettings, z: float, floor: float,
                 vanes: tuple[bool, bool] = (True, True)) -> None:
        """``z``, ``floor``: the isolation bar of the main model's airspeed estimate (for :meth:`follow`).
        ``vanes``: the vehicle's AoA and sideslip vanes are fused. Without the AoA vane the air
        direction takes α from the flight path (:func:`~.wind.path_alpha`) and, without the sideslip
        vane too, β = 0 (coordinated flight); the triangle then measures its noise along that
        direction. A vehicle with an AoA vane but none for sideslip takes β = 0 too, and the triangle
        weighs the apparent wind's component along the body y axis less
        (:attr:`~.wind.WindTriangle.sideslip_sigma`): the model's β, which no vane corrects, wanders."""
        self.settings = settings
        self.vanes = (bool(vanes[0]), bool(vanes[1]))
        self.triangle = WindTriangle(q_wind=0.01**2, q_bias=0.2**2, gust_angles=self.vanes[0])
        self.z = z
        self.floor = floor
        self._held = math.nan  # the airspeed bias the main model holds, where it calls the airspeed
        self.level = settings.k_max
        """The drift level in σ at the last decision."""
        self._hist: deque[tuple[float, float, float]] = deque()  # (t, b̂, b_now) once per HOME_EVERY_S
        self._now: deque[tuple[float, float]] = deque()  # (t, b) instantaneous, over NOW_S
        self.home = 0.0
        """m/s: the median of the triangle's bias over the last ``HOME_S`` (0 until ``HOME_MIN_S``)."""
        self._home_now = 0.0  # the same of the instantaneous biases
        self.early: tuple[float, float] | None = None
        """m/s: the medians of the first ``HOME_EARLY_S`` of history (bias, instantaneous bias) while the
        home is not yet learnt (None before them and after)."""
        self._learnt = False  # the home is the median of HOME_MIN_S of history
        self._confirmed = False  # the triangle agreed with the standing bias alert (watch)
        self.last = (np.full(3, math.nan), np.full(3, math.nan))
        """The last sample's air direction ``d`` (NED unit vector) and the triangle's wind before it (m/s;
        NaN before it is ready), for the altimeter check (:mod:`.altimeter`)."""

    def update(self, t: float, v_ground: np.ndarray, airspeed: float, phi: float, theta: float, psi: float,
               alpha: float, beta: float, teach: bool = True) -> None:
        """One GNSS ground velocity (NED, m/s) with the measured airspeed, the attitude and the
        estimator's α, β (rad) at its time (the ones of an absent vane are not used). ``teach``: the
        airspeed has no alert, so the sample may go into the home's history."""
        w = self.triangle
        lateral = None
        if not self.vanes[0]:  # the climb angle against the triangle's airspeed, not the reading it judges
            V = float(np.linalg.norm(v_ground - w.x[:3])) if w.ready else airspeed
            alpha = path_alpha(phi, theta, float(v_ground[2]), V)
            if not self.vanes[1]:
                beta = 0.0
        elif not self.vanes[1]:  # β = 0 ± the triangle's sideslip_sigma, along the body y axis
            beta = 0.0
            lateral = body_y_ned(phi, theta, psi)
        d = air_direction_ned(phi, theta, psi, alpha, beta)
        now = self._now
        self.last = (d, w.x[:3].copy() if w.ready else np.full(3, math.nan))
        if w.ready:  # the bias this sample alone says, against the wind before it: b = V_m − d·(v_g − ŵ)
            b_now = float(airspeed - d @ (v_ground - w.x[:3]))
            if math.isfinite(b_now):
                now.append((t, b_now))
                while t - now[0][0] > NOW_S:
                    now.popleft()
        w.update(t, v_ground, airspeed, d, teach, lateral)
        h = self._hist
        if teach and w.ready and now and (not h or t - h[-1][0] >= HOME_EVERY_S):
            h.append((t, float(w.x[3]), median([b for _, b in now])))
            while t - h[0][0] > HOME_S:
                h.popleft()
            n = len(h)
            if n >= HOME_MIN_S / HOME_EVERY_S and n % HOME_REFIT_N == 0:
                self.home, self._home_now = _homes(h)
                self.early, self._learnt = None, True
            elif self.early is None and not self._learnt and n >= HOME_EARLY_N:
                self.early = _homes(list(h)[:HOME_EARLY_N])

    @property
    def home_now(self) -> float:
        """m/s: the home of the single-sample biases (0 before there is one)."""
        return self._home_now

    def offset_now(self, home: float | None = None) -> float:
        """m/s: the median of the last ``NOW_S`` of instantaneous triangle biases, from their home
        (:attr:`home_now`, or ``home``): the offset the reading has now, without the filter's lag
        behind a drift (NaN before the triangle is ready)."""
        if not self._now:
            return math.nan
        return median([b for _, b in self._now]) - (self._home_now if home is None else home)

    def returned(self) -> float:
        """The reading returned from a fault (a faster detector saw the step that undid it): the
        triangle's bias goes back to its home, its variance widened by the offset it held; returns that
        offset (m/s). Moving it by the step instead overshoots where the filter lagged the fault (−9 m/s
        held against −17 at the end of a blockage on a real Citation II, and a +22 m/s return)."""
        w = self.triangle
        o = float(w.x[3]) - self.home
        w.x[3] = self.home
        w.release_bias(o * o)
        return o

    def release(self, var: float) -> None:
        """A model that calls the airspeed let go of a bias (m²/s² of its square)."""
        self.triangle.release_bias(var)

    def follow(self, fault: bool, healed: bool, f: float, fs: float) -> None:
        """Where the main model calls the airspeed (no airspeed hypothesis): its decision's airspeed
        estimate ``f ± fs`` while its fault hypothesis won (``fault``), or healed (``healed``).
        Releases the bias it let go of, or healed."""
        sig = significant(f, fs, self.z, self.floor)
        if healed and sig:
            self.release(f * f)
        held = fault and sig
        if not held and math.isfinite(self._held):
            self.release(self._held ** 2)
        self._held = f if held else math.nan

    def ends_offset(self, f: float, sf: float) -> bool:
        """Is a new airspeed bias ``f ± sf`` (m/s) the sensor returning from an offset the triangle holds?
        Its offset from home ``o = b̂ − home`` (σ ``σ_b``) must be at least ``end_z σ_b``, of the sign
        opposite to ``f``, and ``f`` must bring it nearer home than half of it or within
        ``end_k √(sf² + σ_b²)``; or, as the filter lags a drift by metres per second, bring the offset
        of the last seconds (:meth:`offset_now`) nearer home than half of it. Until the home is learnt,
        its early level (:attr:`early`) serves as a home too (:meth:`returned` still goes to the
        learnt home, 0 until then, its variance widened by the offset held)."""
        if self._returns_to(f, sf, self.home, self._home_now):
            return True
        return self.early is not None and self._returns_to(f, sf, *self.early)

    def _returns_to(self, f: float, sf: float, home: float, home_now: float) -> bool:
        """:meth:`ends_offset` from this home, and this home of the instantaneous biases."""
        w, s = self.triangle, self.settings
        b, sb = w.bias
        if not (w.ready and math.isfinite(b) and math.isfinite(f) and math.isfinite(sf)):
            return False
        o = b - home
        if not (abs(o) >= s.end_z * sb and o * f < 0.0):
            return False
        if abs(f + o) <= max(s.end_k * math.sqrt(sf * sf + sb * sb), 0.5 * abs(o)):
            return True
        o_now = self.offset_now(home_now)
        return o_now * f < 0.0 and abs(f + o_now) <= 0.5 * abs(o_now)

    def eases(self, f: float, sf: float) -> bool:
        """Does a new airspeed bias ``f ± sf`` (m/s) take the reading back toward home from an offset the
        triangle holds (at least ``end_z σ_b``, of the sign opposite to ``f``), without passing home by more
        than that offset: ``|f + o| < |o| + end_k √(sf² + σ_b²)``? The part of a return a lagged sensor shows
        first (a bias of +2.0 m/s found at the end of a ramp held at −4.8 by an air-data computer's
        reading, which climbed back over a second). Looser than :meth:`ends_offset`, so only for
        an alert already raised on the offset."""
        if not (self.holds_offset() and math.isfinite(f) and math.isfinite(sf)):
            return False
        b, sb = self.triangle.bias
        o = b - self.home
        return o * f < 0.0 and abs(f + o) < abs(o) + self.settings.end_k * math.sqrt(sf * sf + sb * sb)

    def watch(self, bias: float) -> None:
        """Each decision: the mean bias (m/s) of the ``bias`` alert the airspeed has (NaN: none). Whether the
        triangle has agreed with it since it was raised (:meth:`agrees`) is remembered for :meth:`let_go`."""
        if not math.isfinite(bias):
            self._confirmed = False
        elif not self._confirmed and self.agrees(bias):
            self._confirmed = True

    def let_go(self, f: float, sf: float) -> bool:
        """Has the triangle, which agreed with the standing ``bias`` alert (:meth:`watch`), let go of it: it
        holds no offset from home now (under ``end_z σ_b``) and rejects the model's bias ``f ± sf`` (m/s),
        ``|f − o| ≥ end_k √(sf² + σ_b²)``? A model that cannot tell its airspeed from its bias can take the
        reading's return into its airspeed (on a JSBSim Cessna 172 in light turbulence the airspeed
        hypothesis's V dropped with the reading at a +3 m/s step's end and its bias stood 174 s past it,
        while the triangle, at +3.1 m/s at the end, was back within 1σ of home 60 s later)."""
        w, s = self.triangle, self.settings
        if not (self._confirmed and w.ready and math.isfinite(f) and math.isfinite(sf)) or self.holds_offset():
            return False
        b, sb = w.bias
        return abs(f - (b - self.home)) >= s.end_k * math.sqrt(sf * sf + sb * sb)

    def agrees(self, f: float) -> bool:
        """The triangle holds an airspeed offset from home of the sign of ``f``, at least ``end_z σ_b``."""
        return self.holds_offset() and (self.triangle.bias[0] - self.home) * f > 0.0

    def holds_offset(self) -> bool:
        """The triangle holds an airspeed offset from home, of either sign, of at least ``end_z σ_b``."""
        w = self.triangle
        b, sb = w.bias
        return w.ready and math.isfinite(b) and abs(b - self.home) >= self.settings.end_z * sb

    def doubts(self) -> bool:
        """By the GNSS the airspeed reading is in doubt now: the triangle holds an offset from home
        (:meth:`holds_offset`) while the aircraft circles (:attr:`~.wind.WindTriangle.circling`), so
        that the data, not the filter's memory of a straight leg, says so."""
        return self.triangle.circling and self.holds_offset()

    def finding(self) -> Finding | None:
        """A drift finding on the airspeed, or None; sets :attr:`level` for this decision. The bias is
        judged from zero, not from home: the home is learned from the flight itself, so a pitot off
        from takeoff (a calibration or a fault older than the log) would be home and never raised."""
        w = self.triangle
        self.level = self.settings.level(w.turbulence)
        b, sb = w.bias
        if w.ready and significant(b, sb, self.level, self.settings.floor):
            return Finding(0, "drift", b, sb)
        return None

    def payload(self) -> dict:
        """The ``wind`` entry of an estimate."""
        w = self.triangle
        b, sb = w.bias
        return {"ready": w.ready, "airspeed_bias": finite(b), "sigma": finite(sb),
                "residual_rms": finite(w.residual_rms), "turbulence": finite(w.turbulence),
                "alert_k": self.level, "wind_ned": [finite(v) for v in w.x[:3]], "home": finite(self.home),
                "refits": w.reseeds}
