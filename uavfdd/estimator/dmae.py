"""Double-model adaptive estimation, Section III of Lu et al. (2021).

Pure functions for the hypothesis update (eq. 26), selective reinitialisation (Fig. 2) and the
covariance adaptation (eqs. 33–34), plus :class:`ReferenceDmae`, a plain NumPy composition of
them and of :mod:`uavfdd.estimator.ukf`. The reference is the oracle the fused kernel
(:mod:`uavfdd.estimator.kernel`) is tested against; it is far too slow for live use.

Multi-rate telemetry (README, "The method"): propagation and attitude-only updates run as they come;
:meth:`ReferenceDmae.decide` makes the hypothesis update and the reinitialisation once per
air-data epoch, from the log-likelihoods accumulated over the epoch's updates (chain rule:
the sum of the sequential updates' ``log N(γ; 0, S)``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import G_matrix, wrap_angle
from .params import DmaeParams
from .ukf import PSI, kalman_update, predict, ukf_weights

NF, AF = 0, 1


def hypothesis_update(logp: np.ndarray, loglik: np.ndarray, p_min: float, p_max: float) -> tuple[np.ndarray, int]:
    """Recursive hypothesis probabilities, eq. (26), in log space, then clipping to ``[p_min, p_max]``.

    ``p_i,k = L_i p_i,k−1 / Σ_j L_j p_j,k−1``. Returns the clipped log-probabilities and the index of
    the most probable hypothesis *before* clipping (which drives reinitialisation).
    """
    a = np.asarray(logp, dtype=float) + np.asarray(loglik, dtype=float)
    a = a - np.logaddexp.reduce(a)
    i_max = int(np.argmax(a))
    p = np.clip(np.exp(a), p_min, p_max)
    p = p / p.sum()
    return np.log(p), i_max


def reinit_fault_filter(x_nf: np.ndarray, P_nf: np.ndarray, n_f: int, x0_f: float,
                        P0_f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fig. 2, ``i_max = nf``: fault filter restarts from the no-fault filter, faults from the prior."""
    x = np.concatenate([x_nf, np.full(n_f, x0_f)])
    P = np.zeros((6 + n_f, 6 + n_f))
    P[:6, :6] = P_nf
    P[6:, 6:] = np.diag(P0_f)
    return x, P


