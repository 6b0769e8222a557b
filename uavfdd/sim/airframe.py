"""An airframe that responds to turbulence: the linear short-period / phugoid / lateral dynamics of a
small fixed wing under an autopilot, driven by the gust field.

The kinematic simulator (:mod:`uavfdd.sim.truth`) flies its path exactly: gusts change the air data
but never move the aircraft, so the IMU never sees them. A real airframe is pushed by them: a
vertical gust raises the lift, the aircraft heaves and pitches into it, and the accelerometers and
gyros feel it. This module gives the perturbation of the aircraft's motion about the nominal path,

    ẋ = A x + B g,   x = [Δu, Δw, Δq, Δθ, Δh, Δv, Δp, Δr, Δφ, Δψ],   g = V_t (body-axis gust, m/s)

with the dimensional stability derivatives of a small fixed wing (:class:`AirframeParams`: the
Aerosonde-class airframe of Beard & McLain, *Small Unmanned Aircraft*, 2012, app. E) evaluated at the
profile's trim, the aerodynamic forces acting on the **air-relative** perturbation ``Δv − V_t``, and
an autopilot (pitch-attitude hold with an altitude outer loop and throttle on airspeed; roll hold
with a heading outer loop; a yaw damper), so the path is held over minutes while gusts move the
aircraft over seconds. Longitudinal (eqs. L1–L5, body axes, level trim at ``θ₀``):

    Δu̇ = X_u (Δu − u_g) + X_w (Δw − w_g) − g cos θ₀ Δθ − k_V (Δu − u_g)          (L1)
    Δẇ = Z_u (Δu − u_g) + Z_w (Δw − w_g) + V₀ Δq − g sin θ₀ Δθ + Z_δe δe          (L2)
    Δq̇ = M_w (Δw − w_g) + M_q Δq + M_δe δe,   δe = k_θ (Δθ − θ_c) + k_q Δq        (L3)
    Δθ̇ = Δq                                                                      (L4)
    Δḣ = sin θ₀ Δu − cos θ₀ Δw + V₀ Δθ                                           (L5)

with the altitude loop's pitch command ``θ_c = sat(−k_h Δh, ±θ_lim)`` (L6). Within the limit ``θ_c``
is linear in ``Δh`` and part of ``A``; past it the excess ``s = −k_h Δh − θ_c`` is an input of its own
(:class:`AltitudeLoop`), held over each step like the climb-rate correction below.

And lateral (eqs. T1–T5):

    Δv̇ = Y_v (Δv − v_g) + g cos θ₀ Δφ − V₀ Δr                                     (T1)
    Δṗ = L_v (Δv − v_g) + L_p Δp + L_r Δr + L_δa δa,   δa = −k_φ (Δφ + k_ψ Δψ) − k_p Δp   (T2)
    Δṙ = N_v (Δv − v_g) + N_p Δp + N_r Δr + N_δr δr,   δr = k_r Δr               (T3)
    Δφ̇ = Δp,   Δψ̇ = Δr / cos θ₀                                                  (T4, T5)

The truth generator adds ``[Δu, Δv, Δw]`` to the body-axis inertial velocity and ``[Δφ, Δθ, Δψ]``
to the Euler angles, with their exact rates from ``ẋ = A x + B g``; body rates, specific force,
ground velocity and air data then follow from the exact kinematics, so the truth still satisfies
eqs. (13)–(21) with the turbulence term of eq. (3) exactly (the linear model only decides how the
aircraft moves). The state is integrated with the exact discretisation of the system for an input
linear between samples (first-order hold): with ``Φ = e^{AΔt}``,

    x₊ = Φ x + (Γ₁ − Γ₂) g + Γ₂ g₊,   Γ₁ = ∫₀^Δt e^{As} ds B,   Γ₂ = (1/Δt) ∫₀^Δt e^{As} (Δt − s) ds B   (H1)

exact for a gust linear over each step. Given the nominal path, ``Δh`` follows the aircraft's exact
climb rate rather than (L5) (eqs. H2, H3 of :class:`AirframeStream`), so the altitude loop holds the
altitude the truth flies. :class:`AirframeStream` carries ``x``, the last gust sample and the last
climb-rate correction from one chunk of samples to the next, so a flight generated in segments
(:class:`uavfdd.sim.truth.TruthStream`) is the same flight; the linearisation point (``V₀``, ``θ₀``,
``ρ``) is the profile's trim, the same for every segment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.linalg

from .. import checks
from ..estimator.model import G0

AIRFRAMES = ("kinematic", "linear")
"""``kinematic``: the path is flown exactly, gusts move only the air data; ``linear``: this module."""


@dataclass(frozen=True)
class AirframeParams:
    """A small fixed wing (SI): mass and inertia, geometry, non-dimensional derivatives, autopilot gains.

    Defaults: the Aerosonde-class UAV of Beard & McLain (2012), app. E (13.5 kg, 2.9 m span).
    """

    mass: float = 13.5
    Jx: float = 0.824
    Jy: float = 1.135
    Jz: float = 1.759
    S: float = 0.55
    b: float = 2.8956
    c: float = 0.18994
    CL_alpha: float = 5.61
    CD0: float = 0.043
    oswald: float = 0.9
    Cm_alpha: float = -2.74
    Cm_q: float = -38.21
    Cm_de: float = -0.99
    CL_de: float = 0.13
    CY_beta: float = -0.98
    Cl_beta: float = -0.12
    Cl_p: float = -0.26
    Cl_r: float = 0.14
    Cl_da: float = 0.17
    Cn_beta: float = 0.25
    Cn_p: float = 0.022
    Cn_r: float = -0.35
    Cn_dr: float = -0.069
    # autopilot
    k_theta: float = 0.6
    """rad of elevator per rad of pitch error."""
    k_q: float = 0.05
    """rad of elevator per rad/s of pitch rate."""
    k_h: float = 0.05
    """rad of pitch command per m of altitude error."""
    pitch_limit_deg: float = 15.0
    """deg: the altitude loop's pitch command is limited to this about trim (an autopilot's pitch
    limits: ArduPlane's ``LIM_PITCH_MAX`` is 20°, PX4's ``FW_P_LIM_MAX`` 30°). Unlimited, a severe
    downdraft's altitude loss commanded pitch without bound; the speed bled away and the linear
    airframe, which has no stall, went on to angles of attack past 90°."""
    k_V: float = 0.3
    """1/s: throttle on the airspeed error."""
    k_phi: float = 0.1
    """rad of aileron per rad of roll error."""
    k_p: float = 0.02
    """rad of aileron per rad/s of roll rate."""
    k_psi: float = 0.5
    """rad of roll command per rad of heading error."""
    k_r: float = 0.1
    """rad of rudder per rad/s of yaw rate."""

    def __post_init__(self) -> None:
        checks.finite(self, "airframe")
        checks.positive(self, "airframe", "mass", "Jx", "Jy", "Jz", "S", "b", "c", "oswald")
        checks.non_negative(self, "airframe", "k_theta", "k_q", "k_h", "k_V", "k_phi", "k_p", "k_psi", "k_r")
        checks.positive(self, "airframe", "pitch_limit_deg")


def check_airframe(name: str) -> str:
    """``name`` if it is one of :data:`AIRFRAMES` (``ValueError`` naming them otherwise)."""
    if name not in AIRFRAMES:
        raise ValueError(f"unknown airframe {name!r}; choose one of {list(AIRFRAMES)}")
    return name


def system(
    V0: float, theta0: float, rho: float, p: AirframeParams = AirframeParams()
) -> tuple[np.ndarray, np.ndarray]:
    """``(A (10×10), B (10×3))`` of eqs. (L1)–(L5), (T1)–(T5) at airspeed ``V0`` (m/s), trim pitch
    ``theta0`` (rad) and density ``rho`` (kg/m³); ``B`` maps the body-axis gust ``[u_g, v_g, w_g]``."""
    if not (np.isfinite(V0) and V0 > 0 and np.isfinite(rho) and rho > 0 and abs(theta0) < 0.5 * np.pi):
        raise ValueError(f"trim must have V0 > 0, rho > 0 and |theta0| < 90 deg, got {V0}, {rho}, {theta0}")
    qS = 0.5 * rho * V0 * V0 * p.S
    CL0 = p.mass * G0 / qS  # trim lift coefficient
    k_ind = 1.0 / (np.pi * p.oswald * p.b * p.b / p.S)
    CD = p.CD0 + k_ind * CL0 * CL0
    CD_alpha = 2.0 * k_ind * CL0 * p.CL_alpha
    mV = p.mass * V0
    Xu, Xw = -2.0 * CD * qS / mV, (CL0 - CD_alpha) * qS / mV
    Zu, Zw = -2.0 * CL0 * qS / mV, -(p.CL_alpha + CD) * qS / mV
    Mw, Mq = p.Cm_alpha * qS * p.c / (p.Jy * V0), p.Cm_q * qS * p.c * p.c / (2.0 * p.Jy * V0)
    Zde, Mde = _elevator(V0, rho, p)
    Yv = p.CY_beta * qS / mV
    lat = qS * p.b / V0
    Lv, Nv = p.Cl_beta * lat / p.Jx, p.Cn_beta * lat / p.Jz
    Lp, Lr = p.Cl_p * lat * p.b / (2 * p.Jx), p.Cl_r * lat * p.b / (2 * p.Jx)
    Np, Nr = p.Cn_p * lat * p.b / (2 * p.Jz), p.Cn_r * lat * p.b / (2 * p.Jz)
    Lda, Ndr = p.Cl_da * qS * p.b / p.Jx, p.Cn_dr * qS * p.b / p.Jz
    ct, st = np.cos(theta0), np.sin(theta0)
    A = np.zeros((10, 10))
    B = np.zeros((10, 3))
    u, w, q, th, h, v, pp, r, ph, ps = range(10)
    # (L1) with throttle on the air-relative speed
    A[u, u], A[u, w], A[u, th] = Xu - p.k_V, Xw, -G0 * ct
    B[u, 0], B[u, 2] = -(Xu - p.k_V), -Xw
    # elevator δe = k_θ (Δθ + k_h Δh) + k_q Δq
    de = np.zeros(10)
    de[th], de[h], de[q] = p.k_theta, p.k_theta * p.k_h, p.k_q
    A[w, u], A[w, w], A[w, q], A[w, th] = Zu, Zw, V0, -G0 * st
    A[w] += Zde * de
    B[w, 0], B[w, 2] = -Zu, -Zw
    A[q, w], A[q, q] = Mw, Mq
    A[q] += Mde * de
    B[q, 2] = -Mw
    A[th, q] = 1.0
    A[h, u], A[h, w], A[h, th] = st, -ct, V0
    # lateral
    A[v, v], A[v, ph], A[v, r] = Yv, G0 * ct, -V0
    B[v, 1] = -Yv
    da = np.zeros(10)
    da[ph], da[ps], da[pp] = -p.k_phi, -p.k_phi * p.k_psi, -p.k_p
    A[pp, v], A[pp, pp], A[pp, r] = Lv, Lp, Lr
    A[pp] += Lda * da
    B[pp, 1] = -Lv
    A[r, v], A[r, pp], A[r, r] = Nv, Np, Nr + Ndr * p.k_r
    B[r, 1] = -Nv
    A[ph, pp] = 1.0
    A[ps, r] = 1.0 / ct
    return A, B


H = 4
"""Index of ``Δh`` in the state."""


@dataclass(frozen=True)
class AltitudeLoop:
    """The altitude loop's pitch-command limit (eq. L6): ``b`` (10,) the state rates per rad of pitch
    command beyond the limit (the elevator ``k_θ`` of it through ``Z_δe``, ``M_δe``), ``k_h`` (rad/m)
    and ``limit`` (rad)."""

    b: np.ndarray
    k_h: float
    limit: float

    def excess(self, dh: np.ndarray | float) -> np.ndarray:
        """``s = −k_h Δh − sat(−k_h Δh, ±limit)`` (rad): the command the limit takes away (0 within it)."""
        c = -self.k_h * np.asarray(dh, dtype=float)
        return c - np.clip(c, -self.limit, self.limit)


def _elevator(V0: float, rho: float, p: AirframeParams) -> tuple[float, float]:
    """``(Z_δe, M_δe)``: the heave (m/s² per rad) and pitch (rad/s² per rad) rates of the elevator at
    airspeed ``V0`` (m/s) and density ``rho`` (kg/m³)."""
    qS = 0.5 * rho * V0 * V0 * p.S
    return -p.CL_de * qS / p.mass, p.Cm_de * qS * p.c / p.Jy


def altitude_loop(V0: float, rho: float, p: AirframeParams = AirframeParams()) -> AltitudeLoop:
    """The :class:`AltitudeLoop` of :func:`system` at airspeed ``V0`` (m/s) and density ``rho`` (kg/m³)
    (the elevator's effect does not depend on the trim pitch)."""
    Zde, Mde = _elevator(V0, rho, p)
    b = np.zeros(10)
    b[1], b[2] = Zde * p.k_theta, Mde * p.k_theta
    return AltitudeLoop(b, p.k_h, math.radians(p.pitch_limit_deg))


@lru_cache(maxsize=16)
def _zoh(A_bytes: bytes, b_bytes: bytes, dt: float) -> np.ndarray:
    """``Γ = ∫₀^Δt e^{As} ds b``: an input ``b`` (10,) held over a step of ``dt`` s."""
    A = np.frombuffer(A_bytes).reshape(10, 10)
    M = np.zeros((11, 11))
    M[:10, :10] = A * dt
    M[:10, 10] = np.frombuffer(b_bytes) * dt
    return scipy.linalg.expm(M)[:10, 10].copy()


@lru_cache(maxsize=16)
def _foh(A_bytes: bytes, B_bytes: bytes, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(Φ, Γ₁ − Γ₂, Γ₂, Γ_h)`` of eqs. (H1), (H3), from one matrix exponential of the augmented system."""
    A = np.frombuffer(A_bytes).reshape(10, 10)
    B = np.frombuffer(B_bytes).reshape(10, 3)
    n, m = 10, 4
    Bh = np.zeros((n, m))
    Bh[:, :3] = B
    Bh[H, 3] = 1.0  # the climb-rate correction enters Δh only
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = A * dt
    M[:n, n : n + m] = Bh * dt
    M[n : n + m, n + m :] = np.eye(m)
    E = scipy.linalg.expm(M)
    Phi, G1, G2 = E[:n, :n], E[:n, n : n + m], E[:n, n + m :]
    return Phi, (G1 - G2)[:, :3], G2[:, :3], G1[:, 3].copy()


def climb_rate(phi: np.ndarray, theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``ḣ = sθ v_x − cθ (sφ v_y + cφ v_z)`` (m/s): the climb rate of body-axis velocity ``v (…×3)``
    at roll ``φ`` and pitch ``θ`` (rad)."""
    return np.sin(theta) * v[..., 0] - np.cos(theta) * (np.sin(phi) * v[..., 1] + np.cos(phi) * v[..., 2])


class AirframeStream:
    """The perturbation state under the gust, in consecutive chunks of samples ``dt`` s apart: the state,
    the last gust sample and the last climb-rate correction carry over from one chunk to the next (the
    first chunk starts at rest, ``x = 0`` at its first sample), so chunks make the same trajectory as
    one call over all of them.

    ``next(g, nominal)`` → ``(x (n×10), ẋ (n×10))`` of the next ``n`` gust samples ``g (n×3)``, m/s.
    ``nominal``: ``(φ̄, θ̄, v̄)``, the nominal path's roll and pitch (rad, ``n``) and body-axis
    velocity (m/s, ``n×3``) at the same samples, or None. With it ``Δh`` follows the exact climb rate
    (H2) instead of its linearisation (L5): the correction

        r = ḣ(φ̄ + Δφ, θ̄ + Δθ, v̄ + [Δu, Δv, Δw]) − ḣ(φ̄, θ̄, v̄) − Δḣ_(L5)                 (H2)

    (:func:`climb_rate`), held over each step, enters ``Δh`` through ``Γ_h = ∫₀^Δt e^{As} ds e_h``:

        x₊ = Φ x + (Γ₁ − Γ₂) g + Γ₂ g₊ + Γ_h r                                          (H3)

    so the autopilot holds the aircraft's altitude, not its linearised one (the second-order terms of
    the climb rate, chiefly ``cθ₀ Δθ Δu``, do not average to zero: nose up when slow). ``r`` enters
    ``Δh``'s equation only, so the other states' rates stay exactly ``A x + B g``; ``ẋ`` of ``Δh``
    includes ``r``.
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, dt: float, loop: AltitudeLoop | None = None) -> None:
        """``loop``: the altitude loop's pitch-command limit (eq. L6; None: unlimited)."""
        self.loop = loop
        self.A = np.ascontiguousarray(A, dtype=float)
        self.B = np.ascontiguousarray(B, dtype=float)
        if self.A.shape != (10, 10) or self.B.shape != (10, 3):
            raise ValueError(f"A must be 10x10 and B 10x3, got {self.A.shape} and {self.B.shape}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be > 0, got {dt}")
        self.dt = float(dt)
        self._x: np.ndarray | None = None
        self._g: np.ndarray | None = None
        self._r = 0.0

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        """``(x, g, r)`` at the last sample so far (None before the first chunk)."""
        return None if self._x is None or self._g is None else (self._x.copy(), self._g.copy(), self._r)

    def next(
        self, g: np.ndarray, nominal: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        g = np.asarray(g, dtype=float).reshape(-1, 3)
        n = g.shape[0]
        x = np.zeros((n, 10))
        if n == 0:
            return x, x.copy()
        Phi, Ga, Gb, Gh = _foh(self.A.tobytes(), self.B.tobytes(), self.dt)
        if self._x is None or self._g is None:  # at rest at the first sample
            xk, out, r_prev = np.zeros(10), x[1:], None
            drive = g[:-1] @ Ga.T + g[1:] @ Gb.T
        else:  # one step (H1) on from the last sample of the chunk before
            xk, out, r_prev = self._x, x, self._r
            drive = np.concatenate([self._g[None], g[:-1]]) @ Ga.T + g @ Gb.T
        PhiT = Phi.T
        r = np.zeros(n)
        loop = self.loop
        Gs = None if loop is None else _zoh(self.A.tobytes(), np.ascontiguousarray(loop.b, dtype=float).tobytes(), self.dt)

        def limited(x_new: np.ndarray, x_old: np.ndarray) -> np.ndarray:
            """The step from ``x_old`` with the command the limit took away at its start (eq. L6)."""
            if Gs is None:
                return x_new
            assert loop is not None
            sk = float(loop.excess(x_old[H]))
            return x_new if sk == 0.0 else x_new + Gs * sk

        if nominal is None:
            for k in range(drive.shape[0]):
                xk = limited(xk @ PhiT + drive[k], xk)
                out[k] = xk
        else:
            phi, theta, v = (np.asarray(a, dtype=float) for a in nominal)
            if phi.shape != (n,) or theta.shape != (n,) or v.shape != (n, 3):
                raise ValueError(f"nominal must be (n,), (n,), (n, 3) for n = {n} gust samples")
            base = climb_rate(phi, theta, v).tolist()
            ph, th, vx, vy, vz = phi.tolist(), theta.tolist(), *v.T.tolist()
            a_h = self.A[H]

            def correction(k: int, xk: np.ndarray) -> float:
                t, f = th[k] + xk[3], ph[k] + xk[8]
                ct = math.cos(t)
                exact = math.sin(t) * (vx[k] + xk[0]) - ct * (
                    math.sin(f) * (vy[k] + xk[5]) + math.cos(f) * (vz[k] + xk[1])
                )
                return exact - base[k] - float(a_h @ xk)

            lag = 0 if r_prev is None else 1  # step k starts from sample k − lag of this chunk
            for k in range(drive.shape[0]):
                i = k - lag
                if i < 0:  # from the chunk before's last sample
                    rk = r_prev
                else:
                    rk = r[i] = correction(i, xk)
                xk = limited(xk @ PhiT + drive[k] + Gh * rk, xk)
                out[k] = xk
            r[-1] = correction(n - 1, xk)
        self._x, self._g, self._r = x[-1].copy(), g[-1].copy(), float(r[-1])
        xd = x @ self.A.T + g @ self.B.T
        xd[:, H] += r
        if loop is not None:
            xd += np.outer(loop.excess(x[:, H]), loop.b)
        return x, xd


def respond(
    A: np.ndarray,
    B: np.ndarray,
    g: np.ndarray,
    dt: float,
    nominal: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    loop: AltitudeLoop | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The perturbation state ``x (n×10)`` from rest and its rate ``ẋ`` under the gust ``g (n×3)`` (m/s)
    sampled every ``dt`` s (first-order hold, eq. H1; ``nominal``, ``loop``: see :class:`AirframeStream`)."""
    return AirframeStream(A, B, dt, loop).next(g, nominal)


def is_stable(A: np.ndarray) -> bool:
    """Every eigenvalue of the closed loop in the left half-plane."""
    return bool(np.all(np.linalg.eigvals(A).real < 0.0))
