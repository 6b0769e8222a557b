"""Dryden turbulence, eqs. (35)–(37) of Lu et al. (2021).

Conventions
-----------
Spectra are **one-sided in temporal frequency** ``ω`` (rad/s, ``ω ≥ 0``): the variance of a component
is ``σ² = ∫₀^∞ Φ(ω) dω``. With ``Ω = ω / V`` the spatial frequency and isotropic ``L``, ``σ``:

    Φ_u(ω) = σ² (2L/(πV)) / (1 + (Lω/V)²)                                  (35)
    Φ_v(ω) = σ² (L/(πV)) (1 + 3(Lω/V)²) / (1 + (Lω/V)²)²                   (36)
    Φ_w(ω) = Φ_v(ω)                                                         (37)

The shaping filters of these spectra are driven by white noise of (two-sided) intensity ``π``; with that
intensity ``Φ(ω) = |H(jω)|²`` exactly, ``H`` the filter's transfer function. The discrete generator
uses the exact discretisation of the continuous filter (``A_d = e^{AΔt}``, process covariance
``Q_d = P∞ − A_d P∞ A_dᵀ`` with ``P∞`` the stationary covariance from the Lyapunov equation) and starts
from the stationary distribution, so the variance is ``σ²`` at any sampling rate. To compare with a
Welch estimate in units²/Hz (scipy's one-sided density), use ``Φ(ω) = P(f) / (2π)``, ``ω = 2πf``.

Smoothness
----------
Dryden paths are not differentiable (``u_w`` is first order; ``v_w``, ``w_w`` have white-noise
feedthrough into their derivative), yet the turbulence term ``d = −V̇_w − ω × V_w`` (eq. 3) needs
``V̇_w``. With ``cutoff`` (rad/s) each component is additionally passed through a critically damped
second-order low-pass ``ω_c² / (s + ω_c)²`` and rescaled so its stationary standard deviation is still
exactly ``σ``. The output then has relative degree 3: ``V̇_w = C A z`` is an exact state-space output
(no finite differences) and the path is C². Choose ``ω_c`` well above ``V/L`` (the spectrum changes
only near and above ``ω_c``).

Levels
------
:data:`TURBULENCE_CASES` are Table I of the paper. :data:`TURBULENCE_LEVELS` are isotropic values for
a small UAV at about 100 m AGL, rounded from MIL-F-8785C low-altitude turbulence: ``σ_w = 0.1·W₂₀``
with ``W₂₀ = 15 / 30 / 45 kt`` for light / moderate / severe (0.77 / 1.54 / 2.31 m/s) and
``σ_u = σ_w / (0.177 + 0.000823 h)^0.4`` (≈ 1.4 σ_w at h = 328 ft), scale ``L_u = h / (0.177 +
0.000823 h)^1.2`` ≈ 260 m, ``L_w = h`` = 100 m. We take ``σ = 0.5 / 1.5 / 3.0 m/s`` and ``L = 200 m``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import scipy.linalg

TURBULENCE_CASES: dict[int, tuple[float, float]] = {
    1: (150.0, 0.25),
    2: (530.0, 0.25),
    3: (530.0, 2.0),
    4: (530.0, 6.4),
}
"""Table I of the paper: case → ``(L [m], σ [m/s])``."""

TURBULENCE_LEVELS: dict[str, tuple[float, float] | None] = {
    "none": None,
    "light": (200.0, 0.5),
    "moderate": (200.0, 1.5),
    "severe": (200.0, 3.0),
}
"""Named small-UAV levels: name → ``(L [m], σ [m/s])`` or ``None`` (see module docstring)."""

NOISE_INTENSITY = np.pi
"""Two-sided intensity of the white noise driving the shaping filters (then ``Φ(ω) = |H(jω)|²``)."""


def resolve_turbulence(spec: str | int | tuple[float, float] | None) -> tuple[float, float] | None:
    """``"moderate"``, ``"3"``, ``3``, ``(L, σ)`` or ``None`` → ``(L, σ)`` or ``None``.

    Raises ``ValueError`` for an unknown name or non-positive ``L`` / negative ``σ``.
    """
    if spec is None:
        return None
    if isinstance(spec, tuple):
        L, sigma = float(spec[0]), float(spec[1])
    elif isinstance(spec, (int, np.integer)) and not isinstance(spec, bool):
        if int(spec) not in TURBULENCE_CASES:
            raise ValueError(f"unknown turbulence case {spec}; cases are {sorted(TURBULENCE_CASES)}")
        L, sigma = TURBULENCE_CASES[int(spec)]
    elif isinstance(spec, str):
        key = spec.strip().lower()
        if key.isdigit():
            return resolve_turbulence(int(key))
        if key not in TURBULENCE_LEVELS:
            raise ValueError(
                f"unknown turbulence {spec!r}; use one of {list(TURBULENCE_LEVELS)} or a case {sorted(TURBULENCE_CASES)}"
            )
        return TURBULENCE_LEVELS[key]
    else:
        raise ValueError(f"cannot interpret turbulence {spec!r}")
    if not (L > 0 and np.isfinite(L)) or not (sigma >= 0 and np.isfinite(sigma)):
        raise ValueError(f"turbulence needs L > 0 and sigma >= 0, got L={L}, sigma={sigma}")
    if sigma == 0:
        return None
    return (L, sigma)


def psd_u(omega: np.ndarray | float, V: float, L: float, sigma: float) -> np.ndarray:
    """Longitudinal Dryden spectrum, eq. (35), one-sided in ω (rad/s), units (m/s)²/(rad/s)."""
    w = np.asarray(omega, dtype=float)
    x = L * w / V
    return sigma**2 * (2.0 * L / (np.pi * V)) / (1.0 + x**2)


def psd_v(omega: np.ndarray | float, V: float, L: float, sigma: float) -> np.ndarray:
    """Lateral Dryden spectrum, eq. (36), one-sided in ω (rad/s)."""
    w = np.asarray(omega, dtype=float)
    x2 = (L * w / V) ** 2
    return sigma**2 * (L / (np.pi * V)) * (1.0 + 3.0 * x2) / (1.0 + x2) ** 2


def psd_w(omega: np.ndarray | float, V: float, L: float, sigma: float) -> np.ndarray:
    """Vertical Dryden spectrum, eq. (37); identical to (36) for isotropic ``L``, ``σ``."""
    return psd_v(omega, V, L, sigma)


def dryden_filters(
    V: float, L: float, sigma: float
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Continuous shaping filters of eqs. (35)–(37) as ``((A_u, B_u, C_u), (A_vw, B_vw, C_vw))``.

    ``u̇_w = −(V/L) u_w + σ√(2V/(πL)) w′`` and, for ``v_w`` (and identically ``w_w``),
    ``[v̇; v̇*] = [[0, 1], [−V²/L², −2V/L]] [v; v*] + [σ√(3V/(πL)); (1−2√3) σ√(V³/(πL³))] w″``,
    output ``v_w = [1, 0] [v; v*]``. Driving noise of intensity π gives spectra (35)–(37).
    """
    _check(V, L, sigma)
    a = V / L
    A_u = np.array([[-a]])
    B_u = np.array([[sigma * np.sqrt(2.0 * V / (np.pi * L))]])
    C_u = np.array([[1.0]])
    A_v = np.array([[0.0, 1.0], [-(a**2), -2.0 * a]])
    B_v = np.array(
        [[sigma * np.sqrt(3.0 * V / (np.pi * L))], [(1.0 - 2.0 * np.sqrt(3.0)) * sigma * np.sqrt(V**3 / (np.pi * L**3))]]
    )
    C_v = np.array([[1.0, 0.0]])
    return (A_u, B_u, C_u), (A_v, B_v, C_v)


