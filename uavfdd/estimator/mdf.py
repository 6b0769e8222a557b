"""Minimum detectable fault: the smallest step a model's decision catches at its onset epoch.

With ``S_j`` the no-fault innovation variance of channel ``j`` (turbulence included through
``Q_d``) and ``S′_j = S_j + P₀_f,j``, the freshly reinitialised fault filter pays ``½ ln(S′_j/S_j)``
on every channel it updates in the epoch, so a step ``b`` on channel ``c`` wins from the clipped
prior ``p_af = 1 − p_max`` to even odds when

    ½ b² (1/S_c − 1/S′_c) = ln(p_max/(1 − p_max)) + Σ_j ½ ln(S′_j/S_j)

(eq. 26 on one epoch). A step below it is seen only by chance (README, "The method").
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from .params import DmaeParams


def onset_mdf(S: Sequence[float], params: DmaeParams, channels: Sequence[int], floors: Sequence[float]) -> list[float]:
    """Per channel (V, α, β; m/s, rad): the step of the closed form above on each of ``channels``,
    at least its isolation floor; NaN where ``S`` is unknown. Plain floats: three per decision,
    and NumPy's per-call cost is larger than the arithmetic."""
    P0 = params.p0f()
    need = 2.0 * math.log(params.p_max / (1.0 - params.p_max))  # from the clip p_af = 1 − p_max to p_af = ½
    for c in channels:
        if S[c] > 0.0:
            need += math.log1p(P0[c] / S[c])
    out = [math.nan, math.nan, math.nan]
    for c in channels:
        if S[c] > 0.0:
            out[c] = max(math.sqrt(need / (1.0 / S[c] - 1.0 / (S[c] + P0[c]))), floors[c])
    return out
