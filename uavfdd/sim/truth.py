"""Kinematically consistent truth flights and measurement noise (the model of Lu et al. 2021, eqs. 13–22,
and the profiles of its Section IV reference simulation and of a small UAV).

The flight is defined analytically, so every derivative is exact:

* nominal airspeed ``V(t)``, angle of attack ``α(t) = α_trim (V₀/V)²`` (constant lift), ``β = 0``;
* turn rate ``ψ̇(t)`` made of smooth (logistic) pulses, ``ψ`` its closed-form integral (softplus),
  bank for a coordinated turn ``φ = atan(ψ̇ V / g)``;
* pitch ``θ = atan(cos φ tan α) + Θ(t)``: level flight for ``Θ = 0`` (the body-axis air velocity then
  has no vertical NED component), climbs and descents from pitch pulses ``Θ(t)``.

The nominal body-axis air velocity is ``v_nom = V [cα cβ, sβ, sα cβ]``; the ground velocity is
``v_g = R_bnᵀ v_nom + W`` (steady wind ``W`` in NED), so the path is independent of the
turbulence (a perfectly tracking autopilot). With body-axis turbulence ``V_t`` the air velocity is
``v_a = R_bn v_g − R_bn W − V_t = v_nom − V_t`` and ``[V, α, β] = air_data(v_a)``.

Inputs, exactly: body rates from the Euler rates (inverse of eqs. 16–18)

    p = φ̇ − ψ̇ sθ,   q = θ̇ cφ + ψ̇ cθ sφ,   r = −θ̇ sφ + ψ̇ cθ cφ,

specific force ``A = R_bn (a_g − g e_down) = v̇_nom + ω × v_nom − g_b`` with
``g_b = g [−sθ, sφ cθ, cφ cθ]``; the steady wind drops out. Then ``ẋ = f̄(x, u)`` without turbulence
and ``ẋ = f̄(x, u) + E(x) d`` with ``d = −V̇_t − ω × V_t`` (eqs. 3, 21), ``V̇_t`` the exact rate of the
smoothed Dryden model (:mod:`uavfdd.sim.turbulence`). ``g = 9.81`` as in the model (eqs. 13–21).

With ``airframe="linear"`` the gusts also move the aircraft: the perturbation of :mod:`uavfdd.sim.airframe`
(``[Δu, Δv, Δw]`` added to ``v_nom``, ``[Δφ, Δθ, Δψ]`` to the Euler angles, with their exact rates)
enters before the body rates, the specific force and the ground path are formed, so all of the above
still holds exactly, about the perturbed attitude and velocity.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from .. import atmosphere
from ..channels import DEG_TO_RAD
from ..estimator.model import G0, air_data_from_body_velocity, turbulence_term, wrap_angle
from .airframe import AirframeStream, altitude_loop, check_airframe, is_stable
from .airframe import system as airframe_system
from .turbulence import DrydenStream, resolve_turbulence, simulate_dryden_with_rate


@dataclass(frozen=True)
class ManoeuvreSettings:
    """A repeating cycle of gentle manoeuvres (times as fractions of ``period_s``).

    Per cycle: a right coordinated turn at ``bank_deg`` (0.13–0.33), a climb at ``+pitch_deg``
    (0.40–0.53) and a descent at ``−pitch_deg`` (0.57–0.70), a speed increase by ``speed_delta``
    (0.75–0.92) overlapping a left turn (0.78–0.95). Transitions are logistic with time scale
    ``transition_s`` (10–90 % rise in about 4.4 × that), so the flight is C^∞.
    """

    bank_deg: float = 25.0
    pitch_deg: float = 4.0
    speed_delta: float = 3.0
    alpha_trim_deg: float = 4.0
    period_s: float = 60.0
    transition_s: float = 1.0
    heading0_deg: float = 30.0


@dataclass(frozen=True)
class Profile:
    """A simulated vehicle: flight condition, sensor noise and telemetry rates.

    ``input_noise_std``: ``[A_x, A_y, A_z]`` (m/s²) and ``[p, q, r]`` (rad/s);
    ``meas_noise_std``: ``[V (m/s), α, β, φ, θ, ψ (rad)]``; ``imu_quant``: ``(accel step m/s²,
    gyro step rad/s)`` or ``None``; ``airspeed_eas``: the airspeed sensor reports EAS (converted
    from the noisy TAS with the ISA density at the current altitude); ``rates``: MAVLink message
    name → Hz; ``imu_message``: ``"SCALED_IMU"`` (int16 mG, mrad/s) or ``"HIGHRES_IMU"`` (float SI);
    ``turbulence_cutoff_hz``: smoothing cutoff of the Dryden model (see :mod:`.turbulence`).
    """

    name: str
    airspeed: float
    altitude: float
    base_rate_hz: float
    input_noise_std: tuple[float, float, float, float, float, float]
    meas_noise_std: tuple[float, float, float, float, float, float]
    imu_quant: tuple[float, float] | None = None
    airspeed_eas: bool = True
    rates: Mapping[str, float] = field(default_factory=dict)
    manoeuvre: ManoeuvreSettings = field(default_factory=ManoeuvreSettings)
    wind_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence_cutoff_hz: float = 5.0
    imu_message: str = "SCALED_IMU"


_MG = 9.80665e-3  # 1 mG in m/s² (SCALED_IMU units)

PROFILES: dict[str, Profile] = {
    # The paper's reference simulation (Section IV): 100 Hz, std = sqrt(diag Q) and sqrt(diag R).
    "paper": Profile(
        name="paper",
        airspeed=256.0,
        altitude=5000.0,
        base_rate_hz=100.0,
        input_noise_std=(1e-2, 1e-2, 1e-2, float(np.sqrt(3e-8)), float(np.sqrt(3e-8)), float(np.sqrt(3e-8))),
        meas_noise_std=(1e-1,) + (float(np.sqrt(3e-6)),) * 2 + (float(np.sqrt(3e-8)),) * 3,
        imu_quant=None,
        airspeed_eas=True,
        rates=MappingProxyType({
            "HIGHRES_IMU": 100.0,
            "ATTITUDE": 100.0,
            "VFR_HUD": 100.0,
            "SCALED_PRESSURE": 100.0,
            "AIRSPEED": 100.0,
            "AOA_SSA": 100.0,
            "GLOBAL_POSITION_INT": 100.0,
            "HEARTBEAT": 1.0,
            "SYSTEM_TIME": 1.0,
        }),
        manoeuvre=ManoeuvreSettings(
            bank_deg=20.0, pitch_deg=2.0, speed_delta=10.0, alpha_trim_deg=2.0, period_s=60.0, transition_s=2.0
        ),
        turbulence_cutoff_hz=10.0,
        imu_message="HIGHRES_IMU",
    ),
    # Small fixed-wing with MEMS sensors.
    "uav": Profile(
        name="uav",
        airspeed=22.0,
        altitude=100.0,
        base_rate_hz=50.0,
        input_noise_std=(0.08, 0.08, 0.08, 0.005, 0.005, 0.005),
        meas_noise_std=(0.35, 0.25 * DEG_TO_RAD, 0.25 * DEG_TO_RAD, 0.2 * DEG_TO_RAD, 0.2 * DEG_TO_RAD, 1.0 * DEG_TO_RAD),
        imu_quant=(_MG, 1e-3),
        airspeed_eas=True,
        rates=MappingProxyType({
            "SCALED_IMU": 50.0,
            "ATTITUDE": 50.0,
            "VFR_HUD": 10.0,
            "SCALED_PRESSURE": 10.0,
            "AIRSPEED": 10.0,
            "AOA_SSA": 20.0,
            "GLOBAL_POSITION_INT": 5.0,
            "HEARTBEAT": 1.0,
            "SYSTEM_TIME": 1.0,
        }),
        manoeuvre=ManoeuvreSettings(),
        wind_ned=(3.0, 1.5, 0.0),
        turbulence_cutoff_hz=5.0,
        imu_message="SCALED_IMU",
    ),
}


def get_profile(name: str | Profile) -> Profile:
    """Profile by name (``"uav"``, ``"paper"``); a :class:`Profile` is returned unchanged."""
    if isinstance(name, Profile):
        return name
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown profile {name!r}; choose from {sorted(PROFILES)}") from None


@dataclass(frozen=True, eq=False)
class Truth:
    """A sampled truth flight; arrays share the leading axis ``n``; times ``t`` in s from the start.

    ``x``: ``[V (TAS), α, β, φ, θ, ψ]`` (ψ wrapped to (−π, π]); ``u``: true ``[A_x, A_y, A_z, p, q, r]``;
    ``wind_body``: total wind (steady + turbulence) in body axes; ``turbulence_body`` and
    ``turbulence_rate``: ``V_t`` and ``V̇_t``; ``d``: turbulence term (eq. 3); ``vel_ned``, ``pos_ned``:
    ground velocity and position from the start point (m, NED); ``alt``: altitude AMSL (m);
    ``pressure`` (Pa), ``temperature`` (K), ``density`` (kg/m³): ISA at ``alt``; ``eas``: true EAS;
    ``airframe``: how the aircraft responds to the gusts (:data:`uavfdd.sim.airframe.AIRFRAMES`).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    wind_body: np.ndarray
    turbulence_body: np.ndarray
    turbulence_rate: np.ndarray
    d: np.ndarray
    vel_ned: np.ndarray
    pos_ned: np.ndarray
    alt: np.ndarray
    pressure: np.ndarray
    temperature: np.ndarray
    density: np.ndarray
    eas: np.ndarray
    profile: str
    turbulence: tuple[float, float] | None
    seed: int
    rate_hz: float
    airframe: str = "kinematic"

    def __len__(self) -> int:
        return int(self.t.shape[0])


