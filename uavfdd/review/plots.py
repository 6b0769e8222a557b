"""Review figures (matplotlib, Agg, no pyplot global state): each function returns PNG bytes.

Every figure shares the flight's time axis (vehicle clock, s), shades the injected fault windows when a
truth file is known (grey, hatched) and the raised→cleared alert intervals (sensor colour). Angles are
shown in degrees, speeds in m/s.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from ..channels import CHANNELS, RAD_TO_DEG, SENSORS
from ..scoring import true_fault_vector
from .collect import TELEMETRY_KEYS, Series

SENSOR_COLOUR = dict(zip(SENSORS, ("#1f77b4", "#d62728", "#2ca02c"), strict=True))
TRUTH_STYLE = {"facecolor": "0.55", "alpha": 0.18, "hatch": "///", "edgecolor": "0.45", "linewidth": 0.0}
ANY_ALERT_COLOUR = "#e377c2"
WIDTH_IN = 11.0


def alert_intervals(alerts: Sequence[dict[str, Any]], t_end: float) -> list[tuple[str, float, float]]:
    """``(sensor, raised, cleared)`` per alert; an alert still active at the end lasts to ``t_end``."""
    out = []
    open_: dict[str, float] = {}
    for a in sorted(alerts, key=lambda a: float(a.get("t_boot", math.nan))):
        s, t = a.get("sensor"), float(a.get("t_boot", math.nan))
        if a.get("state") == "raised" and s not in open_:
            open_[s] = t
        elif a.get("state") == "cleared" and s in open_:
            out.append((s, open_.pop(s), t))
    out += [(s, t0, t_end) for s, t0 in open_.items()]
    return sorted(out, key=lambda x: x[1])


def _png(fig: Figure, dpi: int) -> bytes:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _shade(ax: Any, truth: Sequence[dict[str, Any]], intervals: Sequence[tuple[str, float, float]],
           sensors: str | Sequence[str] | None = None) -> None:
    """Shade truth windows and alert intervals of ``sensors`` (all if None) behind the data."""
    want = None if sensors is None else ({sensors} if isinstance(sensors, str) else set(sensors))
    for f in truth:
        if want is None or f["sensor"] in want:
            ax.axvspan(f["t_on"], f["t_off"], zorder=0, **TRUTH_STYLE)
    for s, t0, t1 in intervals:
        if want is None or s in want:
            ax.axvspan(t0, t1, color=SENSOR_COLOUR.get(s, "0.5"), alpha=0.14, zorder=0, linewidth=0)


def _union(spans: Any) -> list[tuple[float, float]]:
    out: list[list[float]] = []
    for t0, t1 in sorted(spans):
        if out and t0 <= out[-1][1]:
            out[-1][1] = max(out[-1][1], t1)
        else:
            out.append([t0, t1])
    return [(a, b) for a, b in out]


def _alert_lanes(ax: Any, intervals: Sequence[tuple[str, float, float]]) -> None:
    """One lane per sensor with its alert intervals (no overlap, so colours never mix)."""
    sensors = list(SENSOR_COLOUR)
    for k, sensor in enumerate(sensors):
        bars = [(t0, t1 - t0) for s, t0, t1 in intervals if s == sensor]
        if bars:
            ax.broken_barh(bars, (len(sensors) - 1 - k + 0.15, 0.7), color=SENSOR_COLOUR[sensor], alpha=0.8)
    ax.set_ylim(0, len(sensors))
    ax.set_yticks([len(sensors) - 1 - k + 0.5 for k in range(len(sensors))])
    ax.set_yticklabels(sensors, fontsize=8)
    ax.tick_params(axis="y", length=0)


def _legend_patches(truth: Sequence[dict[str, Any]], intervals: Sequence[tuple[str, float, float]]) -> list[Patch]:
    out = []
    if truth:
        out.append(Patch(label="injected fault (truth)", **TRUTH_STYLE))
    present = {i[0] for i in intervals}
    for s in [k for k in SENSOR_COLOUR if k in present]:
        out.append(Patch(color=SENSOR_COLOUR.get(s, "0.5"), alpha=0.25, label=f"{s} alert"))
    return out


def _finish(fig: Figure, axes: Sequence[Any], xlim: tuple[float, float], title: str) -> None:
    for ax in axes:
        ax.grid(True, alpha=0.3, linewidth=0.6)
        if all(math.isfinite(v) for v in xlim) and xlim[1] > xlim[0]:
            ax.set_xlim(*xlim)
    axes[-1].set_xlabel("vehicle time since boot (s)")
    fig.suptitle(title, fontsize=12, x=0.01, ha="left")


def _empty(ax: Any, text: str) -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.4")


def telemetry_figure(s: Series, truth: Sequence[dict[str, Any]], xlim: tuple[float, float], dpi: int = 100) -> bytes:
    """Airspeed, AoA, sideslip (measured, and the estimator's state estimate); attitude; specific
    force; body rates."""
    iv = alert_intervals(s.alerts, xlim[1])
    fig = Figure(figsize=(WIDTH_IN, 11.5), layout="constrained")
    axes = fig.subplots(6, 1, sharex=True, height_ratios=[1.2, 1.0, 1.0, 1.2, 1, 1])
    tel = s.tel
    ax = axes[0]
    _shade(ax, truth, iv, "airspeed")
    if tel["airspeed"].size:
        ax.plot(tel["airspeed"][:, 0], tel["airspeed"][:, 1], lw=0.8, color=SENSOR_COLOUR["airspeed"], label="measured")
    if s.est.size:
        ax.plot(s.col("t"), s.col("x_V"), lw=0.9, color="k", alpha=0.7, label="estimated")
    ax.set_ylabel("true airspeed\n(m/s)")
    for ax, key, col, unit in ((axes[1], "aoa", "x_alpha", "angle of attack\nα (deg)"),
                               (axes[2], "sideslip", "x_beta", "sideslip\nβ (deg)")):
        _shade(ax, truth, iv, key)
        a = tel[key]
        if a.size:
            ax.plot(a[:, 0], a[:, 1] * RAD_TO_DEG, lw=0.8, color=SENSOR_COLOUR[key], label="measured")
        if s.est.size and a.size:
            ax.plot(s.col("t"), s.col(col) * RAD_TO_DEG, lw=0.8, color="k", alpha=0.65, label="estimated")
        ax.set_ylabel(unit)
    ax = axes[3]
    a = tel["attitude"]
    if a.size:
        ax.plot(a[:, 0], a[:, 1] * RAD_TO_DEG, lw=0.8, label="roll φ")
        ax.plot(a[:, 0], a[:, 2] * RAD_TO_DEG, lw=0.8, label="pitch θ")
        ax2 = ax.twinx()
        ax2.plot(a[:, 0], np.unwrap(a[:, 3]) * RAD_TO_DEG % 360.0, lw=0.7, color="0.5", ls="--", label="yaw ψ")
        ax2.set_ylabel("yaw (deg)", color="0.4")
        ax2.set_ylim(0, 360)
        ax2.set_yticks([0, 90, 180, 270, 360])
        ax2.legend(loc="upper right", fontsize=8, framealpha=0.8)
    ax.set_ylabel("roll, pitch\n(deg)")
    a = tel["imu"]
    ax = axes[4]
    if a.size:
        ax.plot(a[:, 0], a[:, 1], lw=0.6, label="A_x")
        ax.plot(a[:, 0], a[:, 2], lw=0.6, label="A_y")
        # A_z sits near −g: its own axis keeps A_x, A_y readable
        ax3 = ax.twinx()
        ax3.plot(a[:, 0], a[:, 3], lw=0.6, color="#2ca02c", label="A_z")
        ax3.set_ylabel("A_z (m/s²)", color="#2ca02c")
        ax3.legend(loc="upper right", fontsize=8, framealpha=0.8)
    ax.set_ylabel("specific force\nA_x, A_y (m/s²)")
    ax = axes[5]
    if a.size:
        for c, lab in zip((4, 5, 6), ("p", "q", "r"), strict=True):
            ax.plot(a[:, 0], a[:, c] * RAD_TO_DEG, lw=0.6, label=lab)
    ax.set_ylabel("body rates\n(deg/s)")
    for ax, key in zip(axes, (*TELEMETRY_KEYS, "imu"), strict=True):
        if not tel[key].size:
            _empty(ax, f"no {key} telemetry")
        elif ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", fontsize=8, ncols=4, framealpha=0.8)
    patches = _legend_patches(truth, iv)
    if patches:
        fig.legend(handles=patches, loc="upper right", ncols=len(patches), fontsize=8, frameon=False)
    _finish(fig, axes, xlim, f"{s.vehicle}: telemetry overview")
    return _png(fig, dpi)


def probability_figure(s: Series, truth: Sequence[dict[str, Any]], xlim: tuple[float, float], dpi: int = 100) -> bytes:
    """Hypothesis probabilities p_nf, p_af (eq. 26) with the raw decision and the alerts."""
    iv = alert_intervals(s.alerts, xlim[1])
    fig = Figure(figsize=(WIDTH_IN, 5.0), layout="constrained")
    ax, ax_raw, ax_al = fig.subplots(3, 1, sharex=True, height_ratios=[4, 0.5, 1.0])
    _shade(ax, truth, [])
    for a in (ax_raw, ax_al):
        _shade(a, truth, [])
    for t0, t1 in _union((t0, t1) for _s, t0, t1 in iv):
        ax.axvspan(t0, t1, color=ANY_ALERT_COLOUR, alpha=0.12, zorder=0, linewidth=0)
    if s.est.size:
        t = s.col("t")
        ax.plot(t, s.col("p_nf"), lw=1.0, color="0.25", label=r"$p_{nf}$ (no fault)")
        ax.plot(t, s.col("p_af"), lw=1.0, color="#ff7f0e", label=r"$p_{af}$ (fault)")
        flag = s.col("fault") > 0.5
        ax_raw.fill_between(t, 0, flag.astype(float), step="post", color="#ff7f0e", alpha=0.8, linewidth=0)
        extra = [Patch(color=ANY_ALERT_COLOUR, alpha=0.25, label="any alert")] if iv else []
        ax.legend(handles=ax.get_legend_handles_labels()[0] + _legend_patches(truth, []) + extra, loc="center right",
                  fontsize=8, framealpha=0.85)
    else:
        _empty(ax, "no estimates")
    _alert_lanes(ax_al, iv)
    ax_al.set_ylabel("alerts", fontsize=9)
    ax.set_ylim(-0.03, 1.03)
    ax.set_ylabel("probability")
    ax_raw.set_ylim(0, 1)
    ax_raw.set_yticks([0.5])
    ax_raw.set_yticklabels([r"$p_{af}>p_{nf}$"], fontsize=8)
    ax_raw.tick_params(axis="y", length=0)
    _finish(fig, [ax, ax_raw, ax_al], xlim, f"{s.vehicle}: hypothesis probabilities ({s.method or 'estimator'})")
    return _png(fig, dpi)


def fault_figure(s: Series, truth: Sequence[dict[str, Any]], xlim: tuple[float, float], dpi: int = 100) -> bytes:
    """Fault estimates f̂ ± σ and f̂_w = p_af f̂ (eq. 27) per sensor, with the true bias when known."""
    iv = alert_intervals(s.alerts, xlim[1])
    fig = Figure(figsize=(WIDTH_IN, 7.0), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    t = s.col("t")
    f, sig, fw = s.block("f"), s.block("s"), s.block("w")
    tt = np.linspace(xlim[0], xlim[1], 4000) if all(math.isfinite(v) for v in xlim) else np.zeros(0)
    true_f, known = true_fault_vector(tt, truth) if truth else (None, None)
    for ax, ch in zip(axes, CHANNELS, strict=True):
        j, sensor, scale, unit = ch.index, ch.sensor, ch.scale, ch.unit
        _shade(ax, truth, iv, sensor)
        c = SENSOR_COLOUR[sensor]
        if t.size and np.isfinite(f[:, j]).any():
            ax.fill_between(t, (f[:, j] - sig[:, j]) * scale, (f[:, j] + sig[:, j]) * scale, color=c, alpha=0.25,
                            linewidth=0, label=r"$\hat{f} \pm \sigma$")
            ax.plot(t, f[:, j] * scale, lw=0.9, color=c, label=r"$\hat{f}$ (fault filter)")
            ax.plot(t, fw[:, j] * scale, lw=1.0, color="k", ls="--", alpha=0.8, label=r"$\hat{f}_w = p_{af}\,\hat{f}$")
            # the ±σ band is huge right after each reinitialisation (P₀_f): zoom on the estimate itself
            vals = np.concatenate([f[:, j][np.isfinite(f[:, j])] * scale, [0.0]])
            if true_f is not None:
                vals = np.concatenate([vals, true_f[known[:, j], j] * scale])
            lo, hi = np.percentile(vals, [0.5, 99.5])
            pad = max(0.25 * (hi - lo), 1.0 if j == 0 else 0.5)
            ax.set_ylim(lo - pad, hi + pad)
        else:
            _empty(ax, f"no {sensor} channel in the fault vector")
        if true_f is not None and tt.size:
            y = np.where(known[:, j], true_f[:, j] * scale, np.nan)
            ax.plot(tt, y, color="0.2", lw=1.4, drawstyle="steps-post", label="true bias")
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_ylabel(f"{ch.label}\nfault ({unit})")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", fontsize=8, ncols=4, framealpha=0.85)
    patches = _legend_patches(truth, iv)
    if patches:
        fig.legend(handles=patches, loc="upper right", ncols=len(patches), fontsize=8, frameon=False)
    _finish(fig, axes, xlim, f"{s.vehicle}: fault estimates")
    return _png(fig, dpi)


def qd0_figure(s: Series, truth: Sequence[dict[str, Any]], xlim: tuple[float, float], dpi: int = 100) -> bytes:
    """Turbulence intensity estimate Q_d⁰ (eq. 34), airspeed and angle channels on their own axes."""
    fig = Figure(figsize=(WIDTH_IN, 4.8), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    t = s.col("t")
    q = s.block("qd0")
    for ax in axes:
        _shade(ax, truth, [])
    if t.size and np.isfinite(q).any() and np.nanmax(np.abs(q)) > 0:
        axes[0].plot(t, q[:, 0], lw=0.8, color=SENSOR_COLOUR["airspeed"], label=r"$Q_d^0$ airspeed")
        axes[1].plot(t, q[:, 1] * RAD_TO_DEG**2, lw=0.8, color=SENSOR_COLOUR["aoa"], label=r"$Q_d^0$ AoA")
        axes[1].plot(t, q[:, 2] * RAD_TO_DEG**2, lw=0.8, color=SENSOR_COLOUR["sideslip"], label=r"$Q_d^0$ sideslip")
        for ax in axes:
            ax.axhline(0.0, color="0.6", lw=0.6)
            ax.legend(loc="upper left", fontsize=8, ncols=3, framealpha=0.85)
    else:
        _empty(axes[0], r"$Q_d^0$ is zero: no covariance adaptation with this method" if t.size else "no estimates")
    axes[0].set_ylabel("airspeed\n((m/s)²)")
    axes[1].set_ylabel("AoA, sideslip\n(deg²)")
    _finish(fig, axes, xlim, f"{s.vehicle}: turbulence intensity $Q_d^0$ (window estimate, eq. 34, before clipping)")
    return _png(fig, dpi)


FIGURES = (
    ("telemetry", "Telemetry overview", telemetry_figure),
    ("probabilities", "Hypothesis probabilities", probability_figure),
    ("faults", "Fault estimates", fault_figure),
    ("qd0", "Turbulence intensity Q_d⁰", qd0_figure),
)
