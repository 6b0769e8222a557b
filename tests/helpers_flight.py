"""A flight whose IMU input changes a lot from one sample to the next, built backwards from its truth.

The truth ``x(t) = [V, α, β, φ, θ, ψ]`` is a trim plus sums of sinusoids up to ``f_max`` Hz; the
IMU input that flies it is the kinematic model (eqs. 13–18) solved for ``u`` at each sample time,
``u = −G(x)⁻¹ (ẋ − f̄(x, 0))``, so the model with that input follows the truth to within its
linear interpolation between samples. Like a real ArduPlane SITL loiter in turbulence (AoA moving
several degrees in 50 ms, matched by the accelerometers), a lost IMU sample there is a lost
stretch of input that the model cannot interpolate across.
"""

from __future__ import annotations

import math

import numpy as np

from uavfdd.estimator.model import G_matrix, f_bar
from uavfdd.samples import Airspeed, AngleOfAttack, Attitude, Heartbeat, Imu, Sideslip

IMU_HZ = 50.0
VANE_HZ = 20.0
AIRSPEED_HZ = 10.0


def _truth(t: np.ndarray, amp: dict[int, list[tuple[float, float, float]]], x0: np.ndarray,
           onset_s: float | None = None, rise_s: float = 0.1):
    """x(t) and ẋ(t) (each ``(len(t), 6)``): ``x0`` plus ``E(t) Σ A sin(2π f t + φ)`` per row, the
    envelope ``E`` 1 throughout, or (``onset_s``) ``(1 + tanh((t − onset_s) / rise_s)) / 2``: calm
    before, the motion's full amplitude from a few ``rise_s`` after."""
    x = np.tile(x0, (t.size, 1))
    xd = np.zeros_like(x)
    if onset_s is None:
        e, ed = np.ones_like(t), np.zeros_like(t)
    else:
        th = np.tanh((t - onset_s) / rise_s)
        e, ed = 0.5 * (1.0 + th), 0.5 * (1.0 - th * th) / rise_s
    for row, comps in amp.items():
        for a, f, ph in comps:
            w = 2.0 * math.pi * f
            sn = a * np.sin(w * t + ph)
            x[:, row] += e * sn
            xd[:, row] += e * a * w * np.cos(w * t + ph) + ed * sn
    return x, xd


def violent_flight(seconds: float = 120.0, seed: int = 3, imu_loss: float = 0.0, f_max: float = 8.0,
                   scale: float = 1.0, onset_s: float | None = None, imu_every: int = 1,
                   n_freqs: int = 6, vane_noise_deg: float = 0.1) -> list:
    """Samples of vehicle 1 (armed), time-ordered, with a fraction ``imu_loss`` of the IMU samples
    lost at random (seeded): 50 Hz IMU and attitude, 20 Hz AoA and sideslip, 10 Hz airspeed, each
    reading the truth plus white noise (0.3 m/s, 0.1° unless told, 0.05° for the attitude). ``scale`` multiplies
    the motion's amplitudes, spread over ``n_freqs`` frequencies from 0.2 Hz to ``f_max``; with
    ``onset_s`` the air is calm until then (:func:`_truth`); ``imu_every``: one IMU sample of every
    that many is sent (a ground station's lower stream rate); ``vane_noise_deg``: the vanes' noise σ."""
    rng = np.random.default_rng(seed)
    deg = math.radians
    x0 = np.array([22.0, deg(4.0), 0.0, 0.0, deg(3.0), 0.0])
    freqs = np.linspace(0.2, f_max, n_freqs)

    def comps(a_total: float) -> list[tuple[float, float, float]]:
        return [(scale * a_total / len(freqs), float(f), float(rng.uniform(0, 2 * math.pi))) for f in freqs]

    amp = {0: comps(3.0), 1: comps(deg(6.0)), 2: comps(deg(3.0)), 3: comps(deg(12.0)), 4: comps(deg(6.0)),
           5: [(deg(20.0), 0.05, 0.0)]}
    n = int(seconds * IMU_HZ)
    t = np.arange(1, n + 1) / IMU_HZ + 10.0
    x, xd = _truth(t, amp, x0, onset_s)
    f0 = f_bar(x, np.zeros_like(x))
    G = G_matrix(x)
    u = -np.linalg.solve(G, (xd - f0)[..., None])[..., 0]
    keep = (rng.random(n) >= imu_loss) & (np.arange(n) % imu_every == 0)
    out: list = [Heartbeat(t=t[0] - 0.5, sysid=1, vehicle_type=1, autopilot=3, armed=True)]
    step_v, step_a = int(IMU_HZ / VANE_HZ * 2), int(IMU_HZ / AIRSPEED_HZ)
    for k in range(n):
        tk = float(t[k])
        if keep[k]:
            out.append(Imu(tk, 1, *map(float, u[k])))
        out.append(Attitude(tk, 1, *(float(x[k, i] + rng.normal(0, deg(0.05))) for i in (3, 4, 5))))
        if (2 * k) % step_v < 2:  # 20 Hz on a 50 Hz clock: 2 of every 5 samples
            out.append(AngleOfAttack(tk, 1, float(x[k, 1] + rng.normal(0, deg(vane_noise_deg)))))
            out.append(Sideslip(tk, 1, float(x[k, 2] + rng.normal(0, deg(vane_noise_deg)))))
        if k % step_a == 0:
            v = float(x[k, 0] + rng.normal(0, 0.3))
            out.append(Airspeed(tk, 1, tas=v, indicated=v))
    return out
