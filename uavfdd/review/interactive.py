"""The review report's interactive figures (Bokeh): one time axis for every plot, zoom, pan, hover.

Bokeh, as PX4 Flight Review uses it: its JavaScript is inlined into the page
(``Resources(mode="inline")``, the core library only, ~1.3 MB), so the report stays one file that opens
offline; every figure shares one ``Range1d`` for time, so zooming or panning one moves them all; the
data go into the page as binary arrays (float32), and each plot has hover values, the alert spans
(raised → cleared, in the sensor's colour) and the truth file's fault windows (grey, hatched).

Decimation (so a 1-hour flight at 50 Hz stays responsive): the page holds every sample of every
series, but draws at most :data:`MAX_POINTS` per series. One JavaScript callback on the shared time
range (:data:`DECIMATE_JS`) re-draws each series from its full arrays whenever the visible window
changes: inside a window that holds at most ``MAX_POINTS`` samples, every sample; in a wider window
the minimum and the maximum of each of ``MAX_POINTS / 2`` buckets, in time order, so no spike is
lost at any zoom; a band (``f̂ ± σ``) keeps each bucket's lowest ``f̂ − σ`` and highest ``f̂ + σ``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from bokeh.document import Document
from bokeh.embed import components
from bokeh.events import DocumentReady
from bokeh.layouts import column
from bokeh.models import (
    Band,
    BoxAnnotation,
    ColumnDataSource,
    CustomJS,
    HoverTool,
    Legend,
    Range1d,
)
from bokeh.plotting import figure
from bokeh.resources import Resources

from ..channels import CHANNELS, RAD_TO_DEG
from ..scoring import true_fault_vector
from .collect import Series
from .plots import ANY_ALERT_COLOUR, SENSOR_COLOUR, alert_intervals

MAX_POINTS = 4000
"""Points drawn per series at most (in a wider window: the extremes of MAX_POINTS / 2 buckets)."""
WIDTH_PX = 1100
TIME_RANGE_NAME = "t_range"
"""Name of the shared time range in the page (``Bokeh.documents[0].get_model_by_name``)."""

DECIMATE_JS = """
const start = t_range.start, end = t_range.end;
function lower(a, x) { let lo = 0, hi = a.length; while (lo < hi) { const m = (lo + hi) >> 1; if (a[m] < x) lo = m + 1; else hi = m; } return lo; }
for (const [full, view, kind] of pairs) {
  const d = full.data, t = d.t, n = t.length;
  const i0 = Math.max(0, lower(t, start) - 1), i1 = Math.min(n, lower(t, end) + 1);
  const cols = Object.keys(d), out = {};
  for (const c of cols) out[c] = [];
  const m = i1 - i0;
  if (m <= max_points) {
    // copied by hand: Bokeh's typed arrays do not take subarray()'s arguments as a plain typed array does
    for (const c of cols) { const src = d[c], a = new Array(m); for (let i = 0; i < m; i++) a[i] = src[i0 + i]; out[c] = a; }
  } else {
    const buckets = Math.floor(max_points / 2), step = m / buckets;
    for (let b = 0; b < buckets; b++) {
      const s = i0 + Math.floor(b * step), e = Math.min(i1, i0 + Math.floor((b + 1) * step));
      if (e <= s) continue;
      if (kind === "band") {
        let lo = Infinity, hi = -Infinity, mid = 0, k = 0;
        for (let i = s; i < e; i++) { const l = d.lo[i], h = d.hi[i]; if (l < lo) lo = l; if (h > hi) hi = h; if (Number.isFinite(d.y[i])) { mid += d.y[i]; k++; } }
        for (const tt of [t[s], t[e - 1]]) { out.t.push(tt); out.lo.push(Number.isFinite(lo) ? lo : NaN); out.hi.push(Number.isFinite(hi) ? hi : NaN); out.y.push(k ? mid / k : NaN); }
      } else {
        let imin = -1, imax = -1;
        for (let i = s; i < e; i++) { const v = d.y[i]; if (!Number.isFinite(v)) continue; if (imin < 0 || v < d.y[imin]) imin = i; if (imax < 0 || v > d.y[imax]) imax = i; }
        if (imin < 0) { for (const c of cols) out[c].push(c === "t" ? t[s] : NaN); continue; }
        const first = Math.min(imin, imax), second = Math.max(imin, imax);
        for (const i of (first === second ? [first] : [first, second])) for (const c of cols) out[c].push(d[c][i]);
      }
    }
  }
  view.data = out;
}
"""
"""Re-draw every series for the visible time window (see the module docstring)."""


def resources() -> Resources:
    """BokehJS, core library only, inlined."""
    return Resources(mode="inline", components=["bokeh"])


def _f32(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float32)


class _Page:
    """The figures of one vehicle, their sources and the shared time range."""

    def __init__(self, t0: float, t1: float, truth: Sequence[dict[str, Any]],
                 intervals: Sequence[tuple[str, float, float]]) -> None:
        pad = 0.01 * max(t1 - t0, 1.0)
        self.t_range = Range1d(t0 - pad, t1 + pad, name=TIME_RANGE_NAME)
        self.truth = truth
        self.intervals = intervals
        self.pairs: list[tuple[ColumnDataSource, ColumnDataSource, str]] = []
        self.figures: list[Any] = []

    def figure(self, title: str, y_label: str, height: int = 210, y_range: Any = None) -> Any:
        kw = {"y_range": y_range} if y_range is not None else {}
        fig = figure(title=title, width=WIDTH_PX, height=height, x_range=self.t_range, y_axis_label=y_label,
                     tools="xpan,xwheel_zoom,box_zoom,reset,save", active_drag="xpan", active_scroll="xwheel_zoom",
                     output_backend="canvas", name=f"fig{len(self.figures)}", **kw)
        fig.xaxis.axis_label = "vehicle time (s)"
        fig.add_layout(Legend(click_policy="hide", location="top_left", background_fill_alpha=0.6), "center")
        for f in self.truth:
            fig.add_layout(BoxAnnotation(left=f["t_on"], right=f["t_off"], fill_color="grey", fill_alpha=0.12,
                                         hatch_pattern="/", hatch_alpha=0.35, hatch_color="grey", line_alpha=0,
                                         level="underlay", name="truth"))
        for sensor, a, b in self.intervals:
            fig.add_layout(BoxAnnotation(left=a, right=b, fill_color=SENSOR_COLOUR.get(sensor, ANY_ALERT_COLOUR),
                                         fill_alpha=0.15, line_alpha=0, level="underlay", name=f"alert-{sensor}"))
        self.figures.append(fig)
        return fig

    def _sources(self, data: dict[str, np.ndarray], kind: str) -> ColumnDataSource:
        full = ColumnDataSource({k: _f32(v) for k, v in data.items()}, name="full")
        view = ColumnDataSource({k: np.zeros(0, dtype=np.float32) for k in data}, name="view")
        self.pairs.append((full, view, kind))
        return view

    def line(self, fig: Any, t: np.ndarray, y: np.ndarray, label: str, color: str, unit: str,
             width: float = 1.3, dash: str = "solid") -> None:
        if t.size == 0:
            return
        view = self._sources({"t": t, "y": y}, "line")
        r = fig.line("t", "y", source=view, color=color, line_width=width, line_dash=dash, legend_label=label)
        fig.add_tools(HoverTool(renderers=[r], tooltips=[(label, f"@y{{0.000}} {unit}"), ("t", "@t{0.00} s")],
                                mode="vline"))

    def band(self, fig: Any, t: np.ndarray, y: np.ndarray, sigma: np.ndarray, label: str, color: str,
             unit: str) -> None:
        if t.size == 0:
            return
        view = self._sources({"t": t, "y": y, "lo": y - sigma, "hi": y + sigma}, "band")
        fig.add_layout(Band(base="t", lower="lo", upper="hi", source=view, fill_color=color, fill_alpha=0.25,
                            line_alpha=0))
        r = fig.line("t", "y", source=view, color=color, line_width=1.4, legend_label=label)
        fig.add_tools(HoverTool(renderers=[r], mode="vline", tooltips=[
            ("f̂", f"@y{{+0.000}} {unit}"), ("f̂ − σ", f"@lo{{+0.000}} {unit}"), ("f̂ + σ", f"@hi{{+0.000}} {unit}"),
            ("t", "@t{0.00} s")]))

    def finish(self) -> Any:
        cb = CustomJS(args={"t_range": self.t_range, "pairs": self.pairs, "max_points": MAX_POINTS},
                      code=DECIMATE_JS)
        self.t_range.js_on_change("start", cb)
        self.t_range.js_on_change("end", cb)
        layout = column(*self.figures)
        layout.tags = [cb]  # the page's document runs it once ready (see :func:`embed`)
        return layout


def vehicle_layout(s: Series, truth: Sequence[dict[str, Any]]) -> Any:
    """The interactive figures of one vehicle (a Bokeh layout): each air-data reading against the
    estimated true value, ``p_nf``/``p_af``, ``f̂ ± σ`` per sensor (with the true fault from the truth
    file), and the attitude."""
    t0, t1 = s.time_range()
    if not (math.isfinite(t0) and math.isfinite(t1)):
        t0, t1 = 0.0, 1.0
    page = _Page(t0, t1, truth, alert_intervals(s.alerts, t1))
    te = s.col("t")
    for ch in CHANNELS:
        tel = s.tel.get(ch.sensor)
        has_est = te.size and np.isfinite(s.col(f"f_{ch.key}")).any()
        if (tel is None or not tel.size) and not has_est:
            continue
        fig = page.figure(f"{ch.label}: reading and estimate", ch.unit)
        if tel is not None and tel.size:
            page.line(fig, tel[:, 0], tel[:, 1] * ch.scale, "reading", "#7f7f7f", ch.unit, width=1.0)
        if has_est:
            page.line(fig, te, s.col(f"x_{ch.key}") * ch.scale, "estimated true value", SENSOR_COLOUR[ch.sensor],
                      ch.unit)
    if te.size:
        fig = page.figure("hypotheses", "probability", y_range=Range1d(-0.02, 1.02))
        page.line(fig, te, s.col("p_nf"), "p_nf (no fault)", "#1f77b4", "")
        page.line(fig, te, s.col("p_af"), "p_af (fault)", "#d62728", "")
        for ch in CHANNELS:
            f = s.col(f"f_{ch.key}")
            if not np.isfinite(f).any():
                continue
            fig = page.figure(f"{ch.label}: fault estimate f̂ ± σ", ch.unit)
            page.band(fig, te, f * ch.scale, s.col(f"s_{ch.key}") * ch.scale, "f̂ ± σ", SENSOR_COLOUR[ch.sensor],
                      ch.unit)
            true_f = _true_fault(truth, ch.sensor, te)
            if true_f is not None:
                page.line(fig, te, true_f * ch.scale, "true fault", "black", ch.unit, width=1.0, dash="dashed")
    att = s.tel.get("attitude")
    if att is not None and att.size:
        fig = page.figure("attitude", "deg", height=180)
        page.line(fig, att[:, 0], att[:, 1] * RAD_TO_DEG, "roll", "#9467bd", "deg", width=1.0)
        page.line(fig, att[:, 0], att[:, 2] * RAD_TO_DEG, "pitch", "#8c564b", "deg", width=1.0)
    return page.finish()


def _true_fault(truth: Sequence[dict[str, Any]], sensor: str, t: np.ndarray) -> np.ndarray | None:
    """The injected bias of ``sensor`` at times ``t`` (NaN where a non-bias fault makes it unknown),
    or None without a fault of that sensor."""
    if not any(f["sensor"] == sensor for f in truth):
        return None
    f, known = true_fault_vector(t, truth)
    j = [c.sensor for c in CHANNELS].index(sensor)
    return np.where(known[:, j], f[:, j], np.nan)


def embed(layouts: dict[str, Any]) -> tuple[str, dict[str, str]]:
    """The page's ``<script>`` blocks and one ``<div>`` per vehicle (by name) for ``layouts``."""
    if not layouts:
        return "", {}
    doc = Document()
    for layout in layouts.values():
        doc.add_root(layout)
        for cb in layout.tags:
            doc.js_on_event(DocumentReady, cb)  # the first drawing: every series for the whole flight
    script, divs = components(layouts)
    return script, dict(divs)