def _check(V: float, L: float, sigma: float) -> None:
    if not (np.isfinite(V) and V > 0):
        raise ValueError(f"Dryden filters need airspeed V > 0, got {V}")
    if not (np.isfinite(L) and L > 0):
        raise ValueError(f"Dryden filters need scale length L > 0, got {L}")
    if not (np.isfinite(sigma) and sigma >= 0):
        raise ValueError(f"Dryden filters need sigma >= 0, got {sigma}")


def _with_lowpass(A: np.ndarray, B: np.ndarray, C: np.ndarray, wc: float) -> tuple[np.ndarray, ...]:
    """Series connection ``Dryden → ω_c²/(s+ω_c)²`` (two first-order stages ``ω_c/(s+ω_c)``)."""
    n = A.shape[0]
    Aa = np.zeros((n + 2, n + 2))
    Aa[:n, :n] = A
    Aa[n, :n] = wc * C[0]
    Aa[n, n] = -wc
    Aa[n + 1, n] = wc
    Aa[n + 1, n + 1] = -wc
    Ba = np.zeros((n + 2, 1))
    Ba[:n] = B
    Ca = np.zeros((1, n + 2))
    Ca[0, n + 1] = 1.0
    return Aa, Ba, Ca


def continuous_model(V: float, L: float, sigma: float, cutoff: float | None = None) -> tuple[np.ndarray, ...]:
    """Block-diagonal continuous model of ``[u_w, v_w, w_w]``: ``ż = A z + B w``, ``V_w = C z``.

    ``w`` is 3-dimensional white noise of intensity π per component. With ``cutoff`` (rad/s) every
    component has the extra low-pass described in the module docstring and ``B`` is rescaled so
    each stationary std is exactly ``σ``. Returns ``(A, B, C, P∞)``.
    """
    _check(V, L, sigma)
    (Au, Bu, Cu), (Av, Bv, Cv) = dryden_filters(V, L, 1.0)
    blocks = [(Au, Bu, Cu), (Av, Bv, Cv), (Av, Bv, Cv)]
    if cutoff is not None:
        if not (np.isfinite(cutoff) and cutoff > 0):
            raise ValueError(f"cutoff must be a positive frequency in rad/s, got {cutoff}")
        blocks = [_with_lowpass(A, B, C, float(cutoff)) for A, B, C in blocks]
    scaled = []
    for A, B, C in blocks:
        P = scipy.linalg.solve_continuous_lyapunov(A, -NOISE_INTENSITY * (B @ B.T))
        var = float((C @ P @ C.T)[0, 0])
        scaled.append((A, B * (sigma / np.sqrt(var)), C))
    A = scipy.linalg.block_diag(*[b[0] for b in scaled])
    B = scipy.linalg.block_diag(*[b[1] for b in scaled])
    C = scipy.linalg.block_diag(*[b[2] for b in scaled])
    P = scipy.linalg.solve_continuous_lyapunov(A, -NOISE_INTENSITY * (B @ B.T))
    P = 0.5 * (P + P.T)
    return A, B, C, P


