"""Stateful DMAE estimator around the fused kernel: what the live monitor and replay drive.

``Dmae(params)`` holds the state arrays; ``reset(x0)`` initialises (the paper's Section IV:
``x₀`` = first measurement, ``P₀``), then per IMU sample ``predict(u, dt)``, per measurement set
``update(y, mask)``, and once per air-data epoch ``decide()`` (README, "Multi-rate telemetry").
``run(...)`` runs a whole array of steps in one compiled call (the paper's 100 Hz every-channel
case, benchmarks). This module and :mod:`.kernel` are the only ones that know the layout of the
kernel's flat arrays; everything else reads plain floats from :class:`Verdict` and the accessors.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from . import kernel as K
from .params import DmaeParams
from .ukf import ukf_weights


class Verdict(NamedTuple):
    """What one decision said, as plain floats: the hypotheses' probabilities (clipped, eq. 26),
    the winning filter's state (6) and the fault filter's estimate and σ per channel (V, α, β;
    NaN where the vehicle has no such sensor), read before the reinitialisation (Fig. 2)."""

    t: float
    p_nf: float
    p_af: float
    i_max: int
    """The more probable filter before clipping, which reinitialised the other (0 no-fault, 1 fault)."""
    x: list[float]
    f: list[float]
    f_sigma: list[float]
    qd0: list[float]
    """Raw ``Q_d⁰`` of eq. (34) on V, α, β."""
    log_odds: float
    """``ln p_af − ln p_nf`` (clipped)."""

    @property
    def won(self) -> bool:
        """The fault hypothesis is the more probable: ``p_af > p_nf``."""
        return self.p_af > self.p_nf


def pack_params(params: DmaeParams) -> tuple[np.ndarray, np.ndarray]:
    """Parameter array ``Pm`` and the static part of ``I`` for the kernel."""
    Pm = np.zeros(K.P_SIZE)
    Pm[K.P_Q:K.P_Q + 6] = params.Q
    Pm[K.P_R:K.P_R + 6] = params.R
    qf = params.qf()
    p0f = params.p0f()
    for k, c in enumerate(params.fault_channels):
        Pm[K.P_QF + k] = qf[c]
        Pm[K.P_P0F + k] = p0f[c]
    Pm[K.P_X0F] = params.x0_f
    Pm[K.P_PMIN] = params.p_min
    Pm[K.P_PMAX] = params.p_max
    Pm[K.P_ADAPT] = 1.0 if params.adaptive else 0.0
    for off, n in ((K.P_WNF, 6), (K.P_WAF, 6 + params.n_f)):
        w = ukf_weights(n, params.ut_alpha, params.ut_beta, params.ut_kappa)
        Pm[off:off + 4] = (w.lam, w.Wm[0], w.Wc[0], w.Wm[1])
    c = params.angle_var_cap
    Pm[K.P_CAPS:K.P_CAPS + 6] = (50.0**2, c, c, c, c, np.pi**2)
    Pm[K.P_ORDER_DT] = float(params.rk2_max_dt)
    Pm[K.P_WARMUP] = params.warmup
    I = np.zeros(K.I_SIZE, dtype=np.int64)
    I[K.I_NF] = params.n_f
    I[K.I_FC:K.I_FC + 3] = -1
    I[K.I_SLOT:K.I_SLOT + 3] = -1
    for k, ch in enumerate(params.fault_channels):
        I[K.I_FC + k] = ch
        I[K.I_SLOT + ch] = k
    I[K.I_WINN] = params.window
    return Pm, I


class Dmae:
    """Double-model adaptive estimator (no-fault UKF + fault-augmented UKF), Section III and eqs. 26–49."""

    def __init__(self, params: DmaeParams | None = None):
        self.params = params or DmaeParams()
        self.Pm, self._I0 = pack_params(self.params)
        self._q0 = self.Pm[K.P_Q:K.P_Q + 6].copy()
        self.S = np.zeros(K.S_SIZE)
        self.Pn = np.eye(6)
        self.Pa = np.eye(9)
        self.I = self._I0.copy()
        self.initialized = False

    # ---- lifecycle ---------------------------------------------------------------------------
    def reset(self, x0: np.ndarray, t: float = 0.0) -> None:
        """Start both filters from ``x0`` with ``P₀`` and the priors ``p_nf = 0.9, p_af = 0.1``."""
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (6,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be 6 finite numbers, got {x0!r}")
        self.S[:] = 0.0
        self.I[:] = self._I0
        self.S[K.LOGP] = np.log1p(-self.params.p0_af)
        self.S[K.LOGP + 1] = np.log(self.params.p0_af)
        self.S[K.T] = t
        K.init_state(self.S, self.Pn, self.Pa, self.I, self.Pm, x0, np.asarray(self.params.P0, dtype=float))
        self.S[K.XOUT:K.XOUT + 6] = self.S[K.XNF:K.XNF + 6]
        self.S[K.FOUT:K.FOUT + 3] = np.nan
        self.S[K.FSOUT:K.FSOUT + 3] = np.nan
        self.initialized = True

    def rearm(self, x: np.ndarray, P: np.ndarray, t: float | None = None) -> None:
        """Return to the no-fault hypothesis from another filter's state ``(x, P)`` (6, 6×6), at its
        time ``t`` if given: the no-fault filter takes it, the fault filter is reinitialised from it
        with the fault prior, and the hypotheses go back to their priors; the adaptation windows are
        kept (no new warm-up)."""
        self.S[K.XNF:K.XNF + 6] = x
        self.Pn[:, :] = 0.5 * (P + P.T)
        K._reinit_af(self.S, self.Pn, self.Pa, self.I, self.Pm)
        self.S[K.LOGP] = np.log1p(-self.params.p0_af)
        self.S[K.LOGP + 1] = np.log(self.params.p0_af)
        self.S[K.LL:K.LL + 2] = 0.0
        self.I[K.I_IMAX] = 0
        if t is not None:
            self.S[K.T] = t

    # ---- steps -------------------------------------------------------------------------------
    def predict(self, u: np.ndarray, dt: float, u_start: np.ndarray | None = None) -> bool:
        """Time update over ``dt`` seconds (eq. 41); the measured input goes linearly from ``u_start``
        (default: ``u`` held) to ``u`` at the end of the interval."""
        u1 = u if type(u) is np.ndarray and u.dtype == np.float64 else np.asarray(u, dtype=float)
        u0 = u1 if u_start is None else np.asarray(u_start, dtype=float)
        return K.predict1(self.S, self.Pn, self.Pa, self.I, self.Pm, u0, u1, float(dt))

    def update(self, y: np.ndarray, mask: np.ndarray) -> bool:
        """Measurement update with the channels flagged in ``mask`` (bool[6]) of ``y``."""
        if not (type(y) is np.ndarray and y.dtype == np.float64):
            y = np.asarray(y, dtype=float)
        if not (type(mask) is np.ndarray and mask.dtype == np.bool_):
            mask = np.asarray(mask, dtype=np.bool_)
        return K.update1(self.S, self.Pn, self.Pa, self.I, self.Pm, y, mask)

    def decide(self) -> Verdict:
        """Hypothesis update, adaptation and selective reinitialisation (once per air-data epoch)."""
        K.decide_step(self.S, self.Pn, self.Pa, self.I, self.Pm)
        S = self.S
        return Verdict(float(S[K.T]), math.exp(S[K.LOGP]), math.exp(S[K.LOGP + 1]), int(self.I[K.I_IMAX]),
                       S[K.XOUT:K.XOUT + 6].tolist(), S[K.FOUT:K.FOUT + 3].tolist(),
                       S[K.FSOUT:K.FSOUT + 3].tolist(), S[K.QD0:K.QD0 + 3].tolist(),
                       float(S[K.LOGP + 1] - S[K.LOGP]))

    def run(self, dt: np.ndarray, U: np.ndarray, Y: np.ndarray, M: np.ndarray | None = None,
            D: np.ndarray | None = None) -> np.ndarray:
        """Run ``len(dt)`` steps in one compiled call; returns ``(T, kernel.OUT_COLS)`` rows."""
        T = len(dt)
        M = np.ones((T, 6), dtype=np.bool_) if M is None else np.asarray(M, dtype=np.bool_)
        D = np.ones(T, dtype=np.bool_) if D is None else np.asarray(D, dtype=np.bool_)
        out = np.empty((T, K.OUT_COLS))
        K.run_batch(self.S, self.Pn, self.Pa, self.I, self.Pm, np.ascontiguousarray(dt, dtype=float),
                    np.ascontiguousarray(U, dtype=float), np.ascontiguousarray(Y, dtype=float), M, D, out)
        return out

    def set_measurement_noise(self, c: int, var: float) -> None:
        """``R`` of row ``c`` from the next update on (m²/s², rad²): a sensor's learned noise."""
        self.Pm[K.P_R + c] = var

    def measurement_noise(self, c: int) -> float:
        """``R`` of row ``c`` now (m²/s², rad²)."""
        return float(self.Pm[K.P_R + c])

    def pin_angles(self, alpha: float, beta: float) -> None:
        """Set both filters' α and β (rad) to values from elsewhere, their covariances untouched:
        a model that observes neither would otherwise integrate them freely."""
        S = self.S
        S[K.XNF + 1] = S[K.XAF + 1] = alpha
        S[K.XNF + 2] = S[K.XAF + 2] = beta

    def draw_angles(self, alpha: float | None, beta: float | None, k: float) -> None:
        """Move each filter's α and β (rad) the fraction ``k`` (0–1) of the way to these values
        (None: leave it), their covariances untouched: angles that no vane observes, drawn to a
        value from elsewhere (each filter from its own value, so the fault filter keeps its own)."""
        S = self.S
        for i, v in ((1, alpha), (2, beta)):
            if v is not None:
                S[K.XNF + i] += k * (v - S[K.XNF + i])
                S[K.XAF + i] += k * (v - S[K.XAF + i])

    def set_input_noise(self, extra: np.ndarray) -> None:
        """The IMU's noise intensity ``Q`` of eq. (41) from now on: the parameters' plus ``extra`` (6:
        ``a_x, a_y, a_z`` in m²/s³, ``p, q, r`` in rad²/s), what the input does between its samples
        (:attr:`~.input_gap.InputGaps.between`)."""
        np.add(self._q0, extra, out=self.Pm[K.P_Q:K.P_Q + 6])

    def add_process_noise(self, var: np.ndarray) -> None:
        """Add ``var`` (6: V in m²/s², α, β, φ, θ, ψ in rad²) to both filters' kinematic state
        variances, as process noise of a time update just taken: input the model did not see."""
        for i in range(6):
            self.Pn[i, i] += var[i]
            self.Pa[i, i] += var[i]

    # ---- views -------------------------------------------------------------------------------
    def air_x(self) -> tuple[float, float, float]:
        """The no-fault filter's ``V, α, β`` now (for the model's running prediction)."""
        S = self.S
        return float(S[K.XNF]), float(S[K.XNF + 1]), float(S[K.XNF + 2])

    @property
    def i_max(self) -> int:
        """The filter the last decision found more probable before clipping (0 no-fault, 1 fault)."""
        return int(self.I[K.I_IMAX])

    @property
    def probabilities(self) -> tuple[float, float]:
        """``(p_nf, p_af)`` now (after a :meth:`rearm`, the priors)."""
        return math.exp(self.S[K.LOGP]), math.exp(self.S[K.LOGP + 1])

    @property
    def watching(self) -> bool:
        """Past the warm-up, with the no-fault hypothesis holding: an innovation now is an onset the
        decision either catches or misses."""
        return self.I[K.I_IMAX] == 0 and self.I[K.I_NDECIDE] >= self.Pm[K.P_WARMUP]

    def nf_innovation(self, c: int) -> tuple[float, float]:
        """The no-fault filter's last innovation of row ``c`` and its variance (NaN if not updated)."""
        return float(self.S[K.GNF + c]), float(self.S[K.SNF + c])

    def nf_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The no-fault filter's state (6) and covariance (6×6), as views."""
        return self.S[K.XNF:K.XNF + 6], self.Pn

    def nf_x(self, c: int) -> float:
        """Row ``c`` of the no-fault filter's state."""
        return float(self.S[K.XNF + c])

    def last_output(self, c: int) -> tuple[float, float, float]:
        """Row ``c`` of the last decision's state, fault estimate and its σ (NaN before the first)."""
        S = self.S
        return float(S[K.XOUT + c]), float(S[K.FOUT + c]), float(S[K.FSOUT + c])

    def on_measurement(self, f: dict[int, tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
        """The fault filter's kinematic state moved onto the measurements, ``x_c + f_c`` for each channel
        ``c`` in ``f`` (with ``σ_c²`` added to its variance): where a healed sensor says the vehicle is."""
        x = self.S[K.XAF:K.XAF + 6].copy()
        P = self.Pa[:6, :6].copy()
        for c, (fc, sc) in f.items():
            x[c] += fc
            P[c, c] += sc * sc
        return x, P

    @property
    def t(self) -> float:
        return float(self.S[K.T])

    @property
    def x_nf(self) -> np.ndarray:
        return self.S[K.XNF:K.XNF + 6].copy()

    @property
    def x_af(self) -> np.ndarray:
        return self.S[K.XAF:K.XAF + 6 + self.params.n_f].copy()

    @property
    def P_nf(self) -> np.ndarray:
        return self.Pn.copy()

    @property
    def P_af(self) -> np.ndarray:
        n = 6 + self.params.n_f
        return self.Pa[:n, :n].copy()

    @property
    def qd_rate(self) -> np.ndarray:
        return self.S[K.QDR:K.QDR + 3].copy()

    def innovations(self) -> dict[str, np.ndarray]:
        """Last innovations and their variances per channel (NaN where not updated)."""
        S = self.S
        return {"gamma_nf": S[K.GNF:K.GNF + 6].copy(), "gamma_af": S[K.GAF:K.GAF + 6].copy(),
                "S_nf": S[K.SNF:K.SNF + 6].copy(), "S_af": S[K.SAF:K.SAF + 6].copy()}

    @property
    def counters(self) -> dict[str, int]:
        return {"cholesky_failures": int(self.I[K.I_CHOLFAIL]), "decisions": int(self.I[K.I_NDECIDE]),
                "updates": int(self.I[K.I_NUPDATE]), "predictions": int(self.I[K.I_NPREDICT])}