# ---------------------------------------------------------------------------------------------
# smooth building blocks


def _sig(z: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * z))


class _Pulses:
    """``f(t) = Σ aᵢ [σ((t−onᵢ)/w) − σ((t−offᵢ)/w)]`` with exact derivatives and integral (from 0)."""

    def __init__(self, pulses: list[tuple[float, float, float]], w: float) -> None:
        self.p = pulses
        self.w = float(w)

    def f(self, t: np.ndarray) -> np.ndarray:
        out = np.zeros_like(t)
        for a, on, off in self.p:
            out += a * (_sig((t - on) / self.w) - _sig((t - off) / self.w))
        return out

    def d1(self, t: np.ndarray) -> np.ndarray:
        out = np.zeros_like(t)
        for a, on, off in self.p:
            for sgn, c in ((1.0, on), (-1.0, off)):
                s = _sig((t - c) / self.w)
                out += sgn * a * s * (1.0 - s) / self.w
        return out

    def integral(self, t: np.ndarray) -> np.ndarray:
        """``∫₀^t f``: ``w [softplus((t−c)/w) − softplus(−c/w)]`` per edge."""
        out = np.zeros_like(t)
        w = self.w
        for a, on, off in self.p:
            for sgn, c in ((1.0, on), (-1.0, off)):
                out += sgn * a * w * (np.logaddexp(0.0, (t - c) / w) - np.logaddexp(0.0, -c / w))
        return out