def _psd_sqrt(M: np.ndarray) -> np.ndarray:
    """Symmetric square root factor ``S`` with ``S Sᵀ = M`` (eigenvalues clipped at 0)."""
    w, U = np.linalg.eigh(0.5 * (M + M.T))
    return U * np.sqrt(np.clip(w, 0.0, None))


@lru_cache(maxsize=64)
def _discrete(V: float, L: float, sigma: float, dt: float, cutoff: float | None) -> tuple[np.ndarray, ...]:
    A, B, C, P = continuous_model(V, L, sigma, cutoff)
    Ad = scipy.linalg.expm(A * dt)
    Qd = P - Ad @ P @ Ad.T
    return Ad, _psd_sqrt(Qd), _psd_sqrt(P), A, C


def _simulate_states(
    n: int, dt: float, V: float, L: float, sigma: float, rng: np.random.Generator, cutoff: float | None,
    z0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` filter states, from the stationary distribution, or one step on from the state ``z0``."""
    if int(n) != n or n < 0:
        raise ValueError(f"n must be a non-negative integer, got {n}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be positive, got {dt}")
    Ad, Sq, Sp, A, C = _discrete(float(V), float(L), float(sigma), float(dt), None if cutoff is None else float(cutoff))
    m = Ad.shape[0]
    z = np.empty((int(n), m))
    if n == 0:
        return z, A, C
    noise = rng.standard_normal((int(n), m))
    if z0 is None:
        z[0] = Sp @ noise[0]
        inc = noise[1:] @ Sq.T
    else:
        inc = noise @ Sq.T
        z[0] = Ad @ z0 + inc[0]
        inc = inc[1:]
    zk = z[0]
    for k in range(1, int(n)):
        zk = Ad @ zk + inc[k - 1]
        z[k] = zk
    return z, A, C


def simulate_dryden(
    n: int,
    dt: float,
    V: float,
    L: float,
    sigma: float,
    rng: np.random.Generator,
    cutoff: float | None = None,
) -> np.ndarray:
    """``(n, 3)`` body-axis turbulence ``[u_w, v_w, w_w]`` (m/s) sampled every ``dt`` seconds.

    Exact discretisation of the shaping filters (module docstring), started from the stationary
    distribution: every sample has std ``σ`` per component. ``cutoff`` (rad/s) adds the smoothing
    low-pass; ``None`` gives pure Dryden with spectra (35)–(37).
    """
    z, _, C = _simulate_states(n, dt, V, L, sigma, rng, cutoff)
    return z @ C.T


def simulate_dryden_with_rate(
    n: int,
    dt: float,
    V: float,
    L: float,
    sigma: float,
    rng: np.random.Generator,
    cutoff: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Turbulence ``V_w`` and its exact time derivative ``V̇_w = C A z`` (both ``(n, 3)``, body axes).

    Needs the smoothing ``cutoff`` (rad/s): without it ``V̇_w`` does not exist (module docstring).
    Draws the same random numbers as :func:`simulate_dryden` with the same arguments.
    """
    if cutoff is None:
        raise ValueError("simulate_dryden_with_rate needs a smoothing cutoff: pure Dryden paths have no derivative")
    z, A, C = _simulate_states(n, dt, V, L, sigma, rng, cutoff)
    return z @ C.T, z @ (C @ A).T


class DrydenStream:
    """:func:`simulate_dryden_with_rate` in consecutive chunks, the shaping filters' state carried from
    one to the next (the first starts from the stationary distribution), for flights too long to hold
    at once. ``next(n)`` → ``(V_w, V̇_w)`` of the next ``n`` samples."""

    def __init__(self, dt: float, V: float, L: float, sigma: float, rng: np.random.Generator, cutoff: float) -> None:
        self.args = (dt, V, L, sigma)
        self.rng = rng
        self.cutoff = cutoff
        self._z: np.ndarray | None = None

    def next(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        z, A, C = _simulate_states(n, *self.args, self.rng, self.cutoff, self._z)
        if n:
            self._z = z[-1].copy()
        return z @ C.T, z @ (C @ A).T
