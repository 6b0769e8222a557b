"""How responsive the review page is on a long flight, in headless chromium (Debian's, via playwright).

    python tools/bench_review_page.py                 # a 1-hour flight at 50 Hz, every series 180,000 samples
    python tools/bench_review_page.py --hours 2 --json

Builds the interactive figures of a synthetic flight (airspeed reading, estimated airspeed and AoA,
``p_nf``/``p_af``, ``f̂ ± σ``, attitude, all at ``--hz``), writes the page, opens it and reports: the page's
size, the time from navigation until every plot is drawn, and the time one zoom takes to re-draw every
series (one run of the decimation callback, measured in the page with ``performance.now()``; the
browser then paints), for a zoom to the
whole flight, to 10 minutes and to 10 s.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]

ZOOM_JS = """async ([a, b]) => { const r = Bokeh.documents[0].get_model_by_name('t_range');
  const cb = r.js_property_callbacks['change:start'][0];
  r.setv({start: a, end: b});
  await cb.execute(r);  // the zoom's own run is asynchronous: time one run of the same callback
  const t0 = performance.now(); await cb.execute(r); return performance.now() - t0; }"""


def build_page(path: Path, hours: float, hz: float) -> int:
    from uavfdd.review import interactive
    from uavfdd.review.collect import Series

    n = int(hours * 3600 * hz)
    rng = np.random.default_rng(1)
    t = 30.0 + np.arange(n) / hz
    tas = 22.0 + 0.3 * rng.standard_normal(n)
    est = np.full((n, len(Series.COLUMNS)), np.nan)
    cols = {c: i for i, c in enumerate(Series.COLUMNS)}
    est[:, cols["t"]] = t
    est[:, cols["p_nf"]] = 0.999
    est[:, cols["p_af"]] = 0.001
    est[:, cols["x_V"]] = tas - 0.1
    est[:, cols["x_alpha"]] = 0.05 + 0.01 * rng.standard_normal(n)
    for k in ("V", "alpha"):
        est[:, cols[f"f_{k}"]] = 0.1 * rng.standard_normal(n)
        est[:, cols[f"s_{k}"]] = 0.2
    att = np.column_stack([t, 0.1 * np.sin(t / 30), 0.05 * np.cos(t / 20), np.zeros(n)])
    tel = {"airspeed": np.column_stack([t, tas]), "aoa": np.column_stack([t, est[:, cols["x_alpha"]]]),
           "sideslip": np.zeros((0, 2)), "attitude": att, "imu": np.zeros((0, 7))}
    s = Series("sys1", 1, tel, est, [{"sensor": "airspeed", "state": "raised", "t_boot": 600.0},
                                     {"sensor": "airspeed", "state": "cleared", "t_boot": 700.0}], None, "dmae-uav")
    script, divs = interactive.embed({"sys1": interactive.vehicle_layout(s, [])})
    path.write_text(f"<!DOCTYPE html><html><head><meta charset='utf-8'>{interactive.resources().render_js()}"
                    f"{script}</head><body>{divs['sys1']}</body></html>", encoding="utf-8")
    return n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--hz", type=float, default=50.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        print("needs Debian's chromium (apt-get install chromium)", file=sys.stderr)
        return 2
    tmp = Path(tempfile.mkdtemp(prefix="uavfdd-page-"))
    page_path = tmp / "long.html"
    t0 = time.perf_counter()
    n = build_page(page_path, args.hours, args.hz)
    res = {"samples_per_series": n, "build_s": time.perf_counter() - t0, "page_mb": page_path.stat().st_size / 1e6}
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(str(tmp / "profile"), executable_path=chromium, args=ARGS,
                                                   headless=True, viewport={"width": 1200, "height": 1400})
        page = ctx.new_page()
        errors: list[str] = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        t0 = time.perf_counter()
        page.goto(page_path.as_uri())
        page.wait_for_function("() => window.Bokeh && Bokeh.documents.length > 0 && [...Bokeh.documents[0]"
                               ".all_models].filter(m => m.name === 'view').every(m => m.data.t.length > 0)",
                               timeout=300_000)
        res["load_to_drawn_s"] = time.perf_counter() - t0
        end = 30.0 + args.hours * 3600
        for label, (a, b) in (("whole_flight", (30.0, end)), ("10_min", (1200.0, 1800.0)), ("10_s", (1500.0, 1510.0))):
            res[f"zoom_{label}_ms"] = min(page.evaluate(ZOOM_JS, [a + k * 1e-3, b]) for k in range(3))
        res["console_errors"] = errors
        ctx.close()
    shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"{n:,} samples per series, page {res['page_mb']:.1f} MB (built in {res['build_s']:.1f} s)")
        print(f"  navigation → every plot drawn   {res['load_to_drawn_s']:6.2f} s")
        for label in ("whole_flight", "10_min", "10_s"):
            print(f"  zoom to {label:13s} re-draw   {res[f'zoom_{label}_ms']:6.1f} ms")
        print(f"  console errors: {len(errors)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