def qd0_estimate(gamma_sq_mean: np.ndarray, gqg_dt: np.ndarray, qf_dt: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Eq. (34), diagonal of the air-data block: ``Q_d⁰ = Ĉ_af − G Q Gᵀ Δt − F Q_f Fᵀ Δt − R``.

    ``gamma_sq_mean`` is the diagonal of eq. (33), the windowed mean of ``γ_af γ_afᵀ``.
    The caller clips at zero before use: ``E Q_d Eᵀ Δt ≈ diag(max(Q_d⁰_ii, 0))``.
    """
    return np.asarray(gamma_sq_mean) - np.asarray(gqg_dt) - np.asarray(qf_dt) - np.asarray(R)


def cap_variances(P: np.ndarray, caps: np.ndarray) -> np.ndarray:
    """Scale rows/columns whose variance exceeds its cap: ``D P D`` stays symmetric positive definite."""
    d = np.ones(P.shape[0])
    n = min(len(caps), P.shape[0])
    diag = np.diag(P)[:n]
    over = diag > caps[:n]
    d[:n][over] = np.sqrt(caps[:n][over] / diag[over])
    return P * d[:, None] * d[None, :]


def state_caps(params: DmaeParams) -> np.ndarray:
    c = params.angle_var_cap
    return np.array([50.0**2, c, c, c, c, np.pi**2])


@dataclass(frozen=True)
class Decision:
    """What one air-data epoch decided (fault estimates before reinitialisation wiped them)."""

    t: float
    p_nf: float
    p_af: float
    i_max: int
    x: np.ndarray
    f: np.ndarray
    f_sigma: np.ndarray
    qd0: np.ndarray


class ReferenceDmae:
    """NumPy DMAE / DMAE-CA: the oracle for the kernel. ``predict`` → ``update``\\* → ``decide``."""

    def __init__(self, params: DmaeParams, x0: np.ndarray):
        self.params = params
        n_f = params.n_f
        self.fc = np.array(params.fault_channels)
        self.n_f = n_f
        self.W = [ukf_weights(6, params.ut_alpha, params.ut_beta, params.ut_kappa),
                  ukf_weights(6 + n_f, params.ut_alpha, params.ut_beta, params.ut_kappa)]
        self.Q = np.array(params.Q)
        self.R = np.array(params.R)
        self.Qf = np.array(params.qf())[self.fc]
        self.P0_f = np.array(params.p0f())[self.fc]
        self.caps = state_caps(params)
        x0 = np.asarray(x0, dtype=float).copy()
        x0[PSI] = wrap_angle(x0[PSI])
        self.x = [x0.copy(), None]
        self.P = [np.diag(params.P0).astype(float), None]
        self.x[AF], self.P[AF] = reinit_fault_filter(self.x[NF], self.P[NF], n_f, params.x0_f, self.P0_f)
        self.logp = np.log(np.array([1.0 - params.p0_af, params.p0_af]))
        self.qd_rate = np.zeros(3)
        self.qd0 = np.zeros(3)
        self.window = np.zeros((3, params.window))
        self.win_pos = np.zeros(3, dtype=int)
        self.t = 0.0
        self.t_last = np.full(3, np.nan)
        self.ll = np.zeros(2)
        self.updated = np.zeros(3, dtype=bool)
        self.dt_ch = np.zeros(3)
        self.gqg_ch = np.zeros(3)
        self.n_decisions = 0

    def _Qc(self, x6: np.ndarray, dt: float, n_f: int) -> np.ndarray:
        Gm = G_matrix(x6)
        Qc = np.zeros((6 + n_f, 6 + n_f))
        Qc[:6, :6] = Gm @ np.diag(self.Q) @ Gm.T * dt
        Qc[0:3, 0:3] += np.diag(self.qd_rate * dt)
        if n_f:
            Qc[6:, 6:] = np.diag(self.Qf * dt)
        return Qc

    def predict(self, u0: np.ndarray, u1: np.ndarray, dt: float) -> None:
        """Time update of both filters over ``dt``, measured input from ``u0`` to ``u1`` (eq. 41, eq. 31)."""
        for i, n_f in ((NF, 0), (AF, self.n_f)):
            n = 6 + n_f
            x, P = predict(self.x[i], self.P[i], u0, u1, dt, self.W[i], np.zeros((n, n)),
                           float(self.params.rk2_max_dt))
            self.x[i], self.P[i] = x, P + self._Qc(x[:6], dt, n_f)  # G, E at the predicted mean
        self.t += dt

    def update(self, y: np.ndarray, mask: np.ndarray) -> None:
        """Measurement update of both filters with the channels in ``mask`` (eqs. 22–25, 44–49)."""
        mask = np.asarray(mask, dtype=bool)
        rows = np.flatnonzero(mask)
        if rows.size == 0:
            return
        ysel = np.asarray(y, dtype=float)[rows]
        Rsel = np.diag(self.R[rows])
        angle = rows == PSI
        # pre-update G at the predicted fault-filter state, for eq. (34)
        Gm = G_matrix(self.x[AF][:6])
        gqg = np.einsum("ij,j,ij->i", Gm, self.Q, Gm)
        for i, n_f in ((NF, 0), (AF, self.n_f)):
            H = np.zeros((rows.size, 6 + n_f))
            H[np.arange(rows.size), rows] = 1.0
            for k, c in enumerate(self.fc[:n_f]):
                H[rows == c, 6 + k] = 1.0
            up = kalman_update(self.x[i], self.P[i], ysel, H, Rsel, angle)
            self.x[i] = up.x
            self.P[i] = cap_variances(up.P, self.caps)
            self.ll[i] += up.loglik
            if i == AF:
                for r, c in enumerate(rows):
                    if c < 3 and c in self.fc:
                        dtc = self.t - self.t_last[c] if np.isfinite(self.t_last[c]) else 0.0
                        self.t_last[c] = self.t
                        self.window[c, self.win_pos[c]] = up.gamma[r] ** 2
                        self.win_pos[c] = (self.win_pos[c] + 1) % self.params.window
                        self.updated[c] = True
                        self.dt_ch[c] = dtc
                        self.gqg_ch[c] = gqg[c]

    def decide(self) -> Decision:
        """Once per air-data epoch: eq. (26), adaptation (33)–(34), selective reinitialisation (Fig. 2)."""
        p = self.params
        if self.n_decisions < p.warmup:
            self.ll[:] = 0.0
        self.logp, i_max = hypothesis_update(self.logp, self.ll, p.p_min, p.p_max)
        if self.n_decisions < p.warmup:
            i_max = NF
        self.n_decisions += 1
        self.ll[:] = 0.0
        xa, Pa = self.x[AF], self.P[AF]
        f = np.full(3, np.nan)
        fs = np.full(3, np.nan)
        f[self.fc] = xa[6:]
        fs[self.fc] = np.sqrt(np.diag(Pa)[6:])
        if p.adaptive:
            qf_full = np.zeros(3)
            qf_full[self.fc] = self.Qf
            for c in np.flatnonzero(self.updated):
                dtc = self.dt_ch[c]
                if dtc <= 0:
                    continue
                C_hat = self.window[c].mean()  # eq. (33), zero-initialised window of N
                q = qd0_estimate(C_hat, self.gqg_ch[c] * dtc, qf_full[c] * dtc, self.R[c])
                self.qd0[c] = q
                self.qd_rate[c] = max(q, 0.0) / dtc
        self.updated[:] = False
        x_out = self.x[i_max][:6].copy()
        if i_max == NF:
            self.x[AF], self.P[AF] = reinit_fault_filter(self.x[NF], self.P[NF], self.n_f, p.x0_f, self.P0_f)
        else:
            self.x[NF] = xa[:6].copy()
            self.P[NF] = Pa[:6, :6].copy()
        pr = np.exp(self.logp)
        return Decision(self.t, float(pr[NF]), float(pr[AF]), i_max, x_out, f, fs, self.qd0.copy())
