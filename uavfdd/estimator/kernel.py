"""Fused DMAE kernel (numba): the arithmetic of :mod:`.ukf` and :mod:`.dmae` in one compiled step.

Why: a NumPy UKF step costs tens of microseconds in Python overhead alone; a live monitor and
hours of replay need ~10 µs for *both* filters. The kernel keeps the whole estimator state in flat
arrays (``S`` float64 vectors and scalars, ``Pn`` 6×6, ``Pa`` 9×9, ``I`` int64 counters) with the
layout below, so a step is a single call and the state is four plain arrays. The hot loop
(sigma-point integration) works on scalars, not arrays: numba reference-counts every array passed
to a function, and that alone cost more than the arithmetic. Every function mirrors a reference function and is tested
against it (``tests/test_dmae.py``, ``tests/test_estimator_math.py``).

Exploited structure (Appendix): the measurement model is linear (exact Kalman update, no sigma
points); fault states have no dynamics, and with the lower Cholesky factor the sigma points
along fault directions share the central point's kinematic part, so the 9-state filter
integrates 13 sigma points, not 19.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# ---- layout of S (float64) --------------------------------------------------------------------
XNF = 0  # 6   (P_nf lives in its own (6,6) array Pn, P_af in a (9,9) array Pa)
XAF = 42  # 9
LOGP = 132  # 2
LL = 134  # 2 accumulated log-likelihood of the epoch
QDR = 136  # 3 adapted Q_d rate (per s) on V, alpha, beta
QD0 = 139  # 3 last raw Q_d0 (eq. 34)
T = 142  # current filter time
TLAST = 143  # 3 last update time per air-data channel
DTCH = 146  # 3 interval of the last update per channel
GQGCH = 149  # 3 (G Q G^T)_cc at the last update per channel
FOUT = 152  # 3 fault estimate at the last decision (pre-reinit)
FSOUT = 155  # 3 its sigma
XOUT = 158  # 6 state of the winning filter at the last decision
GNF = 164  # 6 last innovation of nf (per channel, NaN if not updated)
GAF = 170  # 6 last innovation of af
SNF = 176  # 6 last innovation variance of nf (diag S)
SAF = 182  # 6 last innovation variance of af
WIN = 188  # 3 * NMAX circular windows of gamma_af^2
NMAX = 4000
S_SIZE = WIN + 3 * NMAX

# ---- layout of I (int64) ----------------------------------------------------------------------
I_NF = 0  # number of fault states
I_FC = 1  # 3: channel of fault slot k (or -1)
I_SLOT = 4  # 3: fault slot of channel c (or -1)
I_WINN = 7
I_WPOS = 8  # 3
I_UPD = 11  # 3 channel updated this epoch
I_CHOLFAIL = 14
I_IMAX = 15
I_NDECIDE = 16
I_NUPDATE = 17
I_NPREDICT = 18
I_SIZE = 19

# ---- layout of Pm (float64 parameters) -------------------------------------------------------
P_Q = 0  # 6
P_R = 6  # 6
P_QF = 12  # 3 per fault slot
P_P0F = 15  # 3 per fault slot
P_X0F = 18
P_PMIN = 19
P_PMAX = 20
P_ADAPT = 21
P_WNF = 22  # lam, wm0, wc0, wi
P_WAF = 26
P_CAPS = 30  # 6
P_ORDER_DT = 36  # dt above which RK4 is used instead of Heun (RK2)
P_WARMUP = 37  # decisions after a reset during which the hypotheses are held at their priors
P_SIZE = 38

G0 = 9.81
V_MIN = 1.0
COS_MIN = 1e-6
TWO_PI = 2.0 * math.pi
FASTMATH = {"contract", "arcp", "reassoc", "nsz"}
"""LLVM fast-math flags *without* ``nnan``/``ninf``: NaN checks in the kernel stay meaningful."""
LOG2PI = math.log(2.0 * math.pi)


@njit(cache=True, fastmath=FASTMATH, inline="always")
def _wrap(a: float) -> float:
    return math.pi - ((math.pi - a) % TWO_PI)


@njit(cache=True, fastmath=FASTMATH, inline="always")
def _scos(a: float) -> float:
    c = math.cos(a)
    if abs(c) < COS_MIN:
        return COS_MIN if c >= 0.0 else -COS_MIN
    return c


@njit(cache=True, fastmath=FASTMATH)
def f6(V, a, b, ph, th, Ax, Ay, Az, p, q, r):
    """Eqs. (13)–(18) on scalars (no arrays: no reference counting in the hot loop). ψ is not needed."""
    if V < V_MIN:
        V = V_MIN
    ca = math.cos(a)
    sa = math.sin(a)
    cb = _scos(b)
    sb = math.sin(b)
    cp = math.cos(ph)
    sp = math.sin(ph)
    ct = _scos(th)
    st = math.sin(th)
    X = Ax - G0 * st
    Y = Ay + G0 * sp * ct
    Z = Az + G0 * cp * ct
    iV = 1.0 / V
    icb = 1.0 / cb
    ict = 1.0 / ct
    w = q * sp + r * cp
    return (X * ca * cb + Y * sb + Z * sa * cb,
            (Z * ca - X * sa) * iV * icb + q - (p * ca + r * sa) * sb * icb,
            (-X * ca * sb + Y * cb - Z * sa * sb) * iV + p * sa - r * ca,
            p + w * st * ict,
            q * cp - r * sp,
            w * ict)


@njit(cache=True, fastmath=FASTMATH)
def integrate6(x0, x1, x2, x3, x4, x5, u0, u1, dt, order_dt):
    """Integrate eqs. (13)–(18) over one input interval, the input linear from ``u0`` (start) to ``u1`` (end).

    Heun (RK2) for ``dt ≤ order_dt``, classical RK4 above (midpoint input ``(u0+u1)/2``). With
    ``u0 = u1`` this is the zero-order hold.
    """
    a0, a1, a2, a3, a4, a5 = f6(x0, x1, x2, x3, x4, u0[0], u0[1], u0[2], u0[3], u0[4], u0[5])
    if dt <= order_dt:
        b0, b1, b2, b3, b4, b5 = f6(x0 + dt * a0, x1 + dt * a1, x2 + dt * a2, x3 + dt * a3, x4 + dt * a4,
                                    u1[0], u1[1], u1[2], u1[3], u1[4], u1[5])
        h = 0.5 * dt
        return (x0 + h * (a0 + b0), x1 + h * (a1 + b1), x2 + h * (a2 + b2), x3 + h * (a3 + b3),
                x4 + h * (a4 + b4), x5 + h * (a5 + b5))
    h = 0.5 * dt
    Ax = 0.5 * (u0[0] + u1[0])
    Ay = 0.5 * (u0[1] + u1[1])
    Az = 0.5 * (u0[2] + u1[2])
    p = 0.5 * (u0[3] + u1[3])
    q = 0.5 * (u0[4] + u1[4])
    r = 0.5 * (u0[5] + u1[5])
    b0, b1, b2, b3, b4, b5 = f6(x0 + h * a0, x1 + h * a1, x2 + h * a2, x3 + h * a3, x4 + h * a4,
                                Ax, Ay, Az, p, q, r)
    c0, c1, c2, c3, c4, c5 = f6(x0 + h * b0, x1 + h * b1, x2 + h * b2, x3 + h * b3, x4 + h * b4,
                                Ax, Ay, Az, p, q, r)
    d0, d1, d2, d3, d4, d5 = f6(x0 + dt * c0, x1 + dt * c1, x2 + dt * c2, x3 + dt * c3, x4 + dt * c4,
                                u1[0], u1[1], u1[2], u1[3], u1[4], u1[5])
    k = dt / 6.0
    return (x0 + k * (a0 + 2.0 * b0 + 2.0 * c0 + d0), x1 + k * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
            x2 + k * (a2 + 2.0 * b2 + 2.0 * c2 + d2), x3 + k * (a3 + 2.0 * b3 + 2.0 * c3 + d3),
            x4 + k * (a4 + 2.0 * b4 + 2.0 * c4 + d4), x5 + k * (a5 + 2.0 * b5 + 2.0 * c5 + d5))


@njit(cache=True, fastmath=FASTMATH)
def integrate_k(x, u0, u1, dt, order_dt, out):
    """Array form of :func:`integrate6` (tests and tools)."""
    y = integrate6(x[0], x[1], x[2], x[3], x[4], x[5], u0, u1, dt, order_dt)
    for i in range(6):
        out[i] = y[i]


@njit(cache=True, fastmath=FASTMATH)
def chol_k(A, n, L) -> bool:
    """Lower Cholesky factor of ``A[:n,:n]`` into ``L``; False if not positive definite."""
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        L[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s * inv
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(cache=True, fastmath=FASTMATH)
def gqg_k(x, Q, out, G):
    """``G(x) diag(Q) G(x)ᵀ`` (6×6), G from eq. (21)."""
    V = x[0] if x[0] > V_MIN else V_MIN
    ca = math.cos(x[1])
    sa = math.sin(x[1])
    cb = _scos(x[2])
    sb = math.sin(x[2])
    cp = math.cos(x[3])
    sp = math.sin(x[3])
    ct = _scos(x[4])
    st = math.sin(x[4])
    tb = sb / cb
    tt = st / ct
    G[:, :] = 0.0
    G[0, 0] = -ca * cb
    G[0, 1] = -sb
    G[0, 2] = -sa * cb
    G[1, 0] = sa / (V * cb)
    G[1, 2] = -ca / (V * cb)
    G[1, 3] = ca * tb
    G[1, 4] = -1.0
    G[1, 5] = sa * tb
    G[2, 0] = ca * sb / V
    G[2, 1] = -cb / V
    G[2, 2] = sa * sb / V
    G[2, 3] = -sa
    G[2, 5] = ca
    G[3, 3] = -1.0
    G[3, 4] = -sp * tt
    G[3, 5] = -cp * tt
    G[4, 4] = -cp
    G[4, 5] = sp
    G[5, 4] = -sp / ct
    G[5, 5] = -cp / ct
    for i in range(6):
        for j in range(i, 6):
            s = 0.0
            for k in range(6):
                s += G[i, k] * Q[k] * G[j, k]
            out[i, j] = s
            out[j, i] = s


@njit(cache=True, fastmath=FASTMATH)
def predict_k(x, P, n, u0, u1, dt, lam, wm0, wc0, wi, Q, qdr, qf, order_dt, wk):
    """UKF time update, eqs. (41)–(43): sigma points from ``chol((n+λ)P)``, RK2/RK4 per point.

    Only the ``2·6+1`` points with a kinematic offset are integrated (see module docstring); the
    result equals the full ``2n+1``-point transform (tested against :func:`.ukf.predict`).
    Returns False (state untouched) if ``P`` is not positive definite.
    """
    L, dev, GQG, A, mdev, G6 = wk[0], wk[1], wk[2], wk[3], wk[4], wk[5]
    c = n + lam
    for i in range(n):
        for j in range(n):
            A[i, j] = P[i, j] * c
    if not chol_k(A, n, L):
        return False
    # Sigma points along fault directions (j ≥ 6) have no kinematic offset, and fault states have
    # no dynamics: only the central point and the 12 points x ± L[:, j<6] are integrated; the fault
    # block and the kinematic/fault cross terms follow in closed form:
    #   mean_f = x_f,  P*_ff = 2 wi Σ_j L_f,j L_f,jᵀ = P_ff,  P*_kf = wi Σ_{j<6} (d⁺_j − d⁻_j) L_f,jᵀ,
    # and each of the 2(n−6) fault-direction points adds wi·m mᵀ to P*_kk (its deviation is −m).
    y = integrate6(x[0], x[1], x[2], x[3], x[4], x[5], u0, u1, dt, order_dt)
    c0 = y
    for j in range(6):
        for sgn in range(2):
            s = 1.0 if sgn == 0 else -1.0
            y = integrate6(x[0] + s * L[0, j], x[1] + s * L[1, j], x[2] + s * L[2, j],
                           x[3] + s * L[3, j], x[4] + s * L[4, j], x[5] + s * L[5, j], u0, u1, dt, order_dt)
            r = 2 * j + sgn
            for i in range(6):
                dev[i, r] = y[i] - c0[i]
            dev[5, r] = _wrap(dev[5, r])
    for i in range(6):
        acc = 0.0
        for r in range(12):
            acc += dev[i, r]
        mdev[i] = wi * acc
    # cross terms first (they use the uncentred deviations and the pre-update P's factor L)
    for i in range(6):
        for f in range(6, n):
            acc = 0.0
            for j in range(6):
                acc += (dev[i, 2 * j] - dev[i, 2 * j + 1]) * L[f, j]
            P[i, f] = wi * acc
            P[f, i] = P[i, f]
    for i in range(6):
        for r in range(12):
            dev[i, r] -= mdev[i]
    wm = wc0 + 2.0 * (n - 6) * wi
    for i in range(6):
        for j in range(i, 6):
            acc = 0.0
            for r in range(12):
                acc += dev[i, r] * dev[j, r]
            v = wm * mdev[i] * mdev[j] + wi * acc
            P[i, j] = v
            P[j, i] = v
    for i in range(6):
        x[i] = c0[i] + mdev[i]
    x[5] = _wrap(x[5])
    # fault means and P_ff are unchanged by the transform
    # additive process noise: G Q G^T dt + E Q_d E^T dt (adapted diagonal) [+ Q_f dt]
    gqg_k(x[:6], Q, GQG, G6)
    for i in range(6):
        for j in range(6):
            P[i, j] += GQG[i, j] * dt
    for i in range(3):
        P[i, i] += qdr[i] * dt
    for k in range(n - 6):
        P[6 + k, 6 + k] += qf[k] * dt
    return True


@njit(cache=True, fastmath=FASTMATH)
def update_k(x, P, n, y, rows, m, R, slot, caps, gam, Sd, wk):
    """Exact Kalman update for ``y = H x + ν``, ``H = [I₆, F]`` rows ``rows`` (eqs. 22–25, 44–49).

    Cholesky solve for ``K``, ``P − K S Kᵀ`` (symmetrised), variance caps, heading residual wrapped.
    Writes the innovations ``gam[:m]`` and ``diag S`` into ``Sd[:m]``; returns ``log N(γ; 0, S)``
    (``nan`` if ``S`` is not positive definite, state untouched).
    """
    work_S, work_L, PHt, z, K, tmp, d = wk[6], wk[7], wk[8], wk[9], wk[10], wk[11], wk[12]
    # PHt (n x m): column r = P[:, rows[r]] + P[:, 6+slot] if fault state for that row
    for r in range(m):
        c = rows[r]
        k = slot[c] if (n > 6 and c < 3) else -1
        for i in range(n):
            v = P[i, c]
            if k >= 0:
                v += P[i, 6 + k]
            PHt[i, r] = v
        yhat = x[c]
        if k >= 0:
            yhat += x[6 + k]
        g = y[c] - yhat
        if c == 5:
            g = _wrap(g)
        gam[r] = g
    # S = H P H^T + R
    for a in range(m):
        ca = rows[a]
        ka = slot[ca] if (n > 6 and ca < 3) else -1
        for b in range(m):
            v = PHt[ca, b]
            if ka >= 0:
                v += PHt[6 + ka, b]
            work_S[a, b] = v
        work_S[a, a] += R[ca]
    for a in range(m):
        for b in range(a + 1, m):
            v = 0.5 * (work_S[a, b] + work_S[b, a])
            work_S[a, b] = v
            work_S[b, a] = v
    for a in range(m):
        Sd[a] = work_S[a, a]
    if not chol_k(work_S, m, work_L):
        return np.nan
    # z = L^-1 gamma ; log det S = 2 log prod diag L
    for a in range(m):
        d[a] = 1.0 / work_L[a, a]
    det = 1.0
    for a in range(m):
        s = gam[a]
        for b in range(a):
            s -= work_L[a, b] * z[b]
        z[a] = s * d[a]
        det *= work_L[a, a]
    ll = 0.0
    for a in range(m):
        ll += z[a] * z[a]
    ll = -0.5 * (ll + 2.0 * math.log(det) + m * LOG2PI)
    # K = PHt S^-1 : solve S K^T = PHt^T row by row (forward then back substitution)
    for i in range(n):
        for a in range(m):
            s = PHt[i, a]
            for b in range(a):
                s -= work_L[a, b] * tmp[b]
            tmp[a] = s * d[a]
        for a in range(m - 1, -1, -1):
            s = tmp[a]
            for b in range(a + 1, m):
                s -= work_L[b, a] * K[i, b]
            K[i, a] = s * d[a]
    # x += K gamma
    for i in range(n):
        s = 0.0
        for a in range(m):
            s += K[i, a] * gam[a]
        x[i] += s
    x[5] = _wrap(x[5])
    # P = P - K (P H^T)^T, upper triangle then mirrored (K is exact here, so the short form keeps
    # P symmetric positive definite; the variance caps below are the numerical safety net)
    for i in range(n):
        for j in range(i, n):
            s = P[i, j]
            for a in range(m):
                s -= K[i, a] * PHt[j, a]
            P[i, j] = s
            P[j, i] = s
    # variance caps: D P D
    d[:] = 1.0
    capped = False
    for i in range(6):
        if P[i, i] > caps[i]:
            d[i] = math.sqrt(caps[i] / P[i, i])
            capped = True
    if capped:
        for i in range(n):
            for j in range(n):
                P[i, j] *= d[i] * d[j]
    return ll


@njit(cache=True, fastmath=FASTMATH)
def _reinit_af(S, Pn, Pa, I, Pm):
    n = 6 + I[I_NF]
    for i in range(6):
        S[XAF + i] = S[XNF + i]
    for i in range(6, n):
        S[XAF + i] = Pm[P_X0F]
    for i in range(9):
        for j in range(9):
            if i < 6 and j < 6:
                Pa[i, j] = Pn[i, j]
            elif i == j and i < n:
                Pa[i, j] = Pm[P_P0F + i - 6]
            else:
                Pa[i, j] = 0.0


@njit(cache=True, fastmath=FASTMATH)
def init_state(S, Pn, Pa, I, Pm, x0, P0):
    """Filters from ``x₀`` and ``P₀`` (Section IV), fault filter reinitialised, priors from ``logp`` kept."""
    for i in range(6):
        S[XNF + i] = x0[i]
        for j in range(6):
            Pn[i, j] = P0[i] if i == j else 0.0
    S[XNF + 5] = _wrap(S[XNF + 5])
    _reinit_af(S, Pn, Pa, I, Pm)
    for c in range(3):
        S[QDR + c] = 0.0
        S[QD0 + c] = 0.0
        S[TLAST + c] = np.nan
        I[I_WPOS + c] = 0
        I[I_UPD + c] = 0
        for k in range(NMAX):
            S[WIN + c * NMAX + k] = 0.0
    S[LL] = 0.0
    S[LL + 1] = 0.0


@njit(cache=True, fastmath=FASTMATH)
def make_work():
    """Scratch arrays for one step, allocated once per batch (allocation costs ~50 ns each).

    0 L (9,9), 1 dev (9,19), 2 G Q Gᵀ (6,6), 3 A (9,9), 4 mean deviation (9), 5 G (6,6) — predict;
    6 S (6,6), 7 chol(S) (6,6), 8 P Hᵀ (9,6), 9 z (6), 10 K (9,6), 11 tmp (6), 12 d (9), 13 rows
    (int, 6), 14 γ (6), 15 diag S (6) — update.
    """
    return (np.empty((9, 9)), np.empty((9, 19)), np.empty((6, 6)), np.empty((9, 9)), np.empty(9),
            np.empty((6, 6)),
            np.empty((6, 6)), np.empty((6, 6)), np.empty((9, 6)), np.empty(6), np.empty((9, 6)),
            np.empty(6), np.empty(9), np.empty(6, dtype=np.int64), np.empty(6), np.empty(6))


@njit(cache=True, fastmath=FASTMATH)
def predict_step(S, Pn, Pa, I, Pm, u0, u1, dt, wk):
    """Time update of both filters over ``dt`` (eq. 41; af block-diagonal with Q_f Δt, eq. 31).

    The measured input goes linearly from ``u0`` to ``u1`` over the interval. False on failure.
    """
    Q = Pm[P_Q:P_Q + 6]
    qdr = S[QDR:QDR + 3]
    qf = Pm[P_QF:P_QF + 3]
    od = Pm[P_ORDER_DT]
    ok1 = predict_k(S[XNF:XNF + 6], Pn, 6, u0, u1, dt, Pm[P_WNF], Pm[P_WNF + 1], Pm[P_WNF + 2], Pm[P_WNF + 3],
                    Q, qdr, qf, od, wk)
    n = 6 + I[I_NF]
    ok2 = predict_k(S[XAF:XAF + n], Pa, n, u0, u1, dt, Pm[P_WAF], Pm[P_WAF + 1], Pm[P_WAF + 2], Pm[P_WAF + 3],
                    Q, qdr, qf, od, wk)
    S[T] += dt
    I[I_NPREDICT] += 1
    if not (ok1 and ok2):
        I[I_CHOLFAIL] += 1
        return False
    return True


@njit(cache=True, fastmath=FASTMATH)
def update_step(S, Pn, Pa, I, Pm, y, mask, wk):
    """Measurement update of both filters with channels ``mask`` (bool[6]); log-likelihoods accumulate.

    Returns False if an innovation covariance was not positive definite (nothing accumulated).
    """
    rows, gam, Sd = wk[13], wk[14], wk[15]
    m = 0
    for c in range(6):
        if mask[c]:
            rows[m] = c
            m += 1
    if m == 0:
        return True
    slot = I[I_SLOT:I_SLOT + 3]
    R = Pm[P_R:P_R + 6]
    caps = Pm[P_CAPS:P_CAPS + 6]
    # G Q G^T at the predicted fault-filter state (for eq. 34)
    GQG = wk[2]
    gqg_k(S[XAF:XAF + 6], Pm[P_Q:P_Q + 6], GQG, wk[5])
    ll_nf = update_k(S[XNF:XNF + 6], Pn, 6, y, rows, m, R, slot, caps, gam, Sd, wk)
    for c in range(6):
        S[GNF + c] = np.nan
        S[SNF + c] = np.nan
    for a in range(m):
        S[GNF + rows[a]] = gam[a]
        S[SNF + rows[a]] = Sd[a]
    n = 6 + I[I_NF]
    ll_af = update_k(S[XAF:XAF + n], Pa, n, y, rows, m, R, slot, caps, gam, Sd, wk)
    for c in range(6):
        S[GAF + c] = np.nan
        S[SAF + c] = np.nan
    for a in range(m):
        S[GAF + rows[a]] = gam[a]
        S[SAF + rows[a]] = Sd[a]
    I[I_NUPDATE] += 1
    if not (ll_nf == ll_nf and ll_af == ll_af):
        I[I_CHOLFAIL] += 1
        return False
    S[LL] += ll_nf
    S[LL + 1] += ll_af
    # adaptation windows (eq. 33): gamma_af^2 per air-data channel with a sensor
    t = S[T]
    N = I[I_WINN]
    for a in range(m):
        c = rows[a]
        if c < 3 and slot[c] >= 0:
            tl = S[TLAST + c]
            S[DTCH + c] = t - tl if tl == tl else 0.0
            S[TLAST + c] = t
            pos = I[I_WPOS + c]
            S[WIN + c * NMAX + pos] = gam[a] * gam[a]
            I[I_WPOS + c] = (pos + 1) % N
            I[I_UPD + c] = 1
            S[GQGCH + c] = GQG[c, c]
    return True


@njit(cache=True, fastmath=FASTMATH)
def predict1(S, Pn, Pa, I, Pm, u0, u1, dt):
    """Single-step entry point for live use (allocates its scratch)."""
    return predict_step(S, Pn, Pa, I, Pm, u0, u1, dt, make_work())


@njit(cache=True, fastmath=FASTMATH)
def update1(S, Pn, Pa, I, Pm, y, mask):
    """Single-step entry point for live use (allocates its scratch)."""
    return update_step(S, Pn, Pa, I, Pm, y, mask, make_work())


@njit(cache=True, fastmath=FASTMATH)
def decide_step(S, Pn, Pa, I, Pm):
    """Once per air-data epoch: eq. (26) in log space with clipping, eqs. (33)–(34), Fig. 2.

    Returns the index of the winning hypothesis (0 = nf, 1 = af).
    """
    warm = I[I_NDECIDE] < Pm[P_WARMUP]
    if warm:
        # warm-up: the filters converge from P0 and the adaptation window fills; no decision yet
        S[LL] = 0.0
        S[LL + 1] = 0.0
    a0 = S[LOGP] + S[LL]
    a1 = S[LOGP + 1] + S[LL + 1]
    mx = a0 if a0 > a1 else a1
    lse = mx + math.log(math.exp(a0 - mx) + math.exp(a1 - mx))
    p0 = math.exp(a0 - lse)
    i_max = 0 if (a0 >= a1 or warm) else 1
    pmin = Pm[P_PMIN]
    pmax = Pm[P_PMAX]
    if p0 < pmin:
        p0 = pmin
    elif p0 > pmax:
        p0 = pmax
    S[LOGP] = math.log(p0)
    S[LOGP + 1] = math.log(1.0 - p0)
    S[LL] = 0.0
    S[LL + 1] = 0.0
    n = 6 + I[I_NF]
    for c in range(3):
        S[FOUT + c] = np.nan
        S[FSOUT + c] = np.nan
    for k in range(n - 6):
        c = I[I_FC + k]
        S[FOUT + c] = S[XAF + 6 + k]
        S[FSOUT + c] = math.sqrt(max(Pa[6 + k, 6 + k], 0.0))
    if Pm[P_ADAPT] > 0.0:
        N = I[I_WINN]
        for c in range(3):
            if I[I_UPD + c] == 0:
                continue
            dtc = S[DTCH + c]
            if not dtc > 0.0:
                continue
            s = 0.0
            for j in range(N):
                s += S[WIN + c * NMAX + j]
            k = I[I_SLOT + c]
            qf = Pm[P_QF + k] if k >= 0 else 0.0
            q = s / N - S[GQGCH + c] * dtc - qf * dtc - Pm[P_R + c]
            S[QD0 + c] = q
            S[QDR + c] = (q if q > 0.0 else 0.0) / dtc
    for c in range(3):
        I[I_UPD + c] = 0
    if i_max == 0:
        for i in range(6):
            S[XOUT + i] = S[XNF + i]
        _reinit_af(S, Pn, Pa, I, Pm)
    else:
        for i in range(6):
            S[XOUT + i] = S[XAF + i]
            S[XNF + i] = S[XAF + i]
            for j in range(6):
                Pn[i, j] = Pa[i, j]
    I[I_IMAX] = i_max
    I[I_NDECIDE] += 1
    return i_max


OUT_COLS = 19
"""Columns of a batch output row: t, p_nf, p_af, i_max, x(6), f(3), f_sigma(3), qd0(3)."""


@njit(cache=True, fastmath=FASTMATH)
def _write_out(S, I, row):
    row[0] = S[T]
    row[1] = math.exp(S[LOGP])
    row[2] = math.exp(S[LOGP + 1])
    row[3] = I[I_IMAX]
    for i in range(6):
        row[4 + i] = S[XOUT + i]
    for c in range(3):
        row[10 + c] = S[FOUT + c]
        row[13 + c] = S[FSOUT + c]
        row[16 + c] = S[QD0 + c]


@njit(cache=True, fastmath=FASTMATH)
def run_batch(S, Pn, Pa, I, Pm, dt, U, Y, M, D, OUT):
    """Run a sequence of steps: for each k, predict over ``dt[k]`` with the input going from
    ``U[k-1]`` to ``U[k]`` (``U[0]`` held for the first; skipped if ``dt[k] ≤ 0``), update with
    channels ``M[k]`` of ``Y[k]``, decide if ``D[k]``.

    Writes one :data:`OUT_COLS` row per step into ``OUT`` (rows of steps without a decision
    repeat the last decision). Returns the number of failed steps (non-PD covariance).
    """
    fails = 0
    wk = make_work()
    for k in range(dt.shape[0]):
        ok = True
        if dt[k] > 0.0:
            ok = predict_step(S, Pn, Pa, I, Pm, U[k - 1] if k > 0 else U[0], U[k], dt[k], wk)
        if ok:
            ok = update_step(S, Pn, Pa, I, Pm, Y[k], M[k], wk)
        if D[k]:
            decide_step(S, Pn, Pa, I, Pm)
        if not ok:
            fails += 1
        _write_out(S, I, OUT[k])
    return fails