def _schedule(m: ManoeuvreSettings, V0: float, duration: float, enabled: bool) -> tuple[_Pulses, ...]:
    turn, pitch, speed = [], [], []
    if enabled:
        r1 = G0 * np.tan(m.bank_deg * DEG_TO_RAD) / V0
        P = m.period_s
        k = 0
        while k * P < duration + P:
            o = k * P
            turn += [(r1, o + 0.13 * P, o + 0.33 * P), (-r1, o + 0.78 * P, o + 0.95 * P)]
            pitch += [(m.pitch_deg * DEG_TO_RAD, o + 0.40 * P, o + 0.53 * P), (-m.pitch_deg * DEG_TO_RAD, o + 0.57 * P, o + 0.70 * P)]
            speed += [(m.speed_delta, o + 0.75 * P, o + 0.92 * P)]
            k += 1
    w = m.transition_s
    return _Pulses(turn, w), _Pulses(pitch, w), _Pulses(speed, w)


def _rot_bn(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """NED → body rotation ``R_x(φ) R_y(θ) R_z(ψ)``, shape ``(n, 3, 3)``."""
    cp, sp, ct, st, cs, ss = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    R = np.empty(phi.shape + (3, 3))
    R[..., 0, 0] = ct * cs
    R[..., 0, 1] = ct * ss
    R[..., 0, 2] = -st
    R[..., 1, 0] = sp * st * cs - cp * ss
    R[..., 1, 1] = sp * st * ss + cp * cs
    R[..., 1, 2] = sp * ct
    R[..., 2, 0] = cp * st * cs + sp * ss
    R[..., 2, 1] = cp * st * ss - sp * cs
    R[..., 2, 2] = cp * ct
    return R


def airframe_response(prof: Profile, rate: float) -> AirframeStream:
    """The linear airframe (:mod:`uavfdd.sim.airframe`) at the profile's trim (airspeed, level-flight
    pitch ``θ₀ = α_trim``, ISA density at the profile's altitude), sampled at ``rate`` Hz. The trim is
    the flight's, not a segment's, so every segment integrates the same system."""
    rho0 = float(atmosphere.isa(atmosphere.geopotential_altitude(prof.altitude)).density)
    V0 = float(prof.airspeed)
    A, B = airframe_system(V0, prof.manoeuvre.alpha_trim_deg * DEG_TO_RAD, rho0)
    if not is_stable(A):
        raise ValueError(f"the linear airframe's closed loop is unstable at the trim of profile {prof.name!r}")
    return AirframeStream(A, B, 1.0 / rate, altitude_loop(V0, rho0))


@dataclass
class TruthSegment:
    """Samples ``first`` … ``first + n − 1`` of a longer flight (:class:`TruthStream`), and what carries
    over from the segment before: the turbulence filters' state, the last position and velocity, and the
    linear airframe's state with the gust sample it was last driven by."""

    first: int
    n: int
    turbulence: DrydenStream | None = None
    pos_end: np.ndarray | None = None
    vel_end: np.ndarray | None = None
    airframe: AirframeStream | None = None


def generate_truth(
    profile: str | Profile,
    duration_s: float,
    turbulence: str | int | tuple[float, float] | None = None,
    seed: int = 0,
    manoeuvres: bool = True,
    rate_hz: float | None = None,
    segment: TruthSegment | None = None,
    airframe: str = "kinematic",
) -> Truth:
    """Sample a truth flight of ``duration_s`` seconds at ``rate_hz`` (default: the profile's base rate).

    ``turbulence``: ``(L, σ)``, a Table I case (1–4), a level name or ``None``. ``seed`` drives the
    turbulence only (noise is drawn by :func:`measure` or the vehicle). ``segment``: only those samples
    of the flight (see :class:`TruthStream`); times stay those of the whole flight. ``airframe``:
    ``kinematic`` (the path is flown exactly, gusts change only the air data) or ``linear`` (the gusts
    move the aircraft through the linear dynamics of :mod:`uavfdd.sim.airframe`, from rest at the
    start of the flight).
    """
    prof = get_profile(profile)
    rate = float(prof.base_rate_hz if rate_hz is None else rate_hz)
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration must be positive, got {duration_s}")
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be positive, got {rate}")
    turb = resolve_turbulence(turbulence)
    check_airframe(airframe)
    n = int(round(duration_s * rate)) + 1 if segment is None else segment.n
    t = (np.arange(n) if segment is None else segment.first + np.arange(n)) / rate
    m = prof.manoeuvre
    V0 = float(prof.airspeed)
    turn, pitch, speed = _schedule(m, V0, float(duration_s), manoeuvres)

    # airspeed and angle of attack (constant lift: α ∝ 1/V²)
    V = V0 + speed.f(t)
    Vd = speed.d1(t)
    a_trim = m.alpha_trim_deg * DEG_TO_RAD
    alpha = a_trim * (V0 / V) ** 2
    alpha_d = -2.0 * alpha * Vd / V
    beta = np.zeros(n)
    beta_d = np.zeros(n)
    # heading and coordinated bank
    psi_d = turn.f(t)
    psi_dd = turn.d1(t)
    psi = m.heading0_deg * DEG_TO_RAD + turn.integral(t)
    k = psi_d * V / G0
    phi = np.arctan(k)
    phi_d = (psi_dd * V + psi_d * Vd) / G0 / (1.0 + k**2)
    # pitch: level flight plus climb/descent pulses
    c = np.cos(phi) * np.tan(alpha)
    theta = np.arctan(c) + pitch.f(t)
    c_d = -np.sin(phi) * phi_d * np.tan(alpha) + np.cos(phi) * alpha_d / np.cos(alpha) ** 2
    theta_d = c_d / (1.0 + c**2) + pitch.d1(t)

    # nominal body-axis air velocity and its body-frame derivative
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    v_nom = V[:, None] * np.stack([ca * cb, sb, sa * cb], axis=-1)
    v_nom_d = Vd[:, None] * np.stack([ca * cb, sb, sa * cb], axis=-1) + V[:, None] * np.stack(
        [-sa * cb * alpha_d - ca * sb * beta_d, cb * beta_d, ca * cb * alpha_d - sa * sb * beta_d], axis=-1
    )

    # turbulence (body axes, Dryden at the profile airspeed)
    if turb is None:
        vt = np.zeros((n, 3))
        vt_d = np.zeros((n, 3))
    elif segment is not None and segment.turbulence is not None:
        vt, vt_d = segment.turbulence.next(n)
    else:
        L, sigma = turb
        vt, vt_d = simulate_dryden_with_rate(
            n, 1.0 / rate, V0, L, sigma, np.random.default_rng(seed), cutoff=2 * np.pi * prof.turbulence_cutoff_hz
        )
    if airframe == "linear" and turb is not None:  # the gusts move the aircraft (:mod:`.airframe`)
        if segment is None:
            response = airframe_response(prof, rate)
        else:  # the state carries over from the segment before
            if segment.airframe is None:
                segment.airframe = airframe_response(prof, rate)
            response = segment.airframe
        dx, dx_d = response.next(vt, (phi, theta, v_nom))  # Δh from the exact climb rate
        v_nom = v_nom + dx[:, [0, 5, 1]]
        v_nom_d = v_nom_d + dx_d[:, [0, 5, 1]]
        phi, theta, psi = phi + dx[:, 8], theta + dx[:, 3], psi + dx[:, 9]
        phi_d, theta_d, psi_d = phi_d + dx_d[:, 8], theta_d + dx_d[:, 3], psi_d + dx_d[:, 9]

    # body rates (inverse of eqs. 16–18), specific force
    sp, cp, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    omega = np.stack([phi_d - psi_d * st, theta_d * cp + psi_d * ct * sp, -theta_d * sp + psi_d * ct * cp], axis=-1)
    g_b = G0 * np.stack([-st, sp * ct, cp * ct], axis=-1)
    A = v_nom_d + np.cross(omega, v_nom) - g_b
    u = np.concatenate([A, omega], axis=-1)

    d = turbulence_term(vt, vt_d, omega)
    air = air_data_from_body_velocity(v_nom - vt)
    x = np.concatenate([air, phi[:, None], theta[:, None], wrap_angle(psi)[:, None]], axis=-1)

    # ground path
    R = _rot_bn(phi, theta, psi)
    W = np.asarray(prof.wind_ned, dtype=float)
    vel = np.einsum("nji,nj->ni", R, v_nom) + W
    pos = np.zeros((n, 3))
    if n > 1:
        pos[1:] = np.cumsum(0.5 * (vel[1:] + vel[:-1]) / rate, axis=0)
    if segment is not None:
        if segment.pos_end is not None and segment.vel_end is not None:
            pos += segment.pos_end + 0.5 * (vel[0] + segment.vel_end) / rate
        segment.pos_end, segment.vel_end = pos[-1].copy(), vel[-1].copy()
    alt = prof.altitude - pos[:, 2]
    wind_body = np.einsum("nij,j->ni", R, W) + vt
    st_atm = atmosphere.isa(atmosphere.geopotential_altitude(alt))
    rho = np.asarray(st_atm.density, dtype=float)
    eas = x[:, 0] * np.sqrt(rho / atmosphere.RHO0)
    return Truth(
        t=t,
        x=x,
        u=u,
        wind_body=wind_body,
        turbulence_body=vt,
        turbulence_rate=vt_d,
        d=d,
        vel_ned=vel,
        pos_ned=pos,
        alt=alt,
        pressure=np.asarray(st_atm.pressure, dtype=float),
        temperature=np.asarray(st_atm.temperature, dtype=float),
        density=rho,
        eas=eas,
        profile=prof.name,
        turbulence=turb,
        seed=int(seed),
        rate_hz=rate,
        airframe=airframe,
    )


class TruthStream:
    """The flight of :func:`generate_truth` in segments of ``segment_s`` seconds, for flights too long to
    hold in memory at once: times, manoeuvres and the path are those of the whole flight; the
    turbulence continues from segment to segment (drawn in chunks, so a flight longer than one segment
    is not bit-identical to :func:`generate_truth`'s), and so does the linear airframe's state
    (``airframe``). Iterating yields each segment's :class:`Truth`."""

    def __init__(self, profile: str | Profile, duration_s: float, turbulence: str | int | tuple[float, float] | None = None,
                 seed: int = 0, manoeuvres: bool = True, rate_hz: float | None = None, segment_s: float = 600.0,
                 airframe: str = "kinematic") -> None:
        self.profile = get_profile(profile)
        self.airframe = check_airframe(airframe)
        self.args = (duration_s, turbulence, seed, manoeuvres)
        self.rate = float(self.profile.base_rate_hz if rate_hz is None else rate_hz)
        if not (np.isfinite(segment_s) and segment_s > 0):
            raise ValueError(f"segment_s must be positive, got {segment_s}")
        self.segment_s = float(segment_s)

    @property
    def n(self) -> int:
        """Samples in the whole flight."""
        return int(round(self.args[0] * self.rate)) + 1

    def __iter__(self) -> Iterator[Truth]:
        duration_s, turbulence, seed, manoeuvres = self.args
        turb = resolve_turbulence(turbulence)
        stream = None
        if turb is not None:
            stream = DrydenStream(1.0 / self.rate, float(self.profile.airspeed), turb[0], turb[1],
                                  np.random.default_rng(seed), 2 * np.pi * self.profile.turbulence_cutoff_hz)
        per = max(1, int(round(self.segment_s * self.rate)))
        seg = TruthSegment(0, 0, stream)
        for first in range(0, self.n, per):
            seg.first, seg.n = first, min(per, self.n - first)
            yield generate_truth(self.profile, duration_s, turbulence, seed, manoeuvres, self.rate, segment=seg,
                                 airframe=self.airframe)


def quantise(values: np.ndarray, step: float | None) -> np.ndarray:
    """Round to the nearest multiple of ``step`` (no-op for ``None``)."""
    if step is None:
        return np.asarray(values, dtype=float)
    return np.round(np.asarray(values, dtype=float) / step) * step


def noisy_input(u: np.ndarray, profile: Profile, rng: np.random.Generator) -> np.ndarray:
    """``u_m = u + w`` (eq. 20), ``w ~ N(0, diag(input_noise_std²))``, quantised as the profile says."""
    u = np.asarray(u, dtype=float)
    um = u + rng.standard_normal(u.shape) * np.asarray(profile.input_noise_std)
    if profile.imu_quant is not None:
        um[..., :3] = quantise(um[..., :3], profile.imu_quant[0])
        um[..., 3:] = quantise(um[..., 3:], profile.imu_quant[1])
    return um


def noisy_measurement(x: np.ndarray, profile: Profile, rng: np.random.Generator) -> np.ndarray:
    """``y = x + ν`` (eq. 22 without faults), ``ν ~ N(0, diag(meas_noise_std²))``, heading wrapped."""
    x = np.asarray(x, dtype=float)
    y = x + rng.standard_normal(x.shape) * np.asarray(profile.meas_noise_std)
    y[..., 5] = wrap_angle(y[..., 5])
    return y


def measure(truth: Truth, profile: str | Profile, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Noisy input and measurement at every truth sample: ``(u_m (n,6), y (n,6))``."""
    prof = get_profile(profile)
    um = noisy_input(truth.u, prof, rng)
    y = noisy_measurement(truth.x, prof, rng)
    return um, y
